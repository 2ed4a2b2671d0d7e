"""How each finite-difference method turns its stacked evaluations into a gradient.

:func:`constraint_lab.gradients.finite.value_and_gradient` evaluates the error function once
on a stack: the unperturbed configuration (when the method needs it, or the value was asked
for), then, for each stencil offset ``o`` of the method (:mod:`.methods`) and each coordinate
``j``, the configuration with ``x_j += o*h``.  A method's *combine* function receives

* ``f0`` -- ``(*batch, rows)``, the unperturbed values, or None when they were not evaluated;
* ``fv`` -- ``(len(offsets), k, *batch, rows)``, the perturbed values;
* ``taken`` -- ``(len(offsets), k, *batch)``, the steps actually taken, ``(x + o*h) - x``
  (exact in floating point), or None for complex offsets;
* ``h`` -- ``(*batch,)``, the absolute step;

and returns ``(value or None, D)`` with ``D`` the ``(k, *batch, rows)`` difference quotients.
A new method is one function here plus one entry in :data:`.methods.METHODS` -- and, to run
on the Warp backend too, its device form (the section at the end of this module).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .steps import EPS

NOISE_ULPS = 4.0
"""A difference ``f1 - f0`` of at most this many ulps of ``f1`` is rounding, not slope."""


def quotient(f1: np.ndarray, f0: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``(f1 - f0) / step``, with 0 where the difference is rounding noise.

    At a kink the slope is undefined and the two sides cancel: ``|a - b|`` at coincident
    points gives central differences of ``1e-22`` over a step of ``1e-5``.  Left as it is, that
    noise is a gradient of ``1e-17`` and the XPBD step ``C / |grad C|^2`` throws the points
    ``1e10`` away; as 0 it is a zero gradient, which the solver skips.  A difference that small
    carries no information about the slope anyway.
    """
    num = f1 - f0
    D = num / step[..., None]
    np.abs(num, out=num)  # in place: this runs in every solver sweep (docs/performance.md)
    floor = np.abs(f1)
    floor *= NOISE_ULPS * EPS
    np.copyto(D, 0.0, where=num <= floor)
    if not step.all():  # no step taken (below the coordinate resolution): stays NaN, reported
        D[step == 0] = np.nan
    return D


def forward(f0, fv, taken, h):
    """``(f(x + h) - f(x)) / h``."""
    return f0, quotient(fv[0], f0, taken[0])


def central(f0, fv, taken, h):
    """``(f(x + h) - f(x - h)) / 2h``."""
    return f0, quotient(fv[0], fv[1], taken[0] - taken[1])


def richardson(f0, fv, taken, h):
    """``(4 D(h/2) - D(h)) / 3`` on central quotients ``D``: cancels their ``h^2`` term."""
    D = quotient(fv[0], fv[1], taken[0] - taken[1])
    half = quotient(fv[2], fv[3], taken[2] - taken[3])
    return f0, (4.0 * half - D) / 3.0


def complex_step(f0, fv, taken, h):
    """``Im f(x + ih) / h``.  The value is ``f0``, the real evaluation, never ``Re f(x + ih)
    = f(x) - h^2 f''(x) / 2 + ...``: the two agree to the last bit unless ``f(x)`` is far
    below ``h^2 f''`` -- exactly at a satisfied constraint whose gradient vanishes too (an
    energy at rest), where the residue's ``1e-40`` divided by a gradient of the same order
    was a full-size correction."""
    return f0, fv[0].imag / h[..., None]


EXTRAPOLATION_STEPS = 5
"""Central differences at ``h, h/2, ..., h/16`` (the Neville table of the ``extrapolated``
method's stencil)."""

FALLBACK_SHIFT = 13
"""... and two more central pairs, at ``h / 2^13`` and ``h / 2^14``: about central differences'
own relative step (``h`` is ``L/8`` to a power of two, so ``h / 2^14`` is 5e-6 to 1.1e-5 of
the length scale ``L``), one Richardson level on them the candidate that wins where the
table's steps are too large for the function (a kink within ``L/8``; :func:`extrapolated`)."""

LEVELS_DISAGREE = 1e-4
"""The table's levels *disagree* where the error estimate of its best entry, or its distance
from the small-step candidate, is above this relative to the derivative's scale (the larger
of the candidate and ``|f| / 2h``): a smooth function's estimates stay under 1e-5 of it
(Ridders' estimate is cautious), a kink within ``h/16`` puts them at 1e-3 to 1.  A distance
that large beyond both estimates also hands the coordinate to the small steps (below it,
such a distance is the small steps' own rounding, which their estimate undercounts when the
function's terms are much larger than its value)."""

