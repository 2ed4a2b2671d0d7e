"""Broken plugins: each failure is named with its file or entry point, one line, and the
other plugins still load; ``--strict-plugins`` makes any of them fatal (exit 3), duplicate
names are always fatal (exit 3) and name both sources."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from reliability_helpers import GOOD_PLUGIN, assert_clean, write_plugin

import constraint_lab as cl
from constraint_lab.cli import ExitCode

HOOK = "import constraint_lab as cl\nfrom constraint_lab import ops\n"

# name -> (plugin source, fragment its error must contain)
BROKEN = {
    "syntax": ("def broken(:\n    pass\n", "syntax error at line 1"),
    "indent": ("import constraint_lab as cl\n  x = 1\n", "syntax error at line 2"),
    "missing_import": ("import no_such_module_xyz\n", "No module named 'no_such_module_xyz'"),
    "import_raises": ("raise RuntimeError('plugin exploded at import')\n", "RuntimeError: plugin exploded at import"),
    "exits_on_import": ("import sys\nsys.exit(7)\n", "called sys.exit(7)"),
    "bad_decorator": (
        HOOK + "@cl.constraint(arity=3)\ndef two_points(a, b):\n    return a\n",
        "arity=3 but the function takes 2 point argument(s)",
    ),
    "star_args": (HOOK + "@cl.constraint(arity=1)\ndef f(*pts):\n    return 0\n", "*args/**kwargs"),
    "non_string_name": (
        HOOK + "@cl.constraint(arity=1, name=3)\ndef f(a):\n    return a[..., 0]\n",
        "constraint name must be a string, got int",
    ),
    "bad_kind": (
        HOOK + "@cl.constraint(arity=1, kind='unequal')\ndef f(a):\n    return a[..., 0]\n",
        "kind must be one of",
    ),
    "hook_signature": (
        HOOK + "@cl.hookimpl\ndef constraint_lab_constraints(registry):\n    return []\n",
        "invalid hook constraint_lab_constraints(registry)",
    ),
    "hook_raises": (
        HOOK + "@cl.hookimpl\ndef constraint_lab_constraints():\n    return 1 / 0\n",
        "constraint_lab_constraints() raised: ZeroDivisionError",
    ),
    "hook_exits": (
        HOOK + "import sys\n@cl.hookimpl\ndef constraint_lab_constraints():\n    sys.exit('bye')\n",
        "constraint_lab_constraints() raised: called sys.exit('bye')",
    ),
    "generator_raises": (
        HOOK + "@cl.constraint(arity=1)\ndef g(a, rest):\n    return a[..., 0] - rest\n"
        "@cl.hookimpl\ndef constraint_lab_constraints():\n    yield g\n    raise KeyError('half way')\n",
        "constraint_lab_constraints() raised: KeyError",
    ),
    "returns_function": (
        HOOK + "def f(a, b):\n    return 0\n@cl.hookimpl\ndef constraint_lab_constraints():\n    return [f]\n",
        "returned function 'f', which is not a constraint",
    ),
    "returns_number": (
        HOOK + "@cl.hookimpl\ndef constraint_lab_constraints():\n    return 42\n",
        "must return an iterable of constraints, got int",
    ),
    "returns_mapping": (
        HOOK + "@cl.hookimpl\ndef constraint_lab_constraints():\n    return {'a': 1}\n",
        "must return an iterable of constraints, got dict",
    ),
    "bad_scenes": (
        HOOK + "@cl.hookimpl\ndef constraint_lab_scenes():\n    return {'s': 3}\n",
        "is not a named callable scene builder",
    ),
    "unknown_hook": (
        HOOK + "@cl.hookimpl\ndef constraint_lab_constraint():\n    return []\n",
        "unknown hook(s) constraint_lab_constraint",
    ),
    "unmarked_hook": (
        HOOK + "@cl.constraint(arity=1)\ndef lost(a, rest):\n    return a[..., 0] - rest\n"
        "def constraint_lab_constraints():\n    return [lost]\n",
        "constraint_lab_constraints is not marked with @cl.hookimpl",
    ),
    "same_twice": (
        HOOK + "@cl.constraint(arity=1)\ndef once(a, rest):\n    return a[..., 0] - rest\n"
        "@cl.hookimpl\ndef constraint_lab_constraints():\n    return [once]\n",
        None,
    ),
}
BROKEN.pop("same_twice")  # duplicates are fatal, tested on their own below


@pytest.fixture
def broken_dir(tmp_path):
    d = tmp_path / "plugins"
    d.mkdir()
    for name, (text, _) in BROKEN.items():
        write_plugin(d, name, text)
    write_plugin(d, "zz_good", GOOD_PLUGIN.format(name="survivor"))
    return d


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_each_broken_plugin_is_named_and_isolated(tmp_path, name):
    text, fragment = BROKEN[name]
    bad = write_plugin(tmp_path, name, text)
    good = write_plugin(tmp_path, "good_one", GOOD_PLUGIN.format(name="survivor"))
    reg = cl.load(plugins=[bad, good], plugins_dir=False, entry_points=False)
    assert "survivor" in reg and "distance" in reg
    [failed] = reg.errors
    assert failed.source == str(bad)
    assert fragment in failed.error and str(bad) in failed.error, failed.error
    assert "\n" not in failed.error  # one sentence, even for pluggy's three-line message
    assert not failed.constraints and not failed.scenes  # nothing half-registered
    with pytest.raises(cl.PluginError) as info:
        cl.load(plugins=[bad, good], plugins_dir=False, entry_points=False, strict=True)
    assert str(bad) in str(info.value)


def test_one_folder_of_broken_plugins_with_a_good_one(cli, broken_dir):
    result = cli("--no-entry-points", "--plugins-dir", broken_dir, "list")
    assert_clean(result, codes={0})
    assert "survivor" in result.out and "distance" in result.out
    warnings = [ln for ln in result.err.splitlines() if ln.startswith("constraint-lab: warning:")]
    assert len(warnings) == len(BROKEN)
    for name in BROKEN:
        assert sum(str(broken_dir / f"{name}.py") in w for w in warnings) == 1, name


def test_plugins_command_reports_every_failure_as_json(cli, broken_dir):
    result = cli("--no-entry-points", "--plugins-dir", broken_dir, "plugins", "--json")
    assert_clean(result, codes={0})
    infos = {Path(p["source"]).stem: p for p in json.loads(result.out)["plugins"]}
    for name, (_, fragment) in BROKEN.items():
        assert not infos[name]["ok"] and fragment in infos[name]["error"], name
    assert infos["zz_good"]["ok"] and infos["zz_good"]["constraints"] == ["survivor"]


def test_strict_plugins_exits_3_in_one_sentence(cli, broken_dir):
    result = cli("--no-entry-points", "--plugins-dir", broken_dir, "--strict-plugins", "list")
    assert_clean(result, codes={ExitCode.PLUGIN})
    assert f"and {len(BROKEN) - 1} more" in result.err and str(broken_dir) in result.err
    assert result.out == ""


def test_strict_after_the_command_too(cli, tmp_path):
    bad = write_plugin(tmp_path, "bad", "def (:\n")
    result = cli("list", "--plugin", bad, "--strict-plugins", "--no-entry-points")
    assert_clean(result, codes={ExitCode.PLUGIN})
    assert str(bad) in result.err


def test_printing_plugin_does_not_corrupt_json_stdout(cli, tmp_path):
    chatty = write_plugin(
        tmp_path,
        "chatty",
        "print('hello from a plugin')\n"
        + GOOD_PLUGIN.format(name="chatty_c").replace("return [chatty_c]", "print('hook!')\n    return [chatty_c]"),
    )
    result = cli("--no-entry-points", "--plugin", chatty, "list", "--json")
    assert_clean(result, codes={0})
    assert "chatty_c" in {c["name"] for c in json.loads(result.out)["constraints"]}
    assert "hello from a plugin" in result.err and "hook!" in result.err


def test_keyboard_interrupt_in_a_plugin_is_not_swallowed(cli, tmp_path):
    stuck = write_plugin(tmp_path, "stuck", "raise KeyboardInterrupt\n")
    with pytest.raises(KeyboardInterrupt):
        cl.load(plugins=[stuck], plugins_dir=False, entry_points=False)
    result = cli("--no-entry-points", "--plugin", stuck, "list")
    assert result.code == ExitCode.INTERRUPTED and "interrupted" in result.err


# ----------------------------------------------------------------- duplicates


def test_duplicate_across_files_exits_3_naming_both(cli, tmp_path):
    one = write_plugin(tmp_path, "one", GOOD_PLUGIN.format(name="twin"))
    two = write_plugin(tmp_path, "two", GOOD_PLUGIN.format(name="twin"))
    result = cli("--no-entry-points", "--plugin", one, "--plugin", two, "list")
    assert_clean(result, codes={ExitCode.PLUGIN})
    assert "'twin'" in result.err and str(one) in result.err and str(two) in result.err


def test_duplicate_of_the_standard_library(tmp_path):
    mine = write_plugin(tmp_path, "mine", GOOD_PLUGIN.format(name="distance"))
    with pytest.raises(cl.DuplicateConstraintError) as info:
        cl.load(plugins=[mine], plugins_dir=False, entry_points=False)
    assert str(mine) in str(info.value) and "distance.py" in str(info.value)


def test_duplicate_inside_one_plugin(tmp_path):
    text = HOOK + (
        "@cl.constraint(arity=1)\ndef once(a, rest):\n    return a[..., 0] - rest\n"
        "@cl.hookimpl\ndef constraint_lab_constraints():\n    return [once, once]\n"
    )
    path = write_plugin(tmp_path, "twice", text)
    with pytest.raises(cl.DuplicateConstraintError, match=r"'once' is defined twice by .*twice\.py"):
        cl.load(plugins=[path], plugins_dir=False, entry_points=False)


def test_duplicate_scene_names_both_sources(tmp_path):
    text = (
        HOOK + "def chain_x():\n    return None\n@cl.hookimpl\ndef constraint_lab_scenes():\n"
        "    return {'dup_scene': chain_x}\n"
    )
    one, two = write_plugin(tmp_path, "s1", text), write_plugin(tmp_path, "s2", text)
    with pytest.raises(cl.DuplicateConstraintError) as info:
        cl.load(plugins=[one, two], plugins_dir=False, entry_points=False)
    assert "scene 'dup_scene'" in str(info.value)
    assert str(one) in str(info.value) and str(two) in str(info.value)


def test_same_file_given_twice_is_loaded_once(tmp_path):
    one = write_plugin(tmp_path, "one", GOOD_PLUGIN.format(name="single"))
    reg = cl.load(plugins=[one, one, tmp_path], plugins_dir=False, entry_points=False)
    assert "single" in reg and not reg.errors


# ----------------------------------------------------------------- entry points


def _dist(tmp_path: Path, entry: str) -> None:
    info = tmp_path / "broken_dist-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-dist\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[constraint_lab]\n{entry}\n")


@pytest.mark.parametrize(
    "entry, fragment",
    [
        ("gone = no_such_entry_point_module", "No module named 'no_such_entry_point_module'"),
        ("attr = ep_mod_ok:no_such_attribute", "AttributeError"),
        ("raises = ep_mod_raises", "RuntimeError: entry point exploded"),
    ],
)
def test_broken_entry_point_is_named(tmp_path, monkeypatch, entry, fragment):
    (tmp_path / "ep_mod_ok.py").write_text(GOOD_PLUGIN.format(name="ep_good"))
    (tmp_path / "ep_mod_raises.py").write_text("raise RuntimeError('entry point exploded')\n")
    _dist(tmp_path, entry)
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = cl.load(plugins_dir=False)
    [failed] = [p for p in reg.errors if p.kind == "entry point"]
    name = entry.split(" =")[0]
    assert f"entry point '{name}' (broken-dist 0.1)" in failed.error
    assert fragment in failed.error and "\n" not in failed.error
    assert "distance" in reg


def test_entry_point_duplicate_names_entry_point_and_file(tmp_path, monkeypatch):
    (tmp_path / "ep_twin.py").write_text(GOOD_PLUGIN.format(name="twin_ep"))
    _dist(tmp_path, "twin = ep_twin")
    monkeypatch.syspath_prepend(str(tmp_path))
    other = tmp_path / "other"
    other.mkdir()
    file = write_plugin(other, "file_twin", GOOD_PLUGIN.format(name="twin_ep"))
    with pytest.raises(cl.DuplicateConstraintError) as info:
        cl.load(plugins=[file], plugins_dir=False)
    assert "entry point 'twin' (broken-dist 0.1)" in str(info.value) and str(file) in str(info.value)


# ----------------------------------------------------------------- --plugin values


@pytest.mark.parametrize(
    "spec, fragment",
    [
        ("", "an empty --plugin value"),
        ("   ", "an empty --plugin value"),
        ("missing.py", "no such file"),
        ("no/such/dir/plugin.py", "no such file"),
        ("not a module", "neither an existing .py file nor a module name"),
        (".relative_module", "neither an existing .py file nor a module name"),
        ("trailing.", "neither an existing .py file nor a module name"),
        ("no_such_plugin_module_xyz", "No module named 'no_such_plugin_module_xyz'"),
        ("pkg_xyz.sub", "No module named 'pkg_xyz'"),
    ],
)
def test_malformed_plugin_values(cli, tmp_path, monkeypatch, spec, fragment):
    monkeypatch.chdir(tmp_path)
    result = cli("--no-entry-points", "--plugin", spec, "list")
    assert_clean(result, codes={0})
    assert fragment in result.err and "distance" in result.out
    result = cli("--no-entry-points", "--strict-plugins", "--plugin", spec, "list")
    assert_clean(result, codes={ExitCode.PLUGIN})
    assert fragment in result.err


def test_plugin_that_is_not_python(cli, tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    result = cli("--no-entry-points", "--strict-plugins", "--plugin", tmp_path / "notes.txt", "list")
    assert_clean(result, codes={ExitCode.PLUGIN})
    assert "not a .py file" in result.err


def test_missing_plugins_dir(cli, tmp_path):
    result = cli("--no-entry-points", "--plugins-dir", tmp_path / "nope", "list")
    assert_clean(result, codes={0})
    assert "no such directory" in result.err
    result = cli("--no-entry-points", "--strict-plugins", "--plugins-dir", tmp_path / "nope", "list")
    assert_clean(result, codes={ExitCode.PLUGIN})


def test_broken_plugins_folder_in_a_real_process(broken_dir):
    """The console entry point, not just main(): warnings on stderr, table on stdout, exit 0."""
    run = subprocess.run(
        [sys.executable, "-m", "constraint_lab", "--no-entry-points", "--plugins-dir", str(broken_dir), "list"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0 and "survivor" in run.stdout
    assert "Traceback" not in run.stderr and run.stderr.count("warning:") == len(BROKEN)
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "constraint_lab",
            "--no-entry-points",
            "--plugins-dir",
            str(broken_dir),
            "--strict-plugins",
            "plugins",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 3 and "Traceback" not in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_odd_files_in_a_plugins_folder(tmp_path):
    """Dangling links are each reported (not deduplicated as 'same content'), a folder named
    x.py is not a plugin, bad encodings and BOMs are handled, an empty file is a plugin with
    nothing in it."""
    d = tmp_path / "plugins"
    d.mkdir()
    (d / "folder.py").mkdir()
    (d / "dangling_one.py").symlink_to(tmp_path / "nowhere_1.py")
    (d / "dangling_two.py").symlink_to(tmp_path / "nowhere_2.py")
    (d / "latin1.py").write_bytes(b'x = "\xff\xfe"\n')
    (d / "bom.py").write_bytes(b"\xef\xbb\xbf" + GOOD_PLUGIN.format(name="with_bom").encode())
    (d / "empty.py").write_text("")
    reg = cl.load(plugins_dir=d, entry_points=False)
    errors = {Path(p.source).name: p.error for p in reg.errors}
    assert set(errors) == {"dangling_one.py", "dangling_two.py", "latin1.py"}
    assert "no such file (a dangling link?)" in errors["dangling_one.py"]
    assert "no such file" in errors["dangling_two.py"]
    assert "syntax error at line 1" in errors["latin1.py"]
    assert "with_bom" in reg
    assert "folder" not in {p.name for p in reg.plugins}
    assert {p.name for p in reg.plugins if p.ok} >= {"bom", "empty"}


def test_a_single_plugin_path_as_a_string(tmp_path):
    one = write_plugin(tmp_path, "solo", GOOD_PLUGIN.format(name="solo"))
    for spec in (str(one), one):
        reg = cl.load(plugins=spec, plugins_dir=False, entry_points=False)
        assert "solo" in reg and not reg.errors
