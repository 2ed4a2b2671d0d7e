"""The per-block XPBD kernel: gather -> gradient -> correction -> scatter.

This module is the one place that does the XPBD math of a sweep: everything the numpy
backend (:mod:`.backends`) does to positions goes through the two methods of
:class:`NumpyKernel`; scenes and schemes only build :class:`Block` objects and call them.  A
compiled backend (one module registered in :data:`.backends.BACKENDS`) reproduces exactly
these steps and rules in its own kernels, reading the same blocks of the host plan; the
harness's isolated projection calls :func:`xpbd_update` here rather than keeping a copy.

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

An instance whose ``C`` or gradient is NaN/inf, whose gradient is zero (coincident points, or
zero to rounding: :func:`zero_gradient`) or whose particles are all pinned is skipped: its
``dlam`` and ``dx`` are zero.  Nothing non-finite ever reaches the positions, and a satisfied
constraint never moves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..authoring.constraint import Constraint
from ..gradients import DEFAULT_METHOD, value_and_gradient
from ..gradients.steps import EPS, length_scale_of_points
from .rank import active_rows, warn_if_rank_deficient

__all__ = ["Block", "NumpyKernel", "xpbd_update", "zero_gradient"]

DEGENERATE_ULPS = 4.0
"""A gradient is zero to rounding when moving the whole configuration, its length scale
``L``, changes ``C`` linearly by at most this many ulps of ``C``: ``|grad C| L <=
DEGENERATE_ULPS eps |C|`` (:func:`zero_gradient`)."""


def zero_gradient_ratio(eps: float = EPS) -> float:
    """``DEGENERATE_ULPS eps``, the ratio :func:`zero_gradient` compares with, for the
    precision whose machine epsilon is ``eps`` (compiled backends embed this number)."""
    return DEGENERATE_ULPS * eps


def zero_gradient(g2: np.ndarray, c: np.ndarray, length: np.ndarray, eps: float = EPS) -> np.ndarray:
    """Where a gradient is zero to rounding: ``g2 = |grad C|^2`` (unweighted, every row in
    the system), ``c`` the largest ``|C|`` of those rows, ``length`` the configurations'
    length scales, all ``(k,)``: ``sqrt(g2) L <= DEGENERATE_ULPS eps c``.

    The one rule of "no gradient" for every backend and the harness's isolated projection.
    Relative, not an absolute floor: the Newton step ``|C| / |grad C|`` is then longer than
    ``L / (DEGENERATE_ULPS eps)`` -- ``C`` cannot be resolved along the gradient over the
    whole configuration, and whatever "gradient" there is, is rounding (complex step's
    ``O(h^2)`` residue at a satisfied energy, ``1e-40`` beside a ``C`` of ``1e-17``, used to
    throw a particle by the triangle's size).  A zero ``C`` with a nonzero gradient is fine:
    its step is zero.  ``|C|``, not its square: a ``C`` of ``1e300`` (an attachment that far
    from its target) stays comparable.  NaN counts as zero (such an instance is skipped
    either way).
    """
    return ~(np.sqrt(g2) * length > zero_gradient_ratio(eps) * c)


@dataclass(eq=False)
class Block:
    """Instances of one constraint type that share no particle, and what the kernel needs.

    Coordinates are gathered *coordinate-major*: row ``a * d + c`` of ``XT`` ``(arity * d, k)``
    holds component ``c`` of point ``a`` of every instance.  Every elementwise operation of
    the kernel then runs along the long instance axis (numpy is several times slower on the
    short ``(arity, d)`` axes), and gather and scatter are single 1-D ``take``/assignments
    into the flat position array through the element indices ``elem``.  ``XT`` is a fresh
    array per gather, not a buffer kept per block: a just-freed block of the same size comes
    back hot from the allocator, while one buffer per block is cold by the time its color
    comes round again (the figures are in ``docs/performance.md``).

    ``lam`` is a view into the solver's multiplier storage, so updating it in place updates
    what :attr:`constraint_lab.Solver.lambdas` reports.  ``wT``, ``at`` and ``scale`` depend
    on the masses and the time step and are refreshed before each projection.
    """

    constraint: Constraint
    particles: np.ndarray  # (k, arity) intp, no repeats inside the block
    params: dict[str, np.ndarray]  # name -> (k, *shape)
    compliance: np.ndarray  # (k,)
    lam: np.ndarray  # (k, rows) view
    d: int
    elem: np.ndarray = field(init=False)  # (arity * d, k) flat element indices into x
    wT: np.ndarray = field(init=False)  # (arity * d, k) inverse mass per coordinate, set by refresh
    at: np.ndarray | None = None  # (k,) alpha / dt^2, None when every alpha is 0
    scale: np.ndarray | None = None  # (k,) Jacobi under-relaxation, None for 1
    rank_checked: bool = field(default=False, init=False)  # J W J^T rank warned about once

    def __post_init__(self) -> None:
        self.elem = element_indices(self.particles, self.d)

    def __len__(self) -> int:
        return int(self.particles.shape[0])

    @property
    def w(self) -> np.ndarray:
        """``(k, arity)`` inverse masses."""
        return self.wT[:: self.d].T

    def refresh(self, inv_mass: np.ndarray, inv_dt2: float) -> None:
        """Gather the inverse masses and scale the compliance for a time step ``dt``."""
        self.wT = np.ascontiguousarray(np.repeat(inv_mass[self.particles.T], self.d, axis=0))
        self.at = self.compliance * inv_dt2 if np.any(self.compliance > 0) else None

    def gather(self, flat_x: np.ndarray) -> np.ndarray:
        """``XT`` ``(arity * d, k)``: the block's coordinates from the flat positions."""
        return np.take(flat_x, self.elem)


def element_indices(particles: np.ndarray, d: int) -> np.ndarray:
    """``(arity * d, k)`` indices into ``x.reshape(-1)`` of every coordinate of every instance."""
    k, arity = particles.shape
    return np.ascontiguousarray((particles.T[:, None, :] * d + np.arange(d)[None, :, None]).reshape(arity * d, k))


class NumpyKernel:
    """The numpy backend's kernel (the reference): vectorized numpy over the instances of a block."""

    def __init__(self, method: str = DEFAULT_METHOD, step: float | None = None):
        self.method = method
        self.step = step

    # ----------------------------------------------------------------- the seam

    def project(self, block: Block, flat_x: np.ndarray) -> None:
        """Gauss-Seidel update of one block, in place on ``flat_x`` (``x.reshape(-1)``) and
        ``block.lam``.  No particle repeats in a block: plain assignment scatters."""
        XT = block.gather(flat_x)
        XT += self.correction(block, XT)
        flat_x[block.elem] = XT

    def correction(self, block: Block, XT: np.ndarray) -> np.ndarray:
        """Position corrections ``(arity * d, k)`` for the gathered coordinates ``XT``;
        updates ``block.lam``.  The Jacobi scheme accumulates these instead of scattering."""
        c = block.constraint
        X = XT.T.reshape(len(block), c.arity, block.d)  # (k, arity, d) view
        C, G = value_and_gradient(c, X, block.params, self.method, self.step)
        if C.shape[-1] > 1 and not block.rank_checked:
            # once per block: singular block systems are skipped below, which would otherwise
            # leave a constraint with dependent rows (or rows on pinned particles) silently
            # still; an inequality's rows only count while active (checked once some are)
            active = active_rows(C, block.lam) if c.kind == "inequality" else None
            block.rank_checked = warn_if_rank_deficient(c.name, G, block.w, active)
        length = length_scale_of_points(XT.reshape(c.arity, block.d, -1).transpose(0, 2, 1))
        return xpbd_update(C, G, block.wT, block.lam, block.at, block.scale, c.kind == "inequality", length)


def xpbd_update(
    C: np.ndarray,
    G: np.ndarray,
    wT: np.ndarray,
    lam: np.ndarray,
    at: np.ndarray | None = None,
    scale: np.ndarray | None = None,
    inequality: bool = False,
    length: np.ndarray | None = None,
) -> np.ndarray:
    """The XPBD correction of ``k`` independent instances from their values and gradients:
    steps 2 and 3 of the module docstring and the degenerate-instance rule.

    ``C`` ``(k, rows)``, ``G`` ``(k, rows, arity, d)``, ``wT`` ``(arity * d, k)`` inverse
    masses per coordinate, ``lam`` ``(k, rows)`` multipliers (updated in place), ``at``
    ``(k,)`` alpha / dt^2 or ``None`` for 0, ``scale`` ``(k,)`` multiplier scaling or
    ``None`` for 1, ``length`` ``(k,)`` the configurations' length scales (what a zero
    gradient is relative to, :func:`zero_gradient`; ``None``: 1, for hand-made systems).
    Returns the corrections ``(arity * d, k)`` (coordinate-major, like ``Block.gather``).
    The harness's isolated projection uses this too (unit masses, no compliance), so its
    report and the solver agree on which instances are projected.
    """
    length = np.ones(C.shape[0]) if length is None else np.asarray(length, dtype=float)
    if C.shape[-1] == 1:
        return _scalar_correction(C[:, 0], G, wT, at, lam[:, 0], scale, inequality, length)
    d = G.shape[-1]
    dx = _vector_correction(C, G, wT[::d].T, at, lam, scale, inequality, length)
    return dx.reshape(C.shape[0], -1).T


def _scalar_correction(
    C: np.ndarray,
    G: np.ndarray,
    wT: np.ndarray,
    at: np.ndarray | None,
    lam: np.ndarray,
    scale: np.ndarray | None,
    inequality: bool,
    length: np.ndarray,
) -> np.ndarray:
    k = C.shape[0]
    g = np.ascontiguousarray(G.reshape(k, -1).T)  # (arity * d, k)
    with np.errstate(all="ignore"):  # inf * 0 in a pinned slot: masked below
        wg = wT * g  # W grad C
        wg2 = np.einsum("jk,jk->k", wg, g)  # grad C^T W grad C
        if at is None:
            dlam = -C / wg2
        else:
            dlam = (-C - at * lam) / (wg2 + at)
        # NaN compares False, and dlam * wg2 is finite only when C, the gradient and their
        # product are: the tests reject NaN/inf values, zero gradients (also to rounding)
        # and all-pinned instances.
        ok = (wg2 > 0.0) & ~zero_gradient(np.einsum("jk,jk->k", g, g), np.abs(C), length) & np.isfinite(dlam * wg2)
    if inequality:
        dlam = np.maximum(lam + dlam, 0.0) - lam
    if not ok.all():
        dlam = np.where(ok, dlam, 0.0)
        wg = np.where(ok, wg, 0.0)
    if scale is not None:
        dlam *= scale
    with np.errstate(all="ignore"):
        wg *= dlam  # the corrections W grad C dlam
    if not np.isfinite(wg).all():  # a finite but astronomically large step overflowed: skip it
        bad = ~np.isfinite(wg).all(axis=0)
        dlam[bad] = 0.0
        wg[:, bad] = 0.0
    lam += dlam
    return wg


def _vector_correction(
    C: np.ndarray,
    G: np.ndarray,
    w: np.ndarray,
    at: np.ndarray | None,
    lam: np.ndarray,
    scale: np.ndarray | None,
    inequality: bool,
    length: np.ndarray,
) -> np.ndarray:
    k, rows = C.shape
    with np.errstate(all="ignore"):
        WG = G * w[:, None, :, None]  # (k, rows, arity, d)
        A = np.einsum("krad,ksad->krs", WG, G)  # J W J^T, (k, rows, rows)
        rhs = -C if at is None else -C - at[:, None] * lam
        eye = np.eye(rows)
        Ca, Ga = C, G  # the rows in the system
        if inequality:
            # rows that are satisfied and carry no push drop out of the block system
            active = active_rows(C, lam)
            A = A * (active[:, :, None] & active[:, None, :]) + eye * ~active[:, :, None]
            rhs = np.where(active, rhs, 0.0)
            WG = WG * active[:, :, None, None]
            Ca, Ga = np.where(active, C, 0.0), np.where(active[:, :, None, None], G, 0.0)
        if at is not None:
            A = A + at[:, None, None] * eye
        size = np.einsum("kii->k", A) / rows
        zero = zero_gradient(np.einsum("krad,krad->k", Ga, Ga), np.max(np.abs(Ca), axis=1), length)
        ok = np.isfinite(A).all(axis=(1, 2)) & np.isfinite(rhs).all(axis=1) & (size > 0.0) & ~zero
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
        if scale is not None:
            dlam *= scale[:, None]
        dx = np.einsum("krad,kr->kad", WG, dlam)
    bad = ~np.isfinite(dx).all(axis=(1, 2))  # overflow of an astronomically large step
    if bad.any():
        dlam[bad] = 0.0
        dx[bad] = 0.0
    lam += dlam
    return dx
