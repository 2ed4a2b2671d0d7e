"""CLI fuzz: random combinations of every command's arguments -- good, bad and nonsense
values, misplaced options, broken plugins -- must always end with an exit code of the
contract (0, 1, 2, 3, 5), never a traceback or an internal error, never leave a temporary
file behind, and a failure is one ``constraint-lab: error:`` line.

Runs ``main(argv)`` in-process for speed (the commands are kept cheap: one or two constraints,
one or two samples, a couple of frames), plus a few real subprocesses."""

from __future__ import annotations

import json
import os
import random
import shlex
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from reliability_helpers import GOOD_PLUGIN, Result, assert_clean, bad_input_folder, write_plugin

from constraint_lab.cli import main
from constraint_lab.gradients import METHODS
from constraint_lab.solver import SCHEMES


class Draw:
    """Seeded choices: mostly valid values (so the fuzz reaches past argument parsing into
    the commands), sometimes invalid ones."""

    def __init__(self, seed: int):
        self.rng = random.Random(seed)

    def pick(self, valid, invalid=(), p_invalid=0.2):
        pool = invalid if invalid and self.rng.random() < p_invalid else valid
        return self.rng.choice(list(pool))

    def chance(self, p: float) -> bool:
        return self.rng.random() < p


OUTPUTS = (
    ["out.json", "out.npz", "out.gif", "out.png", "out.html", "out.md", "out.xml", "out.c", "-"],
    ["out.txt", "missing/out.json", "afile/out.json", "adir", ""],
)
NAMES = (["distance", "area", "dist*", "fuzz_good", "fuzz_bad_*", "tether"], ["nope", "", "*x*"])
SEEDS = (["0", "1", "12345"], ["-1", "abc", "", "1e9", "2.5", "--"])

# per command: (option, valid values, invalid values); None as values marks a plain flag
OPTIONS = {
    "plugins": [("--json", None, None)],
    "list": [("--json", None, None)],
    "report": [
        ("--dim", ["2", "3"], ["4", "0", "x"]),
        ("--samples", ["1", "2"], ["0", "-1", "x"]),
        ("--seed", *SEEDS),
        ("--json", *OUTPUTS),
        ("--json", None, None),
        ("--markdown", *OUTPUTS),
        ("--junit", *OUTPUTS),
        ("--html", *OUTPUTS),
    ],
    "baseline": [("--dim", ["2", "3"], ["4"]), ("--samples", ["1", "2"], ["0", "-1"]), ("--seed", *SEEDS)],
    "check": [("--strict", None, None), ("-v", None, None), ("--markdown", *OUTPUTS), ("--junit", *OUTPUTS)],
    "simulate": [
        ("--frames", ["2", "3"], ["0", "-1", "x"]),
        ("--dt", ["0.01", "0.1"], ["0", "-1", "1e-300", "1e300", "nan", "x"]),
        ("--substeps", ["1", "2"], ["0", "x"]),
        ("--iterations", ["1", "3"], ["0", "-3"]),
        ("--gradient", list(METHODS), ["bogus"]),  # every method and scheme the CLI offers
        ("--scheme", list(SCHEMES), ["bogus"]),
        ("--param", ["n=3", "n=5", "size=3"], ["n=0", "n=-2", "n=abc", "nosuch=1", "n"]),
        ("--out", *OUTPUTS),
    ],
    "codegen": [
        ("--lang", ["c", "python"], ["fortran"]),
        ("--dim", ["2", "3"], ["4", "x"]),
        ("--out", *OUTPUTS),
        ("--function", ["f", "grad_c"], ["two words", "int", "9x"]),
    ],
}
GLOBALS = [
    ("--strict-plugins", None, None),
    (
        "--plugin",
        ["fuzz_good.py", "fuzz_bad_fn.py"],
        ["fuzz_broken.py", "missing.py", "", "a b", "adir", "os.path", ".hidden"],
    ),
    ("--plugins-dir", ["plugdir"], ["missing", "afile", ""]),
]
NOISE = ["--bogus", "-x", "list", "--json", "--", "-", "--help", "--version"]


def options(draw: Draw, table, most: int) -> list[str]:
    out = []
    for _ in range(draw.rng.randint(0, most) if table else 0):
        name, valid, invalid = draw.rng.choice(table)
        out += [name] if valid is None else [name, draw.pick(valid, invalid)]
    return out


