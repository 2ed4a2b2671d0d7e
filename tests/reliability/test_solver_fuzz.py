"""The solver never lets a NaN or inf into the scene: degenerate poses (coincident points,
zero-length edges, collinear and flat configurations), all-pinned scenes, coordinates from
1e-9 to 1e6, mass ratios of 1e24, under every scheme and every gradient method; plus
hypothesis-generated scenes and constraint mixes checked for finiteness, for conservation of
linear momentum by internal constraints, and for determinism."""

from __future__ import annotations

import itertools
import random
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import constraint_lab as cl
from constraint_lab import gradients

SCHEMES = tuple(cl.solver.SCHEMES)  # every registered scheme, a new one included
METHODS = tuple(gradients.METHODS)  # every gradient method, a new one included
SCALES = (1e-9, 1e-3, 1.0, 1e3, 1e6)

# Constraints whose C depends only on differences of the points: their corrections conserve
# linear momentum when all masses are equal (the gradients over the points sum to zero).
INTERNAL = ("distance", "angle", "area", "volume", "dihedral", "tether", "triangle_collision")
MIX = INTERNAL + ("plane", "attachment")

FUZZ = settings(
    max_examples=250,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
)


@pytest.fixture(autouse=True)
def _quiet_complex_step():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", cl.ComplexStepWarning)
        yield


def _reads_no_slope_at_a_kink(method: str) -> bool:
    """The exact gradient and symmetric stencils (offsets come in +-h pairs: central,
    richardson) see |a - b| = 0 as a zero slope; one-sided ones (forward, complex step) do not."""
    m = gradients.METHODS[method]
    return m.exact or set(m.offsets) == {-o for o in m.offsets}


def assert_finite(scene: cl.Scene, solver: cl.Solver | None = None) -> None:
    assert np.all(np.isfinite(scene.positions)), scene.positions
    assert np.all(np.isfinite(scene.velocities)), scene.velocities
    if solver is not None:
        for lam in solver.lambdas:
            assert np.all(np.isfinite(lam))


def explicit_params(c: cl.Constraint, d: int, scale: float, rng: np.random.Generator) -> dict:
    """Params given outright (so degenerate poses need not be solvable), on the scene's scale."""
    out = {}
    for name, spec in c.param_specs.items():
        shape = spec.resolved_shape(d)
        if name == "normal":
            v = rng.normal(size=shape)
            out[name] = v / np.linalg.norm(v)
        elif name in ("target", "offset"):
            out[name] = rng.normal(size=shape) * scale
        elif name == "rest" and c.name in ("angle", "dihedral"):
            out[name] = rng.uniform(0.1, 3.0)
        elif spec.required:
            power = {"area": 2, "volume": 3}.get(c.name, 1)
            out[name] = abs(rng.normal()) * scale**power
    return out


def add_everything(scene: cl.Scene, stdlib, scale: float, rng: np.random.Generator) -> None:
    """Every constraint of the mix on the first particles, with explicit params."""
    d, n = scene.dim, scene.n
    for name in MIX:
        c = stdlib[name]
        if d not in c.dims:
            continue
        idx = [list(range(i, i + c.arity)) for i in range(0, n - c.arity + 1, max(1, c.arity - 1))]
        scene.add(c, idx, compliance=0.0, **explicit_params(c, d, scale, rng))


# ----------------------------------------------------------------- degenerate grids


DEGENERATE_POSES = {
    "coincident": lambda x: np.repeat(x[:1], len(x), axis=0),
    "pairs_coincide": lambda x: np.repeat(x[::2], 2, axis=0)[: len(x)],
    "collinear": lambda x: x * np.r_[1.0, np.zeros(x.shape[1] - 1)],
    "flat": lambda x: x * np.r_[np.ones(x.shape[1] - 1), 0.0],
    "far_from_origin": lambda x: x + 1e6,
}


