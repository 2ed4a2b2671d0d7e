"""The finite-difference step actually taken, read off the points the error function receives.

Accuracy bounds are loose (a doubled step or a length scale that grows with the distance from
the origin still gives a good gradient), so these tests pin the step itself: every perturbed
coordinate the error function sees must differ from the configuration by exactly
``offset * rel * L`` for each stencil offset of the method's table entry, where ``L`` is the
RMS distance of the points from their centroid (1 for a single point or coincident points),
computed here independently of ``gradients/steps.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients import METHODS
from constraint_lab.gradients.steps import EPS

FD = METHODS.fd

# The documented stencils and default relative steps (docs/gradients.md), held independently
# of the table: a doubled forward offset would otherwise be "what the table says".
DOCUMENTED = {
    "forward": ((1.0,), EPS**0.5),
    "central": ((1.0, -1.0), EPS ** (1.0 / 3.0)),
    "richardson": ((1.0, -1.0, 0.5, -0.5), EPS**0.2),
    "complex": ((1j,), 1e-20),
}


def recording(arity: int):
    """A constraint of ``arity`` points whose error function keeps every stacked call's points."""
    calls: list[list[np.ndarray]] = []

    def record(points):
        if points[0].ndim == 3:  # (stack, instances, d): a finite-difference call
            calls.append([np.array(p) for p in points])
        total = 0.0
        for p in points:
            total = total + ops.dot(p, p)
        return total

    def one(a):
        return record([a])

    def two(a, b):
        return record([a, b])

    def three(a, b, c):
        return record([a, b, c])

    def four(a, b, c, e):
        return record([a, b, c, e])

    fn = {1: one, 2: two, 3: three, 4: four}[arity]
    return cl.constraint(arity=arity, name=f"recording{arity}")(fn), calls


def expected_scale(X: np.ndarray) -> np.ndarray:
    """RMS distance of the points from their centroid per instance, 1 when it is 0."""
    D = X - X[..., :1, :]  # exact for nearby points (Sterbenz), also far from the origin
    centred = D - D.mean(axis=-2, keepdims=True)
    L = np.sqrt((centred**2).sum(axis=-1).mean(axis=-1))
    return np.where(L > 0, L, 1.0)


def perturbations(calls, X: np.ndarray):
    """``{(instance, point, axis): sorted perturbations}`` from the recorded stacks, checking
    that every row perturbs at most one coordinate of each instance."""
    assert len(calls) == 1, "one stacked call per gradient"
    P = np.stack(calls[0], axis=0)  # (arity, rows, n, d)
    base = np.moveaxis(X, 1, 0)[:, None]  # (arity, 1, n, d)
    if np.iscomplexobj(P):
        np.testing.assert_array_equal(P.real, np.broadcast_to(base, P.shape))
        delta = P.imag * 1j
    else:
        delta = P - base
    out: dict[tuple[int, int, int], list] = {}
    for r in range(P.shape[1]):
        for i in range(X.shape[0]):
            moved = np.argwhere(delta[:, r, i] != 0)
            assert len(moved) <= 1, "a stacked row perturbs one coordinate"
            for a, c in moved:
                out.setdefault((i, int(a), int(c)), []).append(delta[a, r, i, c])
    return out


def check_steps(method: str, X: np.ndarray, offsets, rel: float, step=None) -> None:
    c, calls = recording(X.shape[1])
    c.gradient(X, method=method, step=step)
    seen = perturbations(calls, X)
    n, arity, d = X.shape
    h = rel * expected_scale(X)
    if getattr(METHODS[method], "binary_step", False):
        h = np.exp2(np.round(np.log2(h)))  # the table's rule: the step rounded to a power of two
    assert set(seen) == {(i, a, j) for i in range(n) for a in range(arity) for j in range(d)}
    for (i, a, j), got in seen.items():
        x = X[i, a, j]
        want = [o * h[i] for o in offsets]
        assert len(got) == len(want), (method, i, a, j)
        key = lambda v: (v.real, v.imag)
        for g, w in zip(sorted(got, key=key), sorted(want, key=key)):
            if isinstance(w, complex):
                assert g == w, (method, i, a, j, g, w)  # x + ih: the imaginary part is exact
            else:
                # (x + o h) - x is o h up to the rounding of x + o h
                assert abs(g - w) <= np.spacing(abs(x) + abs(w)), (method, i, a, j, g, w)


def configurations(arity: int, d: int, offset: float) -> np.ndarray:
    """Four instances of different sizes (scales 0.5 .. 100), one degenerate (coincident)."""
    rng = np.random.default_rng(arity * 10 + d)
    X = rng.normal(size=(4, arity, d)) * np.array([0.5, 1.0, 1e2, 0.0])[:, None, None]
    X[3] = rng.normal(size=d)  # all points at one place: no length of its own
    return X + offset


@pytest.mark.parametrize("offset", [0.0, 1e6])
@pytest.mark.parametrize("arity,d", [(2, 3), (2, 2), (3, 3), (4, 2)])
@pytest.mark.parametrize("method", FD)
def test_step_is_the_table_step_times_the_centroid_scale(method, arity, d, offset):
    m = METHODS[method]
    check_steps(method, configurations(arity, d, offset), m.offsets, m.default_step)


