"""Schemes, gradient choice, coloring, the kernel seam and solver settings."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from solver_cases import angle, area, distance

import constraint_lab as cl
from constraint_lab import gradients
from constraint_lab.solver import SCHEMES, NumpyKernel
from constraint_lab.solver.coloring import color_classes, greedy_colors

stdlib_plane = cl.load(plugins_dir=False, entry_points=False)["plane"]

METHODS = tuple(gradients.METHODS)  # every gradient method, a new one included


@pytest.mark.parametrize("scheme, sweeps", [("gauss-seidel", 250), ("colored", 250), ("jacobi", 900)])
def test_pinned_chain_converges_under_every_scheme(scheme, sweeps, chain):
    scene = chain(n=6)
    history = cl.Solver(scene, scheme=scheme).project(iterations=sweeps)
    assert history[0] > 1e-2
    assert history[-1] < 1e-8
    assert scene.positions[0].tolist() == [0.0, 0.0]
    links = np.linalg.norm(np.diff(scene.positions, axis=0), axis=1)
    np.testing.assert_allclose(links, 1.0, atol=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_every_gradient_method_converges_to_the_same_pose(method, chain):
    scene = chain(n=4)
    history = cl.Solver(scene, gradient=method).project(iterations=150)
    assert history[-1] < 1e-8
    reference = chain(n=4)
    cl.Solver(reference, gradient="symbolic").project(iterations=150)
    tol = 1e-8 if method == "forward" else 1e-11  # forward FD errs by ~sqrt(eps) per step
    np.testing.assert_allclose(scene.positions, reference.positions, atol=tol)


def test_colored_equals_serial_gauss_seidel_when_the_coloring_keeps_the_order():
    # even links first, then odd ones: greedy gives evens color 0 and odds color 1, which is
    # exactly the serial order, so the two schemes must agree to the last bits
    n = 9
    x = np.stack([np.arange(n + 1.0), np.zeros(n + 1)], axis=1)
    links = np.stack([np.arange(n), np.arange(1, n + 1)], axis=1)
    runs = []
    for scheme in ("gauss-seidel", "colored"):
        scene = cl.Scene(x, inv_mass=np.r_[0.0, np.ones(n)])
        scene.add(distance, links[0::2])
        scene.add(distance, links[1::2])
        scene.positions[1:, 1] = np.linspace(0.1, 2.0, n)
        solver = cl.Solver(scene, scheme=scheme)
        history = solver.project(iterations=7)
        runs.append((scene.positions.copy(), history, solver.lambdas))
    assert cl.Solver(scene, scheme="colored").plan.colors == {"distance": 2}
    np.testing.assert_allclose(runs[0][0], runs[1][0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(runs[0][1], runs[1][1], rtol=1e-12)
    for a, b in zip(runs[0][2], runs[1][2]):
        np.testing.assert_allclose(a, b, rtol=1e-12)


def test_serial_blocks_are_runs_of_consecutive_instances_that_share_no_particle():
    """A particle an earlier instance of the run touched starts a new block: the serial order
    is kept; one touched by an earlier *block* does not (that block is done)."""
    scene = cl.Scene(np.zeros((8, 2)))
    scene.add(distance, [[0, 1], [2, 3], [3, 4], [5, 6], [1, 7]], rest=1.0)
    scene.add(distance, [[6, 7]], rest=1.0)  # another group: a batch of its own, in add order
    plan = cl.Solver(scene, scheme="gauss-seidel").plan
    assert [b.particles.tolist() for b in plan.blocks] == [[[0, 1], [2, 3]], [[3, 4], [5, 6], [1, 7]], [[6, 7]]]


def _one_instance_per_block(self, batch):
    return [np.array([j]) for j in range(len(batch.indices))]


@pytest.mark.parametrize("method", ["central", "symbolic"])
def test_serial_runs_project_as_one_instance_after_the_other(monkeypatch, method):
    """The serial scheme's merged runs against one block per instance (how it used to walk):
    the same positions, multipliers and residuals, to rounding (numpy may sum a block's
    products in another order than one instance's).  A floor under every particle, pins
    and a chain of links -- runs of every length."""
    rng = np.random.default_rng(3)
    n = 24
    x = np.c_[np.arange(n) * 0.5, 1.0 + rng.uniform(0.0, 0.2, n)]
    runs = []
    for partition in (None, _one_instance_per_block):
        if partition is not None:
            monkeypatch.setattr(cl.solver.schemes.GaussSeidel, "partition", partition)
        scene = cl.Scene(x.copy(), inv_mass=np.r_[0.0, np.ones(n - 1)])
        scene.add(distance, [[i, i + 1] for i in range(n - 1)], rest=0.5, compliance=1e-6)
        scene.add(distance, [[i, i + 2] for i in range(0, n - 2, 2)], rest=1.0)
        scene.add(stdlib_plane, [[i] for i in range(n)], normal=[0.0, 1.0], offset=0.9)
        solver = cl.Solver(
            scene, scheme="gauss-seidel", gradient=method, iterations=6, substeps=2, gravity=[0.0, -9.81]
        )
        blocks = len(solver.plan.blocks)
        for _ in range(5):
            solver.step(1 / 60)
        runs.append(
            (
                scene.positions.copy(),
                scene.velocities.copy(),
                solver.project(3),
                [lam.copy() for lam in solver.lambdas],
                blocks,
            )
        )
    (xa, va, ha, la, merged), (xb, vb, hb, lb, single) = runs
    # links share a particle with the one before (a block each); the floor is one block
    assert (merged, single) == (n - 1 + (n - 2) // 2 + 1, n - 1 + (n - 2) // 2 + n)
    assert np.abs(xa[:, 1] - x[:, 1]).max() > 0.05  # it fell onto the floor and moved
    np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-12)
    np.testing.assert_allclose(va, vb, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ha, hb, rtol=1e-9, atol=1e-15)
    for a, b in zip(la, lb):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)


def test_colored_and_serial_reach_the_same_fixed_point_on_a_coupled_scene():
    rng = np.random.default_rng(7)
    x = rng.normal(size=(12, 2))
    results = []
    for scheme in SCHEMES:  # every registered scheme reaches it
        scene = cl.Scene(x)
        scene.add(distance, [[i, (i + 1) % 12] for i in range(12)])
        scene.add(area, [[0, 4, 8]])
        scene.add(angle, [[2, 3, 4]])
        scene.positions[::3] += 0.05
        history = cl.Solver(scene, scheme=scheme).project(iterations=400)
        assert history[-1] < 1e-8, scheme
        results.append(scene.residual())
    assert max(results) < 1e-8


def test_jacobi_relaxation_trades_speed_for_damping(chain):
    hist = {}
    for omega in (0.5, 1.0, 1.5):
        hist[omega] = cl.Solver(chain(n=6), scheme="jacobi", relaxation=omega).project(iterations=200)
    assert hist[1.5][-1] < hist[1.0][-1] < hist[0.5][-1]


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 40), st.integers(1, 4), st.integers(0, 2**31 - 1))
def test_greedy_coloring_never_puts_two_instances_of_one_particle_in_a_color(n, arity, seed):
    rng = np.random.default_rng(seed)
    arity = min(arity, n)
    k = int(rng.integers(1, 60))
    indices = np.stack([rng.choice(n, size=arity, replace=False) for _ in range(k)])
    colors = greedy_colors(indices)
    classes = color_classes(colors)
    assert sorted(np.concatenate(classes).tolist()) == list(range(k))
    for ids in classes:
        particles = indices[ids].reshape(-1)
        assert len(set(particles.tolist())) == particles.size
    degree = np.bincount(indices.reshape(-1), minlength=n).max()
    assert colors.max() + 1 <= arity * (degree - 1) + 1  # greedy's bound


def test_grid_cloth_gets_the_optimal_eight_colors():
    N = 12
    idx = np.arange(N * N).reshape(N, N)
    edges = np.concatenate(
        [
            np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
            np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1),
            np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()], 1),
            np.stack([idx[:-1, 1:].ravel(), idx[1:, :-1].ravel()], 1),
        ]
    )
    assert greedy_colors(edges).max() + 1 == 8
    shuffled = edges[np.random.default_rng(0).permutation(len(edges))]
    assert greedy_colors(shuffled).max() + 1 == 8  # particle order rescues a shuffled mesh
    chain = np.stack([np.arange(50), np.arange(1, 51)], 1)
    assert greedy_colors(chain[::-1]).max() + 1 == 2


def test_plan_is_rebuilt_when_the_scene_changes(chain):
    scene = chain(n=3)
    solver = cl.Solver(scene)
    solver.project(iterations=2)
    scene.add(distance, [[0, 3]], rest=2.5)
    assert solver.plan.colors == {"distance": 2}  # 0-1, 2-3 | 1-2, 0-3
    history = solver.project(iterations=80)
    assert history[-1] < 1e-8
    assert np.linalg.norm(scene.positions[3] - scene.positions[0]) == pytest.approx(2.5)
    assert [lam.shape for lam in solver.lambdas] == [(3,), (1,)]


def test_the_kernel_is_a_replaceable_seam(chain):
    class CountingKernel(NumpyKernel):
        calls = 0

        def project(self, block, flat_x):
            type(self).calls += 1
            super().project(block, flat_x)

    scene = chain(n=6)
    solver = cl.Solver(scene)
    solver.backend.kernel = CountingKernel(solver.gradient)
    history = solver.project(iterations=5)
    assert CountingKernel.calls == 5 * 2  # one call per color per sweep
    assert history[-1] < history[0]


def test_sweeps_do_not_grow_memory():
    N = 24
    x = np.stack(np.meshgrid(np.arange(N), np.arange(N)), -1).reshape(-1, 2).astype(float)
    idx = np.arange(N * N).reshape(N, N)
    scene = cl.Scene(x)
    scene.add(distance, np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1))
    scene.add(distance, np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1))
    scene.positions += np.random.default_rng(0).normal(scale=0.05, size=x.shape)
    solver = cl.Solver(scene)
    solver.project(iterations=40)
    tracemalloc.start()
    solver.project(iterations=40)
    few = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    solver.project(iterations=400)
    many = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # ten times the sweeps: nothing retained (a few KiB are CPython's float free list) and
    # no higher peak -- the temporaries of one sweep are freed before the next
    assert many[0] <= few[0] + 8192
    assert many[1] <= few[1] * 1.1 + 65536


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"scheme": "sor"}, "unknown scheme 'sor'"),
        ({"gradient": "backward"}, "unknown gradient method 'backward'"),
        ({"iterations": -1}, "iterations must be an integer >= 0"),
        ({"iterations": 2.5}, "iterations must be an integer"),
        ({"substeps": 0}, "substeps must be an integer >= 1"),
        ({"gravity": [0.0, -9.8, 0.0]}, "gravity must be a finite vector of length 2"),
        ({"gravity": [0.0, np.nan]}, "gravity must be a finite vector"),
        ({"damping": -1.0}, "damping must be finite and >= 0"),
        ({"relaxation": 0.0}, "relaxation must be finite and > 0"),
        ({"relaxation": 2.0}, "relaxation must be below 2"),
        ({"step": -1e-6}, "step must be finite and > 0"),
    ],
)
def test_bad_solver_settings(kwargs, match, chain):
    with pytest.raises(ValueError, match=match):
        cl.Solver(chain(n=2), **kwargs)


def test_bad_time_steps_and_state_set_in_place(chain):
    scene = chain(n=2)
    solver = cl.Solver(scene)
    for dt in (0.0, -0.1, np.inf, "x"):
        with pytest.raises(ValueError, match="dt must be"):
            solver.step(dt)
    scene.positions[1, 0] = np.nan
    with pytest.raises(ValueError, match="positions contain NaN or inf"):
        solver.project()
    with pytest.raises(ValueError, match="Solver needs a cl.Scene"):
        cl.Solver(scene.positions)


def test_symbolic_gradient_of_an_untraceable_constraint_is_named():
    @cl.constraint(arity=2)
    def branchy(a, b, rest):
        d = float(np.sqrt(np.sum((a - b) ** 2)))  # a conversion sympy cannot trace
        return d - rest

    scene = cl.Scene([[0.0, 0.0], [1.0, 0.0]])
    scene.add(branchy, [[0, 1]], rest=0.5)
    with pytest.raises(cl.NotTraceable, match="branchy"):
        cl.Solver(scene, gradient="symbolic")


def test_the_jacobi_scheme_defaults_to_the_documented_relaxation():
    # 1.5 is the default the Solver documents; the scheme built on its own (SCHEMES, a
    # backend, a test) or from settings that leave it out must use the same factor
    from constraint_lab.solver.schemes import Jacobi, make_scheme

    assert SCHEMES["jacobi"]().relaxation == 1.5
    assert Jacobi.from_settings().relaxation == 1.5
    assert make_scheme("jacobi").relaxation == 1.5
    assert repr(make_scheme("jacobi")) == "<scheme jacobi relaxation=1.5>"
    # device backends read this flag instead of calling sweep(): Jacobi's blocks all start
    # from the positions of the start of the sweep, the Gauss-Seidel schemes' do not
    assert SCHEMES["jacobi"].simultaneous is True
    assert SCHEMES["colored"].simultaneous is False and SCHEMES["gauss-seidel"].simultaneous is False


@pytest.mark.parametrize("scheme", tuple(SCHEMES))
def test_the_sweep_residual_counts_every_instance_first_and_last(scheme):
    # instance 0 (particles 0-1, both pinned, 2 apart, rest 1) cannot be projected and stays
    # violated by 1; instance 1 (particles 2-3) is satisfied.  The residual each sweep reports
    # is the plan's own chunked evaluation: it must be the scene's, instance 0 included.  An
    # instance with no movable particle is no reason for a warning (Jacobi counts 0 instances
    # touching its movable particles: no division by that zero).
    import warnings

    x = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    scene = cl.Scene(x, inv_mass=[0.0, 0.0, 1.0, 1.0])
    scene.add(distance, [[0, 1], [2, 3]], rest=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        history = cl.Solver(scene, scheme=scheme).project(iterations=2)
    assert history == [pytest.approx(1.0, rel=1e-12)] * 2
    assert scene.residual() == pytest.approx(1.0, rel=1e-12)


def test_make_scheme_names_the_choices_for_an_unknown_or_unhashable_name():
    from constraint_lab.errors import SceneError
    from constraint_lab.solver.schemes import make_scheme

    for bad in ("sor", ["colored"]):
        with pytest.raises(SceneError, match="unknown scheme .*choose from gauss-seidel, colored, jacobi"):
            make_scheme(bad)


@pytest.mark.parametrize("bad", ["sor", ["colored"], None])
def test_the_solver_refuses_an_unknown_scheme_with_the_one_sentence_of_scheme_class(bad):
    """The scheme name is checked in one place (``scheme_class``), and the solver says what it
    says, before any other setting is looked at."""
    from constraint_lab.errors import SceneError
    from constraint_lab.solver.schemes import scheme_class

    with pytest.raises(SceneError) as expected:
        scheme_class(bad)
    with pytest.raises(SceneError) as got:
        cl.Solver(cl.Scene(np.zeros((2, 2))), scheme=bad, iterations="many")
    assert (
        str(got.value) == str(expected.value) == (f"unknown scheme {bad!r}; choose from gauss-seidel, colored, jacobi")
    )
    assert scheme_class("jacobi") is SCHEMES["jacobi"]


@pytest.mark.parametrize("scheme", tuple(SCHEMES))
def test_a_scene_without_constraints_has_residual_zero(scheme):
    scene = cl.Scene(np.zeros((2, 2)))
    assert cl.Solver(scene, scheme=scheme).project(iterations=2) == [0.0, 0.0]


def test_the_residual_of_a_batch_longer_than_one_chunk_counts_every_chunk():
    # more instances than RESIDUAL_CHUNK: the residual is evaluated chunk by chunk; the only
    # violated instance (all are pinned, so nothing moves) sits in the second chunk
    from constraint_lab.solver.schemes import RESIDUAL_CHUNK

    k = RESIDUAL_CHUNK + 1000
    x = np.zeros((2 * k, 2))
    x[1::2, 0] = 1.0  # every pair 1 apart: satisfied at rest 1
    x[2 * (RESIDUAL_CHUNK + 500) + 1, 0] = 3.0  # one pair 3 apart: violated by 2
    scene = cl.Scene(x, inv_mass=np.zeros(2 * k))
    scene.add(distance, np.arange(2 * k).reshape(k, 2), rest=1.0)
    assert cl.Solver(scene, scheme="colored").project(iterations=1) == [pytest.approx(2.0, rel=1e-12)]


def test_plan_colors_add_up_the_blocks_of_every_batch_of_a_name():
    # serial Gauss-Seidel keeps one batch per group and one block per run of instances that
    # share no particle: two groups of the same constraint, of 1 and 3 blocks (4-5 shares
    # particle 4 with 3-4, 5-0 particle 5 with 4-5), are 4 blocks of "distance"
    scene = cl.Scene(np.arange(12.0).reshape(6, 2))
    scene.add(distance, [[0, 1], [2, 3]], rest=1.0)
    scene.add(distance, [[1, 2], [3, 4], [4, 5], [5, 0]], rest=1.0)
    assert cl.Solver(scene, scheme="gauss-seidel").plan.colors == {"distance": 4}


def test_batches_are_compared_and_hashed_by_identity():
    # a batch holds arrays: compared field by field it would be unhashable and `==` between
    # two of them ambiguous; like the scene's groups, each one is itself (a backend may key
    # its device buffers by batch or look one up in plan.batches)
    scene = cl.Scene(np.arange(8.0).reshape(4, 2))
    scene.add(distance, [[0, 1], [2, 3]], rest=1.0)
    scene.add(distance, [[0, 1], [2, 3]], rest=1.0)  # the same instances again
    plan = cl.Solver(scene, scheme="gauss-seidel").plan
    a, b = plan.batches
    assert a is not b and a != b and a == a and len({a, b}) == 2
    assert plan.batches.index(b) == 1
