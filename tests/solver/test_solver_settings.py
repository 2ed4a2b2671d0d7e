"""cl.Solver's settings and time-step rules (solver/solver.py docstrings): the allowed substep
lengths, `project`'s compliance scaled by 1/dt^2, iteration counts, gravity's shape, the plan
rebuilt after Scene.add, and a step refused when the velocities overflow."""

from __future__ import annotations

import numpy as np
import pytest
from solver_cases import distance

import constraint_lab as cl


def pair(length=1.5, compliance=0.0):
    """Particle 0 pinned, particle 1 at ``length`` along x, a rest length of 1."""
    scene = cl.Scene([[0.0, 0.0], [length, 0.0]], inv_mass=[0.0, 1.0])
    scene.add(distance, [[0, 1]], rest=1.0, compliance=compliance)
    return scene


@pytest.mark.parametrize("dt", [1e-100, 1e100])
def test_substeps_of_exactly_the_limits_are_allowed(dt):
    scene = pair()
    cl.Solver(scene, gradient="symbolic").project(iterations=1, dt=dt)  # one substep of dt
    solver = cl.Solver(pair(length=1.0), gradient="symbolic", substeps=2)
    solver.step(2 * dt)  # two substeps of dt


@pytest.mark.parametrize(
    "call",
    [
        lambda s: s.project(iterations=1, dt=1e-101),
        lambda s: s.project(iterations=1, dt=1.01e100),
        lambda s: s.step(1.01e100),
        lambda s: s.step(1e-101),
    ],
)
def test_substeps_beyond_the_limits_are_refused(call):
    scene = pair()
    with pytest.raises(
        cl.SceneError,
        match=r"solver dt must give substeps between 1e-100 and 1e\+100 "
        r"seconds, got dt=.* with 1 substep\(s\)",
    ):
        call(cl.Solver(scene))
    np.testing.assert_array_equal(scene.positions, [[0.0, 0.0], [1.5, 0.0]])


def test_the_substep_length_is_dt_over_substeps():
    solver = cl.Solver(pair(length=1.0), substeps=100)
    with pytest.raises(cl.SceneError, match=r"got dt=1e-99 with 100 substep\(s\)"):
        solver.step(1e-99)  # h = 1e-101
    solver.step(2e-98)  # h = 2e-100: allowed
    big = cl.Solver(pair(length=1.0), substeps=4)
    big.step(4e100)  # h = 1e100: allowed, though dt itself is above the limit


@pytest.mark.parametrize("dt", [0.5, 1.0, 2.0])
def test_project_scales_the_compliance_by_one_over_dt_squared(dt):
    # one XPBD iteration from lam = 0 on a constraint linear along its gradient (w = 1,
    # |grad C| = 1): C becomes C at / (1 + at) with at = alpha / dt^2
    alpha = 0.5
    scene = pair(compliance=alpha)
    history = cl.Solver(scene, gradient="symbolic").project(iterations=1, dt=dt)
    at = alpha / dt**2
    assert history[0] == pytest.approx(0.5 * at / (1.0 + at), rel=1e-12)
    assert scene.positions[1, 0] == pytest.approx(1.0 + 0.5 * at / (1.0 + at), rel=1e-12)


def test_project_defaults_to_dt_one_and_the_solver_iterations():
    scene = pair(compliance=0.5)
    solver = cl.Solver(scene, gradient="symbolic")
    assert solver.iterations == 10 and solver.substeps == 1
    assert solver.project(iterations=1)[0] == pytest.approx(0.5 * 0.5 / 1.5, rel=1e-12)
    assert len(solver.project()) == 10
    assert solver.project(iterations=0) == []
    with pytest.raises(cl.SceneError, match="solver iterations"):
        solver.project(iterations=-1)


def test_gravity_must_have_the_scene_dimension():
    for gravity in ([0.0, -9.8, 0.0], [-9.8], [[0.0, -9.8]]):
        with pytest.raises(cl.SceneError, match=r"solver gravity must be a finite vector of length 2"):
            cl.Solver(pair(), gravity=gravity)
    with pytest.raises(cl.SceneError, match="finite vector"):
        cl.Solver(pair(), gravity=[0.0, np.inf])


def test_the_plan_follows_the_scene_after_add():
    scene = pair()
    solver = cl.Solver(scene)
    first = solver.plan
    assert solver.plan is first  # unchanged topology: the same plan
    scene.add(distance, [[0, 1]], rest=2.0)
    assert solver.plan is not first
    assert [lam.shape for lam in solver.lambdas] == [(1,), (1,)]


def test_a_step_whose_velocities_alone_overflow_is_refused_and_undone(monkeypatch):
    """Positions stay finite, the velocity update does not: an attachment pulls a particle
    1e300 in a substep of 1e-100 s (the exact gradient: at 1e300 a finite difference of one
    point cannot step).  Refused, the scene restored, and the advice is a larger dt (the
    test is the solver's, after any backend's step).

    The kernel itself skips that instance now -- a gradient of 1 beside a C of 1e300 at a
    length scale of 1 is zero to rounding (kernel.zero_gradient): a correction 1e15 times the
    configuration's size is never made -- so the rule is switched off here to reach the
    solver's own guard, which stays for any backend that makes such a step."""
    from constraint_lab.solver import kernel

    monkeypatch.setattr(kernel, "zero_gradient", lambda g2, c, length, eps=None: np.zeros(np.shape(g2), dtype=bool))
    x = np.array([[1e300, 0.0], [2.0, 1.0]])
    scene = cl.Scene(x.copy())
    scene.add(cl.load(plugins_dir=False, entry_points=False)["attachment"], [[0]], target=[0.0, 0.0])
    solver = cl.Solver(scene, iterations=1, gradient="symbolic")
    with pytest.raises(ValueError) as info:
        solver.step(1e-100)
    assert str(info.value) == (
        "solver step overflowed: the velocities (the corrections divided by h = "
        "1e-100 s) left floating-point range; the scene was restored; use a "
        "larger dt or fewer substeps"
    )
    np.testing.assert_array_equal(scene.positions, x)
    np.testing.assert_array_equal(scene.velocities, 0.0)


def test_a_step_that_overflows_is_refused_and_undone():
    # no gravity: the velocity given carries particle 1 past the largest float
    scene = cl.Scene([[0.0, 0.0], [1e308, 0.0]], inv_mass=[0.0, 1.0])
    scene.velocities = [[0.0, 0.0], [1e308, 0.0]]
    solver = cl.Solver(scene, iterations=1)
    with pytest.raises(
        ValueError,
        match=r"solver step overflowed: the prediction left floating-point "
        r"range \(gravity up to 0 with h = 1 s\); the scene was restored",
    ):
        solver.step(1.0)
    np.testing.assert_array_equal(scene.positions, [[0.0, 0.0], [1e308, 0.0]])
    np.testing.assert_array_equal(scene.velocities, [[0.0, 0.0], [1e308, 0.0]])
    strong = cl.Solver(scene, iterations=1, gravity=[3.0, -1e308])
    with pytest.raises(ValueError, match=r"gravity up to 1e\+308 with h = 2 s"):
        strong.step(2.0)
