"""Classic experiments from the papers, as tests.

XPBD: Macklin, Müller and Chentanez 2016, "XPBD: position-based simulation of compliant
constrained dynamics" -- a compliant spring's period, a chain's constraint force from its
multiplier, and cloth stiffness that does not depend on the iteration count.
Small Steps: Macklin, Storey, Lu, Terdiman, Chentanez, Jeschke, Müller 2019, "Small steps in
physics simulation" -- for one budget, substeps beat iterations.
"""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl

G = 9.81


def _upward_crossings(t, y):
    """Times where ``y`` crosses zero upwards, linearly interpolated."""
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def test_xpbd_spring_has_the_analytic_period(stdlib):
    """Rest 1, start 1.5, alpha = 0.001, m = 1: a spring of stiffness 1/alpha, so
    T = 2 pi sqrt(m alpha) = 0.19869 s."""
    scene = cl.Scene([[0.0, 0.0], [1.5, 0.0]], inv_mass=[0.0, 1.0])
    scene.add(stdlib["distance"], [[0, 1]], compliance=1e-3, rest=1.0)
    solver = cl.Solver(scene, iterations=1)
    dt, steps = 1e-3, 700
    x = np.empty(steps)
    for i in range(steps):
        solver.step(dt)
        x[i] = scene.positions[1, 0] - 1.0
    periods = np.diff(_upward_crossings(dt * np.arange(1, steps + 1), x))
    assert len(periods) >= 2
    np.testing.assert_allclose(periods, 2 * np.pi * np.sqrt(1e-3), rtol=2e-3)
    assert 0.3 < x.max() <= 0.5  # it oscillates about rest (implicit Euler damps it a little)


def test_pendulum_has_the_small_swing_period(stdlib):
    scene, settings = stdlib.scenes["pendulum"](angle=5.0, length=0.5, registry=stdlib)
    solver = cl.Solver(scene, **settings)
    dt, steps = 1 / 60, 200
    x = np.empty(steps)
    for i in range(steps):
        solver.step(dt)
        x[i] = scene.positions[1, 0]
    periods = np.diff(_upward_crossings(dt * np.arange(1, steps + 1), x))
    # 2 pi sqrt(L/g), plus the finite-amplitude correction (1 + theta0^2/16)
    expected = 2 * np.pi * np.sqrt(0.5 / G) * (1 + np.radians(5.0) ** 2 / 16)
    np.testing.assert_allclose(periods, expected, rtol=5e-3)


@pytest.mark.parametrize("scheme,steps", [("colored", 90), ("jacobi", 300)])
def test_chain_top_constraint_carries_the_weight(stdlib, scheme, steps):
    """A 20-particle chain hanging at rest: lambda / h^2 of each link is the weight of the
    particles below it, 19 m g at the top (the XPBD paper's force estimate).

    Damped to a steady state, where each substep's corrections must cancel gravity exactly,
    so the multipliers are right even though 20 iterations do not converge the chain (Jacobi,
    slower to converge, takes longer to settle)."""
    scene, settings = stdlib.scenes["chain"](n=20, angle=0.0, registry=stdlib)
    settings.update(substeps=1, iterations=20, scheme=scheme, damping=5.0)
    solver = cl.Solver(scene, **settings)
    h = 1 / 60
    for _ in range(steps):
        solver.step(h)
    force = -solver.lambdas[0].reshape(-1) / h**2  # tension: C = |a - b| - rest > 0 pulls
    np.testing.assert_allclose(force[0], 19 * G, rtol=1e-3)
    np.testing.assert_allclose(force, G * np.arange(19, 0, -1), rtol=1e-3)


def _cloth_stretch(stdlib, compliance, iterations):
    """Mean strain of the stretch constraints of a small cloth hanging from two corners,
    damped to its steady state."""
    scene, settings = stdlib.scenes["cloth"](
        size=5, hanging=True, bending_compliance=None, compliance=compliance, registry=stdlib
    )
    settings.update(substeps=1, iterations=iterations, damping=8.0)
    solver = cl.Solver(scene, **settings)
    for _ in range(30):
        solver.step(1 / 30)
    group = scene.groups[0]
    x = scene.positions
    length = np.linalg.norm(x[group.indices[:, 0]] - x[group.indices[:, 1]], axis=1)
    return float(np.mean(length / group.params["rest"] - 1.0))


def test_xpbd_cloth_stiffness_does_not_depend_on_iterations(stdlib):
    xpbd = [_cloth_stretch(stdlib, 1e-3, n) for n in (20, 40, 80)]
    assert xpbd[0] > 0.01  # visibly compliant
    np.testing.assert_allclose(xpbd, xpbd[0], rtol=0.03)
    # PBD (alpha = 0): the stretch left over is a convergence error, so more iterations make
    # the same cloth stiffer
    pbd = [_cloth_stretch(stdlib, 0.0, n) for n in (20, 40)]
    assert pbd[0] > 3 * pbd[1] > 0


def test_substeps_beat_iterations_on_the_chain(stdlib):
    """Same budget of 20 projections per frame: 20 substeps of 1 iteration keep the chain
    far less stretched and lose far less energy than 1 substep of 20 iterations."""

    def run(substeps, iterations):
        scene, settings = stdlib.scenes["chain"](registry=stdlib)  # released horizontally
        settings.update(substeps=substeps, iterations=iterations)
        solver = cl.Solver(scene, **settings)
        worst = 0.0
        for _ in range(30):
            solver.step(1 / 60)
            worst = max(worst, scene.residual())
        x, v = scene.positions[1:], scene.velocities[1:]
        energy = 0.5 * np.sum(v * v) + G * np.sum(x[:, 1])  # 0 at release
        return worst, -energy

    stretch_sub, lost_sub = run(20, 1)
    stretch_it, lost_it = run(1, 20)
    assert stretch_sub * 5 < stretch_it
    assert 0 < lost_sub * 5 < lost_it
