"""Names of constraints and scenes: plain identifiers.

A name ends up in generated code (a C function, a Python module's header), file names,
Markdown and JUnit reports and terminal logs, so it is kept to characters that mean nothing
special in any of them: ASCII letters, digits and ``_``, with ``-`` and ``.`` allowed inside
(``strain_triangle``, ``bend-2``, ``cloth.shear``).  It starts with a letter or ``_``.  ASCII
only, so that two names that look alike are alike (``foo`` and ``foo\\u200b``, a Latin and a
Cyrillic ``a``).

>>> check_name("strain_triangle"), check_name("cloth.shear-2")
(None, None)
>>> check_name("x\\nimport os")
"must be a plain identifier (ASCII letters, digits and '_', with '-' and '.' inside), got 'x\\\\nimport os'"
"""

from __future__ import annotations

import re
from typing import Any

MAX_NAME_LENGTH = 100
"""Longer names are refused: they become file names and table columns."""

NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:[-.][A-Za-z0-9_]+)*\Z")
RULE = "a plain identifier (ASCII letters, digits and '_', with '-' and '.' inside)"


def check_name(name: Any) -> str | None:
    """Why ``name`` is not a valid constraint or scene name (a phrase), or None if it is."""
    if not isinstance(name, str):
        return f"must be a string, got {type(name).__name__}"
    if len(name) > MAX_NAME_LENGTH:
        return f"must be at most {MAX_NAME_LENGTH} characters, got {len(name)}"
    if not NAME_PATTERN.match(name):
        return f"must be {RULE}, got {shown(name)}"
    return None


def shown(text: Any, limit: int = 60) -> str:
    """``repr``-like quoting (of any value, a string most often) that is always printable ASCII (control characters, lone
    surrogates and invisible characters as escapes), cut to ``limit`` characters."""
    out = repr(text).encode("ascii", "backslashreplace").decode("ascii")
    return out if len(out) <= limit else out[: limit - 4] + "...'"
