"""Invariants of the internal constraints: a rigid motion of all points changes nothing, so
the gradients sum to zero (linear momentum) with zero net torque (angular momentum)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from stdlib_cases import CONTRACT, INTERNAL, random_rotation, typical_poses

INTERNAL_CASES = [(n, d) for n in INTERNAL for d in CONTRACT[n]["dims"]]


def _torque(X, G):
    """Net torque sum_i x_i x g_i of gradients G (..., arity, d) about the origin."""
    if X.shape[-1] == 2:
        return np.sum(X[..., 0] * G[..., 1] - X[..., 1] * G[..., 0], axis=-1)
    return np.sum(np.cross(X, G), axis=-2)


@settings(max_examples=15, deadline=None)
@given(case=st.sampled_from(INTERNAL_CASES), seed=st.integers(0, 2**32 - 1), shift=st.floats(-1e3, 1e3))
def test_rigid_motion_changes_nothing(stdlib, case, seed, shift):
    name, d = case
    c = stdlib[name]
    rng = np.random.default_rng(seed)
    X, params = typical_poses(c, d, 8, rng)
    R = random_rotation(rng, d)
    moved = X @ R.T + shift * rng.normal(size=d)
    np.testing.assert_allclose(c.error(moved, **params), c.error(X, **params), atol=1e-9 * (1 + abs(shift)))


@pytest.mark.parametrize("name,d", INTERNAL_CASES)
def test_gradients_sum_to_zero_without_torque(stdlib, name, d):
    c = stdlib[name]
    X, params = typical_poses(c, d, 32, np.random.default_rng([11, d]))
    G = c.gradient(X, "symbolic", **params)
    G = G.reshape((32, c.rows_for(d)) + G.shape[-2:])
    scale = np.max(np.abs(G))
    np.testing.assert_allclose(G.sum(axis=-2), 0.0, atol=1e-12 * scale)
    Xr = np.broadcast_to(X[:, None], G.shape)
    np.testing.assert_allclose(_torque(Xr, G), 0.0, atol=1e-11 * scale * (1 + np.abs(X).max()))
    # and the finite-difference gradient keeps the momentum balance to its own accuracy
    F = c.gradient(X, "central", **params).reshape(G.shape)
    np.testing.assert_allclose(F.sum(axis=-2), 0.0, atol=1e-7 * scale)


def test_mirror_flips_only_the_signed_ones(stdlib):
    """A reflection is not a rigid motion: signed area (2D), volume and dihedral change sign,
    distance and unsigned 3D area do not."""
    rng = np.random.default_rng(5)
    flip = np.diag([-1.0, 1.0, 1.0])
    for name, sign in [("volume", -1), ("dihedral", -1), ("area", 1), ("distance", 1)]:
        c = stdlib[name]
        X, _ = typical_poses(c, 3, 8, rng)
        zero = {p: 0.0 for p in c.params}
        np.testing.assert_allclose(c.error(X @ flip, **zero), sign * c.error(X, **zero), atol=1e-12)
    tri = rng.normal(size=(8, 3, 2))
    np.testing.assert_allclose(stdlib["area"].error(tri * [-1, 1], rest=0.0), -stdlib["area"].error(tri, rest=0.0))
