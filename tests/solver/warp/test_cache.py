"""Where the Warp backend keeps its code on disk, and what it does when that fails.

``source_folder``: ``$CONSTRAINT_LAB_WARP_CACHE``, else ``$XDG_CACHE_HOME/constraint_lab/warp``,
else ``~/.cache/constraint_lab/warp``.  ``load_source``: the source written once, atomically, to a
file named after its hash (the folder and its parents created), imported as a module of its
own, served from memory the second time; a folder it cannot write is one sentence naming the
folder and the variable that moves it.  Picking a device keeps Warp's native CUDA-driver lines
off a CPU-only user's stderr.  No kernel is compiled here: the sources are plain Python.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import constraint_lab as cl

pytest.importorskip("warp")
from constraint_lab.errors import SceneError  # noqa: E402
from constraint_lab.solver.warp import WarpBackend, cache, runtime  # noqa: E402  (needs warp)
from constraint_lab.solver.warp.cache import load_source, source_folder  # noqa: E402


def test_source_folder_follows_the_variables_in_order(monkeypatch, tmp_path):
    monkeypatch.setenv("CONSTRAINT_LAB_WARP_CACHE", str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert source_folder() == tmp_path / "mine"
    monkeypatch.delenv("CONSTRAINT_LAB_WARP_CACHE")
    assert source_folder() == tmp_path / "xdg" / "constraint_lab" / "warp"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert source_folder() == tmp_path / "home" / ".cache" / "constraint_lab" / "warp"
    monkeypatch.setenv("CONSTRAINT_LAB_WARP_CACHE", "")  # empty: as if unset
    assert source_folder() == tmp_path / "home" / ".cache" / "constraint_lab" / "warp"


def _unique_source(tmp_path) -> str:
    # a source of its own per test (the loaded modules are kept for the process)
    return f"ANSWER = 42\nWHERE = {str(tmp_path)!r}\n"


def test_load_source_creates_the_folder_and_names_the_file_after_the_hash(monkeypatch, tmp_path):
    folder = tmp_path / "not" / "there" / "yet"  # its parents are missing too
    monkeypatch.setenv("CONSTRAINT_LAB_WARP_CACHE", str(folder))
    source = _unique_source(tmp_path)
    module = load_source(source, "probe")
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    path = folder / f"cl_warp_probe_{digest}.py"
    assert module.__name__ == path.stem and module.ANSWER == 42
    assert Path(module.__file__) == path and path.read_text() == source
    assert sys.modules[module.__name__] is module  # Warp looks a kernel's module up by name
    assert sorted(p.name for p in folder.iterdir()) == [path.name]  # no temporary left behind
    assert load_source(source, "probe") is module  # the second time from memory


@pytest.mark.parametrize("old", ["ANSWER = 0\n", "ZZ = 0\n"])  # sorting before and after it
def test_load_source_rewrites_a_file_that_differs_from_the_source(monkeypatch, tmp_path, old):
    monkeypatch.setenv("CONSTRAINT_LAB_WARP_CACHE", str(tmp_path))
    source = _unique_source(tmp_path)
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    stale = tmp_path / f"cl_warp_stale_{digest}.py"
    stale.write_text(old)  # truncated or edited by hand
    assert load_source(source, "stale").ANSWER == 42
    assert stale.read_text() == source


def test_a_folder_it_cannot_write_is_one_sentence(monkeypatch, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    folder = blocker / "warp"  # under a regular file: mkdir fails, even as root
    monkeypatch.setenv("CONSTRAINT_LAB_WARP_CACHE", str(folder))
    with pytest.raises(
        SceneError,
        match=rf"^the warp backend cannot write its generated kernels to "
        rf"{folder} \(.*\); set CONSTRAINT_LAB_WARP_CACHE to a "
        rf"writable folder$",
    ):
        load_source(_unique_source(tmp_path), "blocked")


def test_stems_are_identifiers():
    """A constraint's name becomes part of a module name: ASCII letters, digits and ``_`` only."""
    stem = cache.stem_of("größe-ä b.c/~{x" + "x" * 60)
    assert stem.isidentifier() and stem.isascii() and stem.startswith("gr__e___b_c___x")


def test_the_backend_takes_its_settings_by_keyword_only():
    """As every backend (``cls(plan, gradient=..., step=..., device=...)``, ``step(x, v,
    inv_mass, h=..., ...)``): keyword-only settings let the signatures grow."""
    import inspect

    for func, positional in [
        (WarpBackend.__init__, ["self", "plan"]),
        (WarpBackend.step, ["self", "x", "v", "inv_mass"]),
    ]:
        params = inspect.signature(func).parameters.values()
        assert [p.name for p in params if p.kind is p.POSITIONAL_OR_KEYWORD] == positional
        assert all(p.kind is p.KEYWORD_ONLY for p in params if p.name not in positional), func


