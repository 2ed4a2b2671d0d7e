"""solver/backends.py against its docstrings: the host substep loop of ``Backend.step``
(damping before the kick, pins, the velocity update) and what the numpy backend accepts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from solver_cases import distance

import constraint_lab as cl
from constraint_lab.solver import NumpyBackend


def free_particle(v0=(1.0, 0.0), pinned: bool = False) -> cl.Scene:
    scene = cl.Scene([[0.0, 0.0]], inv_mass=[0.0 if pinned else 1.0])
    scene.velocities[...] = v0
    return scene


@pytest.mark.parametrize("damping", [0.0, 3.0, 1e5])
def test_damping_decays_the_velocity_before_gravity_kicks_it(damping):
    # solver.step: v *= exp(-damping h), then v += g h, then x += v h; the update is
    # v = (x - x_prev) / h.  At damping 1e5 the decay underflows to exactly 0: the old
    # velocity is gone, the kick stays (damping must not weaken a static load)
    h, g = 0.01, np.array([0.0, -9.8])
    scene = free_particle()
    cl.Solver(scene, gravity=g, damping=damping).step(h)
    decay = math.exp(-damping * h)
    v = np.array([1.0, 0.0]) * decay + g * h
    np.testing.assert_allclose(scene.velocities[0], v, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(scene.positions[0], v * h, rtol=1e-12, atol=1e-15)
    if damping == 1e5:
        assert decay == 0.0 and scene.velocities[0, 0] == 0.0


def test_a_pinned_particle_keeps_zero_velocity_and_its_place():
    scene = free_particle(pinned=True)
    cl.Solver(scene, gravity=[0.0, -9.8]).step(0.01)
    assert scene.velocities.tolist() == [[0.0, 0.0]] and scene.positions.tolist() == [[0.0, 0.0]]


def test_the_host_loop_follows_the_shape_of_the_positions_it_is_handed():
    # the seam's arrays are the caller's (n, d): a second call with more or fewer points
    # than the first must not reuse a buffer of the old shape
    scene = cl.Scene([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    scene.add(distance, [[0, 1]], rest=1.0)
    backend = cl.Solver(scene).backend
    settings = dict(h=0.01, substeps=2, iterations=1, gravity=np.array([0.0, -1.0]), damping=0.0)
    for n in (4, 3, 5, 4):
        x = np.column_stack([np.arange(n, dtype=float), np.zeros(n)])
        v = np.zeros((n, 2))
        backend.step(x, v, np.ones(n), **settings)
        np.testing.assert_allclose(v[2:, 1], -2 * 0.01, rtol=1e-12)  # free points: two kicks


def test_the_numpy_backend_refuses_positions_it_cannot_sweep_in_place():
    scene = cl.Scene([[0.0, 0.0], [1.5, 0.0]])
    scene.add(distance, [[0, 1]], rest=1.0)
    backend = cl.Solver(scene).backend
    assert isinstance(backend, NumpyBackend)
    backend.refresh(scene.inv_mass, 1.0)
    strided = np.zeros((2, 3))[:, :2]  # (2, 2) with a gap between rows: flat, it is a copy
    strided[1, 0] = 1.5
    with pytest.raises(cl.SceneError, match="solver positions must be a C-contiguous array"):
        backend.sweep(strided)
    x = np.ascontiguousarray(strided)
    backend.sweep(x)  # in place
    assert abs(np.linalg.norm(x[1] - x[0]) - 1.0) < 1e-9  # central differences


def test_a_backend_takes_its_settings_by_keyword_only():
    # the module docstring's call, cls(plan, gradient=..., step=..., device=...), is the only
    # one: keyword-only settings let a backend's constructor grow without breaking callers
    scene = cl.Scene([[0.0, 0.0], [1.5, 0.0]])
    scene.add(distance, [[0, 1]], rest=1.0)
    solver = cl.Solver(scene)
    plan = solver.plan
    NumpyBackend(plan, gradient="central", step=None)
    with pytest.raises(TypeError):
        NumpyBackend(plan, "central", None)
    with pytest.raises(TypeError):
        cl.solver.backends.Backend(plan, "central", None)
    x, v = scene.positions.copy(), scene.velocities.copy()
    with pytest.raises(TypeError):
        solver.backend.step(x, v, scene.inv_mass, 0.01, 1, 1, np.zeros(2), 0.0)
