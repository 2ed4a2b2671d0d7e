"""The red team's third round (issue 30): each finding reproduced the way a user meets it --
a real ``constraint-lab`` process where concurrency, file descriptors or crashes are
involved -- and held to the contract: one sentence, the documented exit code, nothing lost
or corrupted, stdout holding only the command's output.  Variants of each finding are
tested beside the code they exercise (see each test's docstring)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from reliability_helpers import cli_process

# --------------------------------------------------------------------------- 1. lost updates

BARRIER_SPRINGS = """
import os, pathlib, time
import constraint_lab as cl
from constraint_lab import ops

# Every process waits here until all of them have started (and so have read the baseline
# file as it was): the runs then measure and write at once, as in a CI matrix.
folder = os.environ.get("BARRIER_DIR")
if folder:
    pathlib.Path(folder, str(os.getpid())).touch()
    deadline = time.monotonic() + 120
    while len(os.listdir(folder)) < int(os.environ["BARRIER_N"]) and time.monotonic() < deadline:
        time.sleep(0.02)


def make(name):
    @cl.constraint(arity=2, name=name, dims=(2,))
    def spring(a, b, rest):
        return ops.norm(a - b) - rest
    return spring


SPRINGS = [make(f"spring_{i}") for i in range(3)]


@cl.hookimpl
def constraint_lab_constraints():
    return SPRINGS
"""


@pytest.mark.parametrize("existing", [True, False], ids=["into-a-file", "a-new-file"])
def test_concurrent_baseline_runs_for_different_constraints_all_land(tmp_path, existing):
    """Three ``baseline b.json spring_I`` processes at once, on a file that already holds
    ``distance`` or on no file yet: each measures while the others do, and every entry is in
    the file at the end (read-measure-write kept only the last one's); no lock file or
    temporary is left."""
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "springs.py").write_text(BARRIER_SPRINGS)
    if existing:
        first = cli_process("baseline", "b.json", "distance", "--samples", "2", "--dim", "2", cwd=tmp_path)
        assert first.code == 0, first
    barrier = tmp_path / "barrier"
    barrier.mkdir()
    env = dict(os.environ, BARRIER_DIR=str(barrier), BARRIER_N="3")
    env.pop("GITHUB_STEP_SUMMARY", None)
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "constraint_lab", "--no-entry-points", "baseline", "b.json", f"spring_{i}"],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(3)
    ]
    outcomes = [(p.communicate(timeout=300), p.returncode) for p in procs]
    assert [code for _, code in outcomes] == [0, 0, 0], outcomes
    assert all("wrote b.json" in out for (out, _), _ in outcomes)
    data = json.loads((tmp_path / "b.json").read_text())
    assert sorted(data["constraints"]) == ["distance"] * existing + ["spring_0", "spring_1", "spring_2"]
    assert sorted(os.listdir(tmp_path)) == ["b.json", "barrier", "plugins"]


# --------------------------------------------------------------------------- 2. colliding symbols

COLLIDING = """
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2, dims=(3,))
def kk(a, b, k: cl.Vector, k_0: cl.Scalar):
    return ops.dot(b - a, k) - k_0


@cl.constraint(arity=2, dims=(3,))
def mm(a, b, m: cl.Matrix, m_0: cl.Vector):
    return ops.dot((m @ (b - a)[..., :, None])[..., 0], m_0)


@cl.hookimpl
def constraint_lab_constraints():
    return [kk, mm]