@pytest.mark.parametrize("name", ["backward", "upwind"])  # sorting before and after "complex"
def test_a_method_without_a_warp_combine_is_refused_without_the_complex_clause(name):
    """A method registered in the table after import has no kernel: the refusal lists what
    the backend has and points at numpy; "Warp has no complex type" is complex step's alone."""
    import numpy as np

    import constraint_lab as cl
    from constraint_lab.gradients import METHODS, Method, quotients
    from constraint_lab.gradients.steps import EPS

    def combine(f0, fv, taken, h):
        return f0, quotients.quotient(f0, fv[0], -taken[0])

    METHODS.register(
        Method(
            name,
            f"{name} differences",
            color="#8c564b",
            marker="v",
            base=True,
            offsets=(-1.0,),
            weights=(-1.0,),
            base_weight=1.0,
            default_step=EPS**0.5,
            order=1,
            error_limit=1e-5,
            combine=combine,
        )
    )
    try:
        scene = cl.Scene(np.array([[0.0, 0.0], [1.5, 0.0]]))
        scene.add(cl.load(plugins_dir=False, entry_points=False)["distance"], [[0, 1]], rest=1.0)
        available = ", ".join(WarpBackend.GRADIENTS)
        with pytest.raises(ValueError) as info:
            cl.Solver(scene, gradient=name, backend="warp", device="cpu")
        assert str(info.value) == (
            f"gradient {name!r} is not available on the warp backend (choose from {available}, or use backend='numpy')"
        )
        cl.Solver(scene, gradient=name).project(3)  # numpy runs it
    finally:
        METHODS.unregister(name)


# ----------------------------------------------------------------- Warp's native stderr

_CHECK_DEVICE = (
    "import sys; from constraint_lab.solver.warp import WarpBackend; "
    "print(WarpBackend.check_device(sys.argv[1] if len(sys.argv) > 1 else None))"
)


def _fresh_process(*argv: str) -> subprocess.CompletedProcess:
    # Warp looks for a CUDA driver once per process, when it initialises: a process of its own
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=120)


def test_picking_the_default_device_writes_nothing_to_stderr():
    """Warp's native library prints "Warp CUDA warning: Could not find or load the NVIDIA
    CUDA driver" on every machine without one: a CPU user of the warp backend never sees it."""
    run = _fresh_process("-c", _CHECK_DEVICE)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() in {"cpu", "cuda:0"} and run.stderr == ""


