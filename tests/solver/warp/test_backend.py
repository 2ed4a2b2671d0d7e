"""The Warp backend reproduces the numpy backend (the reference) to rounding.

Every standard constraint, every scheme, every gradient method both backends have: the same
scene projected 15 sweeps on each must end within ``1e-9`` of the scene's size; time steps
(gravity, damping, substeps, pins) likewise.  Plus the XPBD hanging spring on Warp, the refusals
(an untraceable constraint, complex step, an unknown device) and the CUDA device when there is
one.  Warp compiles each kernel once per machine (Warp's kernel cache); the solvers are shared
by the tests of a module, so the whole file costs a few compiles.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from solver_cases import check_a_box_row_that_pushed_lets_go

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.harness.sampling import draw_samples
from constraint_lab.solver import SCHEMES

wp = pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")  # with -n --dist loadgroup one worker compiles
# the Warp modules (once each) instead of every worker compiling all of them at once
from warp_cases import (  # noqa: E402  (needs warp)
    CASES,
    FORWARD_TOLERANCE,
    STDLIB,
    SWEEPS,
    TOLERANCE,
    WARP_METHODS,
    build_scene,
    case_id,
    needs_cuda,
    size_of,
)

from constraint_lab.solver.warp import WarpBackend  # noqa: E402


@pytest.fixture(scope="module")
def compiled(request):
    """Warm the module of every case the selected tests use, once (a compile on the first run
    on a machine, then Warp's cache), so the parametrized tests below only launch.  A ``-k``
    selection compiles only its own cases (the mutation subsets of the Warp wing: each
    mutant of the generated source recompiles what it warms)."""
    used = {
        id(item.callspec.params["case"])
        for item in request.session.items
        if "case" in getattr(getattr(item, "callspec", None), "params", {})
    }
    for case in CASES:
        if id(case) in used:
            cl.Solver(build_scene(*case), backend="warp", device="cpu")
    return True


@pytest.mark.parametrize("method", WARP_METHODS)
@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_projection_matches_numpy(compiled, case, scheme, method):
    c, d = case
    a, b = build_scene(c, d), build_scene(c, d)
    ha = cl.Solver(a, gradient=method, scheme=scheme).project(SWEEPS)
    sb = cl.Solver(b, gradient=method, scheme=scheme, backend="warp", device="cpu")
    start = b.positions.copy()
    hb = sb.project(SWEEPS)
    scale = size_of(a) * (FORWARD_TOLERANCE if method == "forward" else TOLERANCE)
    assert np.all(np.isfinite(b.positions))
    assert np.max(np.abs(a.positions - b.positions)) <= scale
    np.testing.assert_allclose(hb, ha, rtol=1e-6, atol=scale)
    assert not np.array_equal(b.positions, start)  # it projected something


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_steps_match_numpy(compiled, scheme):
    """Gravity, damping, substeps, pins and the velocity update, on two constraint types at
    once; multipliers too."""
    stdlib = cl.load(plugins_dir=False, entry_points=False)
    scenes = []
    for _ in range(2):
        scene = build_scene(stdlib["distance"], 3)
        n = scene.n
        scene.add(stdlib["tether"], [[1, n - 1], [2, n - 2]], max_length=0.5)
        scenes.append(scene)
    a, b = scenes
    kw = dict(scheme=scheme, iterations=5, substeps=3, gravity=[0.0, -9.81, 0.0], damping=0.3)
    sa, sb = cl.Solver(a, **kw), cl.Solver(b, backend="warp", device="cpu", **kw)
    for frame in range(4):
        sa.step(1 / 60)
        sb.step(1 / 60)
        if frame == 1:  # a user's edit between steps is honoured
            for s in (a, b):
                s.positions[3] += 0.01
                s.velocities[4] = 0.5
    scale = size_of(a)
    assert np.max(np.abs(a.positions - b.positions)) <= TOLERANCE * scale
    assert np.max(np.abs(a.velocities - b.velocities)) <= TOLERANCE * scale * 60
    for la, lb in zip(sa.lambdas, sb.lambdas):
        np.testing.assert_allclose(lb, la, rtol=1e-6, atol=1e-12)
    assert b.positions[0].tolist() == a.positions[0].tolist()  # the pin


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_the_seam_call_by_call_matches_numpy(compiled, scheme):
    """The backend seam one call at a time, as a caller that drives it sweep by sweep does:
    ``refresh``, then ``sweep`` and ``residual`` in turn, numpy's backend beside it.  ``1/h^2``
    falls and rises between refreshes (a longer, then a shorter time step): the compliance
    term of the recorded launches follows both ways."""
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    a, b = build_scene(distance, 3), build_scene(distance, 3)
    on_numpy = cl.Solver(a, scheme=scheme).backend
    on_warp = cl.Solver(b, scheme=scheme, backend="warp", device="cpu").backend
    scale = TOLERANCE * size_of(a)
    # a projection of several sweeps first: the residual history then has more than one slot
    # (residual() must write and read the same one)
    on_numpy.project(a.positions, a.inv_mass, 3, 3600.0)
    on_warp.project(b.positions, b.inv_mass, 3, 3600.0)
    for inv_dt2 in (3600.0, 900.0, 14400.0):
        on_numpy.refresh(a.inv_mass, inv_dt2)
        on_warp.refresh(b.inv_mass, inv_dt2)
        for _ in range(3):
            on_numpy.sweep(a.positions)
            on_warp.sweep(b.positions)
            assert np.max(np.abs(a.positions - b.positions)) <= scale
            expected = on_numpy.residual(a.positions)
            assert expected > 0
            assert on_warp.residual(b.positions) == pytest.approx(expected, rel=1e-6, abs=1e-12)
            assert on_warp.residual(a.positions) == pytest.approx(expected, rel=1e-12, abs=1e-15)
        for la, lb in zip(on_numpy.lambdas(), on_warp.lambdas()):
            np.testing.assert_allclose(lb, la, rtol=1e-6, atol=1e-12)


@cl.constraint(arity=2)
def unit_link(a, b):
    """A user's constraint with no params (the standard library's all have some)."""
    return ops.norm(b - a) - 1.0


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_a_constraint_without_params_matches_numpy(compiled, scheme):
    """No params: the kernels still take a params array (one unused slot per instance)."""
    rng = np.random.default_rng(2)
    scenes = []
    for _ in range(2):
        scene = cl.Scene(rng.normal(size=(6, 3)) if not scenes else scenes[0].positions.copy())
        scene.add(unit_link, [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0]], compliance=1e-4)
        scenes.append(scene)
    a, b = scenes
    start = b.residual()
    cl.Solver(a, scheme=scheme).project(SWEEPS)
    cl.Solver(b, scheme=scheme, backend="warp", device="cpu").project(SWEEPS)
    assert np.max(np.abs(a.positions - b.positions)) <= TOLERANCE * size_of(a)
    assert b.residual() < 0.1 * start  # it projected


def test_serial_runs_are_walked_by_one_thread_in_their_order(compiled):
    """Gauss-Seidel's blocks are runs of instances that share no particle, of every length
    here: Warp walks such a batch in one thread (one launch, the exact order) -- and a batch
    that is one run is one parallel launch -- with numpy's positions."""
    stdlib = cl.load(plugins_dir=False, entry_points=False)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(8, 2))
    scenes = []
    for _ in range(2):
        scene = cl.Scene(x.copy(), inv_mass=np.r_[0.0, np.ones(7)])
        scene.add(stdlib["distance"], [[0, 1], [2, 3], [3, 4], [5, 6], [1, 7], [6, 7]], rest=1.0, compliance=1e-5)
        scene.add(stdlib["distance"], [[0, 2], [4, 6], [1, 3], [5, 7]], rest=1.5)  # one run
        scenes.append(scene)
    a, b = scenes
    start = a.residual()
    cl.Solver(a, scheme="gauss-seidel").project(SWEEPS)
    warp = cl.Solver(b, scheme="gauss-seidel", backend="warp", device="cpu")
    assert [[len(blk) for blk in batch.blocks] for batch in warp.plan.batches] == [[2, 3, 1], [4]]
    assert [db.serial for db in warp.backend.batches] == [True, False]
    # the colored scheme's blocks are colors, not runs of the batch order: one launch each
    assert [db.serial for db in cl.Solver(b, backend="warp", device="cpu").backend.batches] == [False]
    warp.project(SWEEPS)
    assert np.max(np.abs(a.positions - b.positions)) <= TOLERANCE * size_of(a)
    assert a.residual() < 0.1 * start and np.abs(b.positions - x).max() > 0.1  # it projected