ROUNDING_ULPS = 10.0
"""The rounding error of a central quotient at step ``t`` is taken as this many ulps of the
function values over ``t``: added to each extrapolated entry's error estimate, so an entry
built from small steps is not picked for agreeing with its noisy neighbours by chance."""


def extrapolated(f0, fv, taken, h):
    """Repeated Richardson extrapolation with a per-coordinate choice of level (Ridders),
    and small steps where the large ones straddle a kink.

    Central quotients ``D_i`` at steps ``h/2^i`` (``i < EXTRAPOLATION_STEPS``) have the error
    series ``c1 t^2 + c2 t^4 + ...``.  The Neville table
    ``T[i, j] = (4^j T[i, j-1] - T[i-1, j-1]) / (4^j - 1)`` removes one even power per
    level (``T[i, j]`` is ``O(t^(2j+2))``).  Each entry's error is estimated as its distance
    to the two entries it was made from (Ridders 1982; numdifftools uses the same idea) plus
    the rounding it amplifies; per coordinate and instance the entry with the smallest
    estimate wins.  Large steps give little rounding and, for smooth functions, the high
    levels remove their truncation; where the series is not yet asymptotic (a step as large
    as the configuration) the estimate is large and a smaller step wins.

    A kink (``acos`` at a straight angle, ``abs``) or a singularity closer than the table's
    smallest step, ``h/16 ~ L/128``, leaves no entry of the table right: the levels
    disagree, and two levels that straddle the kink alike can even agree by chance and
    look right.  So one more candidate is built from two central pairs at steps about
    central differences' own (:data:`FALLBACK_SHIFT`), ``T_f = (4 D(t/2) - D(t)) / 3``,
    with the same kind of estimate.  It wins where its estimate is the smaller, and where it
    and the table's pick differ by more than both estimates together and by more than
    :data:`LEVELS_DISAGREE` of the derivative (one of the two estimates is then wrong, and
    it is the table's steps that straddle something).  For a smooth function its estimate
    (rounding over steps 2^10 times smaller) is far above the table's, which keeps the
    coordinate.  :func:`extrapolation_fallbacks` says where the levels disagreed.

    The ratio of the steps must be exactly 2 for the eliminations to cancel: the method's
    absolute step is a power of two (``binary_step`` in its table entry), so ``x +- h/2^i``
    are exact in floating point at any distance from the origin.
    """
    return f0, _extrapolate(fv, taken)[0]


def extrapolation_fallbacks(fv, taken) -> np.ndarray:
    """``(k, *batch, rows)`` booleans from the stacked values of :func:`extrapolated`: where
    its table's levels disagreed (by more than :data:`LEVELS_DISAGREE` of the derivative)
    and the small-step candidate was taken -- a kink or a singularity within ``L/8``, which
    the report names."""
    return _extrapolate(fv, taken)[1]


def _extrapolate(fv, taken):
    m = EXTRAPOLATION_STEPS
    D = [quotient(fv[2 * i], fv[2 * i + 1], taken[2 * i] - taken[2 * i + 1]) for i in range(m + 2)]
    with np.errstate(all="ignore"):
        scale = np.max(np.abs(fv), axis=0)  # ~|f|, what the values are rounded against
        best, best_err = D[m - 1].copy(), np.full(D[-1].shape, np.inf)
        prev = D[:m]
        for level in range(1, m):
            r = 4.0**level
            cur = [(r * prev[i] - prev[i - 1]) / (r - 1.0) for i in range(1, len(prev))]
            for i, T in enumerate(cur):
                t = np.abs(taken[2 * (i + level)] - taken[2 * (i + level) + 1])[..., None]
                err = np.maximum(np.abs(T - prev[i + 1]), np.abs(T - prev[i]))
                err += ROUNDING_ULPS * EPS * scale / t
                better = err < best_err  # False for NaN: a NaN estimate never wins
                np.copyto(best, T, where=better)
                np.copyto(best_err, err, where=better)
            prev = cur
        # the small-step candidate: one Richardson level on the fallback pairs
        Da, Db = D[m], D[m + 1]
        Tf = (4.0 * Db - Da) / 3.0
        tb = np.abs(taken[2 * m + 2] - taken[2 * m + 3])[..., None]
        err = np.maximum(np.abs(Tf - Db), np.abs(Tf - Da)) + ROUNDING_ULPS * EPS * scale / tb
        gap = np.abs(best - Tf)
        big = LEVELS_DISAGREE * np.maximum(np.abs(Tf), scale / np.abs(taken[0] - taken[1])[..., None])
        fallback = (err < best_err) | ((gap > big) & (gap > best_err + err))
        np.copyto(best, Tf, where=fallback)
        disagree = fallback & ((best_err > big) | (gap > big))
    return best, disagree


