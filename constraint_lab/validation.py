"""The checks on user-supplied numbers, written once.

One rule for every number a user hands to constraint_lab (solver settings, time steps,
scene positions, masses, compliance, params): it must be a real number -- a Python or numpy
int or float, or an array of them.  **Strings and bools are rejected everywhere**
(``dt="0.01"``, ``dt=True``, ``inv_mass="1"`` are mistakes, not numbers), and so are complex
values (a complex position has no meaning in a scene).  Integers (counts, seeds, dimensions)
are ints but not bools.

Every function takes ``what``, the start of the sentence naming the setting
(``"solver dt"``, ``"constraint 'distance': compliance"``), and raises
:class:`constraint_lab.SceneError` (a ``ValueError``) with one sentence saying what is wrong.
Callers raising another family pass ``error=``.

This module sits at the bottom of the layers (beside :mod:`.ops` and :mod:`.errors`): any
module may use it.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, TypeGuard

import numpy as np

from .errors import SceneError

__all__ = ["integer", "is_integer", "number", "real_array"]

REAL_KINDS = "iuf"
"""numpy dtype kinds accepted as numbers: signed, unsigned, floating (not bool ``b``, complex
``c``, strings ``U``/``S``, objects ``O``)."""


def is_integer(value: Any) -> TypeGuard[int]:
    """``value`` is a Python or numpy integer, and not a bool (a type guard: where it holds,
    the value compares and computes as an ``int``)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def integer(
    what: str,
    value: Any,
    minimum: int | None = None,
    *,
    maximum: int | None = None,
    error: type[Exception] = SceneError,
) -> int:
    """``value`` as an ``int`` (``>= minimum``, ``<= maximum`` when given), or ``error``."""
    if not is_integer(value) or (minimum is not None and value < minimum):
        bound = "" if minimum is None else f" >= {minimum}"
        raise error(f"{what} must be an integer{bound}, got {value!r}")
    if maximum is not None and value > maximum:
        raise error(f"{what} must be at most {maximum}, got {value!r}")
    return int(value)


def _is_real_scalar(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return False
    if isinstance(value, np.ndarray):
        return value.ndim == 0 and value.dtype.kind in REAL_KINDS
    return isinstance(value, numbers.Real)


def number(
    what: str, value: Any, *, low: float | None = None, low_open: bool = False, error: type[Exception] = SceneError
) -> float:
    """``value`` as a finite ``float`` (``> low`` when ``low_open``, else ``>= low``), or
    ``error``.  Strings, bools and complex numbers are not numbers."""
    if not _is_real_scalar(value):
        raise error(f"{what} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (low is not None and (v < low or (low_open and v == low))):
        bound = "" if low is None else f" and {'>' if low_open else '>='} {low}"
        raise error(f"{what} must be finite{bound}, got {value!r}")
    return v


def real_array(what: str, value: Any, *, got: str = "type", error: type[Exception] = SceneError) -> np.ndarray:
    """``value`` as a fresh, C-ordered float64 array, or ``error`` when it is not made of real
    numbers.

    C order: a Fortran-ordered (or otherwise strided) input is copied into the row-major
    layout the solver's flat views need.  ``got`` says how the message shows a rejected
    value: ``"type"`` (its type name, for large arrays) or ``"repr"``.  Finiteness is the
    caller's business (NaN is a number; where it is an error the caller says where it is).
    """

    def reject() -> Exception:
        shown = type(value).__name__ if got == "type" else repr(value)
        return error(f"{what} must be numeric, got {shown}")

    if value is None or isinstance(value, (str, bytes, bool, np.bool_)):
        raise reject()  # np.array(None, dtype=float) is NaN: say what is really wrong
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        raise reject() from None
    if raw.dtype.kind == "O":
        # e.g. Fractions or Python ints too large for int64: numbers, but no numeric dtype
        if not all(_is_real_scalar(v) for v in raw.reshape(-1)):
            raise reject()
    elif raw.dtype.kind == "c":
        raise error(f"{what} must be real numbers, got complex values")
    elif raw.dtype.kind not in REAL_KINDS:
        raise reject()
    try:
        return np.array(raw, dtype=float, order="C")
    except (TypeError, ValueError, OverflowError):
        raise reject() from None
