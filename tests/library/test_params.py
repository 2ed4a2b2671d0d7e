"""Params solved from the pose (rest lengths, areas, ... come free) and clear errors for the
ones that cannot be."""

from __future__ import annotations

import numpy as np
import pytest
from stdlib_cases import CONTRACT

import constraint_lab as cl

SOLVABLE = {
    "distance": "rest",
    "angle": "rest",
    "area": "rest",
    "volume": "rest",
    "dihedral": "rest",
    "tether": "max_length",
    "attachment": "target",
    "triangle_collision": "thickness",
}


@pytest.mark.parametrize("name", sorted(SOLVABLE))
def test_solved_params_make_the_pose_rest(stdlib, name):
    c = stdlib[name]
    d = CONTRACT[name]["dims"][-1]
    rng = np.random.default_rng(4)
    X = c.sampler(rng, 20, d) if c.sampler else rng.normal(size=(20, c.arity, d))
    params = c.solve_params(X)
    assert set(params) == set(c.params)
    np.testing.assert_allclose(c.error(X, **params), 0.0, atol=1e-12)


def test_solved_values_are_the_measured_ones(stdlib):
    X = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    assert stdlib["tether"].solve_params(X)["max_length"] == pytest.approx(5.0)
    np.testing.assert_allclose(stdlib["attachment"].solve_params(X[1:])["target"], [3.0, 4.0, 0.0])
    tet = np.array([[0.0, 0, 0], [2, 0, 0], [0, 3, 0], [0, 0, 1]])
    assert stdlib["volume"].solve_params(tet)["rest"] == pytest.approx(1.0)
    col = np.array([[0.1, 0.1, 0.25], [0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert stdlib["triangle_collision"].solve_params(col)["thickness"] == pytest.approx(0.25)


@pytest.mark.parametrize("name", sorted(SOLVABLE))
@pytest.mark.parametrize("scale", [1e-60, 1e60])
def test_params_solve_in_any_units(stdlib, name, scale):
    """The pose in tiny or huge units (a scene in metres or in parsecs): the solved param makes
    C = 0 all the same -- a unit-sized first secant beside C = 1e60 used to round to a zero
    slope and report that no value of 'rest' makes C = 0."""
    c = stdlib[name]
    d = CONTRACT[name]["dims"][-1]
    rng = np.random.default_rng(5)
    X = (c.sampler(rng, 6, d) if c.sampler else rng.normal(size=(6, c.arity, d))) * scale
    with np.errstate(all="ignore"):
        params = c.solve_params(X)
        C = c.error(X, **params)
    size = np.abs(c.error(X, **{k: np.zeros_like(np.asarray(v)) for k, v in params.items()}))
    assert np.all(np.abs(C) <= 1e-12 * np.maximum(size, 1e-300)), (name, C)


def test_plane_needs_its_normal(stdlib):
    with pytest.raises(cl.ConstraintError, match="'plane'.*'normal'"):
        stdlib["plane"].solve_params(np.zeros((1, 1, 3)))
    # with the normal given, the default offset 0 is the plane through the origin
    assert stdlib["plane"].solve_params(np.zeros((1, 1, 3)), normal=[0, 1, 0])["offset"] == 0.0


def test_strain_triangle_needs_its_rest_inverse(stdlib):
    with pytest.raises(cl.ConstraintError, match="'strain_triangle'.*'rest_inverse'.*give them"):
        stdlib["strain_triangle"].solve_params(np.random.default_rng(0).normal(size=(2, 3, 3)))


@pytest.mark.parametrize("name", ["plane", "tether", "triangle_collision"])
def test_inequalities_are_satisfied_on_the_positive_side(stdlib, name):
    c = stdlib[name]
    assert c.kind == "inequality"
    d = CONTRACT[name]["dims"][-1]
    X = {
        "plane": [[0.0, 2.0, 0.0]],
        "tether": [[0.0, 0, 0], [1, 0, 0]],
        "triangle_collision": [[0.2, 0.2, 0.5], [0, 0, 0], [1, 0, 0], [0, 1, 0]],
    }[name]
    ok = {"plane": dict(normal=[0, 1, 0]), "tether": dict(max_length=1.5), "triangle_collision": dict(thickness=0.1)}[
        name
    ]
    assert np.asarray(X).shape[-1] == d
    assert c.error(np.asarray(X), **ok) > 0
