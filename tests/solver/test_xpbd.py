"""XPBD physics: compliant springs, forces, momentum, inequalities, pins, vector constraints,
params solved from the pose, degenerate instances."""

from __future__ import annotations

import numpy as np
import pytest
from solver_cases import angle, area, distance, half_space, offset, tether

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients import METHODS

SCHEMES = tuple(cl.solver.SCHEMES)  # every registered scheme, a new one included
G = 9.81


def hang(
    constraint=distance, scheme="colored", alpha=1e-3, mass=2.0, dt=1 / 60, substeps=2, seconds=3.0, gradient="central"
):
    """A particle of mass ``mass`` hanging 1 below a pinned anchor on a compliant link."""
    scene = cl.Scene([[0.0, 0.0], [0.0, -1.0]], inv_mass=[0.0, 1.0 / mass])
    scene.add(constraint, [[0, 1]], compliance=alpha)
    solver = cl.Solver(
        scene, gradient=gradient, scheme=scheme, iterations=2, substeps=substeps, gravity=[0.0, -G], damping=8.0
    )
    for _ in range(round(seconds / dt)):
        solver.step(dt)
    return scene, solver, dt / substeps


@pytest.mark.parametrize("scheme", SCHEMES)
def test_hanging_spring_settles_at_m_g_alpha(scheme):
    alpha, mass = 1e-3, 2.0
    scene, solver, h = hang(scheme=scheme, alpha=alpha, mass=mass)
    extension = -scene.positions[1, 1] - 1.0
    assert extension == pytest.approx(mass * G * alpha, rel=1e-3)
    assert scene.positions[0].tolist() == [0.0, 0.0]
    np.testing.assert_allclose(scene.velocities[1], 0.0, atol=1e-6)
    # the constraint force lam / h^2 carries the weight (lam < 0: C > 0 is pulled back)
    assert -solver.lambdas[0][0] / h**2 == pytest.approx(mass * G, rel=1e-3)


def test_spring_extension_does_not_depend_on_the_time_step():
    ext = [
        -hang(alpha=5e-3, dt=dt, substeps=s)[0].positions[1, 1] - 1.0
        for dt, s in ((1 / 30, 1), (1 / 60, 4), (1 / 120, 1))
    ]
    np.testing.assert_allclose(ext, 2.0 * G * 5e-3, rtol=1e-3)


def test_vector_valued_spring_and_block_solve():
    # offset (rows = 2): the link's x and y are both held, with compliance alpha
    scene, solver, h = hang(constraint=offset, alpha=2e-3, mass=0.5)
    np.testing.assert_allclose(scene.positions[1], [0.0, -1.0 - 0.5 * G * 2e-3], atol=1e-6)
    lam = solver.lambdas[0]
    assert lam.shape == (1, 2)
    np.testing.assert_allclose(lam[0] / h**2, [0.0, 0.5 * G], atol=1e-3)  # C_y < 0: pushes


def test_vector_valued_rigid_constraint_is_solved_in_one_sweep():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(8, 2))
    scene = cl.Scene(x, inv_mass=rng.uniform(0.5, 2.0, 8))
    scene.add(offset, [[0, 1], [2, 3], [4, 5], [6, 7]])  # disjoint: one color
    scene.positions += rng.normal(scale=0.2, size=(8, 2))
    history = cl.Solver(scene).project(iterations=1)
    assert history[0] < 1e-9  # linear in the positions: the block Newton step is exact


def test_hanging_chain_link_forces_carry_the_weight_below():
    n, mass, h = 3, 0.5, 1 / 60
    x = np.stack([np.zeros(n + 1), -np.arange(n + 1.0)], axis=1)
    scene = cl.Scene(x, inv_mass=[0.0] + [1 / mass] * n)
    scene.add(distance, [[i, i + 1] for i in range(n)], compliance=1e-4)
    solver = cl.Solver(scene, scheme="gauss-seidel", iterations=10, gravity=[0.0, -G], damping=8.0)
    for _ in range(240):
        solver.step(h)
    force = -solver.lambdas[0] / h**2
    np.testing.assert_allclose(force, mass * G * np.array([3.0, 2.0, 1.0]), rtol=1e-3)