"""


def _has(module: str) -> bool:
    import importlib.util
    import shutil

    return shutil.which("cc") is not None if module == "cc" else importlib.util.find_spec(module) is not None


@pytest.mark.parametrize(
    "lang",
    [
        "python",
        pytest.param("c", marks=pytest.mark.skipif(not _has("cc"), reason="no C compiler")),
        pytest.param(
            "warp", marks=[pytest.mark.skipif(not _has("warp"), reason="no warp"), pytest.mark.xdist_group("warp")]
        ),
    ],
)
@pytest.mark.parametrize("name", ["kk", "mm"])
def test_params_that_collide_as_symbols_generate_code_that_computes_c_error(tmp_path, lang, name):
    """``k: Vector`` beside ``k_0: Scalar`` (and ``m: Matrix`` beside ``m_0: Vector``) traced
    k[0] and k_0 as one symbol: python code computing -5 where c.error gives -1, C that did
    not compile, Warp dying in clang.  Now each language is written (exit 0), and the python
    module computes c.error at fresh poses."""
    import numpy as np

    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "colliding.py").write_text(COLLIDING)
    r = cli_process("codegen", name, "--lang", lang, "--out", f"{name}.out", cwd=tmp_path)
    assert r.code == 0, r
    if lang != "python":
        return
    namespace: dict = {}
    exec((tmp_path / f"{name}.out").read_text(), namespace)
    import importlib.util

    spec = importlib.util.spec_from_file_location("colliding_plugin", tmp_path / "plugins" / "colliding.py")
    plugin = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plugin)
    c = getattr(plugin, name)
    rng = np.random.default_rng(7)
    X = rng.normal(size=(5, 2, 3))
    params = {p: rng.normal(size=(5, *spec_.resolved_shape(3))) for p, spec_ in c.param_specs.items()}
    p = np.concatenate([params[q].reshape(5, -1) for q in c.params], axis=1)
    values, _ = namespace[name](X.reshape(5, -1), p)
    np.testing.assert_allclose(values[:, 0], c.error(X, **params), rtol=1e-13, atol=1e-13)


@pytest.mark.skipif(not _has("warp"), reason="no warp")
@pytest.mark.xdist_group("warp")
def test_the_warp_backend_compiles_params_that_collided_and_agrees_with_numpy():
    """The Warp backend died in clang (exit 4) on the colliding params; it now builds the
    constraint's kernels and projects as numpy does."""
    import numpy as np

    import constraint_lab as cl
    from constraint_lab import ops

    @cl.constraint(arity=2, dims=(3,))
    def kk(a, b, k: cl.Vector, k_0: cl.Scalar):
        return ops.dot(b - a, k) - k_0

    x = np.random.default_rng(0).normal(size=(6, 3))
    ends = {}
    for backend, device in (("numpy", None), ("warp", "cpu")):
        scene = cl.Scene(x.copy())
        scene.add(kk, [[0, 1], [2, 3], [4, 5]], k=[1.0, 2.0, 0.5], k_0=0.3)
        cl.Solver(scene, backend=backend, device=device).project(iterations=5)
        ends[backend] = scene.positions
        assert scene.residual() < 1e-12
    np.testing.assert_allclose(ends["warp"], ends["numpy"], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- 4. one identifier, two constraints

VERSIONS = """
import constraint_lab as cl


def make(name):
    @cl.constraint(arity=2, name=name, dims=(2,))
    def spring(a, b, rest):
        return cl.ops.norm(a - b) - rest
    return spring


ALL = [make(n) for n in ("spring-v1", "spring.v1", "spring_v1")]


@cl.hookimpl
def constraint_lab_constraints():
    return ALL
"""


@pytest.mark.parametrize("lang", ["c", "python"])
def test_names_that_become_one_identifier_are_not_generated_silently(tmp_path, lang):
    """``spring-v1``, ``spring.v1`` and ``spring_v1`` all generated ``spring_v1``: now the one
    whose name it is keeps it, the others are refused naming it, and --function names them."""
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "versions.py").write_text(VERSIONS)
    assert cli_process("codegen", "spring_v1", "--lang", lang, cwd=tmp_path).code == 0
    for name in ("spring-v1", "spring.v1"):
        r = cli_process("codegen", name, "--lang", lang, cwd=tmp_path)
        assert r.code == 2 and r.out == "", r
        assert f"constraint '{name}' would generate the " in r.err and "which constraint 'spring_v1'" in r.err
        assert "name this one with --function IDENT" in r.err
    r = cli_process("codegen", "spring-v1", "--lang", lang, "--function", "spring_dash_v1", cwd=tmp_path)
    assert r.code == 0 and "spring_dash_v1(" in r.out