def test_damping_that_underflows_the_decay_to_zero_matches_numpy(compiled):
    """``exp(-damping h)`` underflows to exactly 0 at damping 1e5: the old velocity is gone
    on both backends (the device multiplies by the decay whenever it is not 1)."""
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    a, b = build_scene(distance, 3), build_scene(distance, 3)
    for scene in (a, b):
        scene.velocities[...] = 3.0
    kw = dict(iterations=4, gravity=[0.0, -9.81, 0.0], damping=1e5)
    cl.Solver(a, **kw).step(1 / 60)
    cl.Solver(b, backend="warp", device="cpu", **kw).step(1 / 60)
    assert np.max(np.abs(a.velocities - b.velocities)) <= TOLERANCE * size_of(a) * 60
    assert np.max(np.abs(a.positions - b.positions)) <= TOLERANCE * size_of(a)


@pytest.mark.parametrize("scheme", ["gauss-seidel", "colored"])
def test_a_box_row_that_pushed_lets_go_on_warp(compiled, scheme):
    """The hand-computed case of ``solver_cases`` on Warp: the box's x row
    pushes the point in (lam_x = 0.625 / 1.5^2), an attachment pulls it to x = 0.5 inside,
    and in the next sweep the clamp takes the push back exactly (lam_x = 0).  Without the
    ``lam >= 0`` clamp of the vector kernel the box would keep pulling the point to its wall
    (the random scenes never make a clamp bind within 15 sweeps)."""
    check_a_box_row_that_pushed_lets_go(
        cl.load(plugins_dir=False, entry_points=False), scheme=scheme, backend="warp", device="cpu"
    )


