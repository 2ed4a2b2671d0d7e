"""The ``constraint-lab`` command line."""

from .exitcodes import CLIError, ExitCode
from .main import main

__all__ = ["CLIError", "ExitCode", "main"]
