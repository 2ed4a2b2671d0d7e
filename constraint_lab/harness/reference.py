"""The reference gradient every method is compared with.

Traceable constraints: the sympy Jacobian evaluated in mpmath at ``DPS`` digits from the exact
float64 inputs, rounded once -- so near a singularity, where the float64 evaluation of even
the exact formula loses digits, the reference does not.

Untraceable ones (``cl.NotTraceable``): the best finite difference, *labeled* as such: the
first of ``gradients.REFERENCE_CANDIDATES`` that is valid (it runs, returns finite values,
no piecewise op was flagged where the method assumes an analytic function, and it agrees with
the default method to ``COMPLEX_AGREEMENT``), else the last candidate -- complex step, else
the extrapolated method.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConstraintError, NotTraceable
from ..gradients import DEFAULT_METHOD, EXACT_METHOD, METHODS, REFERENCE_CANDIDATES
from .gradient_error import fd_gradient
from .metrics import relative_errors

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

DPS = 40
"""Decimal digits of the mpmath reference."""

COMPLEX_AGREEMENT = 1e-6
"""Median relative difference from the default method (central differences) under which a
reference candidate (complex step) counts as a valid reference for an untraceable constraint."""

TRACE_AGREEMENT = 1e-8
"""Relative difference between the traced expression (in extended precision and in float64,
whichever is closer) and the float64 function beyond which the trace is not trusted (it baked
in a branch taken at trace time, say)."""


@dataclass
class Reference:
    """``grad`` is ``(n, rows, arity, d)`` float64; ``method`` is ``symbolic`` or the FD method
    used; ``available``/``reason`` describe the symbolic gradient; ``symbolic`` is the
    :class:`~constraint_lab.gradients.symbolic.SymbolicConstraint` or None, and ``grad64`` its
    gradient evaluated in float64 at the same configurations (None without it)."""

    grad: np.ndarray
    method: str
    label: str
    available: bool
    reason: str | None
    symbolic: Any = None
    grad64: np.ndarray | None = None

    def evaluate(self, c: "Constraint", X: np.ndarray, params: dict) -> np.ndarray:
        """The reference gradient at other configurations (degenerate probes), same kind."""
        if self.method == EXACT_METHOD:
            return self.symbolic.value_and_gradient_mp(X, params, dps=DPS)[1]
        return fd_gradient(c, X, params, self.method)


def fd_label(method: str) -> str:
    return f"{METHODS[method].label} (FD, labeled: not traceable)"


def symbolic_label() -> str:
    return f"symbolic (mpmath {DPS} digits)"


def _trace(c: "Constraint", d: int, X: np.ndarray, params: dict) -> Reference | str:
    """The symbolic reference at ``X``, or the reason there is none."""
    try:
        sym = c.symbolic(d)
    except NotTraceable as exc:
        return exc.reason
    try:
        values, grad = sym.value_and_gradient_mp(X, params, dps=DPS)
    except Exception as exc:  # an mpmath function the expression needs but lacks, say
        return f"the traced expression cannot be evaluated in mpmath ({type(exc).__name__}: {exc})"
    # Compared with the float64 function both in extended precision and in float64: an
    # ill-conditioned function differs from its exact value, not from its own float64 trace.
    ours = c.evaluate(X, params, check=False)
    values64, grad64 = sym.value_and_gradient(X, params)
    with np.errstate(all="ignore"):
        diff = np.minimum(np.abs(values - ours), np.abs(values64 - ours)) / np.maximum(1.0, np.abs(ours))
    bad = ~(diff <= TRACE_AGREEMENT)
    if np.any(bad):
        k = int(np.sum(np.any(bad, axis=-1)))
        return (
            f"the traced expression disagrees with the float64 function at {k} of "
            f"{len(X)} configurations (a branch fixed at trace time?)"
        )
    return Reference(grad, EXACT_METHOD, symbolic_label(), True, None, sym, grad64)


def best_fd_reference(c: "Constraint", X: np.ndarray, params: dict) -> tuple[str, np.ndarray]:
    """The first valid of ``REFERENCE_CANDIDATES`` (complex step), else the last (extrapolated)."""
    default = fd_gradient(c, X, params, DEFAULT_METHOD)
    *candidates, fallback = REFERENCE_CANDIDATES
    for method in candidates:
        try:
            g = fd_gradient(c, X, params, method)
        except ConstraintError:
            continue
        if METHODS[method].analytic_only and c.nonanalytic:  # read after the call: it records them
            continue
        err = relative_errors(g, default)
        if np.all(np.isfinite(g)) and np.nanmedian(err) <= COMPLEX_AGREEMENT:
            return method, g
    return fallback, fd_gradient(c, X, params, fallback)


def compute_reference(c: "Constraint", d: int, X: np.ndarray, params: dict) -> Reference:
    """The reference gradient at the configurations ``X`` (see the module docstring)."""
    traced = _trace(c, d, X, params)
    if isinstance(traced, Reference):
        return traced
    method, grad = best_fd_reference(c, X, params)
    return Reference(grad, method, fd_label(method), False, traced)
