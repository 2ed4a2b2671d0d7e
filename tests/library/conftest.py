"""Put this folder on sys.path so the library and scene tests share ``stdlib_cases``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
