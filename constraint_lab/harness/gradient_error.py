"""Gradient error of one finite-difference method against the reference.

At the method's default relative step: median and max of the per-configuration relative
error (:func:`~.metrics.relative_errors`).  Over the step sweep ``SWEEP_STEPS`` (relative
steps, like every step in constraint_lab): the median error at each step, the best step and
its error, and the observed order (:func:`~.metrics.observed_order`).  Cost: error-function
evaluations per gradient and the wall time of one batched call divided by the batch size.
"""

from __future__ import annotations

import time
import warnings
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ComplexStepWarning, ConstraintError
from ..gradients import METHODS, value_and_gradient
from .metrics import finite_max, finite_median, nonfinite_count, observed_order, relative_errors
from .schema import GradientEntry, SweepPoint

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

SWEEP_STEPS = tuple(float(10.0 ** (-k / 2)) for k in range(2, 27))
"""Relative steps of the sweep: half decades from 1e-1 to 1e-13 (25 points)."""

TIMING_SECONDS = 0.02
"""Minimum total wall time of the timing loop (best of the repeats is kept)."""


def quiet_value_and_gradient(c: "Constraint", X: np.ndarray, params: dict, method: str, step: float | None = None):
    """``value_and_gradient`` with the complex-step warning silenced: the harness reports
    non-analytic ops itself (``c.nonanalytic``), once, in the report."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComplexStepWarning)
        return value_and_gradient(c, X, params, method, step=step)


def fd_gradient(c: "Constraint", X: np.ndarray, params: dict, method: str, step: float | None = None) -> np.ndarray:
    """The gradient alone, ``(n, rows, arity, d)``, warnings silenced."""
    return quiet_value_and_gradient(c, X, params, method, step)[1]


def seconds_per_gradient(fn, n: int, repeats: int = 3) -> float:
    """Best wall time of ``fn()`` over repeats (at least ``repeats``, at least
    ``TIMING_SECONDS`` in total), divided by the ``n`` gradients one call computes."""
    best = float("inf")
    spent, reps = 0.0, 0
    while reps < repeats or spent < TIMING_SECONDS:
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        best = min(best, dt)
        spent += dt
        reps += 1
        if reps >= 50:
            break
    return best / max(n, 1)


def unavailable(method: str, c: "Constraint", d: int, reason: str) -> GradientEntry:
    """The entry of a method that cannot run on this constraint (complex step on a function
    that drops the imaginary part, say)."""
    m = METHODS[method]
    return GradientEntry(
        available=False,
        reason=reason,
        step=m.default_step,
        median_error=None,
        max_error=None,
        best_step=None,
        best_error=None,
        order=None,
        expected_order=m.order,
        evaluations=m.evaluations(c.arity, d),
        seconds_per_gradient=None,
        nonfinite=None,
        sweep=[],
    )


def method_error(
    c: "Constraint", X: np.ndarray, params: dict, g_ref: np.ndarray, method: str
) -> tuple[GradientEntry, np.ndarray | None]:
    """The gradient entry of ``method`` (the JSON ``gradient.<method>`` object) and the
    gradient at the default step (None when the method cannot run)."""
    n, _, d = X.shape
    m = METHODS[method]
    step = m.default_step
    try:
        g = fd_gradient(c, X, params, method)
    except ConstraintError as exc:
        return unavailable(method, c, d, str(exc)), None
    err = relative_errors(g, g_ref)
    median = finite_median(err)
    sweep = [
        SweepPoint(
            step=h, median_error=finite_median(relative_errors(fd_gradient(c, X, params, method, step=h), g_ref))
        )
        for h in SWEEP_STEPS
    ]
    # the best step is looked for over the sweep and the default step
    steps = np.array(SWEEP_STEPS + (step,))
    medians = np.array([np.nan if e is None else e for e in [s["median_error"] for s in sweep] + [median]])
    best_step: float | None
    best_error: float | None
    if np.any(np.isfinite(medians)):
        best = int(np.nanargmin(medians))
        best_step, best_error = float(steps[best]), float(medians[best])
    else:
        best_step = best_error = None
    entry = GradientEntry(
        available=True,
        reason=None,
        step=step,
        median_error=median,
        max_error=finite_max(err),
        best_step=best_step,
        best_error=best_error,
        order=observed_order(steps[:-1], medians[:-1]),
        expected_order=m.order,
        evaluations=m.evaluations(c.arity, d),
        seconds_per_gradient=seconds_per_gradient(lambda: fd_gradient(c, X, params, method), n),
        nonfinite=nonfinite_count(g),
        sweep=sweep,
    )
    return entry, g
