"""A step or projection that raises leaves the scene as it was."""

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops


def test_a_failing_step_leaves_the_scene_as_it_was():
    """An error function that fails mid-step (here: only under complex step) must not leave
    the scene half-stepped."""

    @cl.constraint(arity=2)
    def real_only(a, b, rest):
        return np.sqrt(np.real(ops.dot(a - b, a - b))) - rest  # drops the imaginary part

    scene = cl.Scene(np.array([[0.0, 0.0], [1.5, 0.0], [3.0, 0.0]]))
    scene.add(real_only, [[0, 1], [1, 2]], rest=1.0)
    before = scene.positions.copy(), scene.velocities.copy()
    solver = cl.Solver(scene, gradient="complex", gravity=[0.0, -9.8], scheme="gauss-seidel")
    with pytest.raises(cl.ConstraintError, match="real_only"):
        solver.step(0.01)
    np.testing.assert_array_equal(scene.positions, before[0])
    np.testing.assert_array_equal(scene.velocities, before[1])
    with pytest.raises(cl.ConstraintError):
        solver.project(5)
    np.testing.assert_array_equal(scene.positions, before[0])
