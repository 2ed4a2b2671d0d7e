"""cl.Scene's edges (solver/scene.py docstrings): empty groups, scalar and mis-shaped indices,
which index an error names, state edited in place, and the violation helpers."""

from __future__ import annotations

import numpy as np
import pytest
from solver_cases import angle, distance, half_space, tether

import constraint_lab as cl
from constraint_lab.solver.scene import instance_violations, largest_violation, violation_of

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def test_a_scene_without_violations_has_residual_zero():
    scene = cl.Scene(SQUARE)
    assert scene.residual() == 0.0 and scene.violations() == []
    empty = scene.add(distance, np.zeros((0, 2), dtype=int))
    assert scene.residual() == 0.0
    [v] = scene.violations()
    assert v.shape == (0,)
    assert empty.violation(scene.positions).shape == (0,)
    assert empty.params["rest"].shape == (0,)
    scene.add(tether, [[0, 1]], max_length=5.0)  # satisfied inequality: violation 0
    assert scene.residual() == 0.0


def test_the_first_out_of_range_index_is_named():
    scene = cl.Scene(SQUARE)
    with pytest.raises(cl.SceneError, match="index -1 is out of range for a scene of 4"):
        scene.add(distance, [[1, 2], [3, -1]])
    with pytest.raises(cl.SceneError, match="index 7 is out of range"):
        scene.add(distance, [[1, 2], [7, 0]])
    with pytest.raises(cl.SceneError, match="index 5 is out of range"):
        scene.add(distance, [[5, 1], [2, -1]])  # the first of two, in order


def test_the_instance_that_repeats_a_particle_is_named():
    scene = cl.Scene(SQUARE)
    with pytest.raises(cl.SceneError, match=r"instance 2 uses one particle twice \(\[3, 3\]\)"):
        scene.add(distance, [[0, 1], [1, 2], [3, 3]])
    with pytest.raises(cl.SceneError, match=r"instance 1 uses one particle twice \(\[3, 1, 3\]\)"):
        scene.add(angle, [[0, 1, 2], [3, 1, 3]])  # the repeat is not the smallest particle
    with pytest.raises(cl.SceneError, match=r"instance 0 uses one particle twice \(\[2, 0, 0\]\)"):
        scene.add(angle, [[2, 0, 0], [0, 1, 2]])
    assert scene.groups == []


@pytest.mark.parametrize("dtype", ["m8[s]", "M8[s]", complex, bool, "U1", object])
def test_indices_of_a_non_integer_dtype_are_refused(dtype):
    scene = cl.Scene(SQUARE)
    raw = np.array([[0, 1]]).astype(dtype)
    with pytest.raises(cl.SceneError, match="indices must be integers, got dtype"):
        scene.add(distance, raw)


@pytest.mark.parametrize(
    "constraint, indices, shape",
    [
        (half_space, 2, "()"),  # one scalar index, arity 1
        (distance, 2, "()"),
        (distance, [0, 1, 2], r"\(3,\)"),  # neither one instance nor k of arity 1
        (distance, [0], r"\(1,\)"),
        (distance, np.zeros((2, 2, 2), dtype=int), r"\(2, 2, 2\)"),
        (distance, np.zeros((1, 1, 2), dtype=int), r"\(1, 1, 2\)"),
    ],
)
def test_indices_of_the_wrong_shape_are_a_scene_error(constraint, indices, shape):
    scene = cl.Scene(SQUARE)
    arity = constraint.arity
    with pytest.raises(
        cl.SceneError,
        match=rf"takes {arity} particle\(s\) per instance: indices must be "
        rf"shaped \(k, {arity}\), got {shape}",
    ):
        scene.add(constraint, indices, **({"normal": [0.0, 1.0]} if arity == 1 else {}))
    assert scene.groups == []


def test_a_non_finite_scalar_mass_names_no_particle():
    with pytest.raises(cl.SceneError) as err:
        cl.Scene(SQUARE, inv_mass=np.nan)
    assert str(err.value) == "scene inv_mass contain NaN or inf"
    with pytest.raises(cl.SceneError, match=r"contain NaN or inf \(first at particle 2\)"):
        cl.Scene(SQUARE, inv_mass=[1.0, 1.0, np.inf, np.nan])


def test_check_state_catches_what_was_set_in_place():
    scene = cl.Scene(SQUARE)
    scene.check_state()
    scene.inv_mass[1] = -0.5
    with pytest.raises(cl.SceneError, match=r"inv_mass must be >= 0 \(set in place\?\)"):
        scene.check_state()
    scene.inv_mass[1] = 0.0  # 0 pins: fine
    scene.check_state()
    scene.velocities[3, 1] = np.nan
    with pytest.raises(cl.SceneError, match=r"velocities contain NaN or inf \(set in place\?\)"):
        scene.check_state()