# --------------------------------------------------------------------------- 3. inf read as 0

STIFF_SCENE = '''
import numpy as np
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2)
def stiff(a, b, rest):
    """Stretched far, exp(50 (|a - b| - rest)) overflows."""
    return ops.exp(50 * (ops.norm(a - b) - rest)) - 1


@cl.constraint(arity=2)
def heading(a, b):
    """NaN where the points coincide."""
    return ops.normalize(b - a)[..., 0] - 1.0


def flung():
    scene = cl.Scene(np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 3.0], [3.0, 3.0]]), inv_mass=[0.0, 1.0, 0.0, 0.0])
    scene.add(stiff, [[0, 1]], rest=1.0)
    scene.add(heading, [[2, 3]])
    scene.velocities[1] = [0.0, -200.0]  # flung away faster than the projection can follow
    return scene, {"gravity": [0.0, -9.81]}


@cl.hookimpl
def constraint_lab_constraints():
    return [stiff, heading]


@cl.hookimpl
def constraint_lab_scenes():
    return {"flung": flung}
'''


def test_an_overflowed_constraint_is_an_infinite_residual_not_zero(tmp_path):
    """``simulate``'s summary said 'final residual 0' while the particle flew away: now it
    says inf, a warning names the constraint, the NaN instance is counted, and the .npz
    holds both."""
    import numpy as np

    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "stiff.py").write_text(STIFF_SCENE)
    r = cli_process("simulate", "flung", "--frames", "30", "--out", "run.npz", cwd=tmp_path)
    assert r.code == 0, r
    assert "; final residual inf (nonfinite: 1, instances whose C is NaN, left out); " in r.out
    assert (
        "constraint-lab: warning: scene 'flung': constraint 'stiff' has 1 instance(s) whose C is infinite at the "
        "last frame (it overflowed, so the solver cannot project them): the final residual is inf"
    ) in r.err
    with np.load(tmp_path / "run.npz") as run:
        assert run["residual"][-1] == np.inf and run["nonfinite"].tolist() == [1] * 30
        assert np.isinf(run["violation_0"][-1, 0]) and np.isnan(run["violation_1"]).all()


# --------------------------------------------------------------------------- 6. <!-- in the player

LABELLED_SCENE = '''
import numpy as np
import constraint_lab as cl


def labelled(label="plain"):
    """A pendulum whose label (any text) travels with the run's settings."""
    scene = cl.Scene(np.array([[0.0, 0.0], [1.0, 0.0]]), inv_mass=[0.0, 1.0])
    scene.add(cl.load(plugins_dir=False, entry_points=False)["distance"], [[0, 1]])
    return scene, {"gravity": [0.0, -9.81]}


@cl.hookimpl
def constraint_lab_scenes():
    return {"labelled": labelled}
'''


def _player_data(page: str) -> dict:
    import re

    return json.loads(re.search(r'<script type="application/json" id="[^"]+">(.*?)</script>', page, re.S).group(1))


def test_a_scene_param_holding_html_comment_or_tag_markup_keeps_the_player_working(tmp_path):
    """``-p label='<!-- x -->'`` was written into the page as ``<\\!--``, not JSON: the page
    showed only an error, exit 0.  Now the data parse, hold the text as given, and the page
    holds no comment or tag that came from it."""
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "labelled.py").write_text(LABELLED_SCENE)
    label = "<!-- a --> </script><script>alert(1)</script> & <b>"
    r = cli_process("simulate", "labelled", "-p", f"label={label}", "--frames", "5", "--out", "run.html", cwd=tmp_path)
    assert r.code == 0, r
    page = (tmp_path / "run.html").read_text()
    body = page[page.index("<body>") :]
    assert "<!--" not in body and body.count("<script") == 2 and page.count("</script>") == 2
    assert _player_data(page)["settings"]["params"] == {"label": label}