@cl.constraint(arity=2)
def quiet_link(a, b):
    """A module of its own, loaded by one test only."""
    return ops.norm(b - a) - 0.75


def test_loading_a_module_prints_nothing(compiled, capfd):
    """Warp's per-module load lines ("Module ... load on device 'cpu' took ...") are for
    Warp's own users: a solver built on Warp says nothing on stdout (the CLI's output is the
    user's)."""
    scene = cl.Scene(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    scene.add(quiet_link, [[0, 1]])
    capfd.readouterr()
    cl.Solver(scene, backend="warp", device="cpu").project(2)
    assert capfd.readouterr().out == ""
    assert abs(scene.residual()) < 1e-9


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_the_scalar_clamp_binds_only_for_inequalities_on_warp(compiled, scheme):
    """The scalar kernel's ``lam >= 0`` clamp, where it binds: a tether that pulled a point
    in lets go once an attachment holds the point inside its length (its multiplier back to 0),
    while an equality's multiplier keeps its sign (a stretched distance pulls its points
    together, lam < 0).  Against numpy, sweep by sweep."""
    stdlib = cl.load(plugins_dir=False, entry_points=False)

    def scene():
        s = cl.Scene(
            [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [5.0, 0.0, 0.0], [6.5, 0.0, 0.0]], inv_mass=[0.0, 1.0, 1.0, 1.0]
        )
        s.add(stdlib["tether"], [[0, 1]], max_length=1.5)
        s.add(stdlib["attachment"], [[1]], target=[[1.0, 0.0, 0.0]])
        s.add(stdlib["distance"], [[2, 3]], rest=1.0)
        return s

    for sweeps in (1, 2, 5):  # from the same start each time
        a, b = scene(), scene()
        on_numpy = cl.Solver(a, scheme=scheme)
        on_warp = cl.Solver(b, scheme=scheme, backend="warp", device="cpu")
        np.testing.assert_allclose(on_warp.project(sweeps), on_numpy.project(sweeps), rtol=1e-9, atol=1e-12)
        assert np.max(np.abs(a.positions - b.positions)) <= TOLERANCE * size_of(a)
        tether, _, distance = on_warp.lambdas
        assert distance[0] < 0, sweeps
        if sweeps == 1:
            assert tether[0] > 0  # it pulls
        elif sweeps == 5 and scheme != "jacobi":  # it has let go (Jacobi only approaches 0)
            assert tether[0] == 0.0, tether


G = 9.81


def test_hanging_spring_settles_at_m_g_alpha_on_warp(compiled):
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    alpha, mass, dt, substeps = 1e-3, 2.0, 1 / 60, 2
    scene = cl.Scene([[0.0, 0.0], [0.0, -1.0]], inv_mass=[0.0, 1.0 / mass])
    scene.add(distance, [[0, 1]], compliance=alpha)
    solver = cl.Solver(
        scene, iterations=20, substeps=substeps, gravity=[0.0, -G], damping=2.0, backend="warp", device="cpu"
    )
    for _ in range(600):
        solver.step(dt)
    extension = -scene.positions[1, 1] - 1.0
    assert extension == pytest.approx(mass * G * alpha, rel=1e-3)
    h = dt / substeps
    assert -solver.lambdas[0][0] / h**2 == pytest.approx(mass * G, rel=1e-3)


@cl.constraint(arity=2, dims=(2,))
def hypot_link(a, b, rest):
    """numpy's hypot: runs on float batches, rejects sympy symbols (cannot be traced)."""
    u = b - a
    return np.hypot(u[..., 0], u[..., 1]) - rest


def test_untraceable_is_refused_when_the_solver_is_built():
    scene = cl.Scene([[0.0, 0.0], [1.0, 0.0]])
    scene.add(hypot_link, [[0, 1]], rest=0.5)
    before = scene.positions.copy()
    with pytest.raises(
        cl.NotTraceable,
        match=r"constraint 'hypot_link' cannot be traced.*numpy "
        r"or math call that rejects symbols.*numpy backend "
        r"\(backend='numpy'\) runs this constraint",
    ):
        cl.Solver(scene, backend="warp", device="cpu")
    assert np.array_equal(scene.positions, before)
    cl.Solver(scene).project(3)  # numpy runs it


def test_complex_step_is_a_clear_error():
    scene = cl.Scene([[0.0, 0.0], [1.0, 0.0]])
    scene.add(cl.load(plugins_dir=False, entry_points=False)["distance"], [[0, 1]])
    with pytest.raises(
        ValueError,
        match=r"gradient 'complex' is not available on the warp "
        r"backend \(Warp has no complex type; choose from forward, "
        r"central, richardson.*symbolic, or use backend='numpy'\)",
    ):
        cl.Solver(scene, gradient="complex", backend="warp", device="cpu")


def test_unknown_device_is_a_clear_error():
    scene = cl.Scene([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match=r"solver device 'cuda:7' is not a Warp device here"):
        cl.Solver(scene, backend="warp", device="cuda:7")


def _grid_scene(n: int) -> cl.Scene:
    """An n x n 3D cloth of structural distance constraints, perturbed, one corner pinned."""
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2).astype(float)
    x = np.concatenate([g, np.zeros((len(g), 1))], axis=1)
    x += np.random.default_rng(0).normal(scale=0.05, size=x.shape)
    inv_mass = np.ones(len(x))
    inv_mass[0] = 0.0
    scene = cl.Scene(x, inv_mass=inv_mass)
    idx = np.arange(n * n).reshape(n, n)
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    scene.add(distance, np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1), compliance=1e-6)
    scene.add(distance, np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1))
    return scene


