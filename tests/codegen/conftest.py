"""Put this folder on sys.path so the codegen tests share ``codegen_support``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
