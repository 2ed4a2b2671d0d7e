"""Bad command lines: each one exits with the contract's code and says what is wrong in one
sentence (never a traceback, never exit 4), and writes nothing."""

from __future__ import annotations

import json
import shlex

import pytest
from reliability_helpers import GOOD_PLUGIN, assert_clean, bad_input_folder, write_plugin

USAGE, NO_MATCH, PLUGIN, FAILED = 2, 5, 3, 1


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A folder with a small valid baseline, corrupt baselines, a file and a sub-folder."""
    d = bad_input_folder(tmp_path_factory.mktemp("cli"))
    write_plugin(d, "good_plugin", GOOD_PLUGIN.format(name="from_cli_plugin"))
    write_plugin(d, "untraceable", UNTRACEABLE)
    return d


UNTRACEABLE = """
import constraint_lab as cl
from constraint_lab import ops

@cl.constraint(arity=2)
def branchy(a, b, rest):
    d = ops.norm(a - b)
    return d - rest if float(d.sum()) > 0 else rest - d

@cl.hookimpl
def constraint_lab_constraints():
    return [branchy]
"""


CASES = [
    # global
    ("", USAGE, "a command is required"),
    ("frobnicate", USAGE, "invalid choice: 'frobnicate'"),
    ("list --frobnicate", USAGE, "unrecognized arguments: --frobnicate"),
    ("--plugin", USAGE, "expected one argument"),
    ("list extra", USAGE, "unrecognized arguments: extra"),
    # report
    ("report nope", NO_MATCH, "no constraint matches 'nope'"),
    ("report 'dist*' nope --samples 1", NO_MATCH, "no constraint matches 'nope'"),
    ("report distance --samples 0", USAGE, "--samples must be between 1"),
    ("report distance --samples -3", USAGE, "--samples must be between 1"),
    ("report distance --samples many", USAGE, "--samples must be an integer"),
    ("report distance --seed -1", USAGE, "--seed must be between 0"),
    ("report distance --dim 4", USAGE, "invalid choice: 4"),
    ("report distance --dim 1", USAGE, "invalid choice: 1"),
    ("report volume --dim 2 --samples 1", NO_MATCH, "declared for dim 2"),
    ("report distance --samples 1 --json missing/r.json", USAGE, "the folder missing does not exist"),
    ("report distance --samples 1 --html afile/r.html", USAGE, "afile"),
    ("report distance --samples 1 --junit adir", USAGE, "adir"),
    ("report distance --samples 1 --markdown missing/r.md", USAGE, "missing"),
    # baseline
    ("baseline", USAGE, "the following arguments are required: PATH"),
    ("baseline b.json nope", NO_MATCH, "no constraint matches 'nope'"),
    ("baseline b.json distance --samples 0", USAGE, "--samples must be between 1"),
    ("baseline b.json distance --seed -1", USAGE, "--seed must be between 0"),
    ("baseline b.json distance --dim 4", USAGE, "invalid choice: 4"),
    ("baseline missing/b.json distance --samples 1 --dim 2", USAGE, "the folder missing does not exist"),
    ("baseline adir distance --samples 1 --dim 2", USAGE, "is a folder"),
    # check
    ("check", USAGE, "the following arguments are required: --baseline"),
    ("check --baseline nope.json", USAGE, "nope.json does not exist"),
    ("check --baseline corrupt.json", USAGE, "corrupt.json is not valid JSON"),
    ("check --baseline empty.json", USAGE, "empty.json is not valid JSON"),
    ("check --baseline list.json", USAGE, "list.json is not a valid constraint_lab baseline"),
    ("check --baseline binary.json", USAGE, "binary.json"),
    ("check --baseline adir", USAGE, "adir is a directory"),
    ("check --baseline good.json nope", NO_MATCH, "no constraint matches 'nope'"),
    ("check --baseline good.json distance --junit missing/j.xml", USAGE, "missing"),
    # simulate
    ("simulate", USAGE, "the following arguments are required: scene"),
    ("simulate nope", USAGE, "unknown scene 'nope' (registered scenes:"),
    ("simulate chain --frames 0", USAGE, "--frames"),
    ("simulate chain --frames -2", USAGE, "--frames"),
    ("simulate chain --dt 0", USAGE, "--dt"),
    ("simulate chain --dt nan", USAGE, "--dt"),
    ("simulate chain --dt 1e-300 --frames 2", USAGE, "dt must give substeps between"),
    ("simulate chain --dt 1e300 --frames 2", USAGE, "dt must give substeps between"),
    ("simulate chain --gradient backward", USAGE, "invalid choice: 'backward'"),
    ("simulate chain --scheme red-black", USAGE, "invalid choice: 'red-black'"),
    ("simulate chain --param nosuch=1", USAGE, "has no parameter 'nosuch'"),
    ("simulate chain --param n", USAGE, "--param needs NAME=VALUE"),
    ("simulate chain --param n=abc --frames 1", USAGE, "chain"),
    ("simulate chain --param n=-4 --frames 1", USAGE, "chain"),
    ("simulate chain --frames 1 --out film.txt", USAGE, "the extension must be one of"),
    ("simulate chain --frames 1 --out missing/x.npz", USAGE, "the folder missing does not exist"),
    ("simulate chain --frames 1 --out afile/x.gif", USAGE, "afile"),
    # codegen
    ("codegen", USAGE, "the following arguments are required: NAME"),
    ("codegen nope", NO_MATCH, "no constraint matches 'nope'"),
    ("codegen '*'", USAGE, "codegen takes one"),
    ("codegen distance --lang fortran", USAGE, "invalid choice: 'fortran'"),
    ("codegen distance --dim 4", USAGE, "declared for dims"),
    ("codegen volume --dim 2", USAGE, "declared for dims"),
    ("codegen distance --function 'two words'", USAGE, "cannot name the generated"),
    ("codegen distance --out missing/d.c", USAGE, "the folder missing does not exist"),
    ("--plugin untraceable.py codegen branchy", USAGE, "constraint 'branchy' cannot be traced with sympy: "),
    ("--plugin untraceable.py codegen branchy --lang python --out b.py", USAGE, "cannot be traced"),
    # a folder nobody may create files in (root included)
    ("report distance --samples 1 --dim 2 --json /proc/r.json", USAGE, "cannot write /proc/r.json: "),
    ("codegen distance --out /proc/self/d.c", USAGE, "cannot write /proc/self/d.c: "),
    # plugins
    ("--strict-plugins --plugin missing_plugin.py list", PLUGIN, "missing_plugin.py: no such file"),
    ("--plugin good_plugin.py --plugin ./good_plugin.py --plugin adir/../good_plugin.py list", 0, ""),
]


@pytest.mark.parametrize("line, code, fragment", CASES, ids=[c[0] or "<empty>" for c in CASES])
def test_bad_arguments(cli, workdir, monkeypatch, line, code, fragment):
    monkeypatch.chdir(workdir)
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)
    before = {p.name: p.stat().st_mtime_ns for p in workdir.iterdir()}
    result = cli("--no-entry-points", *shlex.split(line))
    assert_clean(result, codes={code})
    assert fragment in result.err, result.err
    after = {p.name: p.stat().st_mtime_ns for p in workdir.iterdir()}
    if code:
        assert after == before  # a failed command writes nothing


def test_check_never_writes_the_baseline(cli, workdir, monkeypatch):
    monkeypatch.chdir(workdir)
    before = (workdir / "good.json").read_bytes()
    result = cli("--no-entry-points", "check", "--baseline", "good.json", "distance")
    assert_clean(result, codes={0})
    assert (workdir / "good.json").read_bytes() == before


def test_tampered_baseline_fails_with_exit_1(cli, workdir, monkeypatch, tmp_path):
    data = json.loads((workdir / "good.json").read_text())

    def shrink(node):
        if isinstance(node, dict):
            return {
                k: (
                    v * 1e-6 if k in ("median_error", "max_error", "best_error") and isinstance(v, float) else shrink(v)
                )
                for k, v in node.items()
            }
        if isinstance(node, list):
            return [shrink(v) for v in node]
        return node

    (tmp_path / "tampered.json").write_text(json.dumps(shrink(data)))
    monkeypatch.chdir(tmp_path)
    result = cli("--no-entry-points", "check", "--baseline", "tampered.json")
    assert_clean(result, codes={FAILED})
    assert "distance" in result.out + result.err


def test_json_to_stdout_is_only_json(cli, workdir, monkeypatch):
    monkeypatch.chdir(workdir)
    result = cli(
        "--no-entry-points",
        "--plugin",
        "good_plugin.py",
        "report",
        "distance",
        "--dim",
        "2",
        "--samples",
        "2",
        "--json",
        "-",
    )
    assert_clean(result, codes={0})
    doc = json.loads(result.out)
    assert [c["name"] for c in doc["constraints"]] == ["distance"]


def _drop(key):
    return lambda d: d.pop(key)


def _set(path, value):
    def mutate(d):
        node = d
        for k in path[:-1]:
            node = node[k] if not callable(k) else k(node)
        node[path[-1]] = value

    return mutate


def _entry(d):
    name = next(iter(d["constraints"]))
    return next(iter(d["constraints"][name]["dims"].values()))


CORRUPTIONS = {
    "no constraints": (_drop("constraints"), "'constraints' is missing or not an object"),
    "constraints is a list": (_set(["constraints"], []), "'constraints' is missing"),
    "no settings": (_drop("settings"), "'settings' is missing"),
    "samples 0": (_set(["settings", "samples"], 0), "settings.samples must be a positive integer"),
    "seed negative": (_set(["settings", "seed"], -5), "settings.seed must be a non-negative integer"),
    "dims 4": (_set(["settings", "dims"], [4]), "settings.dims must be null or a list of dimensions 2 and 3"),
    "future schema": (_set(["schema_version"], 99), "schema_version 99 is not supported"),
    "other schema": (_set(["schema"], "something.else"), "'schema' is 'something.else'"),
    "tolerance factor text": (_set(["tolerances", "best_error", "factor"], "x"), "must be a finite number"),
    "metric text": (
        lambda d: _entry(d)["gradient"]["central"].__setitem__("median_error", "small"),
        "median_error must be a number or null",
    ),
    "status unknown": (lambda d: _entry(d).__setitem__("status", "meh"), "status must be"),
}


@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_corrupt_baselines_exit_2_naming_the_file(cli, workdir, monkeypatch, tmp_path, name):
    mutate, fragment = CORRUPTIONS[name]
    data = json.loads((workdir / "good.json").read_text())
    mutate(data)
    path = tmp_path / "corrupted.json"
    path.write_text(json.dumps(data))
    before = path.read_bytes()
    monkeypatch.chdir(tmp_path)
    result = cli("--no-entry-points", "check", "--baseline", "corrupted.json")
    assert_clean(result, codes={USAGE})
    assert "baseline corrupted.json" in result.err and fragment in result.err, result.err
    assert path.read_bytes() == before