@pytest.mark.parametrize("threads", ["1", "2"])
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_sweeps_and_steps_allocate_nothing_on_warp(scheme, threads, monkeypatch):
    """Issue 12's "no per-sweep allocation": once a solver has run its longest call, a call
    allocates no Warp memory (the scene's numpy arrays are copied in and out through views),
    and ten times the sweeps or the steps retain no more Python memory (the per-sweep launches
    of one thread and of a team, the whole calls, Jacobi's gather and the residual history
    included).  The peak is not compared: a returned history holds a float per sweep, and
    Warp leaves each launch's ctypes arguments to the garbage collector."""
    import gc
    import tracemalloc

    from constraint_lab.solver.cpu_team import THREADS_ENV

    monkeypatch.setenv(THREADS_ENV, threads)
    scene = _grid_scene(12)
    solver = cl.Solver(
        scene,
        backend="warp",
        device="cpu",
        scheme=scheme,
        substeps=2,
        iterations=3,
        gravity=(0.0, 0.0, -9.8),
        damping=0.1,
    )
    assert solver.backend.parties == int(threads)
    created = []
    original = wp.array.__init__

    def counting(self, *args, **kwargs):
        original(self, *args, **kwargs)
        if self.deleter is not None:  # owns memory (a view of the caller's numpy array does not)
            created.append(self.shape)

    def measured(call):
        created.clear()
        gc.collect()
        tracemalloc.start()
        call()
        gc.collect()  # a launch's ctypes arguments are Warp's cyclic garbage, freed by the collector
        retained = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        return len(created), retained

    solver.project(4000)  # the longest call first: the residual history is sized once
    for _ in range(1000):  # and long enough for numpy's and ctypes' own bounded caches to fill
        solver.step(1 / 60)
    monkeypatch.setattr(wp.array, "__init__", counting)
    for call, few_call, many_call in [
        ("project", lambda: solver.project(400), lambda: solver.project(4000)),
        ("step", lambda: [solver.step(1 / 60) for _ in range(100)], lambda: [solver.step(1 / 60) for _ in range(1000)]),
    ]:
        few, many = measured(few_call), measured(many_call)
        assert few[0] == many[0] == 0, (call, scheme, threads, few, many)
        # 3,600 more sweeps or 900 more steps: under 7 bytes a sweep, 28 a step.  Not 0: what
        # a call replaces (a block's refreshed factors, Warp's view of a numpy array) is
        # traced in one measurement and not the other, and other threads' allocations (such
        # as pytest-xdist's) are traced too -- up to 16 KiB apart, measured
        assert many[1] <= few[1] + 24576, (call, scheme, threads, few, many)
    assert np.isfinite(scene.positions).all()


