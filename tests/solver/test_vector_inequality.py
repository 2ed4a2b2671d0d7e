"""A vector-valued inequality (the standard ``box``: one row per axis) through the solver,
against hand-computed corrections: only the rows outside are projected (the active set), a
row that pushed and is satisfied again lets go (the ``lam >= 0`` clamp), and a satisfied row
is never pulled to its wall.

The box [0, 2]^3: C_i = p_i (2 - p_i) / 2, dC_i/dp_i = (2 - 2 p_i) / 2 = 1 - p_i.  One XPBD
step of an active row with inverse mass w: dlam_i = -C_i / (w g_i^2), dp_i = w g_i dlam_i =
-C_i / g_i (the rows are decoupled: the Jacobian is diagonal).
"""

from __future__ import annotations

import numpy as np
import pytest
from solver_cases import check_a_box_row_that_pushed_lets_go

import constraint_lab as cl

BOX = {"lower": [0.0, 0.0, 0.0], "upper": [2.0, 2.0, 2.0]}


def one_box(stdlib, p, w=1.0, scheme="colored", gradient="central"):
    scene = cl.Scene([p], inv_mass=[w])
    scene.add(stdlib["box"], [[0]], **BOX)
    return scene, cl.Solver(scene, scheme=scheme, gradient=gradient)


@pytest.mark.parametrize("scheme", tuple(cl.solver.SCHEMES))
@pytest.mark.parametrize("gradient", ["central", "symbolic"])
def test_one_step_moves_only_the_axes_outside(stdlib, scheme, gradient):
    # x: 0.5 outside the lower wall, y: inside (C = 0.5 > 0, must not move), z: 0.2 outside
    # the upper wall
    scene, solver = one_box(stdlib, [-0.5, 1.0, 2.2], w=0.5, scheme=scheme, gradient=gradient)
    solver.project(iterations=1)
    c_x, g_x = -0.5 * 2.5 / 2, 1.5  # -0.625
    c_z, g_z = 2.2 * -0.2 / 2, -1.2  # -0.22
    want = [-0.5 - c_x / g_x, 1.0, 2.2 - c_z / g_z]
    np.testing.assert_allclose(scene.positions[0], want, rtol=1e-9)
    assert scene.positions[0, 1] == 1.0  # the satisfied row is left exactly where it is
    lam = solver.lambdas[0][0]
    np.testing.assert_allclose(lam, [-c_x / (0.5 * g_x**2), 0.0, -c_z / (0.5 * g_z**2)], rtol=1e-9)
    assert lam[1] == 0.0 and (lam >= 0).all()  # an inequality pushes, never pulls


def test_projection_converges_onto_the_walls(stdlib):
    scene, solver = one_box(stdlib, [-0.5, 1.0, 2.2])
    history = solver.project(iterations=30)
    assert history[-1] < 1e-12
    np.testing.assert_allclose(scene.positions[0], [0.0, 1.0, 2.0], atol=1e-9)


def test_inside_the_box_nothing_moves(stdlib):
    scene, solver = one_box(stdlib, [0.3, 1.0, 1.9])
    solver.project(iterations=3)
    assert scene.positions[0].tolist() == [0.3, 1.0, 1.9]
    assert solver.lambdas[0].tolist() == [[0.0, 0.0, 0.0]]


@pytest.mark.parametrize("scheme", ["gauss-seidel", "colored"])
def test_a_row_that_pushed_lets_go_when_satisfied(stdlib, scheme):
    check_a_box_row_that_pushed_lets_go(stdlib, scheme=scheme)  # the case, worked by hand there


