"""One rule for numbers (constraint_lab/validation.py): strings, bools and complex values are
rejected everywhere, counts are ints but not bools, arrays come in C-ordered."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from solver_cases import distance

import constraint_lab as cl
from constraint_lab.validation import integer, is_integer, number, real_array

X = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]


def chain_scene(positions=X):
    scene = cl.Scene(positions, inv_mass=[0.0, 1.0, 1.0])
    scene.add(distance, [[0, 1], [1, 2]])
    return scene


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda s: cl.Solver(s).step("0.01"), "solver dt must be a number, got '0.01'"),
        (lambda s: cl.Solver(s).step(True), "solver dt must be a number, got True"),
        (lambda s: cl.Solver(s).project(dt=1j), "solver dt must be a number"),
        (lambda s: cl.Solver(s, damping="1"), "solver damping must be a number"),
        (lambda s: cl.Solver(s, step=False), "solver step must be a number"),
        (lambda s: cl.Solver(s, relaxation="1.5", scheme="jacobi"), "solver relaxation must be a number"),
        (lambda s: cl.Solver(s, iterations=True), "solver iterations must be an integer >= 0, got True"),
        (lambda s: cl.Solver(s, substeps=np.bool_(True)), "solver substeps must be an integer"),
        (lambda s: cl.Solver(s, gravity=["0", "-9.8"]), "solver gravity must be numeric"),
        (lambda s: cl.Solver(s, gravity=[False, True]), "solver gravity must be numeric"),
        (lambda s: cl.Scene(X, inv_mass="1"), "scene inv_mass must be numeric, got str"),
        (lambda s: cl.Scene(X, inv_mass=True), "scene inv_mass must be numeric, got bool"),
        (lambda s: cl.Scene(np.array(X) + 0j), "scene positions must be real numbers, got complex values"),
        (lambda s: cl.Scene([["0", "1"]]), "scene positions must be numeric"),
        (
            lambda s: s.add(distance, [[0, 2]], compliance="0"),
            "constraint 'distance': compliance must be numeric, got '0'",
        ),
        (lambda s: s.add(distance, [[0, 2]], compliance=[True]), "compliance must be numeric"),
        (lambda s: setattr(s, "velocities", np.zeros((3, 2), dtype=complex)), "velocities must be real numbers"),
    ],
)
def test_strings_bools_and_complex_values_are_not_numbers(call, match):
    scene = chain_scene()
    with pytest.raises(cl.SceneError, match=match):
        call(scene)
    assert len(scene.groups) == 1  # nothing half-added


def test_real_numbers_of_every_kind_are_accepted():
    scene = chain_scene(np.array(X, dtype=np.float32))
    solver = cl.Solver(scene, iterations=np.int64(3), damping=np.float32(0.5), gravity=np.array([0, -9]))
    solver.step(np.array(0.01))
    solver.step(1)  # an int time step
    assert cl.Scene([[Fraction(1, 2), 0]]).positions.tolist() == [[0.5, 0.0]]
    assert scene.positions.dtype == np.float64 and np.all(np.isfinite(scene.positions))


def test_fortran_ordered_positions_are_copied_to_c_order():
    fortran = np.asfortranarray(np.array(X) + [[0.0, 0.0], [0.0, 0.3], [0.0, -0.2]])
    scene = chain_scene(fortran)
    assert scene.positions.flags.c_contiguous and scene.positions is not fortran
    reference = chain_scene(np.ascontiguousarray(fortran))
    for s in (scene, reference):
        cl.Solver(s).project(iterations=5)
    np.testing.assert_array_equal(scene.positions, reference.positions)
    assert fortran[1, 1] == 0.3  # the caller's array is not touched


def test_the_validators():
    assert is_integer(3) and is_integer(np.int8(3))
    assert not any(is_integer(v) for v in (True, np.bool_(False), 3.0, "3", None))
    assert integer("n", 4, 1) == 4 and type(integer("n", np.int64(4))) is int
    with pytest.raises(TypeError, match="n must be an integer >= 5, got 4"):
        integer("n", 4, 5, error=TypeError)
    assert number("x", np.float32(0.5), low=0.0, low_open=True) == 0.5
    for bad in ("1", b"1", True, 1j, None, [1.0], np.array([1.0])):
        with pytest.raises(cl.SceneError, match="x must be a number"):
            number("x", bad)
    for bad, low_open in ((0.0, True), (-1.0, False), (np.nan, False), (np.inf, False)):
        with pytest.raises(cl.SceneError, match="x must be finite"):
            number("x", bad, low=0.0, low_open=low_open)
    assert real_array("a", np.arange(4).reshape(2, 2).T).flags.c_contiguous
    with pytest.raises(cl.SceneError, match="a must be numeric, got list"):
        real_array("a", [[1.0], [1.0, 2.0]])  # ragged
    with pytest.raises(ValueError, match=r"a must be numeric, got \['x'\]"):
        real_array("a", ["x"], got="repr", error=ValueError)