def command_line(seed: int) -> list[str]:
    draw = Draw(seed)
    command = draw.pick(sorted(OPTIONS), ["", "frobnicate"], p_invalid=0.05)
    argv = ["--no-entry-points"] + options(draw, GLOBALS, 2)
    if command:
        argv.append(command)
    if command == "baseline":
        argv.append(draw.pick(["new.json", "good.json"], ["missing/b.json", "adir", ""]))
    if command == "check":
        argv += ["--baseline", draw.pick(["good.json"], ["corrupt.json", "empty.json", "missing.json", "adir"])]
    if command in ("report", "baseline", "check", "codegen"):
        argv += [draw.pick(*NAMES) for _ in range(1 if command == "codegen" else draw.rng.randint(1, 2))]
    if command == "simulate":
        argv.append(draw.pick(["chain", "pendulum", "cloth", "softbody"], ["nope", ""]))
    argv += options(draw, OPTIONS.get(command, []), 4)
    if command in ("report", "baseline") and "--samples" not in argv:
        argv += ["--samples", "1"]  # keep measuring cheap
    if command == "simulate" and "--frames" not in argv:
        argv += ["--frames", "2"]
    if draw.chance(0.1):  # a stray token somewhere
        argv.insert(draw.rng.randint(1, len(argv)), draw.rng.choice(NOISE))
    return argv


BAD_FUNCTIONS = """
import constraint_lab as cl
from constraint_lab import ops

@cl.constraint(arity=2)
def fuzz_bad_nan(a, b, rest):
    return ops.norm(a - b) * float("nan") + rest

@cl.constraint(arity=2)
def fuzz_bad_raises(a, b, rest):
    raise RuntimeError("not written yet")

@cl.constraint(arity=2)
def fuzz_bad_shape(a, b, rest):
    return a - b + rest

_calls = []

@cl.constraint(arity=2)
def fuzz_bad_random(a, b, rest):
    _calls.append(1)
    return ops.norm(a - b) - rest + 1e-9 * len(_calls)

@cl.hookimpl
def constraint_lab_constraints():
    return [fuzz_bad_nan, fuzz_bad_raises, fuzz_bad_shape, fuzz_bad_random]
"""


@pytest.fixture(scope="module")
def playground(tmp_path_factory):
    d = bad_input_folder(tmp_path_factory.mktemp("fuzz"))
    (d / "plugdir").mkdir()
    write_plugin(d, "fuzz_good", GOOD_PLUGIN.format(name="fuzz_good"))
    write_plugin(d / "plugdir", "dir_good", GOOD_PLUGIN.format(name="fuzz_dir_good"))
    write_plugin(d / "plugdir", "dir_broken", "import nowhere_to_be_found\n")
    write_plugin(d, "fuzz_broken", "def broken(:\n")
    write_plugin(d, "fuzz_bad_fn", BAD_FUNCTIONS)
    return d


def run_in(folder: Path, argv: list[str], capsys) -> Result:
    capsys.readouterr()
    old = os.getcwd()
    os.chdir(folder)
    try:
        code = main(argv)
    finally:
        os.chdir(old)
    out, err = capsys.readouterr()
    return Result(int(code), out, err)


def no_temporaries(folder: Path) -> None:
    stray = [p.name for p in folder.rglob(".*") if p.is_file()]
    assert not stray, stray


FUZZ_RUNS = 250


def test_fuzzed_command_lines(playground, capsys, monkeypatch):
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)
    failures, codes = [], Counter()
    for seed in range(FUZZ_RUNS):
        argv = command_line(seed)
        result = run_in(playground, argv, capsys)
        codes[result.code] += 1
        try:
            assert_clean(result)
            no_temporaries(playground)
            if result.code == 0 and argv[-2:] == ["--json", "-"] and "--help" not in argv:
                json.loads(result.out)
        except AssertionError as exc:
            failures.append(f"seed {seed}: {shlex.join(argv)}\n    {str(exc)[:400]}")
    assert not failures, "\n".join(failures)
    # the fuzz must reach the commands, not only the argument parser
    assert codes[0] >= FUZZ_RUNS // 4 and codes[2] >= FUZZ_RUNS // 10, codes


