"""Property-based: random scenes (coincident points, pins, stiff and soft, every scheme and
gradient) never put a NaN or inf into positions, velocities or multipliers."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from solver_cases import angle, area, distance, half_space, offset, tether

import constraint_lab as cl
from constraint_lab import gradients

METHODS = tuple(gradients.METHODS)  # every gradient method, a new one included
SCHEMES = tuple(cl.solver.SCHEMES)  # every registered scheme, a new one included


@st.composite
def scenes(draw):
    d = draw(st.sampled_from([2, 3]))
    n = draw(st.integers(2, 9))
    # few distinct coordinates so that coincident and collinear points are common
    grid = draw(st.sampled_from([0.5, 1.0, 1e-3, 1e3]))
    x = draw(st.lists(st.lists(st.integers(-2, 2), min_size=d, max_size=d), min_size=n, max_size=n))
    x = np.array(x, dtype=float) * grid
    w = np.array(draw(st.lists(st.sampled_from([0.0, 0.1, 1.0, 10.0]), min_size=n, max_size=n)))
    scene = cl.Scene(x, inv_mass=w)
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))

    def pick(arity, k):
        return np.stack([rng.choice(n, size=arity, replace=False) for _ in range(k)])

    for _ in range(draw(st.integers(1, 5))):
        kind = draw(st.sampled_from(["distance", "angle", "tether", "area", "offset", "floor"]))
        k = draw(st.integers(1, 4))
        alpha = draw(st.sampled_from([0.0, 0.0, 1e-4, 1.0]))
        if kind == "distance":
            scene.add(distance, pick(2, k), compliance=alpha, rest=rng.uniform(0, 2, k) * grid)
        elif kind == "angle" and n >= 3:
            scene.add(angle, pick(3, k), compliance=alpha, rest=rng.uniform(0, 3, k))
        elif kind == "tether":
            scene.add(tether, pick(2, k), compliance=alpha, max_length=rng.uniform(0, 2, k) * grid)
        elif kind == "area" and d == 2 and n >= 3:
            scene.add(area, pick(3, k), compliance=alpha)  # rest from the (maybe degenerate) pose
        elif kind == "offset" and d == 2:
            scene.add(offset, pick(2, k), compliance=alpha, rest=rng.normal(size=(k, 2)) * grid)
        elif kind == "floor":
            normal = rng.normal(size=d)
            scene.add(half_space, pick(1, k), normal=normal, offset=grid)
    return scene


@settings(max_examples=60, deadline=None)
@given(scenes(), st.sampled_from(METHODS), st.sampled_from(SCHEMES), st.booleans())
def test_random_scenes_stay_finite(scene, method, scheme, gravity):
    pinned = scene.inv_mass == 0
    x_pinned = scene.positions[pinned].copy()
    solver = cl.Solver(
        scene,
        gradient=method,
        scheme=scheme,
        iterations=3,
        substeps=2,
        gravity=[0.0] * (scene.dim - 1) + [-9.81] if gravity else None,
        damping=0.5,
    )
    history = solver.project(iterations=3)
    for _ in range(3):
        solver.step(1 / 60)
    assert np.all(np.isfinite(scene.positions))
    assert np.all(np.isfinite(scene.velocities))
    assert all(np.all(np.isfinite(lam)) for lam in solver.lambdas)
    assert all(np.isfinite(h) for h in history) and np.isfinite(scene.residual())
    np.testing.assert_array_equal(scene.positions[pinned], x_pinned)