# --------------------------------------------------------------------------- 7. the player's size bound


def test_a_300k_particle_run_states_the_real_size_of_its_page(tmp_path):
    """A 300,000-particle run: its indices alone are megabytes, so no frame selection fits
    3 MB.  The banner said 'under 3.0 MB' for a 14.4 MB file; now the page and a warning
    give its real size."""
    import warnings

    import numpy as np

    import constraint_lab as cl
    from constraint_lab.reports import player

    n, frames = 300_000, 4
    x = np.zeros((frames, n, 3))
    x[:, :, 0] = np.arange(n) * 0.01
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    traj = cl.Trajectory(
        name="rope",
        dim=3,
        times=np.arange(frames) / 60,
        positions=x,
        inv_mass=np.ones(n),
        residual=np.full(frames, 1e-3),
        groups=[cl.TrackedGroup("distance", "equality", 2, pairs, np.full((frames, n - 1), 1e-3))],
        hints=cl.DrawingHints(edges=pairs),
    )
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        traj.to_html(tmp_path / "rope.html")
    size = (tmp_path / "rope.html").stat().st_size
    assert size > player.MAX_BYTES
    note = _player_data((tmp_path / "rope.html").read_text())["note"]
    assert note.startswith(f"This file is {size / 1e6:.1f} MB, over the 3.0 MB it was to stay under")
    [warning] = [w for w in seen if issubclass(w.category, cl.errors.OutputSizeWarning)]
    assert f"the player page is {size / 1e6:.1f} MB, over its 3.0 MB bound" in str(warning.message)


# --------------------------------------------------------------------------- 12. the HTML writer


def test_report_html_escapes_a_lone_surrogate_like_every_other_format(tmp_path):
    """A plugin file whose name is not UTF-8, an error message holding ``\\udc80``: ``--html``
    died with UnicodeEncodeError (exit 4) after the JSON and Markdown were written.  Now
    every output is written, each valid UTF-8 showing the escape."""
    name = os.fsdecode(b"caf\xe9.py")  # a Latin-1 file name: not UTF-8
    (tmp_path / name).write_text(
        "import constraint_lab as cl\nfrom constraint_lab import ops\n\n"
        "@cl.constraint(arity=2, dims=(2,))\ndef spring(a, b, rest):\n    return ops.norm(a - b) - rest\n\n"
        "@cl.constraint(arity=2, dims=(2,))\ndef broken(a, b):\n    raise ValueError('bad byte \\udc80')\n\n"
        "@cl.hookimpl\ndef constraint_lab_constraints():\n    return [spring, broken]\n"
    )
    outputs = ["--json", "r.json", "--markdown", "r.md", "--html", "r.html", "--junit", "r.xml"]
    r = cli_process("--plugin", name, "report", "spring", "broken", "--samples", "4", *outputs, cwd=tmp_path)
    assert r.code == 1 and "Traceback" not in r.err and "internal error" not in r.err, r
    for out in ("r.json", "r.md", "r.html", "r.xml"):
        (tmp_path / out).read_bytes().decode("utf-8")
    page = (tmp_path / "r.html").read_text()
    assert "caf\\udce9.py" in page and "bad byte \\udc80" in page


# --------------------------------------------------------------------------- 5. stdout is output