def test_broken_error_functions_do_not_stop_the_report(playground, capsys):
    """The harness goes on: good constraints measured, broken ones failed entries, exit 1."""
    result = run_in(
        playground,
        [
            "--no-entry-points",
            "--plugin",
            "fuzz_bad_fn.py",
            "report",
            "distance",
            "fuzz_bad_*",
            "--dim",
            "2",
            "--samples",
            "2",
            "--json",
            "-",
        ],
        capsys,
    )
    assert_clean(result, codes={1})
    doc = json.loads(result.out)
    by_name = {c["name"]: c for c in doc["constraints"]}
    assert by_name["distance"]["status"] == "ok"
    for name, fragment in (
        ("fuzz_bad_nan", "NaN"),
        ("fuzz_bad_raises", "not written yet"),
        ("fuzz_bad_shape", "shape"),
        ("fuzz_bad_random", "not deterministic"),
    ):
        entry = by_name[name]
        assert entry["status"] != "ok" and fragment in entry["failure"] and name in entry["failure"], entry


def subprocess_run(folder: Path, *argv: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("GITHUB_STEP_SUMMARY", None)
    return subprocess.run(
        [sys.executable, "-m", "constraint_lab", "--no-entry-points", *argv],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )


@pytest.mark.parametrize(
    "argv, code",
    [
        (["report", "nope"], 5),
        (["--strict-plugins", "--plugin", "fuzz_broken.py", "list"], 3),
        (["check", "--baseline", "corrupt.json"], 2),
        (["simulate", "chain", "--frames", "2", "--out", "missing/x.gif"], 2),
        (["codegen", "distance", "--dim", "4"], 2),
    ],
)
def test_real_processes(playground, argv, code):
    run = subprocess_run(playground, *argv)
    assert run.returncode == code, run
    assert "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) == 1, run.stderr


CHATTY = """
import numpy as np
import constraint_lab as cl
from constraint_lab import ops

@cl.constraint(arity=2)
def chatty(a, b, rest):
    print("debug: evaluating", a.shape)
    return ops.norm(a - b) - rest

def chatty_scene(n=3):
    print("building the scene")
    s = cl.Scene(np.c_[np.arange(float(n)), np.zeros(n)])
    s.add(chatty, [[0, 1], [1, 2]])
    return s

@cl.hookimpl
def constraint_lab_constraints():
    return [chatty]

@cl.hookimpl
def constraint_lab_scenes():
    return [chatty_scene]
"""


@pytest.mark.parametrize(
    "argv, parse",
    [
        (["report", "chatty", "--dim", "2", "--samples", "2", "--json", "-"], json.loads),
        (["list", "--json"], json.loads),
        (["codegen", "chatty", "--lang", "python"], lambda text: compile(text, "generated", "exec")),
    ],
)
def test_prints_in_user_code_never_corrupt_stdout(capsys, tmp_path, argv, parse):
    write_plugin(tmp_path, "chatty", CHATTY)
    result = run_in(tmp_path, ["--no-entry-points", "--plugin", "chatty.py", *argv], capsys)
    assert_clean(result, codes={0})
    parse(result.out)
    assert "debug: evaluating" in result.err or argv[0] == "list"


def test_prints_in_a_scene_builder_go_to_stderr(capsys, tmp_path):
    write_plugin(tmp_path, "chatty", CHATTY)
    result = run_in(
        tmp_path, ["--no-entry-points", "--plugin", "chatty.py", "simulate", "chatty_scene", "--frames", "2"], capsys
    )
    assert_clean(result, codes={0})
    assert "building the scene" in result.err and "building" not in result.out


KINKY_SCENE = """
import warnings
import numpy as np
import constraint_lab as cl
from constraint_lab import ops

@cl.constraint(arity=2)
def kinky(a, b, rest):
    return ops.abs(a[..., 0] - b[..., 0]) - rest

def kinky_scene(n=3):
    warnings.warn("this scene is\\nexperimental")
    s = cl.Scene(np.c_[np.arange(float(n)), np.zeros(n)])
    s.add(kinky, [[0, 1], [1, 2]])
    return s

@cl.hookimpl
def constraint_lab_scenes():
    return [kinky_scene]
"""


def test_python_warnings_are_one_line(capsys, tmp_path):
    write_plugin(tmp_path, "kinky", KINKY_SCENE)
    result = run_in(
        tmp_path,
        [
            "--no-entry-points",
            "--plugin",
            "kinky.py",
            "simulate",
            "kinky_scene",
            "--frames",
            "2",
            "--gradient",
            "complex",
        ],
        capsys,
    )
    assert_clean(result, codes={0})
    assert result.err.splitlines() == [
        "constraint-lab: warning: UserWarning: this scene is experimental",
        "constraint-lab: warning: constraint 'kinky' uses abs under complex step: the derivative is "
        "exact away from the kink, undefined on it",
    ]
