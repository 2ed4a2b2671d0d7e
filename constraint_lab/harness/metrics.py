"""The metric definitions of the report, each a small pure function (``docs/report.md``).

>>> import numpy as np
>>> g_ref = np.array([[[[3.0, 4.0]]]])
>>> g = g_ref + np.array([0.0, 5e-6])  # off by 5e-6 in a gradient of norm 5
>>> round(float(relative_errors(g, g_ref)[0]), 12)
1e-06
>>> steps = np.array([1e-1, 1e-2, 1e-3, 1e-4])
>>> round(observed_order(steps, 0.5 * steps**2), 6)
2.0
"""

from __future__ import annotations

import math

import numpy as np

ROUNDING_MARGIN = 30.0
"""The truncation-dominated window of a sweep starts where the error is this many times the
best error (below that, rounding contributes)."""

ASYMPTOTIC_LIMIT = 0.1
"""... and ends where the relative error exceeds this (beyond it the Taylor series is not yet
asymptotic)."""

ABSOLUTE_FLOOR = 1e-13
"""... and where the error is above this (about 500 ulp), whatever the best error: a method
with no truncation error has only rounding, which has no order."""

RESIDUAL_FLOOR = 1e-13
"""Residuals below this are rounding noise: not used for orders and rates."""


def relative_errors(g: np.ndarray, g_ref: np.ndarray) -> np.ndarray:
    """Per configuration ``||g - g_ref||_F / ||g_ref||_F`` over all rows, points and axes.

    ``g`` and ``g_ref`` are ``(n, ...)``; the result is ``(n,)``.  NaN where either gradient
    is not finite or the reference is zero (those configurations are counted, not averaged).
    """
    n = g.shape[0]
    g = np.asarray(g, dtype=float).reshape(n, -1)
    r = np.asarray(g_ref, dtype=float).reshape(n, -1)
    with np.errstate(all="ignore"):
        num = np.linalg.norm(g - r, axis=1)
        den = np.linalg.norm(r, axis=1)
        err = num / den
    ok = np.all(np.isfinite(g), axis=1) & np.all(np.isfinite(r), axis=1) & (den > 0)
    return np.where(ok, err, np.nan)


def nonfinite_count(g: np.ndarray) -> int:
    """How many configurations (leading axis) have a NaN or inf anywhere in ``g``."""
    g = np.asarray(g)
    return int(np.sum(~np.all(np.isfinite(g.reshape(g.shape[0], -1)), axis=1)))


def finite_median(x: np.ndarray) -> float | None:
    """Median of the finite entries, None when there are none."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else None


def finite_max(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else None


def observed_order(steps: np.ndarray, errors: np.ndarray) -> float | None:
    """Slope of ``log(error)`` against ``log(step)`` in the truncation-dominated window.

    The window: steps larger than the best step, with errors at least ``ROUNDING_MARGIN`` times
    the best error, at least ``ABSOLUTE_FLOOR`` and at most ``ASYMPTOTIC_LIMIT``.  Least squares over at least two points;
    None when there are fewer (a method with no truncation error, e.g. central differences
    of a quadratic, or complex step on an affine function).
    """
    steps = np.asarray(steps, dtype=float)
    errors = np.asarray(errors, dtype=float)
    ok = np.isfinite(errors) & (errors > 0)
    if not np.any(ok):
        return None
    best = np.argmin(np.where(ok, errors, np.inf))
    floor = errors[best]
    window = (
        ok
        & (steps > steps[best])
        & (errors >= max(ROUNDING_MARGIN * floor, ABSOLUTE_FLOOR))
        & (errors <= ASYMPTOTIC_LIMIT)
    )
    if np.sum(window) < 2:
        return None
    x, y = np.log(steps[window]), np.log(errors[window])
    slope = np.polyfit(x, y, 1)[0]
    return float(slope)


def convergence_order(residuals: np.ndarray) -> float | None:
    """Observed order of convergence of one residual sequence ``r_0, r_1, ...``.

    ``q = log(r_{k+1} / r_k) / log(r_k / r_{k-1})`` for the last three consecutive residuals
    that are all above ``RESIDUAL_FLOOR`` and strictly decreasing; None when there is no
    such triple (converged to rounding in one or two iterations).

    >>> round(convergence_order(np.array([1e-1, 1e-2, 1e-4, 1e-8, 1e-16])), 6)
    2.0
    """
    r = np.asarray(residuals, dtype=float)
    for k in range(len(r) - 2, 0, -1):
        a, b, c = r[k - 1], r[k], r[k + 1]
        if min(a, b, c) > RESIDUAL_FLOOR and a > b > c and np.isfinite(a):
            return float(math.log(c / b) / math.log(b / a))
    return None


NOISE_MARGIN = 10.0
"""A violation within this factor of the scene's rounding noise (:func:`at_noise_floor`) is
noise: it is left out of a rate."""


def linear_rate(history: np.ndarray, noise: float = 0.0) -> float | None:
    """Asymptotic linear rate of a violation history ``v_1, v_2, ...`` (one per sweep).

    The geometric mean of ``v_{k+1} / v_k`` from the first sweep to the last sweep whose
    violation (like every one before it) is above ``RESIDUAL_FLOOR``, ``1e-12 * v_1`` and
    ``NOISE_MARGIN`` times ``noise`` (the scene's rounding level).  0.0 when the violation is
    below that floor after the second sweep already (faster than linear); None when there are
    not two sweeps to compare, or when the first sweep is at the noise floor already
    (:func:`at_noise_floor`: a rate of the sweeps after it would measure rounding).

    >>> round(linear_rate(np.array([1.0, 0.5, 0.25, 0.125, 0.0625])), 6)
    0.5
    >>> linear_rate(np.array([0.18, 0.17, 0.16, 0.18, 0.25]), noise=0.1) is None  # noise, not divergence
    True
    """
    v = np.asarray(history, dtype=float)
    if v.size < 2 or not np.isfinite(v[0]):
        return None
    if at_noise_floor(v, noise):
        return None
    if v[0] <= RESIDUAL_FLOOR:
        return 0.0
    floor = max(RESIDUAL_FLOOR, 1e-12 * v[0], NOISE_MARGIN * noise)
    last = 0
    for k in range(1, len(v)):
        if not (np.isfinite(v[k]) and v[k] > floor):
            break
        last = k
    if last == 0:
        return 0.0
    return float((v[last] / v[0]) ** (1.0 / last))


def at_noise_floor(history: np.ndarray, noise: float) -> bool:
    """Is the first sweep's violation already within ``NOISE_MARGIN`` of the scene's rounding
    noise (and that noise above ``RESIDUAL_FLOOR``)?  Then the later sweeps wander on rounding
    (far from the origin, or a function that loses digits), and a "rate" of them -- often
    above 1 -- is no convergence rate: the report says "at noise floor" instead."""
    v = np.asarray(history, dtype=float)
    floor = NOISE_MARGIN * float(noise)
    return bool(v.size and floor > RESIDUAL_FLOOR and np.isfinite(v[0]) and v[0] <= floor)
