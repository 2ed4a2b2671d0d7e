"""``constraint-lab codegen NAME --lang c|python|warp [--dim D] [--out FILE]``."""

from __future__ import annotations

from pathlib import Path

import codegen_cases
import pytest

from constraint_lab.cli import ExitCode, main

CASES_FILE = str(Path(codegen_cases.__file__))


def run(capsys, *argv):
    code = main(["--plugin", CASES_FILE, "--no-entry-points", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_prints_c_for_the_last_declared_dim(capsys):
    code, out, err = run(capsys, "codegen", "pair_rows")
    assert code == ExitCode.OK and err == ""
    assert out == codegen_cases.pair_rows.codegen("c", 3)


def test_python_to_a_file(capsys, tmp_path):
    dest = tmp_path / "quadric_2d.py"
    code, out, err = run(capsys, "codegen", "quadric", "--lang", "python", "--dim", "2", "--out", str(dest))
    assert code == ExitCode.OK and out == "" and err == ""
    assert dest.read_text() == codegen_cases.quadric.codegen("python", 2)
    assert [p.name for p in tmp_path.iterdir()] == ["quadric_2d.py"]  # no temp file left


def test_function_name_option(capsys):
    code, out, _ = run(capsys, "codegen", "quadric", "--function", "quadric_3d")
    assert code == ExitCode.OK and "void quadric_3d(const double *x" in out


@pytest.mark.parametrize(
    ("argv", "exit_code", "message"),
    [
        (
            ["codegen", "untraceable"],
            ExitCode.USAGE,
            "constraint 'untraceable' cannot be traced with sympy: a Python branch",
        ),
        (
            ["codegen", "soft-min.2", "--dim", "3"],
            ExitCode.USAGE,
            "constraint 'soft-min.2' is declared for dims 2, not 3",
        ),
        (["codegen", "no_such_constraint"], ExitCode.NO_MATCH, "no constraint matches 'no_such_constraint'"),
        (["codegen", "p[ao]*"], ExitCode.USAGE, "'p[ao]*' matches 2 constraints (pair_rows, powers)"),
        (
            ["codegen", "quadric", "--function", "double"],
            ExitCode.USAGE,
            "'double' cannot name the generated C99 function",
        ),
        (["codegen", "quadric", "--lang", "fortran"], ExitCode.USAGE, "invalid choice: 'fortran'"),
        (
            ["codegen", "quadric", "--out", "/no/such/folder/q.c"],
            ExitCode.USAGE,
            "cannot write --out /no/such/folder/q.c",
        ),
    ],
)
def test_failures_are_one_sentence(capsys, argv, exit_code, message):
    code, out, err = run(capsys, *argv)
    assert code == exit_code
    assert out == "" and "Traceback" not in err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_failed_write_keeps_the_old_file(capsys, tmp_path):
    dest = tmp_path / "kept.c"
    dest.write_text("old")
    code, _, _ = run(capsys, "codegen", "untraceable", "--out", str(dest))
    assert code == ExitCode.USAGE and dest.read_text() == "old"


def test_warp_module(capsys):
    code, out, err = run(capsys, "codegen", "quadric", "--lang", "warp", "--dim", "2")
    assert code == ExitCode.OK and err == ""
    assert out == codegen_cases.quadric.codegen("warp", 2)
    assert "@wp.func\ndef quadric_value(x: quadric_x, p: quadric_p):" in out


def test_a_function_name_another_constraint_generates_is_refused(capsys, tmp_path):
    plugin = tmp_path / "versions.py"
    plugin.write_text(
        "import constraint_lab as cl\n\n"
        "def make(name):\n"
        "    @cl.constraint(arity=2, name=name, dims=(2,))\n"
        "    def spring(a, b, rest):\n"
        "        return cl.ops.norm(a - b) - rest\n"
        "    return spring\n\n"
        "ALL = [make(n) for n in ('spring-v1', 'spring.v1', 'spring_v1')]\n\n"
        "@cl.hookimpl\ndef constraint_lab_constraints():\n    return ALL\n"
    )
    code, out, err = run(capsys, "--plugin", str(plugin), "codegen", "spring.v1", "--lang", "python")
    assert code == ExitCode.USAGE and out == ""
    assert err == (
        "constraint-lab: error: constraint 'spring.v1' would generate the numpy function spring_v1, which "
        f"constraint 'spring_v1' ({plugin}) generates too (two functions of one name do not link in one "
        "engine); name this one with --function IDENT\n"
    )
    code, out, _ = run(capsys, "--plugin", str(plugin), "codegen", "spring.v1", "--function", "spring_dot_v1")
    assert code == ExitCode.OK and "void spring_dot_v1(" in out
    code, out, _ = run(capsys, "--plugin", str(plugin), "codegen", "spring_v1")
    assert code == ExitCode.OK and "void spring_v1(" in out
