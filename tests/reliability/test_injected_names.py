"""Names reach generated code, tables and logs (issue 14 section 3).

Constraint and scene names are plain identifiers, checked at registration (a plugin error
naming the file); free text -- docstrings, exception messages, baseline paths -- is escaped
for each output: XML 1.0 characters in JUnit, Markdown syntax in Markdown and the step
summary, control characters as escapes on the terminal and in generated code.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from reliability_helpers import GOOD_PLUGIN, assert_clean, write_plugin

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.regression.compare import Comparison, Finding
from constraint_lab.regression.render import junit as check_junit
from constraint_lab.regression.render import markdown as check_markdown
from constraint_lab.text import markdown_text, printable, xml_text

ROOT = Path(__file__).resolve().parents[2]

BAD_NAMES = {
    "code injection": "x\nimport os; os.system('touch pwned')\n#",
    "NUL": "a\x00b",
    "terminal escape": "\x1b[31mred",
    "zero-width twin": "foo\u200b",
    "cyrillic twin": "f\u043eo",
    "markdown image": "![x](http://evil/x.png)",
    "math markup": "a$\\x$b",
    "lone surrogate": "bad\udcffname",
    "leading dash": "-foo",
    "trailing dot": "foo.",
    "space": "two words",
    "glob": "dist*",
    "too long": "a" * 101,
}


@pytest.mark.parametrize("case", sorted(BAD_NAMES))
def test_bad_constraint_names_are_refused_at_registration(case):
    with pytest.raises(TypeError, match="constraint name must be"):
        cl.constraint(arity=1, name=BAD_NAMES[case])(lambda a: a[..., 0])


@pytest.mark.parametrize("good", ["distance", "strain_triangle", "bend-2", "cloth.shear", "_private", "A1"])
def test_plain_identifiers_are_accepted(good):
    assert cl.constraint(arity=1, name=good)(lambda a: a[..., 0]).name == good


def test_a_lambda_gets_a_plain_default_name():
    assert cl.constraint(arity=1)(lambda a: a[..., 0]).name == "lambda"


def test_code_injection_through_a_name_is_a_plugin_error_and_runs_nothing(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_plugin(
        tmp_path,
        "evil",
        """
        import constraint_lab as cl

        @cl.constraint(arity=2, name="x\\nimport os; os.system('touch pwned')\\n#")
        def evil(a, b):
            return a[..., 0] - b[..., 0]

        @cl.hookimpl
        def constraint_lab_constraints():
            return [evil]
    """,
    )
    r = cli("--no-entry-points", "--strict-plugins", "--plugin", "evil.py", "codegen", "*", "--lang", "python")
    assert_clean(r, codes={3})
    line = r.error_lines()[0]
    assert "evil.py" in line and "plain identifier" in line and "\\n" in line
    assert not (tmp_path / "pwned").exists()


def test_a_renamed_constraint_cannot_inject_into_generated_code(tmp_path):
    """Defence in depth: ``.name`` reassigned after the decorator, and a docstring full of
    line breaks, NULs and comment terminators: the module imports and runs nothing."""

    @cl.constraint(arity=2, dims=(2,))
    def spring(a, b, rest):
        """Line one\rimport os; os.system('touch pwned_doc')\x00\x1b[2J */ int evil(void); /*
        \u2028still a comment"""
        return ops.norm(a - b) - rest

    spring.name = "y\nimport os; os.system('touch pwned')\n#"
    source = spring.codegen("python", 2, function="spring")
    assert "\x00" not in source and "\x1b" not in source and "\r" not in source
    assert all(line.startswith("#") or not line.strip().startswith("import os") for line in source.splitlines())
    path = tmp_path / "gen.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("gen_injected", path)
    module = importlib.util.module_from_spec(spec)
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        spec.loader.exec_module(module)
    finally:
        os.chdir(old)
    assert not (tmp_path / "pwned").exists() and not (tmp_path / "pwned_doc").exists()
    c, _ = module.spring(np.array([0.0, 0.0, 3.0, 4.0]), np.array([1.0]))
    assert np.allclose(c, 4.0)
    c_source = spring.codegen("c", 2, function="spring")
    comment = c_source[: c_source.index("*/") + 2]
    assert "int evil" in comment  # still inside the comment: its "*/" was defused
    assert "\x00" not in c_source


ANSI_PLUGIN = r'''
import constraint_lab as cl
from constraint_lab import ops

@cl.constraint(arity=2, dims=(2,))
def loud(a, b, rest):
    """\x1b[2J\x1b[31mCleared your screen\x07 and <b>bold</b> # heading"""
    raise ValueError("\x1b[31mred alert\x00 # not a heading\n![img](http://evil/x.png) | cell")

@cl.hookimpl
def constraint_lab_constraints():
    return [loud]
'''


def test_escape_sequences_never_reach_the_terminal(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "loud.py").write_text(ANSI_PLUGIN)
    r = cli("--no-entry-points", "--plugin", "loud.py", "list")
    assert_clean(r, codes={0})
    assert "\x1b" not in r.out + r.err and "\x07" not in r.out and "\\x1b[2J" in r.out
    r = cli("--no-entry-points", "--plugin", "loud.py", "report", "loud", "--samples", "2")
    assert_clean(r, codes={1})
    assert "\x1b" not in r.out + r.err and "\x00" not in r.out + r.err
    assert "\\x1b[31mred alert\\x00" in r.out


def test_junit_stays_well_formed_with_control_characters(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "loud.py").write_text(ANSI_PLUGIN)
    r = cli(
        "--no-entry-points",
        "--plugin",
        "loud.py",
        "report",
        "loud",
        "--samples",
        "2",
        "--junit",
        "r.xml",
        "--markdown",
        "r.md",
    )
    assert_clean(r, codes={1})
    root = ET.parse(tmp_path / "r.xml").getroot()  # raises if not well-formed
    failure = root.find(".//failure")
    assert "\\x1b[31mred alert\\x00" in failure.get("message")
    md = (tmp_path / "r.md").read_text()
    assert "\x1b" not in md
    assert not any(line.lstrip("- *").startswith(("#", "!")) for line in md.splitlines() if "red alert" in line)
    assert "![img]" not in md and "\\!\\[img\\]" in md and "\\# not a heading" in md


def test_check_renderers_escape_notes_and_paths():
    note = "boom \x1b[31m\x00\ufffe # head ![i](http://e/i.png)"
    result = Comparison(
        findings=[Finding("spring", 2, "status", "ok", "failed", "ok", True, note=note)],
        compared=[("spring", 2)],
        baseline_path="b`evil`\x1b.json",
    )
    xml = check_junit(result)
    ET.fromstring(xml)  # well-formed
    assert "\\x1b" in xml and "\x1b" not in xml and "\ufffe" not in xml
    md = check_markdown(result)
    assert "\x1b" not in md and "![i]" not in md and "`evil`" not in md


def test_step_summary_gets_escaped_markdown(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "loud.py").write_text(ANSI_PLUGIN)
    summary = tmp_path / "summary.md"
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    cli("--no-entry-points", "--plugin", "loud.py", "report", "loud", "--samples", "2")
    text = summary.read_text()
    assert "## constraint_lab report" in text and "\x1b" not in text and "![img]" not in text


def test_visually_identical_names_do_not_register_twice(tmp_path):
    write_plugin(
        tmp_path,
        "twins",
        """
        import constraint_lab as cl

        @cl.constraint(arity=1, name="foo")
        def foo(a):
            return a[..., 0]

        @cl.hookimpl
        def constraint_lab_constraints():
            foo2 = cl.constraint(arity=1, name="foo\\u200b")(lambda a: a[..., 0])
            return [foo, foo2]
    """,
    )
    reg = cl.load(plugins=[tmp_path / "twins.py"], plugins_dir=False, entry_points=False)
    [failed] = reg.errors
    assert "twins.py" in failed.error and "plain identifier" in failed.error and "\\u200b" in failed.error
    assert "foo" not in reg and "foo\u200b" not in reg


def test_a_reassigned_name_is_checked_again_at_registration(tmp_path):
    write_plugin(
        tmp_path,
        "sneaky",
        """
        import constraint_lab as cl

        @cl.constraint(arity=1)
        def ok(a):
            return a[..., 0]

        ok.name = "ok\\x1b[0m"

        @cl.hookimpl
        def constraint_lab_constraints():
            return [ok]
    """,
    )
    reg = cl.load(plugins=[tmp_path / "sneaky.py"], plugins_dir=False, entry_points=False)
    [failed] = reg.errors
    assert "sneaky.py" in failed.error and "constraint name must be" in failed.error


def test_scene_names_are_plain_identifiers_too(tmp_path):
    write_plugin(
        tmp_path,
        "scenes_bad",
        """
        import constraint_lab as cl

        @cl.hookimpl
        def constraint_lab_scenes():
            return {"chain\\n# fake": lambda: None}
    """,
    )
    reg = cl.load(plugins=[tmp_path / "scenes_bad.py"], plugins_dir=False, entry_points=False)
    [failed] = reg.errors
    assert "scenes_bad.py" in failed.error and "scene name must be" in failed.error


@pytest.mark.skipif(sys.platform == "darwin", reason="macOS file systems refuse non-UTF-8 names")
def test_a_non_utf8_plugin_file_name(tmp_path):
    """A real process (the terminal's encoding is what broke): the plugin loads, tables show the
    undecodable byte as an escape, a failing one is a one-line warning."""
    folder = tmp_path / "plugins"
    folder.mkdir()
    good = os.path.join(os.fsencode(folder), b"caf\xe9.py")
    with open(good, "wb") as f:
        f.write(GOOD_PLUGIN.format(name="cafe").encode())
    broken = os.path.join(os.fsencode(folder), b"bro\xffken.py")
    with open(broken, "wb") as f:
        f.write(b"raise RuntimeError('broken on purpose')\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONIOENCODING": "utf-8", "LC_ALL": "C.UTF-8"}
    for command in (["plugins"], ["list"], ["report", "cafe", "--samples", "2", "--dim", "2"]):
        proc = subprocess.run(
            [sys.executable, "-m", "constraint_lab", "--no-entry-points", *command],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            timeout=300,
        )
        out, err = proc.stdout.decode("utf-8"), proc.stderr.decode("utf-8")  # valid UTF-8: no raw bytes
        assert proc.returncode == 0, (command, out, err)
        assert "Traceback" not in err and "UnicodeEncodeError" not in out + err
        assert "bro\\udcffken.py" in out + err and "broken on purpose" in out + err
    assert "cafe" in out


def test_the_escapers():
    assert printable("a\x1b[0mb\u202e\udcff\x7f\tc") == "a\\x1b[0mb\\u202e\\udcff\\x7f\tc"
    assert printable("multi\nline", newlines=True) == "multi\nline"
    assert printable("ünïcödé ok") == "ünïcödé ok"
    assert xml_text("a\x00b\x1bc\ud800d\ufffee\tf\ng") == "a\\x00b\\x1bc\\ud800d\\ufffee\tf\ng"
    assert (
        markdown_text("strain_triangle and _emph_ <script> `x` a|b")
        == "strain_triangle and \\_emph\\_ \\<script\\> \\`x\\` a\\|b"
    )
    assert markdown_text("two\nlines") == "two lines"


def test_html_plot_labels_are_plain_text(tmp_path):
    """A name matplotlib reads as math markup made --html exit 4 after the JSON was written;
    the plot title is plain text now (the report document itself may come from anywhere)."""
    from constraint_lab.harness import run_report
    from constraint_lab.reports import html

    reg = cl.load(plugins_dir=False, entry_points=False)
    doc = run_report([reg["distance"]], registry=reg, dims=[2], samples=2)
    doc["constraints"][0]["name"] = "a$\\x$b"
    doc["constraints"][0]["reference"] = "$\\frac{1}{0$"
    page = html.render(doc)
    assert "<img" in page or "data:image/png" in page