@pytest.mark.parametrize("pose", sorted(DEGENERATE_POSES))
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("method", METHODS)
def test_degenerate_poses_stay_finite(stdlib, pose, scheme, method):
    rng = np.random.default_rng(11)
    for d, scale in ((3, 1e-9), (2, 1.0), (3, 1e6)):
        x = DEGENERATE_POSES[pose](rng.normal(size=(8, d)) * scale)
        scene = cl.Scene(x)
        add_everything(scene, stdlib, scale, rng)
        solver = cl.Solver(
            scene, gradient=method, scheme=scheme, iterations=4, gravity=np.r_[np.zeros(d - 1), -9.81 * scale]
        )
        for _ in range(3):
            solver.step(1 / 60)
        history = solver.project(3)
        assert_finite(scene, solver)
        assert all(np.isfinite(history))


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("method", METHODS)
def test_all_pinned_scene_does_not_move(stdlib, scheme, method):
    rng = np.random.default_rng(5)
    x = rng.normal(size=(8, 3))
    scene = cl.Scene(x.copy(), inv_mass=0.0)
    add_everything(scene, stdlib, 1.0, rng)
    solver = cl.Solver(scene, gradient=method, scheme=scheme, iterations=3, gravity=[0, -9.81, 0])
    solver.step(0.1)
    solver.project(2)
    np.testing.assert_array_equal(scene.positions, x)
    np.testing.assert_array_equal(scene.velocities, 0.0)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("method", METHODS)
def test_extreme_mass_ratios_and_scales(stdlib, scheme, method):
    rng = np.random.default_rng(8)
    for scale in SCALES:
        x = rng.normal(size=(8, 3)) * scale
        w = 10.0 ** rng.choice([-12.0, -6.0, 0.0, 6.0, 12.0], size=8)
        w[rng.integers(8)] = 0.0
        scene = cl.Scene(x, inv_mass=w)
        add_everything(scene, stdlib, scale, rng)
        solver = cl.Solver(
            scene, gradient=method, scheme=scheme, iterations=5, substeps=2, gravity=[0.0, -9.81 * scale, 0.0]
        )
        for _ in range(3):
            solver.step(1 / 60)
        assert_finite(scene, solver)


def test_zero_length_edges_with_zero_rest(stdlib):
    """A distance constraint with rest 0 on coincident points is satisfied; nothing moves."""
    for scheme, method in itertools.product(SCHEMES, METHODS):
        x = np.zeros((3, 2))
        scene = cl.Scene(x)
        scene.add(stdlib["distance"], [[0, 1], [1, 2]], rest=0.0)
        cl.Solver(scene, gradient=method, scheme=scheme).project(3)
        np.testing.assert_array_equal(scene.positions, 0.0)


@pytest.mark.parametrize("where", [0.0, 0.5, 1e6])
def test_stretched_coincident_pair_is_skipped_not_exploded(stdlib, where):
    """Coincident points with rest 1: no direction to push along.  Central differences (and
    Richardson, and the exact gradient) see the kink as a zero slope and the instance is
    skipped -- the rounding noise of |h| - |-h| used to be a 1e-17 'gradient' that threw the
    points 1e10 away.  One-sided methods (forward, complex step) read a slope of 1 off the
    kink: a bounded push, never an explosion."""
    for scheme, method in itertools.product(SCHEMES, METHODS):
        x = np.array([[0.5, 0.5], [0.5, 0.5], [2.0, 0.5]]) + where
        scene = cl.Scene(x.copy())
        scene.add(stdlib["distance"], [[0, 1]], rest=1.0)
        solver = cl.Solver(scene, gradient=method, scheme=scheme)
        solver.project(3)
        assert_finite(scene, solver)
        moved = np.abs(scene.positions - x).max()
        if _reads_no_slope_at_a_kink(method):
            assert moved == 0.0, (scheme, method, scene.positions)
        else:
            assert moved <= 1.0, (scheme, method, scene.positions)


# ----------------------------------------------------------------- hypothesis scenes


