"""The engine's floating-point precision: the one table every threshold is computed from.

A solver, a report and the generated code run in one :class:`Precision` -- ``float64`` (the
default: prototyping and measuring) or ``float32`` (what engines and GPUs run).  Nothing
downstream keeps a constant of its own for one precision: finite-difference steps, the
quotient's rounding-noise floor, the zero-gradient test, convergence tolerances, residual
floors and conditioning limits are each a formula in the precision's machine epsilon
``eps`` (and, where an underflow matters, its smallest normal number ``tiny``), so a new
precision is one entry in :data:`PRECISIONS`.

>>> precision_of("float32").eps
1.1920928955078125e-07
>>> precision_of(None).name
'float64'
>>> precision_of("float16")
Traceback (most recent call last):
    ...
ValueError: unknown precision 'float16'; choose from float64, float32
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_PRECISION", "PRECISIONS", "Precision", "precision_of"]


@dataclass(frozen=True)
class Precision:
    """One floating-point format the engine computes in.

    ``dtype`` is numpy's real type, ``complex_dtype`` the complex type complex step perturbs
    in; ``eps`` the machine epsilon (the gap above 1.0), ``tiny`` the smallest normal number,
    ``huge`` the largest finite one; ``digits`` the significant decimal digits that identify
    every value (a literal printed with this many reads back as the same number: what
    generated code prints its literals with).
    """

    name: str
    dtype: type[np.floating]
    complex_dtype: type[np.complexfloating]
    digits: int

    @property
    def eps(self) -> float:
        return float(np.finfo(self.dtype).eps)

    @property
    def tiny(self) -> float:
        return float(np.finfo(self.dtype).tiny)

    @property
    def huge(self) -> float:
        return float(np.finfo(self.dtype).max)

    def __str__(self) -> str:
        return self.name


PRECISIONS: dict[str, Precision] = {
    p.name: p
    for p in (
        Precision("float64", np.float64, np.complex128, digits=17),
        Precision("float32", np.float32, np.complex64, digits=9),
    )
}
"""Every precision, by name; the CLI's ``--precision`` choices follow it."""

DEFAULT_PRECISION = "float64"


def precision_of(precision: str | Precision | None) -> Precision:
    """The :class:`Precision` named ``precision`` (``None``: the default); one sentence
    naming the choices for an unknown one."""
    if isinstance(precision, Precision):
        return precision
    name = DEFAULT_PRECISION if precision is None else precision
    try:
        return PRECISIONS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown precision {precision!r}; choose from {', '.join(PRECISIONS)}") from None