NOISY = r'''
import ctypes, os, subprocess, sys
import constraint_lab as cl
from constraint_lab import ops

subprocess.run([sys.executable, "-c", "print('a subprocess at import')"])
os.write(1, b"os.write at import\n")
sys.__stdout__.write("sys.__stdout__ at import\n")
sys.__stdout__.flush()
print("print at import")
LIBC = ctypes.CDLL(None)
LIBC.printf(b"printf at import, never flushed by us\n")


@cl.constraint(arity=2, dims=(2,))
def noisy(a, b, rest):
    """Writes to descriptor 1 every way there is, every time it is called."""
    os.write(1, b"os.write in the error function\n")
    LIBC.printf(b"printf in the error function\n")
    print("print in the error function")
    return ops.norm(a - b) - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [noisy]
'''

NOISE = ("subprocess", "os.write", "__stdout__", "print", "printf")


def _noisy_project(tmp_path: Path) -> Path:
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "noisy.py").write_text(NOISY)
    return tmp_path


@pytest.mark.parametrize(
    "argv, parse",
    [
        (["report", "noisy", "--samples", "2", "--json", "-"], json.loads),
        (["report", "noisy", "--samples", "2", "--json", "-", "--jobs", "2"], json.loads),
        (["baseline", "-", "noisy", "--samples", "2"], json.loads),
        (["baseline", "-", "noisy", "--samples", "2", "--jobs", "2"], json.loads),
        (["codegen", "noisy", "--lang", "python"], lambda text: compile(text, "generated", "exec")),
        (["list", "--json"], json.loads),
    ],
    ids=["report", "report-jobs", "baseline", "baseline-jobs", "codegen", "list"],
)
def test_stdout_holds_only_the_command_s_output(tmp_path, argv, parse):
    """A plugin that writes to descriptor 1 at import (a subprocess, os.write, sys.__stdout__,
    a C printf left in its buffer) and an error function doing it on every call: stdout
    parses as the output alone; what they wrote is on stderr."""
    r = cli_process(*argv, cwd=_noisy_project(tmp_path))
    assert r.code == 0, r
    parse(r.out)
    assert not [word for word in NOISE if word in r.out], r.out[:500]
    assert "a subprocess at import" in r.err and "printf at import" in r.err and "os.write at import" in r.err


# --------------------------------------------------------------------------- 8. dead workers

DYING = """
import ctypes, os, signal
import constraint_lab as cl
from constraint_lab import ops


def measuring(a):  # not the decoration-time probe (5 configurations) nor the trace
    return os.environ.get("DIE") and a.dtype.kind == "f" and a.ndim == 2 and a.shape[0] > 5


def make(name, die):
    @cl.constraint(arity=2, dims=(2,), name=name)
    def fn(a, b, rest):
        if measuring(a):
            die()
        return ops.norm(a - b) - rest
    return fn


ALL = [
    make("segfaults", lambda: ctypes.string_at(0)),
    make("exits", lambda: os._exit(0)),
    make("killed", lambda: os.kill(os.getpid(), signal.SIGKILL)),
    make("aborts", os.abort),
    make("fine", lambda: None),
]


@cl.hookimpl
def constraint_lab_constraints():
    return ALL
"""

DEATHS = {
    "segfaults": "SIGSEGV",
    "exits": "it exited with status 0 before sending its result (os._exit? sys.exit in a thread?)",
    "killed": "SIGKILL",
    "aborts": "SIGABRT",
}


