"""Which line of the user's error function an exception came from.

An error function fails deep inside numpy or sympy; the message a user can act on names *their*
line: ``at plugins/bend.py:12 `if d > 0:```.
"""

from __future__ import annotations

import linecache
import os
import traceback
from collections.abc import Callable


def blame(exc: BaseException, fn: Callable | None) -> str | None:
    """``at FILE:LINE `SOURCE``` for the innermost frame of ``fn``'s file in ``exc``'s
    traceback (None when the exception did not pass through it).

    >>> def f(x):
    ...     return x + "s"
    >>> try:
    ...     f(1)
    ... except TypeError as exc:
    ...     print(blame(exc, f).split(" `")[1])
    return x + "s"`
    """
    code = getattr(getattr(fn, "__wrapped__", fn), "__code__", None)
    if code is None:
        return None
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if f.filename == code.co_filename]
    if not frames:
        return None
    frame = frames[-1]
    line = (frame.line or linecache.getline(frame.filename, frame.lineno or 0)).strip()
    try:
        shown = os.path.relpath(frame.filename)
        if shown.startswith(".." + os.sep + ".."):
            shown = frame.filename
    except ValueError:  # another drive (Windows)
        shown = frame.filename
    return f"at {shown}:{frame.lineno} `{line}`" if line else f"at {shown}:{frame.lineno}"