def test_empty_scene_and_zero_iterations(compiled):
    scene = cl.Scene(np.zeros((0, 3)))
    solver = cl.Solver(scene, backend="warp", device="cpu")
    assert solver.project(3) == [0.0, 0.0, 0.0]
    solver.step(0.1)
    c, d = CASES[0]
    scene = build_scene(c, d)
    before = scene.positions.copy()
    assert cl.Solver(scene, backend="warp", device="cpu").project(0) == []
    assert np.array_equal(scene.positions, before)


@needs_cuda
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_cuda_matches_cpu(compiled, scheme):
    """The same kernels on a CUDA device (skipped without one)."""
    c, d = CASES[0]
    a, b = build_scene(c, d), build_scene(c, d)
    cl.Solver(a, scheme=scheme, backend="warp", device="cpu").project(SWEEPS)
    cl.Solver(b, scheme=scheme, backend="warp", device="cuda").project(SWEEPS)
    assert np.max(np.abs(a.positions - b.positions)) <= TOLERANCE * size_of(a)


def test_simulate_command_runs_on_warp(compiled, tmp_path, monkeypatch, capsys):
    """``constraint-lab simulate SCENE --backend warp --device cpu``: the numpy trajectory."""
    from constraint_lab.cli.main import main

    monkeypatch.chdir(tmp_path)
    base = ["--no-entry-points", "simulate", "chain", "--frames", "4"]
    assert main([*base, "--out", "numpy.npz"]) == 0
    assert main([*base, "--out", "warp.npz", "--backend", "warp", "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "central gradient, colored, warp backend on cpu; final residual" in out
    with np.load(tmp_path / "numpy.npz") as a, np.load(tmp_path / "warp.npz") as b:
        assert np.max(np.abs(a["positions"] - b["positions"])) <= TOLERANCE
    assert main([*base, "--device", "cpu"]) == 2  # the numpy backend runs on the host
    assert "solver device must be None" in capsys.readouterr().err


def test_simulate_says_building_the_solver_compiles_on_warp(compiled):
    """Building a Warp solver compiles its kernels (seconds per constraint, once per machine):
    the progress says so before it instead of sitting silent; numpy's does not.  A build that
    fails ends the line."""
    registry = cl.load(plugins_dir=False, entry_points=False)
    calls = {}
    for backend in ("numpy", "warp"):
        seen = calls[backend] = []
        cl.simulate(
            "chain",
            3,
            backend=backend,
            registry=registry,
            progress=lambda done, total, label: seen.append((done, total, label)),
        )
    assert calls["numpy"] == [(1, 2, "frames"), (2, 2, "frames"), (3, 3, "")]
    building = (0, 2, "building the warp solver (its kernels compile the first time on a machine)")
    assert calls["warp"] == [building, *calls["numpy"]]
    seen = []
    with pytest.raises(cl.SceneError, match="complex"):
        cl.simulate(
            "chain",
            3,
            backend="warp",
            gradient="complex",
            registry=registry,
            progress=lambda done, total, label: seen.append((done, total, label)),
        )
    assert seen == [building, (1, 1, "")]


def test_harness_coupled_rates_on_warp(compiled):
    """The harness's coupled-system run takes the backend; complex step is left out there."""
    from constraint_lab.harness import convergence

    c = cl.load(plugins_dir=False, entry_points=False)["distance"]
    s = draw_samples(c, 3, 24, 5)
    on_numpy = convergence.coupled_rates(c, s, ["central", "complex"], 5)
    on_warp = convergence.coupled_rates(c, s, ["central", "complex"], 5, backend="warp", device="cpu")
    assert set(on_warp) == {"central"}
    np.testing.assert_allclose(
        on_warp["central"]["coupled_history"], on_numpy["central"]["coupled_history"], rtol=1e-6, atol=1e-12
    )


@pytest.mark.parametrize("method", WARP_METHODS)
def test_degenerate_instances_are_skipped_as_on_numpy(compiled, method):
    """Coincident points (zero gradient), an all-pinned instance and a scene far from the
    origin: nothing non-finite enters the positions, and warp still agrees with numpy (the FD
    step is relative to the configuration, not to its distance from the origin)."""
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    rng = np.random.default_rng(11)
    x = rng.normal(size=(8, 3)) + 1e6
    x[1] = x[0]  # coincident
    scenes = []
    for _ in range(2):
        scene = cl.Scene(x.copy(), inv_mass=[1, 1, 0, 0, 1, 1, 1, 1])
        scene.add(distance, [[0, 1], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [1, 7]], rest=0.8)
        scenes.append(scene)
    a, b = scenes
    cl.Solver(a, gradient=method).project(SWEEPS)
    cl.Solver(b, gradient=method, backend="warp", device="cpu").project(SWEEPS)
    assert np.all(np.isfinite(b.positions))
    assert np.array_equal(b.positions[2:4], x[2:4])  # the all-pinned instance never moves
    tol = (FORWARD_TOLERANCE if method == "forward" else TOLERANCE) * size_of(a)
    assert np.max(np.abs(a.positions - b.positions)) <= tol


def test_missing_warp_is_a_clear_error(monkeypatch):
    """Without Warp importable, backend='warp' says how to install it (one sentence)."""
    import sys

    monkeypatch.setitem(sys.modules, "warp", None)  # `import warp` now raises ImportError
    scene = cl.Scene([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(
        ValueError,
        match=r"solver backend 'warp' needs NVIDIA Warp, which is not "
        r"importable .*pip install 'constraint-lab\[warp\]'",
    ):
        cl.Solver(scene, backend="warp")


def test_every_real_method_of_the_table_runs_on_warp():
    """The parametrized comparisons above cover ``WarpBackend.GRADIENTS``: every method of the
    table except complex step must be there (a method added to the table without its kernel
    would otherwise drop out of them silently)."""
    from constraint_lab.gradients import METHODS

    assert set(WARP_METHODS) == set(METHODS) - {"complex"}


def test_a_method_registered_with_its_device_combine_runs_on_warp():
    """A new FD method is its table entry and its combine function, numpy's and the
    device's (both in ``gradients/quotients.py``'s style): nothing in the Warp wing names it,
    yet the backend runs it and agrees with numpy."""
    from constraint_lab.gradients import METHODS, Method, quotients
    from constraint_lab.gradients.steps import EPS

    def backward(f0, fv, taken, h):
        return f0, quotients.quotient(f0, fv[0], -taken[0])

    def backward_on_device(wp, F, quotient, eps):
        @wp.func
        def backward_combine(f0: Any, v: Any, t: Any):
            return quotient(f0, v[0], -t[0])

        return backward_combine

    METHODS.register(
        Method(
            "backward",
            "backward differences",
            color="#8c564b",
            marker="v",
            base=True,
            offsets=(-1.0,),
            weights=(-1.0,),
            base_weight=1.0,
            default_step=EPS**0.5,
            order=1,
            error_limit=1e-5,
            combine=backward,
            device_combine=backward_on_device,
        )
    )
    try:
        assert "backward" in WarpBackend.GRADIENTS
        c = STDLIB["distance"]
        a, b = build_scene(c, 3), build_scene(c, 3)
        cl.Solver(a, gradient="backward").project(SWEEPS)
        cl.Solver(b, gradient="backward", backend="warp", device="cpu").project(SWEEPS)
        assert np.max(np.abs(a.positions - b.positions)) <= FORWARD_TOLERANCE * size_of(a)
        assert not np.array_equal(b.positions, build_scene(c, 3).positions)
    finally:
        METHODS.unregister("backward")


@pytest.mark.parametrize("gradient", ["central", "symbolic"])
def test_a_tiny_system_is_projected_on_warp_like_a_unit_one(compiled, gradient):
    """2D triangles of size 1e-152 (signed areas ~1e-304, ``|grad C|^2 ~ 1e-304``; 2D, whose
    area is a polynomial: the 3D norm would underflow): a zero gradient is relative to ``C``
    and the length scale (``kernel.zero_gradient``), not an absolute floor, so the device
    projects them as numpy does -- the unit scene's corrections scaled back."""
    area = STDLIB["area"]
    rng = np.random.default_rng(5)
    x = rng.normal(size=(9, 2))
    tris = np.arange(9).reshape(3, 3)
    u, v = x[1::3] - x[0::3], x[2::3] - x[0::3]
    rest = 0.5 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]) * 1.2
    moved = []
    for scale, backend in [(1.0, "numpy"), (1e-152, "numpy"), (1e-152, "warp")]:
        scene = cl.Scene(x * scale)
        scene.add(area, tris, rest=rest * scale**2)
        on_device = {"device": "cpu"} if backend == "warp" else {}
        cl.Solver(scene, gradient=gradient, backend=backend, **on_device).project(3)
        moved.append((scene.positions - x * scale) / scale)
    unit, tiny, on_warp = moved
    assert np.max(np.abs(unit)) > 1e-3  # the areas grow by 20 %: the points move
    np.testing.assert_allclose(tiny, unit, rtol=0, atol=1e-9)
    np.testing.assert_allclose(on_warp, tiny, rtol=0, atol=1e-9)


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("gradient", ["central", "symbolic"])
def test_a_point_on_the_box_mid_planes_moves_on_warp_as_on_numpy(compiled, scheme, gradient):
    """y and z on the box's mid-planes (their rows satisfied, with zero gradients: out of the
    system) while x is outside: only the active rows count toward the zero-gradient test, so
    the point goes to its wall and y, z stay to the bit -- the numpy case of
    ``test_vector_inequality`` on the device."""
    scene = cl.Scene([[-0.5, 1.0, 1.0]])
    scene.add(STDLIB["box"], [[0]], lower=[0.0, 0.0, 0.0], upper=[2.0, 2.0, 2.0])
    cl.Solver(scene, scheme=scheme, gradient=gradient, backend="warp", device="cpu").project(30)
    np.testing.assert_allclose(scene.positions[0], [0.0, 1.0, 1.0], atol=1e-9)
    assert scene.positions[0, 1:].tolist() == [1.0, 1.0]