def test_native_lines_other_than_warps_cuda_lines_are_passed_on(capfd):
    wp = runtime.warp_module()
    with runtime.native_stderr(wp) as held:
        os.write(2, b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver.\na line of someone else's\n")
    err = capfd.readouterr().err
    assert held.no_cuda == (wp.get_cuda_device_count() == 0)
    assert "a line of someone else's\n" in err
    assert ("Warp CUDA" in err) == (not held.no_cuda)  # with a CUDA device, nothing is dropped


def test_asking_for_cuda_without_a_device_is_one_line_from_the_cli(tmp_path):
    if runtime.warp_module().get_cuda_device_count():
        pytest.skip("this machine has a CUDA device")
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "constraint_lab",
            "--no-entry-points",
            "simulate",
            "chain",
            "--frames",
            "1",
            "--backend",
            "warp",
            "--device",
            "cuda",
            "--out",
            str(tmp_path / "x.npz"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    assert run.stderr.splitlines() == [
        "constraint-lab: error: scene 'chain': bad solver settings: solver device 'cuda' is not a Warp "
        "device here (available: cpu; Warp found no CUDA device or driver on this machine)"
    ]
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize(
    "command", [["simulate", "chain", "--frames", "1"], ["report", "distance", "--dim", "3", "-q"]]
)
def test_a_kernel_cache_warp_cannot_make_is_one_line_from_the_cli(tmp_path, command):
    """``WARP_CACHE_PATH`` (or a read-only home) where no folder can be made: Warp's own
    initialisation raises; the user gets one sentence naming the folder and the variable, the
    bad-settings exit code, no file, and none of Warp's CUDA lines."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = tmp_path / "x.npz"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "constraint_lab",
            "--no-entry-points",
            *command,
            "--backend",
            "warp",
            *(["--out", str(out)] if command[0] == "simulate" else []),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, WARP_CACHE_PATH=str(blocker / "warp")),
    )
    assert run.returncode == 2, run.stderr
    lines = run.stderr.splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith("constraint-lab: error: ")
    assert f"the warp backend cannot start Warp: Warp's kernel cache {blocker / 'warp'}{os.sep}" in lines[0], lines[0]
    assert lines[0].endswith(
        " cannot be made (Not a directory); set WARP_CACHE_PATH to a writable folder and run again"
    )
    assert not out.exists()


_CACHE_UNDER_A_FILE = """
import sys
import numpy as np
import warp as wp
import constraint_lab as cl
from constraint_lab.solver.warp import WarpBackend

WarpBackend.check_device("cpu")  # Warp starts with a good cache, then it cannot be written
wp.config.kernel_cache_dir = sys.argv[1]
scene = cl.Scene(np.array([[0.0, 0.0], [1.5, 0.0]]))
scene.add(cl.load(plugins_dir=False, entry_points=False)["distance"], [[0, 1]], rest=1.0)
try:
    cl.Solver(scene, backend="warp", device="cpu")
except cl.SceneError as exc:
    print(exc)
"""


def test_a_kernel_cache_warp_cannot_write_is_one_sentence_when_the_solver_is_built(tmp_path):
    """A cache Warp can start with but not write (a read-only disk: checked by hand on a
    read-only bind mount; here a file in the way of the first compile's folders): the
    solver's first launches fail, and the user gets one sentence naming the folder."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    run = subprocess.run(
        [sys.executable, "-c", _CACHE_UNDER_A_FILE, str(blocker / "warp")],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, WARP_CACHE_PATH=str(tmp_path / "good"), CONSTRAINT_LAB_WARP_CACHE=str(tmp_path / "cl")),
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == (
        f"the warp backend cannot compile its kernels: Warp's kernel cache "
        f"{blocker / 'warp'} cannot be written (Not a directory); set "
        "WARP_CACHE_PATH to a writable folder and run again"
    )


def test_a_file_outside_the_cache_that_cannot_be_written_is_named(monkeypatch):
    """Warp's precompiled headers live in a temporary folder: no space there is not the
    kernel cache's fault, and the sentence names the file instead."""

    def full(self):
        raise OSError(28, "No space left on device", "/tmp/wp_pch_x/builtin.h.pch")

    monkeypatch.setattr(WarpBackend, "_record", full)
    with pytest.raises(SceneError) as err:
        cl.Solver(_two_points(), backend="warp", device="cpu")
    assert str(err.value) == (
        "the warp backend cannot compile its kernels: /tmp/wp_pch_x/builtin.h.pch cannot be "
        "written (No space left on device)"
    )


def _two_points() -> cl.Scene:
    scene = cl.Scene(np.array([[0.0, 0.0], [1.5, 0.0]]))
    scene.add(cl.load(plugins_dir=False, entry_points=False)["distance"], [[0, 1]], rest=1.0)
    return scene


def _simulate(tmp_path, name: str, env: dict) -> tuple[np.ndarray, str]:
    """``simulate chain --backend warp`` in a fresh process with ``env``'s caches."""
    run = subprocess.run(
        [sys.executable, "-m", "constraint_lab", "--no-entry-points", "simulate", "chain", "--frames", "2"]
        + ["--backend", "warp", "--device", "cpu", "--out", str(tmp_path / f"{name}.npz")],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    with np.load(tmp_path / f"{name}.npz") as out:
        return out["positions"], run.stderr


def _others(stderr: str) -> list[str]:
    """stderr without our lines per compiled kernel (every first compile from the CLI)."""
    return [line for line in stderr.splitlines() if not line.startswith("constraint-lab: compil")]


def _damage(obj: Path, meta: Path, how: str) -> None:
    if how == "object cut short":
        obj.write_bytes(b"")
    elif how == "metadata not JSON":
        meta.write_text('{"kernels": [')
    elif how == "metadata gone":
        meta.unlink()


@pytest.mark.parametrize("how", ["object cut short", "metadata not JSON", "metadata gone"])
def test_a_damaged_kernel_cache_is_compiled_again(tmp_path, how):
    """A module of Warp's kernel cache damaged -- an object file cut short (a full disk, a
    killed process), a metadata file that is not JSON or is gone -- made every later solver
    of that constraint an internal error: now the next run compiles the module again (Warp
    itself where it can: a metadata file gone), gives the same positions and says nothing
    but Warp's own native line about a bad object file (and, as every first compile from the
    command line, a line per kernel compiled)."""
    env = dict(os.environ, WARP_CACHE_PATH=str(tmp_path / "warp"), CONSTRAINT_LAB_WARP_CACHE=str(tmp_path / "cl"))
    first, quiet = _simulate(tmp_path, "first", env)
    assert "constraint-lab: compiled Warp kernels for distance 2D" in quiet and _others(quiet) == []
    (module,) = [p for p in (tmp_path / "warp").rglob("wp_cl_program_distance_2d_*") if p.is_dir()]
    (obj,) = module.glob("*.o")
    (meta,) = module.glob("*.meta")
    _damage(obj, meta, how)
    again, said = _simulate(tmp_path, "damaged", env)
    assert np.array_equal(again, first)
    assert all(line.startswith("Failed to add object file") for line in _others(said)), said
    assert obj.stat().st_size > 0 and meta.is_file()  # compiled again, into the same place
    json.loads(meta.read_text())


def test_two_processes_compiling_one_kernel_both_finish(tmp_path):
    """Two first runs at once on one cache (a CI matrix, two terminals): the second waits for
    the first's compile (the module's lock) instead of taking its half-built entry for
    damage; both give the same positions."""
    env = dict(os.environ, WARP_CACHE_PATH=str(tmp_path / "warp"), CONSTRAINT_LAB_WARP_CACHE=str(tmp_path / "cl"))
    command = [sys.executable, "-m", "constraint_lab", "--no-entry-points", "simulate", "chain", "--frames", "2"]
    command += ["--backend", "warp", "--device", "cpu", "--out"]
    runs = [
        subprocess.Popen([*command, str(tmp_path / f"{k}.npz")], stderr=subprocess.PIPE, text=True, env=env)
        for k in range(2)
    ]
    errs = [p.communicate(timeout=300)[1] for p in runs]
    assert [p.returncode for p in runs] == [0, 0], errs
    assert all(_others(err) == [] for err in errs), errs
    with np.load(tmp_path / "0.npz") as a, np.load(tmp_path / "1.npz") as b:
        assert np.array_equal(a["positions"], b["positions"])


def _unloadable(monkeypatch, tmp_path, calls: list):
    """Warp's cache in ``tmp_path``, where every load of a module fails as a damaged one does
    (its folder re-made by each compile)."""
    wp = runtime.warp_module()
    monkeypatch.setattr(wp.config, "kernel_cache_dir", str(tmp_path))

    def load_module(module, device=None):
        folder = tmp_path / f"wp_{module.name}_abcdef0"
        calls.append(folder.is_dir())
        folder.mkdir(exist_ok=True)  # compiled (again), and again unloadable
        raise Exception(f"Failed to load CPU module '{module.name}' (device='cpu', block_dim=1, module_hash=abcdef0)")

    monkeypatch.setattr(wp, "load_module", load_module)
    monkeypatch.setattr(cache, "_LOADED", set())


def test_a_cache_entry_still_damaged_after_compiling_again_is_one_sentence(tmp_path, monkeypatch):
    calls: list = []
    _unloadable(monkeypatch, tmp_path, calls)
    with pytest.raises(SceneError) as err:
        cl.Solver(_two_points(), backend="warp", device="cpu")
    assert calls == [False, False]  # compiled, unloadable, removed, compiled again: still unloadable
    (folder,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert str(err.value).startswith(
        f"the warp backend cannot load its compiled kernels: {folder.resolve()} in "
        "Warp's kernel cache is damaged and compiling it again did not mend it (Exception: Failed to load CPU module"
    )
    assert str(err.value).endswith("delete that folder or set WARP_CACHE_PATH to another one")


def test_a_damaged_entry_that_cannot_be_removed_says_so(tmp_path, monkeypatch):
    calls: list = []
    _unloadable(monkeypatch, tmp_path, calls)

    def read_only(path, onerror):
        onerror(os.rmdir, str(path), (OSError, OSError(30, "Read-only file system"), None))

    monkeypatch.setattr(cache.shutil, "rmtree", read_only)
    with pytest.raises(SceneError) as err:
        cl.Solver(_two_points(), backend="warp", device="cpu")
    (folder,) = [p.resolve() for p in tmp_path.iterdir() if p.is_dir()]
    assert str(err.value) == (
        f"the warp backend cannot load its compiled kernels: {folder} in Warp's "
        f"kernel cache is damaged and cannot be removed ({folder}: [Errno 30] "
        "Read-only file system); delete that folder or set WARP_CACHE_PATH to a writable one"
    )


@pytest.mark.parametrize(
    "folder, found",
    [
        ("wp_cl_program_x_2d_central_0123abcd_abcdef0", True),
        ("wp_cl_program_x_2d_central_0123abcd_abcdef0_p4242_t139", False),  # a compile under way beside it
        ("wp_cl_program_y_2d_central_0123abcd_abcdef0", False),  # another module
    ],
)
def test_only_a_module_folder_of_warps_cache_is_the_modules(tmp_path, folder, found):
    (tmp_path / folder).mkdir()
    got = cache.module_folders(str(tmp_path), "cl_program_x_2d_central_0123abcd")
    assert got == ([(tmp_path / folder).resolve()] if found else [])


def test_a_file_size_limit_during_the_first_compile_is_one_sentence(tmp_path):
    """``ulimit -f`` (EFBIG) while Warp writes a module is like a full disk: one sentence
    naming the cache, exit 2, not an internal error."""
    import resource

    env = dict(os.environ, WARP_CACHE_PATH=str(tmp_path / "warp"), CONSTRAINT_LAB_WARP_CACHE=str(tmp_path / "cl"))

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    run = subprocess.run(
        [sys.executable, "-m", "constraint_lab", "--no-entry-points", "simulate", "chain", "--frames", "2"]
        + ["--backend", "warp", "--device", "cpu"],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        preexec_fn=limit,
    )
    assert run.returncode == 2, run.stderr
    err = [line for line in _others(run.stderr) if not line.startswith("Warp ")]
    assert err[-1].startswith("constraint-lab: error: scene 'chain': the warp backend cannot compile its kernels: "), (
        err
    )
    assert "File too large" in err[-1]


def test_without_a_python_stderr_nothing_is_held_back(monkeypatch):
    """pythonw or a service: ``sys.stderr`` is None; picking a device must still work."""
    wp = runtime.warp_module()
    monkeypatch.setattr(sys, "stderr", None)
    with runtime.native_stderr(wp) as held:
        wp.init()
    assert held.no_cuda is False  # nothing was looked at


def test_only_a_cuda_device_that_is_missing_mentions_cuda():
    wp = runtime.warp_module()
    available = ", ".join(str(x) for x in wp.get_devices())
    with pytest.raises(SceneError) as info:
        WarpBackend.check_device("tpu")
    assert str(info.value) == f"solver device 'tpu' is not a Warp device here (available: {available})"


def test_threads_picking_devices_at_once_leave_stderr_where_it_was():
    """fd 2 is the process's: two threads swapping it at once would leave it pointing at one
    of the held-back temporary files."""
    import threading

    before = os.fstat(2)
    errors = []

    def pick():
        try:
            for _ in range(50):
                WarpBackend.check_device("cpu")
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=pick) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    after = os.fstat(2)
    assert not errors and (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)


@pytest.mark.parametrize(
    "configured, ours",
    [
        (
            "-march=native -mllvm=-slp-recursion-max-depth=4 -mllvm=-undef-reg-clearance=4294967295",
            "-march=native -mllvm=-slp-recursion-max-depth=12 -mllvm=-undef-reg-clearance=4294967295",
        ),
        ("-march=native", None),  # a user's own flags: inherited as they are
        ("-march=native -mllvm=-slp-recursion-max-depth=8", None),
        ("", None),  # the generic CPU target
        (None, None),
    ],
)
def test_our_kernels_lift_only_warps_slp_depth_cap(configured, ours):
    assert cache.cpu_compiler_flags(configured) == ours


def test_every_kernel_is_compiled_with_our_module_options(monkeypatch):
    """Every kernel of the backend is a module of its own, with the options of
    ``module_options``: no adjoints, loops unrolled, and the CPU flags of
    ``cpu_compiler_flags`` (Warp's default with the SLP depth lifted; a user's own
    ``wp.config.cpu_compiler_flags`` left to apply)."""
    wp = runtime.warp_module()
    scene = _two_points()
    solver = cl.Solver(scene, backend="warp", device="cpu")
    kernels = [cmd.kernel for cmds in solver.backend._cmds for role in cmds.values() for cmd in role]
    assert kernels
    expected = cache.cpu_compiler_flags(wp.config.cpu_compiler_flags)
    for kernel in kernels:
        options = kernel.module.options
        assert options["enable_backward"] is False and options["max_unroll"] == 256
        assert options.get("cpu_compiler_flags") == expected, kernel.key
    monkeypatch.setattr(wp.config, "cpu_compiler_flags", "-march=native -mllvm=-slp-recursion-max-depth=4")
    assert cache.module_options()["cpu_compiler_flags"] == "-march=native -mllvm=-slp-recursion-max-depth=12"
    monkeypatch.setattr(wp.config, "cpu_compiler_flags", "-march=native")
    assert "cpu_compiler_flags" not in cache.module_options()
