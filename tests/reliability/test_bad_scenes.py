"""Bad scenes and solver settings: ``ValueError`` with the reason, raised when the scene is
built (never a numpy IndexError, never a NaN discovered frames later)."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl

X3 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])


@pytest.fixture
def scene():
    return cl.Scene(X3.copy())


@pytest.mark.parametrize(
    "positions, inv_mass, fragment",
    [
        (np.array([[0.0, np.nan, 0.0]]), None, "positions contain NaN or inf (first at particle 0)"),
        (np.array([[0.0, 0, 0], [np.inf, 0, 0]]), None, "positions contain NaN or inf (first at particle 1)"),
        (np.zeros(3), None, "positions must be shaped (n, d)"),
        (np.zeros((2, 2, 2)), None, "positions must be shaped (n, d)"),
        ([["a", "b"]], None, "positions must be numeric"),
        (None, None, "positions must be"),
        (X3, -1.0, "inv_mass must be >= 0"),
        (X3, [1.0, 1.0, -0.5, 1.0], "got -0.5 at particle 2"),
        (X3, [1.0, np.nan, 1.0, 1.0], "inv_mass contain NaN or inf"),
        (X3, np.inf, "inv_mass contain NaN or inf"),
        (X3, [1.0, 1.0], "inv_mass must be a scalar or shaped (4,)"),
        (X3, "heavy", "inv_mass must be numeric"),
    ],
)
def test_bad_particles(positions, inv_mass, fragment):
    with pytest.raises(ValueError) as info:
        cl.Scene(positions, inv_mass=inv_mass)
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    "name, indices, fragment",
    [
        ("distance", [[0, 4]], "index 4 is out of range for a scene of 4 particle(s)"),
        ("distance", [[-1, 2]], "index -1 is out of range"),
        ("distance", [[0, 1, 2]], "takes 2 particle(s) per instance: indices must be shaped (k, 2)"),
        ("angle", [[0, 1]], "takes 3 particle(s) per instance"),
        ("distance", [[[0, 1]]], "indices must be shaped (k, 2)"),
        ("distance", [[0.5, 1.0]], "indices must be integers"),
        ("distance", [["a", "b"]], "indices must be integers"),
        ("distance", [[1, 1]], "instance 0 uses one particle twice ([1, 1])"),
        ("volume", [[0, 1, 2, 0]], "uses one particle twice"),
    ],
)
def test_bad_indices(scene, stdlib, name, indices, fragment):
    with pytest.raises(ValueError) as info:
        scene.add(stdlib[name], indices)
    assert fragment in str(info.value) and f"'{name}'" in str(info.value)
    assert not scene.groups  # nothing half-added


@pytest.mark.parametrize(
    "kw, fragment",
    [
        (dict(rest_length=1.0), "has no param 'rest_length' (its params: rest)"),
        (dict(rest=np.nan), "NaN"),
        (dict(rest=[1.0, 2.0, 3.0]), "must be a scalar or shaped (2,)"),
        (dict(rest="long"), "must be numeric"),
        (dict(compliance=-1e-3), "compliance must be finite and >= 0"),
        (dict(compliance=np.nan), "compliance"),
        (dict(compliance=[0.0, 0.0, 0.0]), "compliance must be a scalar or shaped (2,)"),
    ],
)
def test_bad_params_and_compliance(scene, stdlib, kw, fragment):
    with pytest.raises(ValueError) as info:
        scene.add(stdlib["distance"], [[0, 1], [1, 2]], **kw)
    assert fragment in str(info.value) and "'distance'" in str(info.value)
    assert not scene.groups


def test_wrong_dimension_for_the_constraint(stdlib):
    flat = cl.Scene(np.zeros((4, 2)) + np.arange(8).reshape(4, 2))
    with pytest.raises(ValueError, match="'volume' is declared for dims \\(3,\\), got d=2"):
        flat.add(stdlib["volume"], [[0, 1, 2, 3]])


def test_not_a_constraint(scene):
    with pytest.raises(ValueError, match="needs a constraint made by @cl.constraint, got function"):
        scene.add(lambda a, b: 0, [[0, 1]])


def test_param_not_solvable_from_pose(scene, stdlib):
    with pytest.raises(ValueError, match="'strain_triangle': cannot solve 'rest_inverse'"):
        scene.add(stdlib["strain_triangle"], [[0, 1, 2]])


def test_coincident_rest_pose_that_cannot_be_solved(stdlib):
    """The angle at a vertex that coincides with a neighbour is undefined: say so at build."""
    s = cl.Scene(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError, match="'angle'"):
        s.add(stdlib["angle"], [[0, 1, 2]])


@pytest.mark.parametrize(
    "kw, fragment",
    [
        (dict(scheme="red-black"), "unknown scheme 'red-black'"),
        (dict(gradient="backward"), "unknown gradient method 'backward'"),
        (dict(iterations=-1), "iterations must be an integer >= 0"),
        (dict(iterations=2.5), "iterations must be an integer"),
        (dict(substeps=0), "substeps must be an integer >= 1"),
        (dict(gravity=[0.0, -9.81]), "gravity must be a finite vector of length 3"),
        (dict(gravity=[0.0, np.nan, 0.0]), "gravity must be a finite vector"),
        (dict(damping=-1.0), "damping must be finite and >= 0"),
        (dict(damping=np.inf), "damping must be finite"),
        (dict(relaxation=0.0), "relaxation must be finite and > 0"),
        (dict(relaxation=2.0), "relaxation must be below 2"),
        (dict(step=0.0), "step must be finite and > 0"),
    ],
)
def test_bad_solver_settings(scene, stdlib, kw, fragment):
    scene.add(stdlib["distance"], [[0, 1]])
    with pytest.raises(ValueError) as info:
        cl.Solver(scene, **kw)
    assert fragment in str(info.value)


def test_not_a_scene():
    with pytest.raises(ValueError, match="Solver needs a cl.Scene"):
        cl.Solver(np.zeros((3, 3)))


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan, np.inf, "fast"])
def test_bad_time_steps(scene, stdlib, dt):
    scene.add(stdlib["distance"], [[0, 1]])
    solver = cl.Solver(scene)
    with pytest.raises(ValueError, match="dt must be"):
        solver.step(dt)
    with pytest.raises(ValueError, match="dt must be"):
        solver.project(3, dt=dt)


@pytest.mark.parametrize("dt", [1e-310, 1e-200, 1e200, 1e300])
def test_time_steps_outside_float_range(scene, stdlib, dt):
    """1/dt**2 or g*dt**2 would leave floating-point range: refuse instead of writing inf."""
    scene.add(stdlib["distance"], [[0, 1]], compliance=1e-3)
    solver = cl.Solver(scene, gravity=[0.0, -9.81, 0.0])
    before = scene.positions.copy()
    with pytest.raises(ValueError, match="dt must give substeps between"):
        solver.step(dt)
    with pytest.raises(ValueError, match="dt must give substeps between"):
        solver.project(2, dt=dt)
    np.testing.assert_array_equal(scene.positions, before)


def test_nan_written_into_a_scene_in_place_is_caught(scene, stdlib):
    scene.add(stdlib["distance"], [[0, 1]])
    solver = cl.Solver(scene)
    scene.positions[2, 1] = np.nan
    with pytest.raises(ValueError, match="positions contain NaN or inf"):
        solver.step(0.01)
    scene.positions[2, 1] = 0.0
    scene.velocities[0, 0] = np.inf
    with pytest.raises(ValueError, match="velocities contain NaN or inf"):
        solver.project(2)
    with pytest.raises(ValueError, match="positions contain NaN or inf"):
        scene.positions = np.full((4, 3), np.nan)
    with pytest.raises(ValueError, match="must have shape \\(4, 3\\)"):
        scene.positions = np.zeros((3, 3))


def test_symbolic_solver_on_untraceable_constraint(scene):
    @cl.constraint(arity=2)
    def branchy(a, b, rest):
        return cl.ops.norm(a - b) - rest if float(a[..., 0].sum()) > 0 else rest

    scene.add(branchy, [[0, 1]], rest=1.0)
    with pytest.raises(cl.NotTraceable, match="'branchy' cannot be traced"):
        cl.Solver(scene, gradient="symbolic")
    cl.Solver(scene, gradient="central").project(2)  # finite differences still work


def test_empty_index_list_is_fine(scene, stdlib):
    group = scene.add(stdlib["distance"], np.zeros((0, 2), dtype=int))
    assert len(group) == 0
    assert cl.Solver(scene).project(2) == [0.0, 0.0]
