"""The per-block XPBD kernel: gather -> gradient -> correction -> scatter.

This module is the *backend seam*.  Everything a sweep does to positions goes through the two
methods of :class:`NumpyKernel`; scenes and schemes only build :class:`Block` objects and call
them, so a compiled backend can replace this file without touching either.

A block is a set of instances of one constraint type in which no particle repeats (one color
of the colored scheme, one instance of serial Gauss-Seidel).  For each block the kernel

1. gathers the positions ``X`` ``(k, arity, d)`` and evaluates ``C`` and ``dC/dX`` in one
   stacked call (:func:`constraint_lab.gradients.value_and_gradient`);
2. computes the XPBD multiplier update (Macklin, Müller, Chentanez 2016, eq. 18)::

       dlam = (-C - at * lam) / (sum_i w_i |dC/dx_i|^2 + at),     at = alpha / dt^2

   or, for a vector-valued constraint (``rows > 1``), the small block system
   ``(J W J^T + at I) dlam = -C - at lam`` batched over instances;
3. clamps ``lam >= 0`` for an inequality (it can push, never pull), so a satisfied
   inequality with no accumulated push is left exactly where it is;
4. scatters ``dx_i = w_i dC/dx_i dlam``.  No particle repeats in a block, so the scatter is
   a direct fancy-index assignment, not ``np.add.at``.

An instance whose ``C`` or gradient is NaN/inf, whose gradient is zero (coincident points) or
whose particles are all pinned is skipped: its ``dlam`` and ``dx`` are zero.  Nothing
non-finite ever reaches the positions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..authoring.constraint import Constraint
from ..gradients import value_and_gradient

__all__ = ["Block", "NumpyKernel"]

# A gradient whose weighted squared norm is below this is treated as zero: the Newton step
# C / |grad C| would be meaningless (and overflow) there.
DEGENERATE = 1e-300


@dataclass(eq=False)
class Block:
    """Instances of one constraint type that share no particle, plus their buffers.

    ``lam`` is a view into the solver's multiplier storage, so updating it in place updates
    what :attr:`constraint_lab.Solver.lambdas` reports.  ``w``, ``at`` and ``scale`` depend on
    the masses and the time step and are refreshed by the solver before each projection.
    """

    constraint: Constraint
    particles: np.ndarray                 # (k, arity) intp, no repeats inside the block
    params: dict[str, np.ndarray]         # name -> (k, *shape)
    compliance: np.ndarray                # (k,)
    lam: np.ndarray                       # (k, rows) view
    flat: np.ndarray = field(init=False)  # (k * arity,) particles, for gather/scatter
    X: np.ndarray = field(init=False)     # (k, arity, d) gather buffer
    w: np.ndarray | None = None           # (k, arity) inverse masses
    at: np.ndarray | None = None          # (k,) alpha / dt^2, None when every alpha is 0
    scale: np.ndarray | None = None       # (k,) Jacobi under-relaxation, None for 1
    d: int = 0

    def __post_init__(self) -> None:
        self.flat = np.ascontiguousarray(self.particles.reshape(-1))
        k, arity = self.particles.shape
        self.X = np.empty((k, arity, self.d))

    def __len__(self) -> int:
        return int(self.particles.shape[0])

    def refresh(self, inv_mass: np.ndarray, inv_dt2: float) -> None:
        """Gather the inverse masses and scale the compliance for a time step ``dt``."""
        self.w = inv_mass[self.particles]
        self.at = self.compliance * inv_dt2 if np.any(self.compliance > 0) else None


class NumpyKernel:
    """The reference backend: vectorized numpy over the instances of a block."""

    def __init__(self, method: str = "central", step: float | None = None):
        self.method = method
        self.step = step

    # ----------------------------------------------------------------- the seam

    def project(self, block: Block, x: np.ndarray) -> None:
        """Gauss-Seidel update of one block, in place on ``x`` ``(n, d)`` and ``block.lam``."""
        X = block.X
        np.take(x, block.flat, axis=0, out=X.reshape(-1, X.shape[-1]))
        dx = self.correction(block, X)
        dx += X
        x[block.flat] = dx.reshape(-1, X.shape[-1])

    def correction(self, block: Block, X: np.ndarray) -> np.ndarray:
        """Position corrections ``(k, arity, d)`` for the gathered ``X``; updates ``block.lam``.

        Used directly by the Jacobi scheme, which accumulates them instead of scattering.
        """
        c = block.constraint
        C, G = value_and_gradient(c, X, block.params, self.method, self.step)
        if c.rows == 1:
            return _scalar_correction(block, C[:, 0], G[:, 0], c.kind == "inequality")
        return _vector_correction(block, C, G, c.kind == "inequality")


def _scalar_correction(block: Block, C: np.ndarray, g: np.ndarray, inequality: bool) -> np.ndarray:
    w, at, lam = block.w, block.at, block.lam[:, 0]
    wg = g * w[:, :, None]                       # W grad C, (k, arity, d)
    wg2 = np.einsum("kad,kad->k", wg, g)         # grad C^T W grad C
    with np.errstate(all="ignore"):
        if at is None:
            dlam = -C / wg2
        else:
            dlam = (-C - at * lam) / (wg2 + at)
        # NaN compares False: a NaN/inf C or gradient, a zero gradient and all-pinned
        # instances all fail this one test.
        ok = (wg2 > DEGENERATE) & (wg2 < np.inf) & (np.abs(dlam) < np.inf)
    if inequality:
        dlam = np.maximum(lam + dlam, 0.0) - lam
    if not ok.all():
        dlam = np.where(ok, dlam, 0.0)
        wg = np.where(ok[:, None, None], wg, 0.0)
    if block.scale is not None:
        dlam *= block.scale
    lam += dlam
    wg *= dlam[:, None, None]
    return wg


def _vector_correction(block: Block, C: np.ndarray, G: np.ndarray, inequality: bool) -> np.ndarray:
    w, at, lam = block.w, block.at, block.lam
    k, rows = C.shape
    WG = G * w[:, None, :, None]                 # (k, rows, arity, d)
    with np.errstate(all="ignore"):
        A = np.einsum("krad,ksad->krs", WG, G)   # J W J^T, (k, rows, rows)
        rhs = -C if at is None else -C - at[:, None] * lam
        eye = np.eye(rows)
        if inequality:
            # rows that are satisfied and carry no push drop out of the block system
            active = (C < 0) | (lam > 0)
            A = A * (active[:, :, None] & active[:, None, :]) + eye * ~active[:, :, None]
            rhs = np.where(active, rhs, 0.0)
            WG = WG * active[:, :, None, None]
        if at is not None:
            A = A + at[:, None, None] * eye
        size = np.einsum("kii->k", A) / rows
        ok = np.isfinite(A).all(axis=(1, 2)) & np.isfinite(rhs).all(axis=1) & (size > DEGENERATE)
        A = np.where(ok[:, None, None], A, eye)
        ok &= np.abs(np.linalg.det(A)) > 1e-12 * np.where(ok, size, 1.0) ** rows
        A = np.where(ok[:, None, None], A, eye)
        rhs = np.where(ok[:, None], rhs, 0.0)
        dlam = np.linalg.solve(A, rhs[..., None])[..., 0]
        if inequality:
            dlam = np.maximum(lam + dlam, 0.0) - lam
        ok &= np.isfinite(dlam).all(axis=1)
        dlam = np.where(ok[:, None], dlam, 0.0)
        WG = np.where(ok[:, None, None, None], WG, 0.0)
    if block.scale is not None:
        dlam *= block.scale[:, None]
    lam += dlam
    return np.einsum("krad,kr->kad", WG, dlam)
