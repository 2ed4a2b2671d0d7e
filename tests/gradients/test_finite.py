"""Finite-difference gradients against hand-derived truth, batched and far from the origin."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import angle_gradient, distance_gradient, relative_error
from hypothesis import given, settings
from hypothesis import strategies as st

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients import METHODS

# Median relative error each method must reach on smooth, well-conditioned poses.
BOUNDS = {
    "forward": 1e-6,
    "central": 1e-9,
    "richardson": 1e-11,
    "extrapolated": 2e-13,
    "complex": 1e-13,
    "symbolic": 1e-13,
}


@cl.constraint(arity=2)
def distance(a, b, rest):
    return ops.norm(a - b) - rest


@cl.constraint(arity=3)
def angle(a, b, c, rest):
    return rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b)))


@cl.constraint(arity=2)
def linear(a, b, w: cl.Vector):
    """Affine in the points: central differences have no truncation error."""
    return ops.dot(w, a - 2.0 * b) + 1.0


def bent_triples(rng, n, d, offset=0.0):
    a = rng.normal(size=(n, d))
    b = a + rng.normal(size=(n, d))
    c = b + rng.normal(size=(n, d))
    return np.stack([a, b, c], axis=1) + offset


@pytest.mark.parametrize("method", list(BOUNDS))
@pytest.mark.parametrize("d", [2, 3])
def test_distance_matches_analytic(method, d, rng):
    X = rng.normal(size=(200, 2, d))
    g = distance.gradient(X, method=method, rest=0.5)
    assert g.shape == (200, 2, d)
    assert np.median(relative_error(g, distance_gradient(X), 2, d)) < BOUNDS[method]


@pytest.mark.parametrize("method", list(BOUNDS))
@pytest.mark.parametrize("d", [2, 3])
def test_angle_matches_analytic(method, d, rng):
    X = bent_triples(rng, 200, d)
    g = angle.gradient(X, method=method, rest=0.3)
    assert np.median(relative_error(g, angle_gradient(X), 3, d)) < BOUNDS[method]


@pytest.mark.parametrize("method", METHODS.fd)  # a new FD method needs its BOUNDS entry
def test_far_from_origin_keeps_accuracy(method, rng):
    """Steps scale with the configuration, not its distance from the origin."""
    X = bent_triples(rng, 200, 3)
    far = X + 1e4
    err = relative_error(angle.gradient(far, method=method, rest=0.3), angle_gradient(X), 3, 3)
    # Subtracting two coordinates of size 1e4 loses 4 digits before the function even runs,
    # so allow that factor over the near-origin bound.
    assert np.median(err) < max(1e4 * BOUNDS[method], 1e-11)
    if method == "central":
        assert np.median(err) < 1e-5


@pytest.mark.parametrize("offset", [1e4, 1e6])
def test_extrapolated_is_flat_far_from_the_origin(offset, rng):
    """Power-of-two steps keep the step ratios exact at any distance from the origin, so the
    extrapolation is as good 1e6 away as at the origin (against the analytic gradient of the
    same, translated pose)."""
    far = bent_triples(rng, 200, 3) + offset * np.array([0.48, -0.6, 0.64])
    err = relative_error(angle.gradient(far, method="extrapolated", rest=0.3), angle_gradient(far), 3, 3)
    assert np.median(err) < BOUNDS["extrapolated"]


def test_scale_invariance_of_the_step(rng):
    X = bent_triples(rng, 50, 3)
    for scale in (1e-6, 1e6):
        g = angle.gradient(X * scale, method="central", rest=0.3) * scale
        assert np.median(relative_error(g, angle_gradient(X), 3, 3)) < 1e-8


def test_linear_constraint_central_is_exact(rng):
    X = rng.normal(size=(20, 2, 3))
    w = np.array([0.3, -1.2, 2.0])
    g = linear.gradient(X, method="central", w=w)
    expect = np.broadcast_to(np.stack([w, -2 * w]), g.shape)
    np.testing.assert_allclose(g, expect, rtol=1e-9)


def test_batched_shapes_and_params_broadcast(rng):
    X = bent_triples(rng, 12, 3).reshape(3, 4, 3, 3)
    rest = np.linspace(0.1, 0.4, 4)  # broadcasts over the last batch axis
    e = angle.error(X, rest=rest)
    assert e.shape == (3, 4)
    for method in METHODS:
        assert angle.gradient(X, method=method, rest=rest).shape == (3, 4, 3, 3)
    # values are exact: batched equals one-at-a-time
    flat = X.reshape(12, 3, 3)
    one = [angle.error(flat[i], rest=rest[i % 4]) for i in range(12)]
    np.testing.assert_array_equal(e.reshape(-1), np.array(one))


def test_one_stacked_call_per_method(rng):
    calls = []

    @cl.constraint(arity=2)
    def counted(a, b, rest):
        calls.append(a.shape)
        return ops.norm(a - b) - rest

    X = rng.normal(size=(1000, 2, 3))
    for method, k in (("forward", 7), ("central", 12), ("complex", 6), ("richardson", 24), ("extrapolated", 84)):
        calls.clear()
        counted.gradient(X, method=method, rest=1.0)
        # the public gradient first checks C itself (one plain call), then one stacked call:
        # never a Python loop over instances
        assert calls == [(1000, 3), (k, 1000, 3)], method
        assert METHODS[method].evaluations(2, 3) == k


def test_explicit_step_is_relative_to_length_scale(rng):
    X = rng.normal(size=(10, 2, 3))
    coarse = distance.gradient(X, method="forward", step=1e-2, rest=1.0)
    fine = distance.gradient(X, method="forward", step=1e-8, rest=1.0)
    truth = distance_gradient(X)
    assert np.median(relative_error(coarse, truth, 2, 3)) > 100 * np.median(relative_error(fine, truth, 2, 3))
    with pytest.raises(ValueError):
        distance.gradient(X, method="central", step=-1.0, rest=1.0)


def test_unknown_method_is_named():
    with pytest.raises(ValueError, match="unknown gradient method 'secant'"):
        distance.gradient(np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], method="secant", rest=1.0)


def test_complex_step_misuse_detected(rng):
    @cl.constraint(arity=2)
    def modulus(a, b):
        return np.sqrt(np.real(ops.dot(a - b, a - b)))  # np.real drops the imaginary part

    X = rng.normal(size=(5, 2, 3))
    with pytest.raises(cl.ConstraintError, match="dropped the imaginary part"):
        modulus.gradient(X, method="complex")
    # central differences are fine with it
    assert np.all(np.isfinite(modulus.gradient(X, method="central")))


def test_piecewise_op_under_complex_step_warns_once(rng):
    @cl.constraint(arity=2)
    def manhattan(a, b):
        return ops.sum(ops.abs(a - b))

    X = rng.normal(size=(5, 2, 3))
    with pytest.warns(cl.ComplexStepWarning, match="manhattan.*abs"):
        g = manhattan.gradient(X, method="complex")
    np.testing.assert_allclose(g[:, 0], np.sign(X[:, 0] - X[:, 1]))
    assert manhattan.nonanalytic == {"abs"}


def test_singular_gradient_raises_naming_constraint():
    X = np.array([[[0.0, 0, 0], [0, 0, 0], [1, 0, 0]]])  # a = b: the angle is undefined
    with pytest.raises(cl.ConstraintError, match="'angle'.*NaN or inf"):
        angle.gradient(X, rest=1.0)


def test_coincident_points_give_the_zero_subgradient():
    # |a - b| at a = b: central differences see a symmetric cone and return 0, which the
    # solver treats as a degenerate instance and skips
    g = distance.gradient(np.zeros((1, 2, 3)), rest=1.0)
    np.testing.assert_array_equal(g, 0.0)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-1e5, 1e5), st.sampled_from([1e-3, 1.0, 1e3]))
def test_property_translation_invariance_and_accuracy(seed, shift, scale):
    rng = np.random.default_rng(seed)
    X = bent_triples(rng, 8, 3) * scale
    g = angle.gradient(X + shift, method="central", rest=0.2)
    ref = angle_gradient(X)
    # translation invariance: the gradients of an internal constraint sum to zero
    np.testing.assert_allclose(g.sum(axis=1), 0.0, atol=1e-5 * np.abs(ref).max())
    # accuracy degrades only by the digits lost to the shift
    lost = max(1.0, abs(shift) / scale)
    assert np.median(relative_error(g, ref, 3, 3)) < 1e-8 * lost


def test_configuration_below_the_coordinate_resolution_is_reported_not_guessed():
    # a 1e-8 triangle at 1e6: the forward step (1.5e-16) is below the ulp of 1e6 (1.2e-10), so
    # no difference quotient can resolve it; that is an error naming the constraint, never a
    # made-up gradient (the solver skips such an instance)
    X = np.array([[[1e6, 1e6, 1e6], [1e6 + 1e-8, 1e6, 1e6], [1e6 + 1e-8, 1e6 + 1e-8, 1e6]]])
    with pytest.raises(cl.ConstraintError, match="'angle'.*NaN or inf"):
        angle.gradient(X, method="forward", rest=0.3)
    assert np.all(np.isfinite(angle.gradient(X, method="symbolic", rest=0.3)))
