"""cl.Scene: validation of bad input, params per instance and solved from the pose, residual."""

from __future__ import annotations

import numpy as np
import pytest
from solver_cases import angle, area, distance, half_space, offset, tether

import constraint_lab as cl

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def test_defaults_and_own_arrays():
    scene = cl.Scene(SQUARE)
    assert scene.n == 4 and scene.dim == 2
    np.testing.assert_array_equal(scene.inv_mass, np.ones(4))
    np.testing.assert_array_equal(scene.velocities, np.zeros((4, 2)))
    scene.positions[0] = [5.0, 5.0]  # the scene's own array, not a copy
    assert scene.positions[0, 0] == 5.0
    assert SQUARE[0, 0] == 0.0  # ... but the caller's input was copied
    scene.inv_mass = 2.0
    np.testing.assert_array_equal(scene.inv_mass, np.full(4, 2.0))


@pytest.mark.parametrize(
    "positions, match",
    [
        (np.array([[0.0, np.nan]]), "NaN or inf"),
        (np.array([[0.0, np.inf], [1.0, 1.0]]), "NaN or inf"),
        (np.zeros(3), r"shaped \(n, d\)"),
        ([["a", "b"]], "numeric"),
    ],
)
def test_bad_positions(positions, match):
    with pytest.raises(ValueError, match=match):
        cl.Scene(positions)


@pytest.mark.parametrize(
    "inv_mass, match",
    [
        ([1.0, -1.0, 1.0, 1.0], ">= 0"),
        ([1.0, np.nan, 1.0, 1.0], "NaN or inf"),
        ([1.0, 1.0], r"shaped \(4,\)"),
        (-1.0, ">= 0"),
    ],
)
def test_bad_masses(inv_mass, match):
    with pytest.raises(ValueError, match=match):
        cl.Scene(SQUARE, inv_mass=inv_mass)


def test_bad_assignments_leave_state_untouched():
    scene = cl.Scene(SQUARE)
    with pytest.raises(ValueError, match="NaN or inf"):
        scene.positions = np.full((4, 2), np.nan)
    with pytest.raises(ValueError, match="shape"):
        scene.velocities = np.zeros((3, 2))
    with pytest.raises(ValueError, match=">= 0"):
        scene.inv_mass = [0.0, 0.0, -2.0, 0.0]
    np.testing.assert_array_equal(scene.positions, SQUARE)
    np.testing.assert_array_equal(scene.inv_mass, np.ones(4))


@pytest.mark.parametrize(
    "indices, match",
    [
        ([[0, 4]], "index 4 is out of range for a scene of 4"),
        ([[-1, 2]], "index -1 is out of range"),
        ([[0, 1, 2]], r"takes 2 particle\(s\) per instance"),
        ([[0.5, 1.0]], "must be integers"),
        ([["0", "1"]], "must be integers"),
        ([[1, 1]], "uses one particle twice"),
    ],
)
def test_bad_indices(indices, match):
    scene = cl.Scene(SQUARE)
    with pytest.raises(ValueError, match=match):
        scene.add(distance, indices)
    assert scene.groups == []  # nothing half-added


def test_indices_forms():
    scene = cl.Scene(SQUARE)
    assert scene.add(distance, [0, 1]).indices.tolist() == [[0, 1]]  # one instance
    assert scene.add(distance, np.array([[1.0, 2.0]])).indices.tolist() == [[1, 2]]  # integral floats
    assert len(scene.add(distance, np.zeros((0, 2), dtype=int))) == 0
    floor = scene.add(half_space, [0, 1, 2], normal=[0.0, 1.0])  # arity 1: k instances
    assert floor.indices.shape == (3, 1)


def test_bad_params_and_dims():
    scene = cl.Scene(SQUARE)
    with pytest.raises(ValueError, match="has no param 'length'"):
        scene.add(distance, [[0, 1]], length=1.0)
    with pytest.raises(ValueError, match=r"param 'rest' must be a scalar or shaped \(2,\)"):
        scene.add(distance, [[0, 1], [1, 2]], rest=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="NaN"):
        scene.add(distance, [[0, 1]], rest=np.nan)
    with pytest.raises(ValueError, match="compliance must be finite and >= 0"):
        scene.add(distance, [[0, 1]], compliance=-1.0)
    with pytest.raises(ValueError, match="compliance"):
        scene.add(distance, [[0, 1], [1, 2]], compliance=[0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="made by @cl.constraint"):
        scene.add("distance", [[0, 1]])
    scene3 = cl.Scene(np.zeros((3, 3)) + np.eye(3))
    with pytest.raises(ValueError, match="declared for dims"):
        scene3.add(area, [[0, 1, 2]])
    assert scene.groups == [] and scene3.groups == []


def test_params_solved_from_pose_and_given_per_instance():
    scene = cl.Scene(SQUARE)
    edges = scene.add(distance, [[0, 1], [1, 2], [0, 2]])
    np.testing.assert_allclose(edges.params["rest"], [1.0, 1.0, np.sqrt(2.0)], rtol=1e-14)
    tri = scene.add(area, [[0, 1, 2], [0, 2, 1]])  # signed: +1/2 and -1/2
    np.testing.assert_allclose(tri.params["rest"], [0.5, -0.5], rtol=1e-14)
    bend = scene.add(angle, [[0, 1, 2]])
    np.testing.assert_allclose(bend.params["rest"], [np.pi / 2], rtol=1e-12)
    given = scene.add(distance, [[0, 1], [2, 3]], rest=[0.5, 2.0])
    np.testing.assert_array_equal(given.params["rest"], [0.5, 2.0])
    shared = scene.add(distance, [[0, 1], [2, 3]], rest=3.0)  # a scalar for every instance
    np.testing.assert_array_equal(shared.params["rest"], [3.0, 3.0])
    vec = scene.add(offset, [[0, 1], [0, 2]])  # vector param solved from the pose
    np.testing.assert_allclose(vec.params["rest"], [[1.0, 0.0], [1.0, 1.0]], atol=1e-14)
    floor = scene.add(half_space, [[2], [3]], normal=[0.0, 1.0])  # default offset kept
    np.testing.assert_array_equal(floor.params["normal"], [[0.0, 1.0], [0.0, 1.0]])
    np.testing.assert_array_equal(floor.params["offset"], [0.0, 0.0])
    assert scene.residual() == pytest.approx(2.0)  # rest 3 on unit edges is the worst
    assert len(scene.groups) == 7 and scene.version == 7


def test_residual_counts_inequalities_only_when_violated():
    scene = cl.Scene(SQUARE)
    scene.add(tether, [[0, 1]], max_length=2.0)  # slack: satisfied
    assert scene.residual() == 0.0
    scene.add(tether, [[0, 2]], max_length=1.0)  # |0-2| = sqrt 2 > 1: violated by 0.414
    assert scene.residual() == pytest.approx(np.sqrt(2.0) - 1.0)
    scene.add(distance, [[0, 3]], rest=1.25)  # equality: |C| = 0.25 counts too
    v = scene.violations()
    assert v[0][0] == 0.0 and v[2][0] == pytest.approx(0.25)


def test_residual_leaves_out_degenerate_instances():
    scene = cl.Scene(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]))
    scene.add(angle, [[0, 1, 2]], rest=1.0)  # coincident a, b: C is NaN
    scene.add(distance, [[1, 2]], rest=0.5)
    assert scene.residual() == pytest.approx(0.5)
    assert np.isnan(scene.violations()[0][0])