def free_body(seed=0):
    """Two triangles and a quad of springs, no pins, equal masses, no gravity."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(7, 2))
    scene = cl.Scene(x)
    scene.add(distance, [[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 6], [6, 3], [3, 5]])
    scene.add(area, [[0, 1, 2]])
    scene.add(angle, [[3, 4, 5]])
    scene.positions += rng.normal(scale=0.1, size=x.shape)
    scene.velocities = rng.normal(size=x.shape)
    return scene


@pytest.mark.parametrize("scheme", SCHEMES)
def test_internal_constraints_conserve_linear_momentum(scheme):
    scene = free_body()
    p0 = scene.velocities.sum(axis=0)
    c0 = scene.positions.mean(axis=0)
    solver = cl.Solver(scene, scheme=scheme, iterations=5, substeps=2)
    for _ in range(50):
        solver.step(0.01)
    np.testing.assert_allclose(scene.velocities.sum(axis=0), p0, atol=1e-8)
    np.testing.assert_allclose(scene.positions.mean(axis=0), c0 + 0.5 * p0 / 7, atol=1e-8)


def test_violated_inequalities_end_satisfied_satisfied_ones_stay_put():
    x = np.array([[0.0, 0.0], [3.0, 0.0], [10.0, 0.0], [11.0, 0.5], [5.0, -0.3], [6.0, 2.0]])
    scene = cl.Scene(x)
    slack = scene.add(tether, [[2, 3]], max_length=2.0)  # |2-3| = 1.1: satisfied
    taut = scene.add(tether, [[0, 1]], max_length=2.0)  # 3 > 2: violated
    floor = scene.add(half_space, [[4], [5]], normal=[0.0, 1.0])  # 4 below y = 0, 5 above
    solver = cl.Solver(scene, iterations=3)
    solver.project()
    assert scene.residual() < 1e-12
    assert np.linalg.norm(scene.positions[0] - scene.positions[1]) == pytest.approx(2.0, abs=1e-12)
    assert scene.positions[4, 1] == pytest.approx(0.0, abs=1e-12)
    for i in (2, 3, 5):  # satisfied from the start: not moved by a single bit
        assert scene.positions[i].tolist() == x[i].tolist()
    lam = solver.lambdas
    assert lam[0][0] == 0.0 and lam[1][0] > 0 and lam[2][0] > 0 and lam[2][1] == 0.0
    assert slack.constraint.kind == taut.constraint.kind == floor.constraint.kind == "inequality"


def test_particles_fall_onto_a_floor_and_rest_on_it():
    x = np.array([[0.0, 1.0], [1.0, 0.5], [2.0, 3.0]])
    scene = cl.Scene(x)
    scene.add(half_space, [0, 1, 2], normal=[0.0, 1.0], offset=-1.0)  # floor at y = -1
    solver = cl.Solver(scene, iterations=2, substeps=2, gravity=[0.0, -G])
    for _ in range(240):
        solver.step(1 / 60)
        assert np.all(scene.positions[:, 1] >= -1.0 - 1e-12)
    np.testing.assert_allclose(scene.positions[:, 1], -1.0, atol=1e-12)
    np.testing.assert_array_equal(scene.positions[:, 0], x[:, 0])
    np.testing.assert_allclose(scene.velocities, 0.0, atol=1e-9)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_pins_never_move(scheme, chain):
    scene = chain(n=4)
    scene.inv_mass[2] = 0.0  # a second pin in the middle
    before = scene.positions[[0, 2]].copy()
    solver = cl.Solver(scene, scheme=scheme, gravity=[0.3, -G], substeps=2)
    for _ in range(20):
        solver.step(1 / 60)
    solver.project(iterations=5)
    np.testing.assert_array_equal(scene.positions[[0, 2]], before)
    np.testing.assert_array_equal(scene.velocities[[0, 2]], 0.0)


def test_all_pinned_scene_is_left_alone():
    x = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 1.0]])
    scene = cl.Scene(x, inv_mass=0.0)
    scene.add(distance, [[0, 1], [1, 2]], rest=1.0)
    solver = cl.Solver(scene, gravity=[0.0, -G])
    assert solver.project(iterations=3) == [np.sqrt(5.0) - 1.0] * 3  # nothing can move
    solver.step(0.1)
    np.testing.assert_array_equal(scene.positions, x)
    np.testing.assert_array_equal(solver.lambdas[0], [0.0, 0.0])


def test_area_rest_solved_from_the_pose_is_restored():
    x = np.array([[0.0, 0.0], [2.0, 0.0], [0.5, 1.5], [2.5, 2.0]])
    scene = cl.Scene(x)
    tris = scene.add(area, [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_allclose(tris.params["rest"], [1.5, 1.875], rtol=1e-14)
    scene.positions[2] = [0.4, 0.8]  # squash both triangles
    assert scene.residual() > 0.3
    history = cl.Solver(scene, iterations=30).project()
    assert history[-1] < 1e-10
    C = area.error(scene.positions[tris.indices], rest=tris.params["rest"])
    np.testing.assert_allclose(C, 0.0, atol=1e-10)


@pytest.mark.parametrize("gradient", list(METHODS))  # every method, a new one included
def test_coincident_points_are_skipped_never_nan(gradient):
    x = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [3.0, 0.0], [3.5, 0.0]])
    scene = cl.Scene(x)
    scene.add(distance, [[0, 1], [2, 3], [4, 5]], rest=1.0)  # two coincident pairs
    scene.add(angle, [[0, 1, 2]], rest=0.5)  # undefined angle: C is NaN
    solver = cl.Solver(scene, gradient=gradient)
    solver.project(iterations=3)
    solver.step(0.01)
    assert np.all(np.isfinite(scene.positions)) and np.all(np.isfinite(scene.velocities))
    assert np.linalg.norm(scene.positions[5] - scene.positions[4]) == pytest.approx(1.0, abs=1e-6)
    assert all(np.all(np.isfinite(lam)) for lam in solver.lambdas)


def test_an_error_function_returning_nan_for_some_instances_skips_only_those():
    @cl.constraint(arity=2)
    def fragile(a, b, rest):
        d = ops.norm(a - b)
        return ops.where(d > 5.0, np.nan, d - rest)  # undefined beyond 5

    x = np.array([[0.0, 0.0], [1.5, 0.0], [10.0, 0.0], [20.0, 0.0]])
    scene = cl.Scene(x)
    scene.add(fragile, [[0, 1], [2, 3]], rest=1.0)
    cl.Solver(scene).project(iterations=2)
    np.testing.assert_allclose(np.linalg.norm(scene.positions[1] - scene.positions[0]), 1.0)
    np.testing.assert_array_equal(scene.positions[2:], x[2:])


def test_extrapolated_gradient_projects_like_the_exact_one(rng):
    """``Solver(gradient="extrapolated")``: the same positions as the exact gradient to ~1e-12
    (its gradient is within ~1e-13 of exact), where central differences differ by ~1e-9."""
    x = rng.normal(size=(12, 3))
    out = {}
    for gradient in ("extrapolated", "symbolic", "central"):
        scene = cl.Scene(x.copy())
        scene.add(distance, [[i, i + 1] for i in range(11)], rest=1.0)
        scene.add(angle, [[i, i + 1, i + 2] for i in range(10)], rest=0.4)
        cl.Solver(scene, gradient=gradient, scheme="gauss-seidel").project(iterations=5)
        out[gradient] = scene.positions
    near = np.max(np.abs(out["extrapolated"] - out["symbolic"]))
    far = np.max(np.abs(out["central"] - out["symbolic"]))
    assert near < 1e-11 and near < far / 100