@st.composite
def scenes(draw, mix=MIX, pins=True, external=True):
    d = draw(st.sampled_from((2, 3)))
    n = draw(st.integers(2, 9))
    scale = draw(st.sampled_from(SCALES))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, d)) * scale + draw(st.sampled_from((0.0, 1e3))) * scale
    if draw(st.booleans()):  # mixed scales in one scene: particles from 1e-9 to 1e6 apart
        x *= 10.0 ** rng.uniform(-9.0, 6.0, size=(n, 1)) / scale
    for i in range(n):  # glue some particles together, flatten others: degenerate poses
        trick = draw(st.sampled_from(("none", "none", "none", "coincide", "collinear")))
        if trick == "coincide":
            x[i] = x[draw(st.integers(0, n - 1))]
        elif trick == "collinear" and i >= 2:
            t = rng.uniform(-2, 2)
            x[i] = x[0] + t * (x[1] - x[0])
    if pins:
        w = np.array([draw(st.sampled_from((0.0, 1.0, 1.0, 1e-12, 1e-6, 1e6, 1e12))) for _ in range(n)])
    else:
        w = np.ones(n)
    candidates = list(mix)
    parts = []
    for _ in range(draw(st.integers(1, 6))):
        name = draw(st.sampled_from(candidates))
        parts.append((name, draw(st.integers(0, 2**32 - 1)), draw(st.sampled_from((0.0, 0.0, 1e-6, 1e-2)))))
    settings_ = dict(
        scheme=draw(st.sampled_from(SCHEMES)),
        gradient=draw(st.sampled_from(METHODS)),
        iterations=draw(st.integers(1, 4)),
        substeps=draw(st.integers(1, 2)),
        gravity=(np.r_[np.zeros(d - 1), -9.81 * scale] if external and draw(st.booleans()) else None),
    )
    return d, scale, x, w, parts, settings_, seed


def build(stdlib, d, scale, x, w, parts, seed):
    rng = np.random.default_rng(seed)
    scene = cl.Scene(x, inv_mass=w)
    for name, part_seed, compliance in parts:
        rnd = random.Random(part_seed)
        c = stdlib[name]
        if d not in c.dims or c.arity > scene.n:
            continue
        k = rnd.randint(1, 3)
        idx = [rnd.sample(range(scene.n), c.arity) for _ in range(k)]
        if rnd.random() < 0.5:
            params = explicit_params(c, d, scale, rng)
        else:
            params = {"normal": explicit_params(c, d, scale, rng)["normal"]} if name == "plane" else {}
        try:
            scene.add(c, idx, compliance=compliance, **params)
        except ValueError as exc:  # a param not solvable from a degenerate pose: named, fine
            assert f"'{name}'" in str(exc)
    return scene


@FUZZ
@given(case=scenes())
def test_random_scenes_stay_finite(stdlib, case):
    d, scale, x, w, parts, solver_settings, seed = case
    scene = build(stdlib, d, scale, x, w, parts, seed)
    solver = cl.Solver(scene, **solver_settings)
    for dt in (1 / 60, 1e-3, 1.0):
        solver.step(dt)
    history = solver.project(2)
    assert_finite(scene, solver)
    assert all(np.isfinite(history))


@settings(FUZZ, max_examples=60)
@given(case=scenes(mix=INTERNAL, pins=False, external=False))
def test_internal_constraints_conserve_momentum(stdlib, case):
    d, scale, x, w, parts, solver_settings, seed = case
    rng = np.random.default_rng(seed)
    x = rng.normal(size=x.shape) * scale  # a well-conditioned pose at one scale: FD errors stay small
    scene = build(stdlib, d, scale, x, w, parts, seed)
    scene.velocities = rng.normal(size=x.shape) * scale
    p0, c0 = scene.velocities.sum(axis=0), scene.positions.mean(axis=0)
    solver = cl.Solver(scene, **solver_settings)
    for _ in range(3):
        solver.step(1 / 60)
    moved = np.abs(scene.positions - x).sum() + np.abs(scene.velocities).sum() / 60
    # FD gradients sum to zero over the points only to their truncation error (~1e-8 for
    # forward differences), and conflicting constraints correct far more than the net motion
    tol = 1e-6 * (moved + scale * len(x))
    np.testing.assert_allclose(scene.velocities.sum(axis=0) / 60, p0 / 60, rtol=0, atol=tol)
    drift = (scene.positions.mean(axis=0) - c0) - 3 / 60 * p0 / len(x)
    np.testing.assert_allclose(drift, 0.0, rtol=0, atol=tol)


@settings(FUZZ, max_examples=40)
@given(case=scenes())
def test_same_input_same_output(stdlib, case):
    d, scale, x, w, parts, solver_settings, seed = case
    runs = []
    for _ in range(2):
        scene = build(stdlib, d, scale, x.copy(), w, parts, seed)
        solver = cl.Solver(scene, **solver_settings)
        for _ in range(2):
            solver.step(1 / 60)
        runs.append((scene.positions.copy(), scene.velocities.copy()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
