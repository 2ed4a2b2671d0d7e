"""gradients/quotients.py, one combine function at a time, on stacks built by hand: the
rounding-noise rule and the missing step of ``quotient``, and the ``extrapolated`` method's
choice of entry (docs/gradients.md, "Extrapolated"), against the algorithm written out."""

from __future__ import annotations

import numpy as np
import pytest

from constraint_lab.gradients import METHODS, quotients
from constraint_lab.gradients.steps import EPS


def test_the_documented_ulps():
    # docs/gradients.md: each estimate adds the rounding it amplifies, 10 ulp |f| / t;
    # docs/backends.md: a difference of at most 4 ulps of the value is rounding
    assert quotients.ROUNDING_ULPS == 10.0
    assert quotients.NOISE_ULPS == 4.0
    assert quotients.EXTRAPOLATION_STEPS == 5


def test_a_missing_step_is_nan_whatever_the_sign_of_the_others():
    # a registered method may divide by a negative step (a backward quotient, as in
    # test_method_table.py); an instance whose step was not taken is NaN, the others are not
    f0 = np.array([[1.0], [2.0], [3.0]])
    f1 = np.array([[0.5], [2.0], [2.0]])
    with np.errstate(invalid="ignore"):
        backward = quotients.quotient(f0, f1, np.array([-0.25, 0.0, -0.5]))
        forward = quotients.quotient(f1, f0, np.array([0.25, 0.0, 0.5]))
    for D in (backward, forward):
        assert D[0, 0] == -2.0 and np.isnan(D[1, 0]) and D[2, 0] == -2.0


def test_a_difference_of_a_few_ulps_of_the_value_is_rounding_not_slope():
    # quotient's docstring: noise like that is a gradient of 1e-17 that the XPBD step turns
    # into a jump of 1e10; as 0 it is a zero gradient, which the solver skips
    f1 = np.array([[1.0, -3.0], [1e10, 1.0]])
    ulp = np.spacing(np.abs(f1))
    step = np.array([1e-5, 1e-5])
    for n in (1, 2, 3):
        np.testing.assert_array_equal(quotients.quotient(f1, f1 + n * ulp, step), 0.0)
        np.testing.assert_array_equal(quotients.quotient(f1, f1 - n * ulp, step), 0.0)
    D = quotients.quotient(f1, f1 - 8 * ulp, step)  # 8 ulps: slope, however small
    np.testing.assert_allclose(D, 8 * ulp / 1e-5, rtol=1e-12)
    assert quotients.quotient(np.array([[0.0]]), np.array([[1e-300]]), np.array([1.0]))[0, 0] == -1e-300


def test_a_difference_of_exactly_the_noise_floor_is_rounding():
    # NOISE_ULPS's docstring: "at most" 4 ulps; at 1.0 an ulp above is EPS, so the floor
    # 4 EPS |f1| is exactly 4 ulps, and one ulp more is slope
    one, step = np.array([[1.0]]), np.array([1e-5])
    assert np.spacing(1.0) == EPS
    assert quotients.quotient(one, one + 4 * EPS, step)[0, 0] == 0.0
    assert quotients.quotient(one, one + 5 * EPS, step)[0, 0] == pytest.approx(-5 * EPS / 1e-5)


def _stack(f, x, h):
    """``fv`` ``(10, 1, n, 1)`` and ``taken`` ``(10, 1, n)`` of the extrapolated stencil."""
    offsets = METHODS["extrapolated"].offsets
    xs = np.stack([x + o * h for o in offsets])
    return f(xs)[:, None, :, None], (xs - x)[:, None, :]


