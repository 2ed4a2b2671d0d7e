"""``python -m constraint_lab``."""

from .cli.main import console_main

console_main()
