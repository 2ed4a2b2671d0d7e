"""The dihedral constraint is right for every bending angle, obtuse ones included.

The acos form of the classic PBD bending constraint cannot tell a fold up from the same fold
down and has an infinite gradient when flat; past 90 degrees of rest angle that is the known
bug class.  These tests build hinges of known angle by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from stdlib_cases import random_rotation

ANGLES = [0.0, 0.3, -0.3, np.pi / 2, 2.0, -2.0, 2.5, 0.9 * np.pi, -0.95 * np.pi, 0.99 * np.pi]


def hinge(theta, rng=None):
    """Hinge a=(0,0,0), b=(1,0,0); wing c in z=0 on +y; wing d rotated from -y by theta
    towards +z (the side n1 points to)."""
    X = np.array([[0.0, 0, 0], [1, 0, 0], [0.3, 1.0, 0], [0.6, -0.8 * np.cos(theta), 0.8 * np.sin(theta)]])
    if rng is not None:
        X = X @ random_rotation(rng, 3).T + rng.normal(size=3)
    return X


@pytest.mark.parametrize("theta", ANGLES)
def test_measures_the_signed_angle(stdlib, theta):
    c = stdlib["dihedral"]
    X = hinge(theta, np.random.default_rng(1))
    assert c.error(X, rest=0.0) == pytest.approx(theta, abs=1e-12)
    assert c.error(X, rest=theta) == pytest.approx(0.0, abs=1e-12)
    solved = c.solve_params(X)["rest"]
    assert np.angle(np.exp(1j * (solved - theta))) == pytest.approx(0.0, abs=1e-10)  # mod 2 pi


def test_error_wraps_the_short_way_round(stdlib):
    """Rest 0.95 pi and a fold to -0.95 pi are 0.1 pi apart across pi, not 1.9 pi."""
    c = stdlib["dihedral"]
    assert c.error(hinge(-0.95 * np.pi), rest=0.95 * np.pi) == pytest.approx(0.1 * np.pi, abs=1e-12)
    # continuous through pi: the value moves smoothly as the fold passes the cut of atan2
    thetas = np.linspace(0.9 * np.pi, 1.1 * np.pi, 41)
    values = np.array([c.error(hinge(t), rest=0.97 * np.pi) for t in thetas])
    np.testing.assert_allclose(np.diff(values), np.diff(thetas), atol=1e-12)


@pytest.mark.parametrize("rest", [2.0, -2.5, 0.9 * np.pi, -0.97 * np.pi, 0.0])
def test_projection_returns_to_an_obtuse_rest_not_its_mirror(stdlib, rest):
    """PBD projection x -= w C grad C / sum w |grad C|^2 from a pose 0.6 rad away (beyond the
    mirror-confusion of acos, which would call +rest and -rest equal) converges to rest."""
    c = stdlib["dihedral"]
    X = hinge(rest - 0.6, np.random.default_rng(2))
    for _ in range(30):
        C = c.error(X, rest=rest)
        G = c.gradient(X, "central", rest=rest)
        X = X - C * G / np.sum(G * G)
    theta = c.error(X, rest=0.0)
    assert theta == pytest.approx(rest, abs=1e-9)
    assert abs(c.error(X, rest=rest)) < 1e-12


def test_gradient_is_finite_and_exact_when_flat_and_folded(stdlib):
    """Where acos(n1.n2) has an infinite gradient (flat, theta = 0) atan2 is smooth; the
    wing's gradient there has magnitude 1/(distance from the hinge line)."""
    c = stdlib["dihedral"]
    for theta in (0.0, 0.999 * np.pi):
        X = hinge(theta)
        G = c.gradient(X, "symbolic", rest=0.0)
        assert np.all(np.isfinite(G))
        assert np.linalg.norm(G[2]) == pytest.approx(1.0)  # wing c stands 1.0 from the hinge
        assert np.linalg.norm(G[3]) == pytest.approx(1 / 0.8)
        np.testing.assert_allclose(c.gradient(X, "central", rest=0.0), G, atol=1e-8)
