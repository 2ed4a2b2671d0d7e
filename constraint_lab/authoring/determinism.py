"""Detect an error function that does not return the same value for the same input.

A function that reads a random generator, a clock or mutable global state still "works" --
until a finite difference divides its noise by a step of 1e-8.  The check is cheap: evaluate
the same configurations twice and compare.  Differences of a few ulps are tolerated (numpy's
SIMD reductions may round differently for temporaries at another alignment); anything larger
is a bug in the function, not a rounding artefact.

>>> import numpy as np
>>> import constraint_lab as cl
>>> @cl.constraint(arity=1)
... def noisy(a):
...     return a[..., 0] + np.random.default_rng().random(a.shape[:-1])
>>> X = np.zeros((5, 1, 2))
>>> nondeterminism(noisy, X, {}) > 0
True
>>> check_deterministic(noisy, X, {})
Traceback (most recent call last):
...
constraint_lab.errors.ConstraintError: constraint 'noisy' is not deterministic: ...
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from ..errors import ConstraintError

if TYPE_CHECKING:
    from .constraint import Constraint

ULPS = 8.0
"""Differences up to ``ULPS * eps * max(1, |C|)`` count as rounding, not non-determinism."""


def nondeterminism(c: "Constraint", X: np.ndarray, params: Mapping[str, Any]) -> float:
    """Largest difference between two evaluations of ``c`` at the same ``X``, in units of
    ``max(1, |C|)`` (0.0 for a deterministic function).  NaN in both runs counts as equal;
    NaN in one run only counts as an infinite difference."""
    X = c.check_points(X)
    first = np.array(c.evaluate(X, params, check=False), dtype=float)
    second = np.array(c.evaluate(X, params, check=False), dtype=float)
    both_nan = np.isnan(first) & np.isnan(second)
    with np.errstate(all="ignore"):
        diff = np.abs(first - second) / np.maximum(1.0, np.abs(first))
    diff = np.where(both_nan | (first == second), 0.0, diff)  # equal infinities too
    diff = np.where(np.isnan(diff), np.inf, diff)
    return float(diff.max(initial=0.0))


def check_deterministic(c: "Constraint", X: np.ndarray, params: Mapping[str, Any]) -> None:
    """Raise :class:`ConstraintError` naming ``c`` when two evaluations at ``X`` differ by
    more than rounding."""
    diff = nondeterminism(c, X, params)
    if diff > ULPS * np.finfo(float).eps:
        raise ConstraintError(
            f"constraint '{c.name}' is not deterministic: two evaluations of the same "
            f"configurations differ by up to {diff:.3g} (relative), which finite differences "
            "amplify; does the error function use random numbers, a clock or global state?",
            constraint=c.name,
        )
