"""The Warp backend on the CPU team's threads: the same bits as one thread.

Every standard constraint and scheme, projected and stepped with three threads (more than this
machine's cores, with shares of zero, one and two instances) against one thread: positions,
residual histories and multipliers are equal to the bit, because a color's instances share no
particle.  A whole call in one launch per thread against the same call launched sweep by sweep
(``WarpBackend.WHOLE_CALLS = False``); a failing thread releases the others; Ctrl-C stops a long
call between its launches; Jacobi's gather sums like one thread's atomic adds.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from interrupts import ctrl_c_once

import constraint_lab as cl
from constraint_lab.solver import SCHEMES, cpu_team
from constraint_lab.solver.cpu_team import THREADS_ENV, thread_count

wp = pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")
from warp_cases import CASES, STDLIB, SWEEPS, build_scene, case_id  # noqa: E402  (needs warp)

from constraint_lab.solver.warp import WarpBackend  # noqa: E402
from constraint_lab.solver.warp.backend import share  # noqa: E402
from constraint_lab.solver.warp.kinds import solve_struct  # noqa: E402
from constraint_lab.solver.warp.programs import block_kernel  # noqa: E402

THREADS = 3


def solver_with(monkeypatch, threads: int, scene: cl.Scene, **kw) -> cl.Solver:
    monkeypatch.setenv(THREADS_ENV, str(threads))
    return cl.Solver(scene, backend="warp", device="cpu", **kw)


def two_batches(scene: cl.Scene) -> cl.Scene:
    """``scene`` plus a second constraint type: a plan of two batches (on a team, one launch
    per call through the plan's program module; on one thread, each walk per sweep)."""
    n = scene.n
    scene.add(cl.load(plugins_dir=False, entry_points=False)["tether"], [[1, n - 1], [2, n - 2]], max_length=0.5)
    return scene


@pytest.mark.parametrize("method", ["central", "symbolic"])
@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_threads_project_the_same_bits_as_one_thread(monkeypatch, case, scheme, method):
    c, d = case
    runs = []
    for threads in (1, THREADS):
        scene = build_scene(c, d)
        start = scene.positions.copy()
        solver = solver_with(monkeypatch, threads, scene, gradient=method, scheme=scheme)
        assert solver.backend.parties == threads
        history = solver.project(SWEEPS)
        runs.append((scene.positions.copy(), history, [lam.copy() for lam in solver.lambdas]))
    (x1, h1, l1), (x3, h3, l3) = runs
    assert np.array_equal(x1, x3) and not np.array_equal(x1, start)  # it projected
    assert h1 == h3
    for a, b in zip(l1, l3):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_threads_step_the_same_bits_as_one_thread(monkeypatch, scheme):
    """Gravity, damping and substeps (thread 0 clears the multipliers between substeps), two
    constraint types, and the seam called sweep by sweep."""
    stdlib = cl.load(plugins_dir=False, entry_points=False)
    runs = []
    for threads in (1, THREADS):
        scene = two_batches(build_scene(stdlib["distance"], 3))
        solver = solver_with(
            monkeypatch, threads, scene, scheme=scheme, iterations=4, substeps=3, gravity=[0.0, -9.81, 0.0], damping=0.3
        )
        runs.append(stepped(solver, scene, [1 / 60] * 3))
    (x1, v1, r1, l1), (x3, v3, r3, l3) = runs
    assert np.array_equal(x1, x3) and np.array_equal(v1, v3)
    assert r1 == r3 and r1[0] > 0
    for a, b in zip(l1, l3):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("threads", [1, THREADS])
@pytest.mark.parametrize("method", ["central", "symbolic"])
@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_a_whole_call_projects_the_bits_of_a_launch_per_sweep(monkeypatch, case, scheme, method, threads):
    """A plan of one batch on the CPU: ``project`` is one walk launch per thread (its Program
    loops over the sweeps and the residuals), the same bits as the walk launched sweep by
    sweep from Python (``WarpBackend.WHOLE_CALLS = False``, how serial Gauss-Seidel's runs,
    and several constraint types on one thread, run)."""
    c, d = case
    runs = []
    for whole, per_launch in ((True, None), (True, 4), (False, None)):
        monkeypatch.setattr(WarpBackend, "WHOLE_CALLS", whole)
        scene = build_scene(c, d)
        solver = solver_with(monkeypatch, threads, scene, gradient=method, scheme=scheme)
        backend = solver.backend
        # one batch (Gauss-Seidel: one per scene group, two here, through the plan's
        # program); Jacobi walks and gathers on one thread too
        assert backend.whole_calls == whole
        assert len(backend.walked) == (2 if scheme == "gauss-seidel" and c.arity > 1 else 1)
        if per_launch:  # a long call: launches of 4 sweeps (their residual slots offset)
            backend.SWEEP_WORK_PER_LAUNCH = per_launch * backend.coordinates + 1
        launches = count_launches(monkeypatch, backend)
        history = solver.project(SWEEPS)
        if backend.whole_calls:  # the whole projection (or its parts), on every thread
            assert launches == [-(-SWEEPS // (per_launch or SWEEPS))] * threads
        runs.append((scene.positions.copy(), history, [lam.copy() for lam in solver.lambdas]))
    (x1, h1, l1), *others = runs
    assert len(h1) == SWEEPS
    for x2, h2, l2 in others:
        assert np.array_equal(x1, x2) and h1 == h2
        for a, b in zip(l1, l2):
            assert np.array_equal(a, b)


def count_launches(monkeypatch, backend) -> list[int]:
    """Per thread, how many times its walks are launched from now on (filled as they run)."""
    counts = [0] * backend.parties
    for me, cmds in enumerate(backend._cmds):
        for cmd in cmds["sweep"]:
            launch = cmd.launch

            def counted(*args, launch=launch, me=me, **kwargs):
                counts[me] += 1
                return launch(*args, **kwargs)

            monkeypatch.setattr(cmd, "launch", counted)
    return counts


@pytest.mark.parametrize("threads", [1, THREADS])
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_a_whole_step_gives_the_bits_of_a_launch_per_sweep(monkeypatch, scheme, threads):
    """``step`` of a one-batch plan in one launch per thread: prediction (gravity, damping),
    substeps (the multipliers cleared in the kernel between them), sweeps and velocities, the
    bits of the per-sweep launches and the steps module's kernels; then the seam's single
    sweep and residual on the same solvers."""
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    runs = []
    for whole, per_launch in ((True, None), (True, 2), (False, None)):
        monkeypatch.setattr(WarpBackend, "WHOLE_CALLS", whole)
        scene = build_scene(distance, 3)  # one pin, compliant and rigid instances
        solver = solver_with(
            monkeypatch, threads, scene, scheme=scheme, iterations=4, substeps=3, gravity=[0.0, -9.81, 0.0], damping=0.3
        )
        if per_launch:  # a long step: launches of 2 substeps, then 1 (the first clears no lambda)
            solver.backend.SWEEP_WORK_PER_LAUNCH = per_launch * 4 * solver.backend.coordinates
        launches = count_launches(monkeypatch, solver.backend)
        runs.append(stepped(solver, scene, [1 / 60, 1 / 60, 1 / 30]))  # a new dt re-sends h
        if solver.backend.whole_calls:  # (the seam's two sweeps and two residuals: four more)
            assert launches == [3 * (2 if per_launch else 1) + 4] * threads
    (x1, v1, r1, l1), *others = runs
    assert np.abs(v1).max() > 0 and r1[0] > 0
    for x2, v2, r2, l2 in others:
        assert np.array_equal(x1, x2) and np.array_equal(v1, v2) and r1 == r2
        for a, b in zip(l1, l2):
            assert np.array_equal(a, b) and np.abs(a).max() > 0


def a_serial_batch(scene: cl.Scene) -> cl.Scene:
    """``scene`` plus tethers that all share particle 1: colors of one instance each, a batch
    walked serially on thread 0 while the others wait (colored), beside the distance batch."""
    n = scene.n
    scene.add(
        cl.load(plugins_dir=False, entry_points=False)["tether"], [[1, n - 1], [1, n - 2], [1, n - 3]], max_length=0.5
    )
    return scene


def three_types(scene: cl.Scene) -> cl.Scene:
    """``two_batches`` plus a floor under every particle (a third batch: arity 1, an
    inequality that pushes the lower half up)."""
    scene = two_batches(scene)
    y = scene.positions[:, 1]
    scene.add(
        cl.load(plugins_dir=False, entry_points=False)["plane"],
        np.arange(scene.n)[:, None],
        normal=[0.0, 1.0, 0.0],
        offset=float(np.median(y)),
    )
    return scene


@pytest.mark.parametrize("threads", [2, THREADS])
@pytest.mark.parametrize("method", ["central", "symbolic"])
@pytest.mark.parametrize("scheme", ["colored", "jacobi"])
@pytest.mark.parametrize("build", [two_batches, three_types, a_serial_batch])
def test_a_plans_program_gives_the_bits_of_the_per_sweep_launches(monkeypatch, build, scheme, method, threads):
    """Several constraint types on a team: the plan's program module runs a whole ``project``
    and ``step`` in one launch per thread (the batches' functions in plan order), the bits of
    each type's walk launched sweep by sweep (``WHOLE_CALLS = False``)."""
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    runs = []
    for whole in (True, False):
        monkeypatch.setattr(WarpBackend, "WHOLE_CALLS", whole)
        scene = build(build_scene(distance, 3))
        solver = solver_with(
            monkeypatch,
            threads,
            scene,
            gradient=method,
            scheme=scheme,
            iterations=3,
            substeps=2,
            gravity=[0.0, -9.81, 0.0],
            damping=0.2,
        )
        backend = solver.backend
        assert len(backend.batches) == (3 if build is three_types else 2)
        assert any(db.serial for db in backend.batches) == (build is a_serial_batch and scheme == "colored")
        assert backend.whole_calls == whole
        launches = count_launches(monkeypatch, backend)
        history = solver.project(SWEEPS)
        positions = scene.positions.copy()
        if whole:
            assert launches == [1] * threads
        runs.append((positions, history, *stepped(solver, scene, [1 / 60, 1 / 30])))
    (x1, h1, *rest1), (x2, h2, *rest2) = runs
    assert np.array_equal(x1, x2) and h1 == h2 and len(h1) == SWEEPS and h1[0] > 0
    (sx1, v1, r1, l1), (sx2, v2, r2, l2) = rest1, rest2
    assert np.array_equal(sx1, sx2) and np.array_equal(v1, v2) and r1 == r2
    for a, b in zip(l1, l2):
        assert np.array_equal(a, b)


def stepped(solver: cl.Solver, scene: cl.Scene, dts: list[float]):
    """Positions, velocities, the seam's residuals after two single sweeps, and multipliers,
    after ``solver.step(dt)`` for each of ``dts``."""
    for dt in dts:
        solver.step(dt)
    seam = solver.backend
    seam.refresh(scene.inv_mass, 3600.0)
    residuals = []
    for _ in range(2):
        seam.sweep(scene.positions)
        residuals.append(seam.residual(scene.positions))
    return scene.positions.copy(), scene.velocities.copy(), residuals, [lam.copy() for lam in solver.lambdas]


def _in_a_thread(fn, seconds: float = 60.0):
    """``fn()`` on a daemon thread: the error it raised, or a failure if it hangs (a barrier
    nobody releases spins forever; the test must fail, not hang the suite)."""
    out: dict = {}

    def run():
        try:
            fn()
        except BaseException as exc:  # handed to the test
            out["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), "the team hung"
    return out.get("error")


@pytest.mark.parametrize("mode", ["one batch", "program", "per sweep"])
@pytest.mark.parametrize("failing", [0, 1])
def test_a_failing_thread_releases_the_others(monkeypatch, failing, mode):
    """A launch that raises on one thread (the caller's or a worker's) sets the barrier's abort
    flag: the others run through their remaining barriers, the error reaches the caller, the
    scene is restored, and the next projection is whole.  One batch, or two through the plan's
    program: the call's one launch fails; two launched per sweep: the third (a later sweep's)."""
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    build = (
        (lambda: build_scene(distance, 3)) if mode == "one batch" else (lambda: two_batches(build_scene(distance, 3)))
    )
    monkeypatch.setattr(WarpBackend, "WHOLE_CALLS", mode != "per sweep")
    scene = build()
    start = scene.positions.copy()
    solver = solver_with(monkeypatch, 2, scene, iterations=SWEEPS)
    backend = solver.backend
    assert backend.parties == 2 and backend.whole_calls == (mode != "per sweep")
    assert len(backend.walked) == (1 if mode == "one batch" else 2)
    cmd = backend._cmds[failing]["sweep"][0]
    launch = cmd.launch
    calls = {"n": 0}
    fail_at = 3 if mode == "per sweep" else 1

    def fails(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == fail_at:
            raise RuntimeError("a launch failed")
        return launch(*args, **kwargs)

    monkeypatch.setattr(cmd, "launch", fails)
    error = _in_a_thread(solver.project)
    assert isinstance(error, RuntimeError) and str(error) == "a launch failed"
    assert np.array_equal(scene.positions, start)
    history = solver.project()
    reference = build()
    assert history == solver_with(monkeypatch, 1, reference, iterations=SWEEPS).project()
    assert np.array_equal(scene.positions, reference.positions)


def test_shares_cover_every_block_once():
    for count in range(0, 12):
        for parties in range(1, 6):
            spans = [share(5, count, me, parties) for me in range(parties)]
            assert spans[0][0] == 5 and spans[-1][1] == 5 + count
            assert all(a[1] == b[0] for a, b in zip(spans, spans[1:]))
            sizes = [hi - lo for lo, hi in spans]
            assert max(sizes) - min(sizes) <= 1


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**32 - 1),
    threads=st.integers(2, 5),
    n=st.integers(2, 40),
    edges=st.integers(1, 120),
    scheme=st.sampled_from(["colored", "gauss-seidel"]),
)
def test_random_graphs_step_the_same_bits_on_any_team(monkeypatch, seed, threads, n, edges, scheme):
    """Random graphs of distance constraints (colors of every size, particles in many
    colors, pins, repeated edges) stepped on 1 and on 2-5 threads: the same bits."""
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    pairs = rng.integers(0, n, size=(edges, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    if not len(pairs):
        pairs = np.array([[0, 1]])
    inv_mass = np.where(rng.random(n) < 0.1, 0.0, rng.uniform(0.5, 2.0, n))
    rest = rng.uniform(0.5, 1.5, len(pairs))
    compliance = np.where(rng.random(len(pairs)) < 0.5, 0.0, 1e-4)
    runs = []
    for t in (1, threads):
        scene = cl.Scene(x.copy(), inv_mass=inv_mass)
        scene.add(distance, pairs, rest=rest, compliance=compliance)
        solver = solver_with(monkeypatch, t, scene, scheme=scheme, iterations=3, substeps=2, gravity=[0.0, -9.81, 0.0])
        solver.step(1 / 60)
        history = solver.project(4)
        runs.append((scene.positions.copy(), scene.velocities.copy(), history))
    assert np.array_equal(runs[0][0], runs[1][0])
    assert np.array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2]


def test_without_a_yield_function_the_barrier_only_spins(monkeypatch):
    """No ``sched_yield`` found (``yield_address() == 0``): waiting threads spin, and three of
    them on this machine's two cores still finish with the same bits."""
    from constraint_lab.solver.warp import backend as warp_backend

    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    monkeypatch.setattr(warp_backend, "yield_address", lambda: 0)
    scenes = [build_scene(distance, 3) for _ in range(2)]
    spinning = solver_with(monkeypatch, THREADS, scenes[0])
    assert spinning.backend.rec.team.yield_fn == 0 and spinning.backend.parties == THREADS
    assert spinning.project(SWEEPS) == solver_with(monkeypatch, 1, scenes[1]).project(SWEEPS)
    assert np.array_equal(scenes[0].positions, scenes[1].positions)


@pytest.mark.parametrize("whole", [True, False])
@pytest.mark.parametrize("threads", [1, 2])
def test_ctrl_c_stops_a_long_call_between_its_launches(monkeypatch, threads, whole):
    """A whole call is cut into launches of about ``SWEEP_WORK_PER_LAUNCH`` coordinate-sweeps
    (here 10 sweeps a launch; launched per sweep: one): Ctrl-C during a projection of a
    million sweeps stops every thread at the end of the launch it is in (the others see the
    abort flag), the scene keeps its positions, and the solver still works."""
    monkeypatch.setattr(WarpBackend, "WHOLE_CALLS", whole)
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    scene = build_scene(distance, 3)
    start = scene.positions.copy()
    solver = solver_with(monkeypatch, threads, scene)
    backend = solver.backend
    assert backend.whole_calls == whole and backend.parties == threads
    backend.SWEEP_WORK_PER_LAUNCH = 10 * backend.coordinates
    launches = count_launches(monkeypatch, backend)
    with ctrl_c_once(lambda: all(n >= 2 for n in launches)), pytest.raises(KeyboardInterrupt):
        solver.project(10**6)
    total = 10**5 if whole else 10**6
    assert all(1 < n < total for n in launches)  # every thread between two of its launches
    assert np.array_equal(scene.positions, start)
    reference = build_scene(distance, 3)
    assert solver.project(SWEEPS) == solver_with(monkeypatch, 1, reference).project(SWEEPS)
    assert np.array_equal(scene.positions, reference.positions)


@pytest.mark.parametrize(
    "pairs, scheme, tethers, expected",
    [
        (3000, "colored", False, 4),  # one color of 18,000 coordinates: as many threads as CPUs
        (200, "colored", False, 2),  # 1,200 coordinates, one launch per call: two
        (150, "colored", False, 1),  # 900: one
        (3000, "jacobi", False, 4),  # Jacobi too: each instance's corrections summed by coordinate
        (3000, "gauss-seidel", False, 4),  # disjoint pairs: one run, one block, split like a color
        (400, "colored", True, 4),  # two constraint types: 2,400 per block, the plan's program, four
        (400, "gauss-seidel", True, 4),  # Gauss-Seidel's two batches (one run each): the plan's program too
    ],
)
def test_the_backend_counts_the_coordinates_of_an_average_block(monkeypatch, pairs, scheme, tethers, expected):
    """The automatic count (no variable): blocks weighed by coordinates, instances x arity x d
    (a 3D distance constraint has 6), against ``MIN_SHARE_WHOLE_CALL`` (one launch per call) or
    ``MIN_SHARE`` (launched per sweep: ``test_many_batches_are_launched_sweep_by_sweep``) and
    the CPUs."""
    monkeypatch.delenv(THREADS_ENV, raising=False)
    monkeypatch.setattr(cpu_team, "usable_cpus", lambda: 4)
    stdlib = cl.load(plugins_dir=False, entry_points=False)
    scene = cl.Scene(np.random.default_rng(1).normal(size=(2 * pairs, 3)))
    pairs_of = np.arange(2 * pairs).reshape(pairs, 2)  # disjoint: one color
    scene.add(stdlib["distance"], pairs_of)
    if tethers:
        scene.add(stdlib["tether"], pairs_of, max_length=10.0)  # a batch of its own, one color
    backend = cl.Solver(scene, scheme=scheme, backend="warp", device="cpu").backend
    # (several types: one launch per call too, through the plan's program)
    assert backend.parties == expected and backend.whole_calls


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5", "1025", "100000000"])
def test_a_bad_thread_count_is_one_sentence_naming_the_variable(monkeypatch, value):
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    monkeypatch.setenv(THREADS_ENV, value)
    before = threading.active_count()
    with pytest.raises(
        cl.SceneError,
        match=rf"^CONSTRAINT_LAB_WARP_THREADS must be a whole number "
        rf"of threads from 1 to 1024, got '{value}'$",
    ):
        cl.Solver(build_scene(distance, 3), backend="warp", device="cpu")
    assert threading.active_count() == before  # refused before any thread starts


def test_serial_batches_do_not_count_and_blocks_are_averaged(monkeypatch):
    """Serial Gauss-Seidel's batches walk on one thread: they add no block to the average;
    a colored batch's average block is its coordinates over its colors."""
    monkeypatch.delenv(THREADS_ENV, raising=False)
    monkeypatch.setattr(cpu_team, "usable_cpus", lambda: 8)
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    n = 1200
    scene = cl.Scene(np.random.default_rng(2).normal(size=(n, 3)))
    chain = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)  # two colors of ~600
    scene.add(distance, chain)
    colored = cl.Solver(scene, backend="warp", device="cpu").backend
    blocks = [count for db in colored.batches for _, count in db.blocks]
    assert len(blocks) == 2 and thread_count(6 * sum(blocks) / 2, whole_calls=True) == colored.parties == 6
    assert cl.Solver(scene, scheme="gauss-seidel", backend="warp", device="cpu").backend.parties == 1


def test_jacobi_on_a_team_sums_like_one_thread_of_atomic_adds(monkeypatch):
    """The A/B check of the CPU Jacobi: each instance stores its own corrections and a gather
    sums them per coordinate in instance order; the block kernel's atomic adds (CUDA's path,
    plain adds on the CPU, one thread) into a per-coordinate accumulator, then applied, must
    give the same bits -- two constraint types (two batches), particles shared by many
    instances, relaxation factors below 1."""
    stdlib = cl.load(plugins_dir=False, entry_points=False)
    scene = build_scene(stdlib["distance"], 3)
    n = scene.n
    scene.add(stdlib["tether"], [[1, n - 1], [2, n - 2], [1, n - 2]], max_length=0.5)
    backend = solver_with(monkeypatch, THREADS, scene, scheme="jacobi").backend
    assert backend.parties == THREADS
    backend.refresh(scene.inv_mass, 3600.0)
    x = scene.positions.copy()
    by_atomics = x.copy()
    backend._put(backend.x, x)
    acc = wp.zeros(x.size, dtype=wp.float64, device="cpu")
    solve = solve_struct(3, wp.float64)()
    solve.pos, solve.inv_mass, solve.inv_dt2, solve.rel = backend.points, backend.inv_mass, 3600.0, backend.rel
    solve.scaled, solve.acc = 1, acc
    for db in backend.batches:
        b = db.struct(wp, "cpu", 0, 1)
        for offset, count in db.blocks:
            wp.launch(block_kernel(db.kind, "central"), dim=count, inputs=[1, offset, b, solve], device="cpu")
    by_atomics += acc.numpy().reshape(x.shape)
    lam_atomics = [db.lam.numpy().copy() for db in backend.batches]
    backend.reset()
    backend.sweep(x)  # the team's gather
    assert np.array_equal(x, by_atomics) and not np.array_equal(x, scene.positions)
    for db, lam in zip(backend.batches, lam_atomics):
        assert np.array_equal(db.lam.numpy(), lam)


def test_simulate_says_how_many_threads_ran(tmp_path, monkeypatch, capsys):
    """``simulate --backend warp`` names a team of more than one in its summary, and the
    trajectory's settings record the count (1 on numpy); the positions are one thread's."""
    import json

    from constraint_lab.cli.main import main

    monkeypatch.chdir(tmp_path)
    base = ["--no-entry-points", "simulate", "chain", "--frames", "4", "--backend", "warp", "--device", "cpu"]
    monkeypatch.setenv(THREADS_ENV, "2")
    assert main([*base, "--out", "team.npz"]) == 0
    assert "warp backend on cpu (2 threads); final residual" in capsys.readouterr().out
    monkeypatch.setenv(THREADS_ENV, "1")
    assert main([*base, "--out", "one.npz"]) == 0
    assert "warp backend on cpu; final residual" in capsys.readouterr().out
    with np.load(tmp_path / "team.npz") as a, np.load(tmp_path / "one.npz") as b:
        assert json.loads(str(a["settings"]))["threads"] == 2 and json.loads(str(b["settings"]))["threads"] == 1
        assert np.array_equal(a["positions"], b["positions"])
    assert cl.simulate("chain", frames=2).settings["threads"] == 1  # numpy


def test_two_python_threads_driving_teams_take_turns(monkeypatch):
    """Two solvers with teams of two, stepped from two Python threads at once: the process's
    one team runs one program at a time, and both finish with the bits each gets alone."""
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    alone, scenes, solvers = [], [], []
    for seed in (3, 4):
        for target in (alone, scenes):
            scene = build_scene(distance, 3, seed=seed)
            target.append(scene)
        solvers.append(solver_with(monkeypatch, 2, scenes[-1], substeps=2, gravity=[0.0, -9.81, 0.0]))
    for scene in alone:
        s = solver_with(monkeypatch, 2, scene, substeps=2, gravity=[0.0, -9.81, 0.0])
        for _ in range(20):
            s.step(1 / 60)

    def run(solver):
        for _ in range(20):
            solver.step(1 / 60)

    threads = [threading.Thread(target=run, args=(s,), daemon=True) for s in solvers]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
        assert not t.is_alive(), "the teams deadlocked"
    for a, b in zip(alone, scenes):
        assert np.array_equal(a.positions, b.positions)


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_the_cuda_plan_run_on_the_cpu_device_gives_the_teams_bits(monkeypatch, scheme):
    """No GPU here, but the CUDA plan is plain Warp kernels too: one launch per color, Jacobi's
    atomic adds and apply, the residual's atomic max, one device thread per coordinate for
    the prediction and the velocities.  Run on the CPU device (one host thread: its atomics
    are exact there) it must give the bits of the CPU team -- every host-side line of the
    CUDA path (what it records, sets and reads back) is tested although no CUDA device is."""

    stdlib = cl.load(plugins_dir=False, entry_points=False)
    runs = []
    for cuda_plan in (False, True):
        if cuda_plan:
            monkeypatch.setattr(WarpBackend, "_walks_on_host", staticmethod(lambda device: False))
        scene = two_batches(build_scene(stdlib["distance"], 3))
        solver = solver_with(
            monkeypatch, THREADS, scene, scheme=scheme, iterations=3, substeps=2, gravity=[0.0, -9.81, 0.0], damping=0.2
        )
        assert solver.backend.parties == (1 if cuda_plan else THREADS)
        for _ in range(3):
            solver.step(1 / 60)
        history = solver.project(SWEEPS)
        seam = solver.backend
        seam.refresh(scene.inv_mass, 900.0)
        seam.sweep(scene.positions)
        runs.append(
            (
                scene.positions.copy(),
                scene.velocities.copy(),
                history,
                seam.residual(scene.positions),
                [lam.copy() for lam in solver.lambdas],
            )
        )
    (x1, v1, h1, r1, l1), (x2, v2, h2, r2, l2) = runs
    assert np.array_equal(x1, x2) and np.array_equal(v1, v2)
    assert h1 == h2 and r1 == r2 > 0
    for a, b in zip(l1, l2):
        assert np.array_equal(a, b)


def test_the_gauge_switches_between_the_team_and_one_thread_with_the_same_bits(monkeypatch):
    """Without the thread variable, a solver's calls run on the team or on one thread as its
    gauge picks (the time decides; here the picks alternate): every call gives the bits of
    a solver on one thread, projection and step alike."""
    monkeypatch.delenv(THREADS_ENV, raising=False)
    monkeypatch.setattr(cpu_team, "usable_cpus", lambda: 2)
    picks = iter([2, 1, 1, 2, 1, 2, 2, 1] * 4)
    monkeypatch.setattr(cpu_team.Gauge, "next", lambda self: next(picks))
    scenes = [build_scene(STDLIB["distance"], 3, instances=400) for _ in range(2)]
    gauged = cl.Solver(scenes[0], backend="warp", device="cpu", gravity=(0.0, -9.81, 0.0))
    assert gauged.backend.parties == 2 and gauged.backend.gauge is not None
    monkeypatch.setenv(THREADS_ENV, "1")
    alone = cl.Solver(scenes[1], backend="warp", device="cpu", gravity=(0.0, -9.81, 0.0))
    assert alone.backend.gauge is None and alone.backend.parties == 1
    used = set()
    for k in range(8):
        if k % 2:
            assert gauged.project(3) == alone.project(3)
        else:
            gauged.step(1 / 60)
            alone.step(1 / 60)
        used.add(gauged.backend.rec.parties)
        assert np.array_equal(scenes[0].positions, scenes[1].positions), k
        assert np.array_equal(scenes[0].velocities, scenes[1].velocities), k
    assert used == {1, 2}
