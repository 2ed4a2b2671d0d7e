"""Output paths never destroy and never clobber (issue 14 section 1).

Every case runs in a temporary directory: FIFOs and symlinks are made there, never taken
from the system (no test writes to /dev/null or any other real special file).
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from reliability_helpers import assert_clean, bad_input_folder, read_fifo

from constraint_lab.io import atomic_path, write_text
from constraint_lab.reports.markdown import append_step_summary

REPORT = ["--no-entry-points", "report", "distance", "--dim", "2", "--samples", "2"]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_output_is_written_through_not_replaced(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = read_fifo(fifo, got)
    write_text(fifo, '{"a": 1}')
    reader.join(10)
    assert got == [b'{"a": 1}']
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)  # still a FIFO, not a regular file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_through_atomic_path_too(tmp_path):
    """Writers that need a path (matplotlib, numpy) get a temporary, copied into the FIFO."""
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = read_fifo(fifo, got)
    with atomic_path(fifo) as tmp:
        assert tmp.parent != tmp_path  # never a temporary in the special file's folder
        tmp.write_bytes(b"payload")
    reader.join(10)
    assert got == [b"payload"] and stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert not tmp.exists()


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_report_json_into_a_fifo(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    os.mkfifo("pipe")
    got: list[bytes] = []
    reader = read_fifo(tmp_path / "pipe", got)
    r = cli(*REPORT, "--json", "pipe")
    reader.join(10)
    assert_clean(r)
    assert r.code == 0 and json.loads(got[0])["constraints"][0]["name"] == "distance"
    assert stat.S_ISFIFO(os.lstat("pipe").st_mode)


def test_a_symlink_output_keeps_the_link_and_replaces_its_target(tmp_path):
    real = tmp_path / "data" / "report.json"
    real.parent.mkdir()
    real.write_text("old")
    link = tmp_path / "latest.json"
    link.symlink_to(Path("data") / "report.json")
    write_text(link, "new")
    assert link.is_symlink() and os.readlink(link) == str(Path("data") / "report.json")
    assert real.read_text() == "new"
    assert sorted(p.name for p in real.parent.iterdir()) == ["report.json"]  # no litter


def test_a_dangling_symlink_creates_its_target(tmp_path):
    link = tmp_path / "out.json"
    link.symlink_to(tmp_path / "made.json")
    write_text(link, "x")
    assert link.is_symlink() and (tmp_path / "made.json").read_text() == "x"


def test_report_through_a_symlink_from_the_cli(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("target.md").write_text("old")
    Path("link.md").symlink_to("target.md")
    r = cli(*REPORT, "--markdown", "link.md")
    assert_clean(r)
    assert Path("link.md").is_symlink() and "constraint_lab report" in Path("target.md").read_text()


@pytest.mark.parametrize("mode", [0o600, 0o640, 0o444])
def test_a_replaced_file_keeps_its_mode(tmp_path, mode):
    target = tmp_path / "report.json"
    target.write_text("old")
    target.chmod(mode)
    write_text(target, "new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == mode


def test_check_refuses_to_write_its_own_baseline(tmp_path, cli, monkeypatch):
    bad_input_folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = Path("good.json").read_bytes()
    for opt in ("--junit", "--markdown"):
        r = cli("--no-entry-points", "check", "--baseline", "good.json", opt, "good.json")
        assert_clean(r)
        assert r.code == 2 and "an input of this command" in r.error_lines()[0], r
        assert opt in r.error_lines()[0]
    Path("alias.json").symlink_to("good.json")  # the same file under another name
    r = cli("--no-entry-points", "check", "--baseline", "good.json", "--junit", "alias.json")
    assert r.code == 2 and "an input" in r.err
    assert Path("good.json").read_bytes() == before


def test_an_output_never_replaces_a_plugin_file(tmp_path, cli, monkeypatch):
    from reliability_helpers import GOOD_PLUGIN

    monkeypatch.chdir(tmp_path)
    Path("mine.py").write_text(GOOD_PLUGIN.format(name="mine"))
    r = cli("--no-entry-points", "--plugin", "mine.py", "report", "mine", "--samples", "2", "--html", "mine.py")
    assert_clean(r)
    assert r.code == 2 and "plugin file" in r.error_lines()[0]
    assert Path("mine.py").read_text() == GOOD_PLUGIN.format(name="mine")


@pytest.mark.parametrize("first, second", [("--json", "--html"), ("--markdown", "--junit"), ("--json", "--junit")])
def test_two_outputs_on_one_path(tmp_path, cli, monkeypatch, first, second):
    monkeypatch.chdir(tmp_path)
    r = cli(*REPORT, first, "r", second, "./r")
    assert_clean(r)
    assert r.code == 2 and "are one file" in r.error_lines()[0]
    assert not Path("r").exists()  # refused before measuring


def test_two_outputs_on_stdout(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = cli(*REPORT, "--json", "-", "--markdown", "-")
    assert_clean(r)
    assert r.code == 2 and "both write to stdout" in r.error_lines()[0]


@pytest.mark.parametrize(
    "opt, marker",
    [
        ("--html", "<html"),
        ("--markdown", "## constraint_lab report"),
        ("--junit", "<testsuites"),
        ("--json", '"schema_version"'),
    ],
)
def test_dash_is_stdout_for_every_report_output(tmp_path, cli, monkeypatch, opt, marker):
    monkeypatch.chdir(tmp_path)
    r = cli(*REPORT, opt, "-")
    assert_clean(r)
    assert r.code == 0 and marker in r.out
    assert "median relative gradient error per method" not in r.out  # stdout holds only that output
    assert not Path("-").exists()


def test_dash_is_stdout_for_check_codegen_and_baseline(tmp_path, cli, monkeypatch):
    bad_input_folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    r = cli("--no-entry-points", "check", "--baseline", "good.json", "distance", "--junit", "-")
    assert r.code == 0 and r.out.startswith("<?xml") and "no regressions" in r.err
    r = cli("--no-entry-points", "codegen", "distance", "--lang", "python", "--out", "-")
    assert r.code == 0 and "def distance" in r.out
    r = cli("--no-entry-points", "baseline", "-", "distance", "--dim", "2", "--samples", "2")
    assert r.code == 0 and json.loads(r.out)["schema"] == "constraint_lab.baseline"
    assert "wrote -" in r.err
    assert not Path("-").exists()


def test_simulate_refuses_stdout(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = cli("--no-entry-points", "simulate", "pendulum", "--frames", "2", "--out", "-")
    assert_clean(r)
    assert r.code == 2 and "cannot write to stdout" in r.error_lines()[0]


def test_step_summary_appends_in_one_o_append_write(tmp_path):
    """Many writers at once: every section is there, none overwritten (a read-then-rewrite
    loses entries under concurrency)."""
    summary = tmp_path / "summary.md"
    summary.write_text("# earlier step\n")
    env = {"GITHUB_STEP_SUMMARY": str(summary)}
    sections = [f"## section {i}\n" + "x" * 2000 + "\n" for i in range(40)]
    threads = [threading.Thread(target=append_step_summary, args=(s, env)) for s in sections]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    text = summary.read_text()
    assert text.startswith("# earlier step\n")
    assert all(s in text for s in sections)
    assert len(text) == len("# earlier step\n") + sum(map(len, sections))


def test_step_summary_concurrent_processes(tmp_path):
    summary = tmp_path / "summary.md"
    code = (
        "import sys; from constraint_lab.reports.markdown import append_step_summary as a; "
        "[a(f'## {sys.argv[1]}-{i}\\n', {'GITHUB_STEP_SUMMARY': sys.argv[2]}) for i in range(50)]"
    )
    root = Path(__file__).resolve().parents[2]
    procs = [subprocess.Popen([sys.executable, "-c", code, str(k), str(summary)], cwd=root) for k in range(4)]
    assert all(p.wait(60) == 0 for p in procs)
    lines = summary.read_text().splitlines()
    assert sorted(lines) == sorted(f"## {k}-{i}" for k in range(4) for i in range(50))


def test_a_non_utf8_step_summary_is_a_warning(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    summary = tmp_path / "summary.md"
    summary.write_bytes(b"earlier \xff\xfe step\n")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    r = cli(*REPORT, "--json", "r.json", "--junit", "r.xml")
    assert_clean(r)
    assert r.code == 0
    assert "warning: $GITHUB_STEP_SUMMARY" in r.err and "not UTF-8" in r.err
    assert json.loads(Path("r.json").read_text())["constraints"] and Path("r.xml").exists()
    data = summary.read_bytes()
    assert data.startswith(b"earlier \xff\xfe step\n") and b"## constraint_lab report" in data


OUTPUTS = ["--json", "r.json", "--markdown", "r.md", "--html", "r.html", "--junit", "r.xml"]


def test_a_renderer_that_fails_leaves_every_output_as_it_was(tmp_path, cli, monkeypatch):
    """Issue 30: ``--html`` died after the JSON and the Markdown of the run were written.
    Every output is rendered before any is written: none appears, an old one stays."""
    import constraint_lab.reports.html as html_report

    monkeypatch.chdir(tmp_path)
    (tmp_path / "r.json").write_text("old")

    def broken(doc):
        raise RuntimeError("renderer bug")

    monkeypatch.setattr(html_report, "render", broken)
    r = cli(*REPORT, *OUTPUTS)
    assert r.code == 4 and "RuntimeError: renderer bug" in r.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"] and (tmp_path / "r.json").read_text() == "old"


def test_a_write_that_fails_leaves_every_output_as_it_was(tmp_path, cli, monkeypatch):
    """The disk fills while the third output is written: the two before it were only
    temporaries, removed with it; exit 2 naming the file that could not be written."""
    import errno

    monkeypatch.chdir(tmp_path)
    (tmp_path / "r.md").write_text("old")
    written = []
    real = Path.write_bytes

    def fills_up(self, data):
        written.append(self.name)
        if len(written) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", fills_up)
    r = cli(*REPORT, *OUTPUTS)
    assert r.code == 2 and r.err.strip().endswith("cannot write r.html: No space left on device"), r.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.md"] and (tmp_path / "r.md").read_text() == "old"


def test_every_output_escapes_a_lone_surrogate(tmp_path, cli, monkeypatch):
    """A plugin file whose name is not UTF-8 (its path holds ``\\udc80``) and an error message
    holding one: every format shows an escape, none fails to encode, all are written."""
    monkeypatch.chdir(tmp_path)
    name = os.fsdecode(b"bad\x80name.py")
    (tmp_path / name).write_text(
        "import constraint_lab as cl\n\n"
        "@cl.constraint(arity=2, dims=(2,))\n"
        "def broken(a, b):\n"
        "    raise ValueError('not text: \\udc80')\n\n"
        "@cl.hookimpl\ndef constraint_lab_constraints():\n    return [broken]\n"
    )
    r = cli("--no-entry-points", "--plugin", name, "report", "broken", "--samples", "2", *OUTPUTS)
    assert_clean(r, codes={1})
    for out in ("r.json", "r.md", "r.html", "r.xml"):
        text = (tmp_path / out).read_bytes().decode("utf-8")  # valid UTF-8, every one
        assert "\\udc80" in text or "\\\\udc80" in text, out
    page = (tmp_path / "r.html").read_text()
    assert "bad\\x80name.py" not in page and "bad\\udc80name.py" in page and "not text: \\udc80" in page
