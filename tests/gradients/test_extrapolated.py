"""``method="extrapolated"``: repeated Richardson extrapolation with a per-coordinate choice of
level, against the 40-digit reference (side by side with numdifftools: test_numdifftools.py)."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import OFFSETS, coordinate_reference, median_relative_error, translated

from constraint_lab import ops
from constraint_lab.gradients import METHODS
from constraint_lab.harness.sampling import draw_samples

# Constraints of the relative position of their points (a single point against a plane is
# a function of absolute position: see docs/gradients.md, "Limits").
INTERNAL = [
    ("distance", 2),
    ("distance", 3),
    ("angle", 2),
    ("angle", 3),
    ("area", 3),
    ("volume", 3),
    ("dihedral", 3),
    ("tether", 3),
    ("triangle_collision", 3),
    ("strain_triangle", 3),
]


def _poses(c, d, n, offset):
    s = draw_samples(c, d, n, 2026)
    return translated(s.X, offset), s.params


@pytest.mark.parametrize("name,d", INTERNAL)
def test_flat_at_every_offset(stdlib, name, d):
    """Median within 2e-13 of the exact gradient at 0, 1e4 and 1e6 (Richardson's one level
    reaches 3-9e-13, and only near the origin for numdifftools)."""
    c = stdlib[name]
    for offset in OFFSETS:
        X, params = _poses(c, d, 16, offset)
        err = median_relative_error(c.gradient(X, "extrapolated", **params), coordinate_reference(c, d, X, params))
        assert err < 2e-13, f"{name} {d}D at {offset:g}: {err:.1e}"


def test_evaluations_are_under_half_of_numdifftools():
    """14 per coordinate (five central pairs and the two small-step pairs): 168 for k = 12,
    against numdifftools' 30 k + 1 = 361."""
    assert METHODS["extrapolated"].evaluations(4, 3) == 168 <= (30 * 12 + 1) // 2


def test_polynomial_is_exact_to_rounding(stdlib):
    """The volume is cubic: one level removes its only truncation term, and the large steps
    the estimate then picks leave only rounding (numdifftools: 2-3e-15)."""
    c = stdlib["volume"]
    X, params = _poses(c, 3, 32, 0.0)
    err = median_relative_error(c.gradient(X, "extrapolated", **params), coordinate_reference(c, 3, X, params))
    assert err < 3e-15


def _near_straight(rng, n, d, turn):
    """Angle poses turning by ``turn`` radians (either way), random segment lengths,
    orientations, sizes and places."""
    from constraint_lab.sampling import random_rotation

    l1, l2 = rng.uniform(0.2, 3.0, (2, n))
    side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    X = np.zeros((n, 3, d))
    X[:, 1, 0] = l1
    X[:, 2, 0] = l1 + l2 * np.cos(turn)
    X[:, 2, 1] = side * l2 * np.sin(turn)
    X = X @ np.swapaxes(random_rotation(rng, n, d), 1, 2)
    size = 10.0 ** rng.uniform(-3, 3, n)[:, None, None]
    return size * (X + 10.0 * rng.normal(size=(n, 1, d)))


@pytest.mark.parametrize("d", [2, 3])
def test_angle_at_a_small_turn_is_within_1e_8_where_the_table_alone_was_wrong(stdlib, d):
    """The peers' repro: acos is kinked at a straight angle, and at a 0.01 rad turn the kink
    is closer than the table's smallest step (L/128); the table alone was 80-97 % off there.
    The small-step candidate holds every pose within 1e-8 (central differences: 1e-9 in the
    plane of the turn, up to 3e-6 rotated in 3D, where acos is a cone around the line)."""
    c = stdlib["angle"]
    rng = np.random.default_rng(27 + d)
    X = _near_straight(rng, 64, d, 0.01)
    params = {"rest": 0.0}
    ref = coordinate_reference(c, d, X, params)
    g = c.gradient(X, "extrapolated", **params).reshape(ref.shape)
    err = np.linalg.norm((g - ref).reshape(64, -1), axis=1) / np.linalg.norm(ref.reshape(64, -1), axis=1)
    assert err.max() < 1e-8, f"{err.max():.1e}"


def test_the_levels_disagree_at_a_kink_and_nowhere_on_the_standard_library(stdlib):
    """``quotients.extrapolation_fallbacks`` (what the report names) is True at the near-straight
    angle and never at the standard library's sampled rest and perturbed poses."""
    from constraint_lab.gradients import quotients
    from constraint_lab.gradients.finite import stencil

    c = stdlib["angle"]
    X = _near_straight(np.random.default_rng(3), 32, 3, 0.01)
    _, fv, taken, _ = stencil(c, X, {"rest": 0.0}, "extrapolated")
    assert quotients.extrapolation_fallbacks(fv, taken).any(axis=(0, 2)).all()
    for name, con in stdlib.items():
        for d in con.dims:
            s = draw_samples(con, d, 64, 0)
            for poses in (s.rest, s.X):
                _, fv, taken, _ = stencil(con, poses, s.params, "extrapolated")
                assert not quotients.extrapolation_fallbacks(fv, taken).any(), (name, d)


def test_an_abs_kink_within_the_steps_is_differenced_on_its_own_side():
    """``|a_x - b_x|`` 0.3 % of the length scale from its kink: the slope of the side the
    pose is on, +-1."""
    import constraint_lab as cl

    c = cl.constraint(arity=2, name="gap")(lambda a, b: ops.abs(a[..., 0] - b[..., 0]) + a[..., 1] - b[..., 1])
    rng = np.random.default_rng(5)
    n = 32
    side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    a = rng.normal(size=(n, 2))
    X = np.stack([a, a - np.stack([side * 0.003, np.full(n, 1.0)], axis=-1)], axis=1)  # L ~ 0.5
    g = c.gradient(X, "extrapolated")
    np.testing.assert_allclose(g[:, 0, 0], side, rtol=1e-8)


def test_the_classic_acos_bend_near_flat_is_within_1e_7():
    """The classic PBD bend ``acos(n1 . n2)``, kinked where flat, 0.005 rad from it."""
    import constraint_lab as cl
    from constraint_lab.sampling import random_rotation

    @cl.constraint(arity=4, dims=(3,))
    def acos_bend(p0, p1, p2, p3, rest):
        n1 = ops.normalize(ops.cross(p1 - p0, p2 - p0))
        n2 = ops.normalize(ops.cross(p1 - p0, p3 - p0))
        return ops.acos(ops.dot(n1, n2)) - rest

    rng = np.random.default_rng(6)
    n, theta = 32, 0.005
    X = np.zeros((n, 4, 3))
    X[:, 1] = [1.0, 0.0, 0.0]  # the hinge p0-p1 on the x axis
    X[:, 2] = [0.3, 1.0, 0.0]  # n1 = z
    X[:, 3] = [0.6, np.cos(theta), np.sin(theta)]  # n2 = (0, -sin, cos): theta from n1
    X = X @ np.swapaxes(random_rotation(rng, n, 3), 1, 2) + rng.normal(size=(n, 1, 3))
    params = {"rest": 0.0}
    ref = coordinate_reference(acos_bend, 3, X, params)
    g = acos_bend.gradient(X, "extrapolated", **params).reshape(ref.shape)
    err = np.linalg.norm((g - ref).reshape(n, -1), axis=1) / np.linalg.norm(ref.reshape(n, -1), axis=1)
    assert err.max() < 1e-7, f"{err.max():.1e}"