def test_box_keeps_falling_particles_in_a_container(stdlib):
    # a 2D cloud dropped into the box [0, 1] x [0, 1]: after a second of gravity every particle
    # is inside (to the solver's tolerance) and they rest on the floor
    rng = np.random.default_rng(1)
    x = rng.uniform(0.1, 0.9, size=(20, 2))
    scene = cl.Scene(x)
    scene.add(stdlib["box"], [[i] for i in range(20)], lower=[0.0, 0.0], upper=[1.0, 1.0])
    solver = cl.Solver(scene, gravity=[0.0, -9.81], iterations=5)
    for _ in range(60):
        solver.step(1 / 60)
    assert np.all(scene.positions > -1e-6) and np.all(scene.positions < 1.0 + 1e-6)
    np.testing.assert_allclose(scene.positions[:, 1], 0.0, atol=1e-4)
    np.testing.assert_allclose(scene.positions[:, 0], x[:, 0], atol=1e-9)  # no sideways push


def test_a_satisfied_row_coupled_to_an_active_one_drops_out_of_the_block_system():
    # the box's rows are decoupled (a diagonal Jacobian), so this is written by hand with
    # xpbd_update: one point in 2-D, rows g_0 = (1, 0) (C_0 = -1, violated) and g_1 =
    # (0.5, 1) (C_1 = 1, satisfied, no push yet); J J^T couples them (off-diagonal 0.5).
    # Row 1 is not in the active set, so row 0 is projected as if alone: dlam_0 = -C_0 /
    # |g_0|^2 = 1, dx = g_0 dlam_0 = (1, 0).  Keeping the coupling to the inactive row
    # would solve [[1, 0.5], [0.5, 1]] instead and move 4/3.
    from constraint_lab.solver.kernel import xpbd_update

    C = np.array([[-1.0, 1.0]])
    G = np.array([[[[1.0, 0.0]], [[0.5, 1.0]]]])  # (k, rows, arity, d)
    lam = np.zeros((1, 2))
    dx = xpbd_update(C, G, np.ones((2, 1)), lam, inequality=True)
    np.testing.assert_allclose(dx[:, 0], [1.0, 0.0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lam[0], [1.0, 0.0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("scheme", tuple(cl.solver.SCHEMES))
@pytest.mark.parametrize("gradient", ["central", "symbolic"])
def test_a_point_on_mid_planes_moves_correctly_and_silently(stdlib, scheme, gradient):
    """y and z on the box's mid-planes (dC/dp = 0 there: zero rows, but satisfied ones, out of
    the system) while x is outside: the rank counts only the active rows, so no
    RankDeficientWarning (it used to say the point "does not move"), and x goes to its wall."""
    import warnings

    from constraint_lab.errors import RankDeficientWarning

    scene, solver = one_box(stdlib, [-0.5, 1.0, 1.0], scheme=scheme, gradient=gradient)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RankDeficientWarning)
        solver.project(iterations=30)
    np.testing.assert_allclose(scene.positions[0], [0.0, 1.0, 1.0], atol=1e-9)
    assert scene.positions[0, 1:].tolist() == [1.0, 1.0]


def test_dependent_active_rows_still_warn_once_they_are_active():
    """Two rows that are one (``p_x - a``, twice) start satisfied: nothing to check on the
    first projection; once the point is moved out, the check runs on the active rows and
    warns (and the instance is skipped, as it must be: J W J^T is singular)."""
    from constraint_lab import ops
    from constraint_lab.errors import RankDeficientWarning

    @cl.constraint(arity=1, kind="inequality", rows=2, dims=(2,))
    def twice(p, a):
        return ops.stack([p[..., 0] - a, 2.0 * (p[..., 0] - a)], axis=-1)

    scene = cl.Scene([[1.0, 0.0]])
    scene.add(twice, [0], a=0.0)
    solver = cl.Solver(scene, gradient="symbolic")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RankDeficientWarning)
        solver.project(iterations=1)  # satisfied: no active row, nothing checked yet
    scene.positions = [[-1.0, 0.0]]
    with pytest.warns(RankDeficientWarning, match=r"'twice'.*its 2 active rows \(of 2\) have rank 1"):
        solver.project(iterations=1)
    assert scene.positions.tolist() == [[-1.0, 0.0]]
