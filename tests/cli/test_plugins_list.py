"""CLI: plugins and list, global options, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from constraint_lab.cli import ExitCode, main

PLUGIN = textwrap.dedent('''
    import constraint_lab as cl
    from constraint_lab import ops

    @cl.constraint(arity=4, dims=(3,))
    def tet_volume(a, b, c, d, rest):
        """Signed volume of a tetrahedron."""
        return ops.dot(ops.cross(b - a, c - a), d - a) / 6.0 - rest

    @cl.hookimpl
    def constraint_lab_constraints():
        return [tet_volume]
''')


@pytest.fixture
def plugin_file(tmp_path):
    path = tmp_path / "tet.py"
    path.write_text(PLUGIN)
    return path


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_list_json_shows_plugin_constraint(capsys, plugin_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "--plugin", str(plugin_file), "list", "--json")
    assert code == ExitCode.OK
    data = json.loads(out)
    by_name = {c["name"]: c for c in data["constraints"]}
    assert {"distance", "angle", "tet_volume"} <= set(by_name)
    tet = by_name["tet_volume"]
    assert tet == {
        "name": "tet_volume",
        "arity": 4,
        "rows": 1,
        "kind": "equality",
        "params": ["rest"],
        "dims": [3],
        "plugin": str(plugin_file),
        "doc": "Signed volume of a tetrahedron.",
    }


def test_global_options_after_the_command(capsys, plugin_file):
    code, out, _ = run(capsys, "list", "--plugin", str(plugin_file), "--no-entry-points")
    assert code == 0 and "tet_volume" in out


def test_plugins_table_and_json(capsys, plugin_file):
    code, out, _ = run(capsys, "--plugin", str(plugin_file), "plugins")
    assert code == 0
    assert "builtin" in out and "tet_volume" in out
    code, out, _ = run(capsys, "--plugin", str(plugin_file), "plugins", "--json")
    kinds = {p["name"]: p["kind"] for p in json.loads(out)["plugins"]}
    assert kinds["tet"] == "file"


def test_broken_plugin_warns_and_strict_exits_3(capsys, tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def (:\n")
    code, out, err = run(capsys, "--plugin", str(bad), "list")
    assert code == 0
    assert "warning" in err and str(bad) in err and "syntax error" in err
    assert "distance" in out
    code, out, err = run(capsys, "--plugin", str(bad), "--strict-plugins", "list")
    assert code == ExitCode.PLUGIN
    assert str(bad) in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_duplicate_exits_3_naming_both(capsys, tmp_path, plugin_file):
    twin = tmp_path / "twin.py"
    twin.write_text(PLUGIN)
    code, _, err = run(capsys, "--plugin", str(plugin_file), "--plugin", str(twin), "list")
    assert code == ExitCode.PLUGIN
    assert str(plugin_file) in err and str(twin) in err


def test_usage_errors_exit_2(capsys):
    code, _, err = run(capsys, "no-such-command")
    assert code == ExitCode.USAGE and "invalid choice" in err and "Traceback" not in err
    code, _, err = run(capsys, "list", "--frobnicate")
    assert code == ExitCode.USAGE
    code, _, err = run(capsys)
    assert code == ExitCode.USAGE


def test_python_dash_m_and_version():
    out = subprocess.run([sys.executable, "-m", "constraint_lab", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("constraint-lab ")
    out = subprocess.run([sys.executable, "-m", "constraint_lab", "list", "--json"], capture_output=True, text=True)
    assert out.returncode == 0
    assert "distance" in {c["name"] for c in json.loads(out.stdout)["constraints"]}