@pytest.mark.parametrize("offset", [0.0, 1e6])
@pytest.mark.parametrize("method", FD)
def test_single_point_takes_the_fallback_scale_one(method, offset):
    m = METHODS[method]
    X = np.array([[[0.3, -2.0, 5.0]], [[40.0, 0.0, -1e3]]]) + offset
    check_steps(method, X, m.offsets, m.default_step)


@pytest.mark.parametrize("method", FD)
def test_explicit_relative_step_is_used(method):
    m = METHODS[method]
    rel = 1e-3 if m.dtype is not complex else 1e-30
    check_steps(method, configurations(3, 3, 10.0), m.offsets, rel, step=rel)


@pytest.mark.parametrize("method", sorted(DOCUMENTED))
def test_documented_stencils_and_default_steps(method):
    offsets, rel = DOCUMENTED[method]
    assert METHODS[method].default_step == pytest.approx(rel, rel=1e-15)
    for offset in (0.0, 1e6):
        check_steps(method, configurations(2, 3, offset), offsets, rel)


def test_two_point_scale_is_half_the_distance_far_from_the_origin():
    # a hand-computed case: |a - b| = 3, so L = 1.5 wherever the pair sits
    for offset in (0.0, 1e6, -1e6):
        X = np.array([[[0.0, 0.0, 0.0], [1.0, 2.0, 2.0]]]) + offset
        check_steps("central", X, (1.0, -1.0), EPS ** (1.0 / 3.0) * 1.0)
        c, calls = recording(2)
        c.gradient(X, method="central")
        seen = perturbations(calls, X)
        assert max(seen[(0, 0, 0)]) == pytest.approx(1.5 * EPS ** (1.0 / 3.0), rel=1e-3)


def test_forward_quotient_divides_by_the_step_taken():
    # f = sum |p|^2: the forward quotient is exactly 2x + t for the step t taken
    c, calls = recording(2)
    X = configurations(2, 3, 0.0)
    g = c.gradient(X, method="forward", step=1e-3)  # large enough to see above the rounding
    h = 1e-3 * expected_scale(X)
    np.testing.assert_allclose(g, 2 * X + h[:, None, None], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("bad", [0.0, -1e-6, float("nan"), float("inf"), "small"])
def test_a_step_that_is_not_positive_and_finite_is_refused(bad):
    c, _ = recording(2)
    X = configurations(2, 3, 0.0)
    with pytest.raises(ValueError, match="step must be a positive finite number"):
        c.gradient(X, method="central", step=bad)


def test_length_scale_of_singular_inputs_is_one():
    from constraint_lab.gradients.steps import length_scale

    X = np.array(
        [
            [[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]],  # coincident
            [[np.nan, 0.0], [1.0, 0.0], [2.0, 0.0]],  # NaN input
            [[np.inf, 0.0], [1.0, 0.0], [2.0, 0.0]],  # infinite input
            [[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]],  # an ordinary one, by hand below
        ]
    )
    with np.errstate(invalid="ignore"):  # inf - inf: the NaN the rule maps to 1
        L = length_scale(X)
    # centroid (1, 1): squared distances 2, 5, 5 -> RMS sqrt(4) = 2
    np.testing.assert_array_equal(L, [1.0, 1.0, 1.0, 2.0])
    assert length_scale(np.array([[[5.0, 5.0]]]))[0] == 1.0  # a single point
    assert length_scale(np.array([[0.0, 0.0], [6.0, 8.0]])) == 5.0  # two points: |a - b| / 2


def test_quotient_zeroes_rounding_noise_and_flags_a_step_not_taken():
    from constraint_lab.gradients import quotients

    f0 = np.array([[1.0], [1.0], [1.0], [2.0]])
    ulp = np.spacing(1.0)
    # 4 ulps of f1 is noise; 6 ulps is slope; a real difference; no step taken
    f1 = np.array([[1.0 + 4 * ulp], [1.0 + 6 * ulp], [1.5], [3.0]])
    step = np.array([1e-10, 1e-10, 0.5, 0.0])
    with np.errstate(divide="ignore"):
        D = quotients.quotient(f1, f0, step)
    assert D[0, 0] == 0.0
    assert D[1, 0] == pytest.approx(6 * ulp / 1e-10)
    assert D[2, 0] == 1.0
    assert np.isnan(D[3, 0])
    assert quotients.NOISE_ULPS == 4.0


def test_length_scale_of_an_overflowing_spread_and_of_complex_input():
    from constraint_lab.gradients.steps import length_scale

    # finite coordinates whose squared spread overflows: the scale would be inf; it falls
    # back to 1 (two points take the closed form, three the general one)
    with np.errstate(over="ignore", invalid="ignore"):
        assert length_scale(np.array([[[-1e308, 0.0], [1e308, 0.0]]]))[0] == 1.0
        assert length_scale(np.array([[[0.0, 0.0], [1e200, 0.0]]]))[0] == 1.0
        assert length_scale(np.array([[[-1e308, 0.0], [1e308, 0.0], [0.0, 0.0]]]))[0] == 1.0
    # complex input (a complex-step caller): the scale of the real configuration
    X = configurations(3, 3, 0.0)
    Xc = X + 1e-3j * np.random.default_rng(5).normal(size=X.shape)  # perturbed imaginary parts
    L = length_scale(Xc)
    assert not np.iscomplexobj(L)
    np.testing.assert_array_equal(L, length_scale(X))
