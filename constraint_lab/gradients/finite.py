"""Vectorized finite-difference gradients.

All instances of a constraint and all ``arity * d`` perturbations go through the error
function in **one** stacked call per method: the perturbed copies are stacked on a new
leading axis, which broadcasts against the params exactly as the batch axes do.  There is
never a Python loop over instances (the loops below run over the ``arity * d`` coordinates,
at most 12 of them).

Two details keep the quotients accurate far from the origin:

* the step is relative to the configuration's length scale (:mod:`.steps`);
* the divisor is the step *actually taken*, ``(x + h) - x``, which is exact in floating
  point, so the representation error of ``x + h`` does not become a gradient error.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from .. import ops
from ..errors import ComplexStepWarning
from .steps import absolute_step

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

FD_METHODS = ("forward", "central", "complex", "richardson")

# Multiples of the step in the stacked call, after the unperturbed base configuration.
_STENCILS: dict[str, tuple[float, ...]] = {
    "forward": (1.0,),
    "central": (1.0, -1.0),
    "richardson": (1.0, -1.0, 0.5, -0.5),
}


def _to_gradient(D: np.ndarray, batch: tuple, rows: int, arity: int, d: int) -> np.ndarray:
    """``(k, *batch, rows)`` difference quotients -> ``(*batch, rows, arity, d)``."""
    return np.moveaxis(D, 0, -1).reshape(batch + (rows, arity, d))


def _real_differences(c: "Constraint", X, params, method, h, with_value):
    batch = X.shape[:-2]
    arity, d = X.shape[-2:]
    k = arity * d
    stencil = _STENCILS[method]
    m = len(stencil)
    nb = 1 if (with_value or method == "forward") else 0  # the unperturbed configuration
    Xp = np.empty((nb + m * k,) + X.shape)
    Xp[...] = X
    pert = Xp[nb:].reshape((m, k) + batch + (k,))
    base = X.reshape(batch + (k,))
    taken = np.empty((m, k) + batch)
    for s, mult in enumerate(stencil):
        for j in range(k):
            pert[s, j, ..., j] += mult * h
            taken[s, j] = pert[s, j, ..., j] - base[..., j]  # the step actually taken
    vals = c.evaluate(Xp, params, check=False)
    f0 = vals[0] if nb else None
    fv = vals[nb:].reshape((m, k) + batch + (c.rows,))
    if method == "forward":
        D = (fv[0] - f0) / taken[0][..., None]
    else:
        D = (fv[0] - fv[1]) / (taken[0] - taken[1])[..., None]
        if method == "richardson":
            half = (fv[2] - fv[3]) / (taken[2] - taken[3])[..., None]
            D = (4.0 * half - D) / 3.0  # cancels the h^2 term of the central quotient
    return f0, _to_gradient(D, batch, c.rows, arity, d)


def _complex_step(c: "Constraint", X, params, h):
    batch = X.shape[:-2]
    arity, d = X.shape[-2:]
    k = arity * d
    Xp = np.empty((k,) + X.shape, dtype=complex)
    Xp[...] = X
    pert = Xp.reshape((k,) + batch + (k,))
    for j in range(k):
        pert[j, ..., j] += 1j * h
    with ops.nonanalytic_ops() as used:
        vals = c.evaluate(Xp, params, check=False)
    if used - c.nonanalytic:
        c.nonanalytic |= used
        warnings.warn(
            ComplexStepWarning(
                f"constraint '{c.name}' uses {', '.join(sorted(used))} under complex step: "
                "the derivative is exact away from the kink, undefined on it"
            ),
            stacklevel=4,
        )
    # Re f(x + ih) = f(x) + O(h^2): with h ~ 1e-20 that is f(x) to the last bit.
    return vals[0].real, _to_gradient(vals.imag / h[..., None], batch, c.rows, arity, d)


def value_and_gradient(
    c: "Constraint",
    X: np.ndarray,
    params: Mapping[str, Any],
    method: str = "central",
    step: float | None = None,
    with_value: bool = True,
) -> tuple[np.ndarray | None, np.ndarray]:
    """``(C, dC/dX)`` shaped ``(..., rows)`` and ``(..., rows, arity, d)``, unvalidated.

    Non-finite entries are returned as they are; callers decide (the public
    ``Constraint.gradient`` raises, the solver skips the instance).  ``with_value=False``
    saves central/Richardson the evaluation of the unperturbed configuration and returns
    ``None`` for ``C``.
    """
    if method == "symbolic":
        return c.symbolic(X.shape[-1]).value_and_gradient(X, params)
    if method not in FD_METHODS:
        raise ValueError(
            f"unknown gradient method {method!r}; choose from {', '.join(FD_METHODS + ('symbolic',))}"
        )
    if np.iscomplexobj(X):
        raise ValueError("finite differences need real positions")
    X = np.asarray(X, dtype=float)
    h = absolute_step(method, X, step)
    with np.errstate(all="ignore"):
        if method == "complex":
            return _complex_step(c, X, params, h)
        return _real_differences(c, X, params, method, h, with_value)
