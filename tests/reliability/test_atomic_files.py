"""Files are written atomically: an interrupted or failed write leaves the old file (or no
file) and no temporary litter; bad destinations are one-sentence exit-2 failures."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from constraint_lab.cli.context import Context
from constraint_lab.cli.exitcodes import CLIError, ExitCode
from constraint_lab.io import atomic_path, dumps_json, write_bytes, write_text


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError, OSError])
def test_interrupted_write_keeps_the_old_file(tmp_path, exc):
    target = tmp_path / "report.json"
    target.write_text("old")
    with pytest.raises(exc):
        with atomic_path(target) as tmp:
            tmp.write_text("half of the new")
            raise exc()
    assert target.read_text() == "old"
    assert listing(tmp_path) == ["report.json"]


def test_interrupted_first_write_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(tmp_path / "new.npz") as tmp:
            np.savez(tmp, x=np.zeros(3))
            raise KeyboardInterrupt
    assert listing(tmp_path) == []


def test_ctrl_c_inside_write_text(tmp_path, monkeypatch):
    target = tmp_path / "baseline.json"
    target.write_text('{"old": true}')

    def half_then_interrupt(self, data):
        with open(self, "wb") as f:
            f.write(data[: len(data) // 2])
        raise KeyboardInterrupt

    monkeypatch.setattr(Path, "write_bytes", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_text(target, '{"new": "' + "x" * 1000 + '"}')
    monkeypatch.undo()
    assert json.loads(target.read_text()) == {"old": True}
    assert listing(tmp_path) == ["baseline.json"]


def test_suffix_kept_for_writers_that_pick_a_format(tmp_path):
    with atomic_path(tmp_path / "film.png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path
        tmp.write_bytes(b"png")
    assert (tmp_path / "film.png").read_bytes() == b"png"


def test_success_uses_the_usual_file_mode(tmp_path):
    write_bytes(tmp_path / "out.bin", b"1")
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "out.bin").stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize(
    "where, error, words",
    [
        ("missing/out.json", FileNotFoundError, "the folder"),
        ("afile/out.json", NotADirectoryError, "is not a folder"),
        ("adir", IsADirectoryError, "is a folder"),
    ],
)
def test_bad_destinations(tmp_path, where, error, words):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    with pytest.raises(error) as info:
        write_text(tmp_path / where, "data")
    assert words in (info.value.strerror or "")
    assert sorted(listing(tmp_path)) == ["adir", "afile"]


@pytest.mark.parametrize(
    "where, fragment",
    [
        ("missing/out.json", "the folder"),
        ("afile/out.json", "is not a folder"),
        ("adir", "is a folder"),
    ],
)
def test_context_writers_exit_2_in_one_sentence(tmp_path, where, fragment):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    ctx = Context(argparse.Namespace())
    dest = str(tmp_path / where)
    for write in (
        lambda: ctx.write_file(dest, "text"),
        lambda: ctx.emit_json({"a": 1}, dest),
        lambda: _through_output_path(ctx, dest),
    ):
        with pytest.raises(CLIError) as info:
            write()
        assert info.value.code == ExitCode.USAGE
        message = str(info.value)
        assert message.startswith(f"cannot write {dest}: ") and fragment in message
        assert message.count("cannot write") == 1 and "\n" not in message


def _through_output_path(ctx, dest):
    with ctx.output_path(dest) as tmp:
        tmp.write_text("x")


def test_dumps_json_never_writes_nan():
    text = dumps_json({"a": math.nan, "b": [np.float64(np.inf), np.float32(1.5)], "c": np.int64(3), "z": 0.1 + 0.2})
    data = json.loads(text)
    assert data == {"a": None, "b": [None, 1.5], "c": 3, "z": 0.1 + 0.2}  # floats round-trip
    assert "NaN" not in text and "Infinity" not in text


SLOW_WRITER = textwrap.dedent("""
    import sys, time
    from constraint_lab.io import atomic_path
    with atomic_path(sys.argv[1]) as tmp:
        with open(tmp, "w") as f:
            f.write("partial")
            f.flush()
            print("ready", flush=True)
            time.sleep(60)
""")


def interruptible() -> None:
    """Start the child as a terminal would, SIGINT at its default: a job started in the
    background of a non-interactive shell (``nohup``, ``&``, some CI runners) inherits SIGINT
    ignored, and a Python started that way never turns Ctrl-C into ``KeyboardInterrupt`` --
    the test would then time out instead of testing the interrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_real_process_interrupted_mid_write(tmp_path, sig):
    """A real Ctrl-C (or kill) while the file is half written: the target keeps its old
    content.  SIGINT also removes the temporary file; SIGTERM kills Python without cleanup, so
    at most a hidden temporary beside the target remains -- never a half-written target."""
    target = tmp_path / "out.txt"
    target.write_text("old")
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITER, str(target)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=interruptible,
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(sig)
        proc.wait(timeout=30)
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert target.read_text() == "old"
    leftovers = [n for n in listing(tmp_path) if n != "out.txt"]
    if sig == signal.SIGINT:
        assert leftovers == []
    else:
        assert all(n.startswith(".out.txt.") for n in leftovers)


SLOW_PLUGIN = '''
import pathlib
import time
import constraint_lab as cl
from constraint_lab import ops

@cl.constraint(arity=2)
def slow_distance(a, b, rest):
    """A distance that takes its time (a very slow error function)."""
    if a.shape[:-1] != (5,):  # not the 5-configuration arity probe run at decoration
        pathlib.Path("measuring").touch()  # tells the test the harness has started
    time.sleep(0.02)
    return ops.norm(a - b) - rest

@cl.hookimpl
def constraint_lab_constraints():
    return [slow_distance]
'''


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_during_a_slow_report_writes_nothing(tmp_path, sig):
    """A real Ctrl-C (or a kill, which the CLI unwinds the same way) while the harness is
    measuring a slow constraint: exit 130 with one line, no traceback, and none of the
    requested report files (not even half of one)."""
    (tmp_path / "slow.py").write_text(SLOW_PLUGIN)
    (tmp_path / "old.json").write_text('{"kept": true}')
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "constraint_lab",
            "--no-entry-points",
            "--plugin",
            "slow.py",
            "report",
            "slow_distance",
            "--samples",
            "50",
            "--json",
            "old.json",
            "--html",
            "new.html",
            "--junit",
            "new.xml",
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=interruptible,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (tmp_path / "measuring").exists():
            time.sleep(0.05)
        time.sleep(0.5)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "constraint-lab: error: interrupted"
    assert json.loads((tmp_path / "old.json").read_text()) == {"kept": True}
    assert listing(tmp_path) == ["measuring", "old.json", "slow.py"]