def test_workers_that_die_are_failed_entries_and_the_others_are_reported(tmp_path):
    """``--jobs N`` when a worker dies (a segfault in a C extension, os._exit, SIGKILL, abort):
    ``BrokenProcessPool``, exit 4 and every measured entry lost.  Now each is a failed entry
    naming how it died, the others are reported, exit 1 -- report, baseline and check."""
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "dying.py").write_text(DYING)
    names, die = [*DEATHS, "fine"], dict(os.environ, DIE="1")
    r = cli_process("report", *names, "--samples", "8", "--jobs", "2", "--json", "r.json", cwd=tmp_path, env=die)
    assert r.code == 1 and "Traceback" not in r.err and "internal error" not in r.err, r
    entries = {e["name"]: e for e in json.loads((tmp_path / "r.json").read_text())["constraints"]}
    assert entries["fine"]["status"] == "ok"
    for name, how in DEATHS.items():
        assert entries[name]["failure"] == f"the process measuring '{name}' (2D) died: {how}"

    r = cli_process("baseline", "died.json", *names, "--samples", "8", "--jobs", "3", cwd=tmp_path, env=die)
    assert r.code == 1 and "wrote died.json: 5 entries" in r.out, r
    assert "the process measuring 'segfaults' (2D) died: SIGSEGV; baselined as failed" in r.err

    assert cli_process("baseline", "b.json", *names, "--samples", "8", cwd=tmp_path).code == 0
    r = cli_process("check", "--baseline", "b.json", *names, "--jobs", "2", cwd=tmp_path, env=die)
    assert r.code == 1 and "Traceback" not in r.err, r
    assert "segfaults (dim 2) status: the process measuring 'segfaults' (2D) died: SIGSEGV" in r.out
    assert r.out.strip().splitlines()[-1].startswith("4 regressions in 5 constraints")  # fine: compared, no regression


def test_serially_a_dying_constraint_ends_the_run_as_documented(tmp_path):
    """What ``--jobs`` isolates (docs/cli.md): without it the entries share this process, and
    one that calls os._exit takes the run with it."""
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "dying.py").write_text(DYING)
    r = cli_process(
        "report", "exits", "fine", "--samples", "8", "--json", "r.json", cwd=tmp_path, env=dict(os.environ, DIE="1")
    )
    assert r.code == 0 and not (tmp_path / "r.json").exists()


SLOW = """
import os, pathlib, time
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2, dims=(2,))
def slow(a, b, rest):
    if a.shape[:-1] != (5,):  # measuring, not the decoration-time probe
        pathlib.Path(f"measuring.{os.getpid()}").touch()
        time.sleep(0.05)
    return ops.norm(a - b) - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [slow]
"""


def test_ctrl_c_stops_every_worker_and_writes_nothing(tmp_path):
    """Ctrl-C while workers measure: exit 130 with one line, no traceback from any worker,
    no output file, and no worker left running."""
    import signal
    import time

    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "slow.py").write_text(SLOW)
    proc = subprocess.Popen(
        [sys.executable, "-m", "constraint_lab", "--no-entry-points", "report", "slow", "--samples", "400"]
        + ["--dim", "2", "--jobs", "2", "--json", "r.json"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not list(tmp_path.glob("measuring.*")):
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "constraint-lab: error: interrupted"
    assert not (tmp_path / "r.json").exists()
    workers = [int(p.name.split(".")[1]) for p in tmp_path.glob("measuring.*")]
    assert workers and proc.pid not in workers
    time.sleep(0.5)
    for pid in workers:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        pytest.fail(f"worker {pid} still running")


# --------------------------------------------------------------------------- 11. runs beyond bounds


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--frames", "100000000000"], "needs 48.8 TB, more than the memory limit of"),
        (["--frames", "1" * 30], "more than the memory limit of"),
        (["--substeps", "100000000000000000000000"], "--substeps must be between 1 and 10000"),
        (["--iterations", "100000000"], "--iterations must be between 1 and 10000000"),
    ],
    ids=["1e11-frames", "30-digit-frames", "1e23-substeps", "1e8-iterations"],
)
def test_simulate_refuses_what_it_could_not_finish(tmp_path, argv, says):
    """MemoryError and "maximum allowed dimension exceeded" were exit 4; ``--substeps 1e23``
    ran forever.  Each is one sentence and exit 2 now, at once."""
    r = cli_process("simulate", "chain", *argv, cwd=tmp_path, timeout=120)
    assert r.code == 2 and says in r.err and r.out == "", r
    assert len(r.err.strip().splitlines()) == 1 and "Traceback" not in r.err
