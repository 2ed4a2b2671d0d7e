"""What the Warp backend's kernels are made of, and which launch plan runs them.

The two properties the CPU speed rests on (docs/performance.md): every array a kernel reads --
its arguments and the fields of its structs -- is 1D (a single 2D one sends Warp's CPU code
generator down its general strided path), and no device function calls ``wp.isfinite`` (an
opaque call into Warp's runtime on the CPU device).  The device math is Warp code, not text:
no string of the Warp wing holds kernel source.  And the launch plan's strategy follows the
device and the plan: a whole call per thread, a launch per sweep past
``MAX_PROGRAM_BATCHES`` batches (with numpy's positions), a launch per block on CUDA.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import constraint_lab as cl

wp = pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")
from warp_cases import CASES, STDLIB, SWEEPS, TOLERANCE, build_scene, case_id, size_of  # noqa: E402  (needs warp)

from constraint_lab.solver import warp as warp_package  # noqa: E402
from constraint_lab.solver.warp.plan import MAX_PROGRAM_BATCHES, Strategy  # noqa: E402

WING = Path(warp_package.__file__).parent


def _arrays(t, path: str = ""):
    """Every array type reachable from a kernel argument's type (struct fields included)."""
    if isinstance(t, wp.array):
        yield path, t
    for name, var in getattr(t, "vars", {}).items():
        yield from _arrays(var.type, f"{path}.{name}")


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_every_kernel_reads_1d_arrays_only(case):
    solver = cl.Solver(build_scene(*case), backend="warp", device="cpu", gradient="symbolic")
    kernels = {cmd.kernel for cmds in solver.backend._cmds for role in cmds.values() for cmd in role}
    assert kernels
    for kernel in kernels:
        arrays = [found for arg in kernel.adj.args for found in _arrays(arg.type, arg.label)]
        assert arrays and all(a.ndim == 1 for _, a in arrays), (kernel.key, [(p, a.ndim) for p, a in arrays])


def _strings(path: Path):
    tree = ast.parse(path.read_text())
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef))
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            yield node.lineno, node.value


WARP_SIGNS = ("@wp.func", "@wp.kernel", "def ", "wp.float64(", "wp.where(", "import warp")
"""What Warp source in a string would hold."""
NATIVE_SIGNS = ("#if", "#pragma", "#include", "__atomic", "struct ", "auto ", "return ", "for (", "typedef")
"""What hand-written C++ in a string would hold."""


def test_no_string_of_the_warp_wing_holds_kernel_code():
    """Device code is ``@wp.func`` / ``@wp.kernel`` Python and native code lives in
    ``native/``: no string of the wing holds Warp source, and none but the translator's holds
    C++.  (The user's trace is printed by ``codegen/warp_module.py``; the translator's strings
    are the C++ forms of the constructs it reads, one each, filled in with derived names.)"""
    for path in sorted(WING.glob("*.py")):
        signs = WARP_SIGNS if path.name == "translate.py" else WARP_SIGNS + NATIVE_SIGNS
        for line, text in _strings(path):
            assert not any(sign in text for sign in signs), f"{path.name}:{line}: {text[:60]!r}"


def test_no_device_function_calls_the_runtimes_isfinite():
    for path in sorted(WING.glob("*.py")):
        assert "wp.isfinite(" not in path.read_text(), path.name


def _groups(n: int) -> cl.Scene:
    """A chain added one link at a time: serial Gauss-Seidel keeps a batch per scene group."""
    rng = np.random.default_rng(3)
    scene = cl.Scene(rng.normal(size=(n + 1, 3)), inv_mass=np.r_[0.0, np.ones(n)])
    for k in range(n):
        scene.add(STDLIB["distance"], [[k, k + 1]], rest=1.0, compliance=1e-4 * (k % 2))
    return scene


@pytest.mark.parametrize("groups", [2, MAX_PROGRAM_BATCHES + 2])
def test_the_strategy_follows_the_number_of_batches(groups):
    """Up to ``MAX_PROGRAM_BATCHES`` batches: one program per call; more: each batch's own
    program launched sweep by sweep; the positions are numpy's either way."""
    a, b = _groups(groups), _groups(groups)
    cl.Solver(a, scheme="gauss-seidel").project(SWEEPS)
    solver = cl.Solver(b, scheme="gauss-seidel", backend="warp", device="cpu")
    expected = Strategy.WHOLE_CALL if groups <= MAX_PROGRAM_BATCHES else Strategy.SWEEP_BY_SWEEP
    assert solver.backend.launch.strategy is expected and len(solver.backend.walked) == groups
    solver.project(SWEEPS)
    assert np.max(np.abs(a.positions - b.positions)) <= TOLERANCE * size_of(a)


def test_a_scene_without_constraints_still_steps(monkeypatch):
    """No batch to walk: the steps' own kernels predict and update the velocities."""
    scene = cl.Scene(np.zeros((3, 3)), inv_mass=[0.0, 1.0, 1.0])
    solver = cl.Solver(scene, backend="warp", device="cpu", gravity=[0.0, -10.0, 0.0])
    assert solver.backend.launch.strategy is Strategy.SWEEP_BY_SWEEP
    solver.step(0.1)
    np.testing.assert_allclose(scene.velocities[:, 1], [0.0, -1.0, -1.0])
    np.testing.assert_allclose(scene.positions[:, 1], [0.0, -0.1, -0.1])


def test_cuda_launches_a_block_at_a_time(monkeypatch):
    """The CUDA plan (run on the CPU device, as the tests can): one launch per color."""
    from constraint_lab.solver.warp import WarpBackend

    monkeypatch.setattr(WarpBackend, "_walks_on_host", staticmethod(lambda device: False))
    solver = cl.Solver(build_scene(STDLIB["distance"], 3), backend="warp", device="cpu")
    launch = solver.backend.launch
    assert launch.strategy is Strategy.DEVICE_BLOCKS and launch.parties == 1 and not launch.gather
    colors = sum(len(db.blocks) for db in solver.backend.batches)
    assert len(solver.backend._cmds[0]["sweep"]) == colors