def test_violation_helpers():
    C = np.array([[0.5, -2.0], [np.nan, 1.0], [0.0, 0.0]])
    np.testing.assert_array_equal(violation_of("equality", C), np.abs(C))
    np.testing.assert_array_equal(violation_of("inequality", C), [[0.0, 2.0], [np.nan, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(instance_violations("equality", C), [2.0, np.nan, 0.0])
    np.testing.assert_array_equal(instance_violations("inequality", C), [2.0, np.nan, 0.0])
    assert largest_violation("equality", C) == 2.0
    assert largest_violation("inequality", np.array([[0.5], [3.0]])) == 0.0
    assert largest_violation("equality", np.zeros((0, 1))) == 0.0
    # NaN is a degenerate instance, left out; an infinite C is an infinite violation, never 0
    assert largest_violation("equality", np.array([[np.nan], [1.5]])) == 1.5
    assert largest_violation("equality", np.array([[np.nan], [np.nan]])) == 0.0
    assert largest_violation("equality", np.array([[np.nan], [np.inf], [1.5]])) == np.inf
    assert largest_violation("equality", np.array([[-np.inf], [1.5]])) == np.inf
    assert largest_violation("inequality", np.array([[-np.inf], [0.5]])) == np.inf
    assert largest_violation("inequality", np.array([[np.inf], [-0.5]])) == 0.5  # C = +inf holds


@cl.constraint(arity=2)
def stiff(a, b, rest):
    """A spring that overflows when stretched: exp(50 * 15) is inf in float64."""
    return cl.ops.exp(50 * (cl.ops.norm(a - b) - rest)) - 1


@cl.constraint(arity=2)
def heading(a, b):
    """NaN where the points coincide (the direction of a zero vector)."""
    return cl.ops.normalize(b - a)[..., 0] - 1.0


@pytest.mark.parametrize("scheme", ["gauss-seidel", "colored", "jacobi"])
def test_an_overflowed_instance_is_an_infinite_residual_and_a_nan_one_is_counted(scheme):
    """Issue 30: C = exp(50 (|a - b| - rest)) - 1 stretched far is inf, and the residual said 0.
    Now the scene, the solver's history and the per-instance violations say inf; an instance
    whose C is NaN stays out of the residual and is counted by ``nonfinite``."""
    x = np.array([[0.0, 0.0], [16.0, 0.0], [5.0, 5.0], [5.0, 5.0], [9.0, 9.0], [9.5, 9.0]])
    scene = cl.Scene(x)
    scene.add(stiff, [[0, 1]], rest=1.0)  # stretched by 15: C overflows
    scene.add(heading, [[2, 3]])  # coincident: NaN
    scene.add(distance, [[4, 5]], rest=1.0)  # an ordinary violation of 0.5
    assert scene.residual() == np.inf and scene.nonfinite() == 1
    violations = scene.violations()
    assert violations[0].tolist() == [np.inf] and np.isnan(violations[1]).all() and violations[2].tolist() == [0.5]
    history = cl.Solver(scene, scheme=scheme).project(iterations=3)
    assert history == [np.inf] * 3  # the solver cannot project it: it stays where it is
    assert scene.positions[1].tolist() == [16.0, 0.0]

    scene.positions[1] = [1.5, 0.0]  # within range again: finite
    assert scene.residual() == pytest.approx(np.expm1(25.0)) and scene.nonfinite() == 1


def test_points_of_one_dimension_but_not_of_none():
    # (constraints are declared for 2-D and 3-D points; a scene of particles on a line is
    # still a valid scene: positions are only required to be (n, d) with d >= 1)
    line = cl.Scene(np.array([[0.0], [2.0]]))
    assert line.dim == 1 and line.residual() == 0.0
    with pytest.raises(cl.SceneError, match=r"shaped \(n, d\), got \(3, 0\)"):
        cl.Scene(np.zeros((3, 0)))


def test_instances_are_rigid_unless_given_a_compliance():
    scene = cl.Scene(SQUARE)
    assert scene.add(distance, [[0, 1], [1, 2]]).compliance.tolist() == [0.0, 0.0]
    assert scene.add(distance, [[0, 1], [1, 2]], compliance=[1e-3, 0.0]).compliance.tolist() == [1e-3, 0.0]


def test_only_integral_float_indices_are_accepted():
    scene = cl.Scene(SQUARE)
    for bad in ([[0.7, 1.0]], [[0.0, 2.5]], [[1.0, 2.0], [0.2, 3.0]]):
        with pytest.raises(cl.SceneError, match="indices must be integers, got dtype float64"):
            scene.add(distance, bad)
    assert scene.add(distance, np.linspace(0.0, 3.0, 4).reshape(2, 2)).indices.tolist() == [[0, 1], [2, 3]]


def test_inverse_masses_of_the_wrong_shape_or_sign_name_what_is_wrong():
    for shape in ((5,), (4, 1), (1, 4)):
        with pytest.raises(cl.SceneError, match=rf"scalar or shaped \(4,\), got \({shape[0]},"):
            cl.Scene(SQUARE, inv_mass=np.ones(shape))
    with pytest.raises(cl.SceneError, match="must be >= 0 \\(0 pins a particle\\), got -2.0 at particle 2"):
        cl.Scene(SQUARE, inv_mass=[0.0, 0.5, -2.0, -1.0])


def test_each_add_makes_its_own_group():
    scene = cl.Scene(SQUARE)
    a = scene.add(distance, [[0, 1], [1, 2]], rest=1.0)
    b = scene.add(distance, [[0, 1], [1, 2]], rest=1.0)  # the same instances again
    assert a is not b and a != b and len({a, b}) == 2
    assert scene.groups.index(b) == 1
    assert repr(a) == "<ConstraintGroup 'distance' x2>"


def test_repr_lists_the_groups():
    scene = cl.Scene(SQUARE)
    assert repr(scene) == "<Scene n=4 d=2: no constraints>"
    scene.add(distance, [[0, 1], [1, 2]])
    scene.add(tether, [[0, 2]], max_length=2.0)
    assert repr(scene) == "<Scene n=4 d=2: distance x2, tether x1>"


def test_assigned_positions_and_velocities_keep_the_scene_shape():
    scene = cl.Scene(SQUARE)
    for shape in ((5, 2), (4, 3), (3, 2)):
        for name in ("positions", "velocities"):
            with pytest.raises(
                cl.SceneError, match=rf"scene {name} must have shape \(4, 2\), got \({shape[0]}, {shape[1]}\)"
            ):
                setattr(scene, name, np.zeros(shape))
    np.testing.assert_array_equal(scene.positions, SQUARE)