def _documented_extrapolation(fv, taken):
    """docs/gradients.md's rule for one coordinate of one instance, in plain floats."""
    m = quotients.EXTRAPOLATION_STEPS

    def central(i):
        return float(
            quotients.quotient(
                np.array([[fv[2 * i]]]), np.array([[fv[2 * i + 1]]]), np.array([taken[2 * i] - taken[2 * i + 1]])
            )[0, 0]
        )

    D = [central(i) for i in range(m)]
    scale = max(abs(v) for v in fv)
    best, best_err = D[-1], float("inf")  # the smallest step when no estimate is finite
    prev = D
    for level in range(1, m):
        r = 4.0**level
        cur = []
        for i in range(len(prev) - 1):
            T = (r * prev[i + 1] - prev[i]) / (r - 1.0)  # T[i+level, level]
            finest = abs(taken[2 * (i + level)] - taken[2 * (i + level) + 1])
            err = max(abs(T - prev[i + 1]), abs(T - prev[i])) + 10.0 * EPS * scale / finest
            if err < best_err:  # the first smallest estimate wins
                best, best_err = T, err
            cur.append(T)
        prev = cur
    # the small-step candidate: one Richardson level on the two fallback pairs
    Da, Db = central(m), central(m + 1)
    Tf = (4.0 * Db - Da) / 3.0
    err = max(abs(Tf - Db), abs(Tf - Da)) + 10.0 * EPS * scale / abs(taken[2 * m + 2] - taken[2 * m + 3])
    gap = abs(best - Tf)
    big = 1e-4 * max(abs(Tf), scale / abs(taken[0] - taken[1]))
    if err < best_err or (gap > big and gap > best_err + err):
        return Tf
    return best


@pytest.mark.parametrize("offset", [0.0, 1e3, 1e6])
def test_extrapolated_picks_the_entry_with_the_smallest_estimate(offset):
    # smooth functions on a large constant (so the rounding term decides some choices),
    # at steps from well inside to beyond the asymptotic range
    rng = np.random.default_rng(int(offset) + 3)
    n = 120
    x = rng.uniform(-1.0, 1.0, n)
    w = rng.uniform(0.5, 30.0, n)
    phase = rng.uniform(0.0, 6.0, n)
    h = 2.0 ** rng.integers(-8, 0, n).astype(float)
    fv, taken = _stack(lambda xs: offset + np.sin(w * xs + phase) + 0.1 * xs**3, x, h)
    value, D = quotients.extrapolated(None, fv, taken, h)
    assert value is None and D.shape == (1, n, 1)
    want = [_documented_extrapolation(fv[:, 0, j, 0].tolist(), taken[:, 0, j].tolist()) for j in range(n)]
    assert D[0, :, 0].tolist() == want
    exact = w * np.cos(w * x + phase) + 0.3 * x**2
    assert np.median(np.abs(D[0, :, 0] - exact)) < 1e-6 * max(offset, 1.0)


def test_extrapolated_falls_back_to_smaller_steps_where_the_large_ones_are_not_asymptotic():
    # exp(a (x - x0)) grows by 4-30 e-folds over the largest step: the coarse quotients
    # are far off, the estimates must send each coordinate to a finer entry
    rng = np.random.default_rng(11)
    n = 120
    x = rng.uniform(-1.0, 1.0, n)
    h = 2.0 ** rng.integers(-6, 2, n).astype(float)
    a = rng.uniform(4.0, 30.0, n) / h
    fv, taken = _stack(lambda xs: np.exp(a * (xs - x)), x, h)
    _, D = quotients.extrapolated(None, fv, taken, h)
    want = [_documented_extrapolation(fv[:, 0, j, 0].tolist(), taken[:, 0, j].tolist()) for j in range(n)]
    assert D[0, :, 0].tolist() == want
    coarse = (fv[0, 0, :, 0] - fv[1, 0, :, 0]) / (2 * h)  # the central quotient at h
    assert np.all(np.abs(D[0, :, 0] - a) < np.abs(coarse - a))


def test_extrapolated_falls_back_to_the_smallest_step_without_a_finite_estimate():
    # the largest step overflows the function: every estimate is infinite, and the central
    # quotient of the smallest step, h/16, is what is left; for x^3 it is 3 x^2 + (h/16)^2
    x, h = np.array([1.0, 2.0]), np.array([0.5, 0.25])

    def f(xs):
        out = xs**3
        out[np.abs(xs - x) == h] = np.inf
        return out

    fv, taken = _stack(f, x, h)
    with np.errstate(invalid="ignore"):
        _, D = quotients.extrapolated(None, fv, taken, h)
    assert D[0, :, 0].tolist() == (3 * x**2 + (h / 16) ** 2).tolist()
