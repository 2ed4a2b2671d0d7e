"""``constraint-lab compile`` and what a first Warp compile says (issue 29).

In fresh processes with empty kernel caches (a temporary ``WARP_CACHE_PATH`` and
``CONSTRAINT_LAB_WARP_CACHE``): ``compile`` prints a line per kernel it compiles, with the
seconds, and a line per solver; afterwards a new process builds that solver without compiling
anything (the compile counter stays at 0) and says nothing.  From Python, a first compile says
once on stderr what it compiles, that the cost is once per machine and where the cache lives,
unless ``CONSTRAINT_LAB_QUIET=1``.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")

BUILD = """
import numpy as np, constraint_lab as cl
from constraint_lab.solver import compile_log
reg = cl.load(plugins_dir=False, entry_points=False)
scene = cl.Scene(np.random.default_rng(1).normal(size=(10, 3)))
scene.add(reg["distance"], [[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]], rest=1.0)
cl.Solver(scene, backend="warp", device="cpu").project(3)
print("compiled", compile_log.COMPILES)
"""


def _env(tmp_path, quiet: bool) -> dict:
    env = dict(os.environ, WARP_CACHE_PATH=str(tmp_path / "warp"), CONSTRAINT_LAB_WARP_CACHE=str(tmp_path / "cl"))
    env.pop("CONSTRAINT_LAB_QUIET", None)
    if quiet:
        env["CONSTRAINT_LAB_QUIET"] = "1"
    return env


def _run(args: list[str], env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=600, env=env)


def _ours(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if not line.startswith("Warp CUDA ")]


def test_compile_warms_the_cache_so_a_new_process_compiles_nothing(tmp_path):
    env = _env(tmp_path, quiet=False)
    run = _run(["-m", "constraint_lab", "--no-entry-points", "compile", "distance", "--dim", "3"], env)
    assert run.returncode == 0, run.stderr
    lines = _ours(run.stderr)
    assert (
        lines[0]
        == "constraint-lab: compiling Warp kernels for distance 3D: the solver's program, central (once per machine) ..."
    )
    assert lines[1].startswith(
        "constraint-lab: compiled Warp kernels for distance 3D: the solver's program, central in "
    )
    assert lines[1].endswith(" s") and len(lines) == 2
    assert "distance 3D, central, colored: ready (1 kernel(s) compiled, " in run.stdout
    again = _run(["-c", BUILD], env)
    assert again.returncode == 0, again.stderr
    assert again.stdout.split() == ["compiled", "0"] and _ours(again.stderr) == []


def test_a_first_compile_from_python_says_so_once_unless_quiet(tmp_path):
    env = _env(tmp_path, quiet=False)
    two = BUILD.replace('reg["distance"], [[0, 1]', 'reg["tether"], [[0, 1]').replace("rest=1.0", "max_length=1.0")
    run = _run(["-c", BUILD + two], env)
    assert run.returncode == 0, run.stderr
    lines = _ours(run.stderr)
    assert len(lines) == 1, lines  # two constraints compiled, one notice
    assert lines[0].startswith("constraint_lab: compiling Warp kernels (distance 3D: the solver's program, central)")
    assert "one-time cost on this machine" in lines[0] and str(tmp_path / "warp") in lines[0]
    assert "CONSTRAINT_LAB_QUIET=1 silences this" in lines[0]
    quiet = _run(
        [
            "-c",
            BUILD.replace("distance", "attachment").replace(
                "[[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]], rest=1.0", "[[0], [1]], target=[[0.0, 0.0, 0.0]] * 2"
            ),
        ],
        _env(tmp_path, quiet=True),
    )
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout.split() == ["compiled", "1"] and _ours(quiet.stderr) == []


UNTRACEABLE = """
import numpy as np
import constraint_lab as cl


@cl.constraint(arity=2, dims=(2,))
def hypot_link(a, b, rest):
    u = b - a
    return np.hypot(u[..., 0], u[..., 1]) - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [hypot_link]
"""


def test_compile_names_what_it_cannot_compile(cli, tmp_path):
    """A named constraint the backend cannot run is said and fails the run (exit 1), before
    any kernel compiles; an unknown name is exit 5, as everywhere."""
    plugin = tmp_path / "untraceable.py"
    plugin.write_text(UNTRACEABLE)
    result = cli("--no-entry-points", "--plugin", plugin, "compile", "hypot_link")
    assert result.code == 1, result.err
    assert "hypot_link 2D: skipped: constraint 'hypot_link' cannot be traced" in result.out
    assert "the numpy backend (backend='numpy') runs this constraint" in result.out
    assert cli("--no-entry-points", "compile", "no_such_thing").code == 5
