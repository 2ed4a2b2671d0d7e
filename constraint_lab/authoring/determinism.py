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

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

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


BATCH_PROBES = 3
"""Configurations evaluated alone to check that the batch does not mix them."""

BATCH_TOLERANCE = 1e-9
"""Relative difference (to ``max(1, |C|)``) allowed between a configuration evaluated alone
and inside the batch: SIMD kernels round a lone element and a long array differently by a
few ulps; a function that sums, averages or rolls over the batch is off by O(1)."""


def _one(value: Any, i: int, n: int, trailing: int) -> Any:
    """Configuration ``i`` of a param: its row when it has one per configuration."""
    arr = np.asarray(value)
    return value[i : i + 1] if arr.ndim > trailing and arr.shape[0] == n else value


def check_batch_independent(c: "Constraint", X: np.ndarray, params: Mapping[str, Any]) -> None:
    """Raise :class:`ConstraintError` naming ``c`` when configurations evaluated alone differ
    from the same configurations inside the batch ``X`` ``(n, arity, d)``: the function
    reduces or shifts over the batch axis (``.sum()``, ``.mean()``, ``np.roll``) instead of
    over the last axis, and every number measured from it is meaningless.  Costs
    :data:`BATCH_PROBES` + 1 evaluations, once per entry (never in the solver's sweeps)."""
    n, d = X.shape[0], X.shape[-1]
    if n < 2:
        return
    batch = np.array(c.evaluate(X, params, check=False), dtype=float)
    for i in sorted({0, n // 2, n - 1})[:BATCH_PROBES]:
        own = {
            k: _one(v, i, n, len(c.param_specs[k].resolved_shape(d)) if k in c.param_specs else 0)
            for k, v in params.items()
        }
        alone = np.array(c.evaluate(X[i : i + 1], own, check=False), dtype=float)[0]
        inside = batch[i]
        with np.errstate(all="ignore"):
            diff = np.abs(alone - inside) / np.maximum(1.0, np.abs(inside))
        ok = (alone == inside) | (np.isnan(alone) & np.isnan(inside)) | (diff <= BATCH_TOLERANCE)
        if not np.all(ok):
            j = int(np.argmin(np.ravel(ok)))  # the first value that disagrees
            raise ConstraintError(
                f"constraint '{c.name}' mixes the configurations of its batch: configuration {i} "
                f"evaluated alone gives {np.ravel(alone)[j]:.6g}, inside a batch of {n} "
                f"{np.ravel(inside)[j]:.6g} (a .sum(), .mean() or np.roll over the leading axes?); "
                "reduce over the last axis only (p[..., 0], axis=-1)",
                constraint=c.name,
            )