# --------------------------------------------------------------------------- on a device
#
# The same combines for ONE coordinate and row, in NVIDIA Warp's kernel language, for the
# Warp backend (solver/warp/device.py).  Each is a factory: the backend calls it with Warp
# itself (this layer never imports it), its float type ``F``, its device ``quotient`` and
# the float type's epsilon, and compiles the ``@wp.func`` it returns into its kernels (the
# CPU's SIMD lanes are translated from the same source).  ``v[k]`` is C at ``x + offsets[k]
# h`` for the coordinate, ``t[k]`` the step actually taken, ``f0`` C at ``x``.  The numpy
# forms above are the reference: tests/solver/warp/test_device.py holds each device form to
# its numpy form bit for bit.  A method without one runs on numpy only (complex step: Warp
# has no complex type).


def forward_on_device(wp, F, quotient, eps):
    @wp.func
    def forward_combine(f0: Any, v: Any, t: Any):
        return quotient(v[0], f0, t[0])

    return forward_combine


def central_on_device(wp, F, quotient, eps):
    @wp.func
    def central_combine(f0: Any, v: Any, t: Any):
        return quotient(v[0], v[1], t[0] - t[1])

    return central_combine


def richardson_on_device(wp, F, quotient, eps):
    @wp.func
    def richardson_combine(f0: Any, v: Any, t: Any):
        full = quotient(v[0], v[1], t[0] - t[1])
        half = quotient(v[2], v[3], t[2] - t[3])
        return (F(4.0) * half - full) / F(3.0)

    return richardson_combine


def extrapolated_on_device(wp, F, quotient, eps):
    """:func:`extrapolated` for one coordinate: the Neville table kept in place (entry
    ``i - 1`` of a level overwrites the one it no longer needs), entries compared in numpy's
    order (a strict ``<``: ties keep the earlier entry, a NaN estimate never wins), then the
    small-step candidate of the fallback pairs, taken by numpy's rule."""
    M = EXTRAPOLATION_STEPS
    ROUNDING = ROUNDING_ULPS * eps
    Table = wp.types.vector(length=M + 2, dtype=F)

    @wp.func
    def extrapolated_combine(f0: Any, v: Any, t: Any):
        D = Table()
        for i in range(M + 2):
            D[i] = quotient(v[2 * i], v[2 * i + 1], t[2 * i] - t[2 * i + 1])
        scale = wp.abs(v[0])  # ~|f| over every perturbed value, what the values are rounded against
        for k in range(1, 2 * M + 4):
            scale = wp.max(scale, wp.abs(v[k]))
        Da = D[M]
        Db = D[M + 1]
        best = D[M - 1]
        best_err = F(wp.inf)
        for level in range(1, M):
            for i in range(1, wp.static(M - level + 1)):
                T = (F(wp.static(4.0**level)) * D[i] - D[i - 1]) / F(wp.static(4.0**level - 1.0))
                step = t[wp.static(2 * (i - 1 + level))] - t[wp.static(2 * (i - 1 + level) + 1)]
                err = wp.max(wp.abs(T - D[i]), wp.abs(T - D[i - 1])) + F(ROUNDING) * scale / wp.abs(step)
                better = err < best_err
                best = wp.where(better, T, best)
                best_err = wp.where(better, err, best_err)
                D[i - 1] = T
        # the small-step candidate: one Richardson level on the fallback pairs
        Tf = (F(4.0) * Db - Da) / F(3.0)
        tb = wp.abs(t[wp.static(2 * M + 2)] - t[wp.static(2 * M + 3)])
        err = wp.max(wp.abs(Tf - Db), wp.abs(Tf - Da)) + F(ROUNDING) * scale / tb
        gap = wp.abs(best - Tf)
        big = F(LEVELS_DISAGREE) * wp.max(wp.abs(Tf), scale / wp.abs(t[0] - t[1]))
        fallback = err < best_err or (gap > big and gap > best_err + err)
        return wp.where(fallback, Tf, best)

    return extrapolated_combine
