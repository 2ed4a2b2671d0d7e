"""Helpers for the reliability tests: plugin files, CLI results and how to judge them.

The contract (docs/errors.md): exit 0 ok, 1 failed check, 2 usage or bad input, 3 plugin failure,
5 no constraint matched; a failure is one clear sentence, never a traceback.
"""

from __future__ import annotations

import os
import textwrap
import threading
from dataclasses import dataclass
from pathlib import Path

from plugin_sources import GOOD_PLUGIN  # noqa: F401  (re-exported for the tests here)

from constraint_lab.cli import main

CONTRACT_EXIT_CODES = {0, 1, 2, 3, 5}


@dataclass
class Result:
    code: int
    out: str
    err: str

    def error_lines(self) -> list[str]:
        return [ln for ln in self.err.splitlines() if ln.startswith("constraint-lab: error:")]


def write_plugin(folder: Path, name: str, text: str) -> Path:
    path = folder / f"{name}.py"
    path.write_text(textwrap.dedent(text))
    return path


def assert_clean(result: Result, *, codes=CONTRACT_EXIT_CODES) -> None:
    """An exit code of the contract, no traceback, and a failure told in one sentence."""
    assert result.code in codes, result
    assert "Traceback" not in result.out + result.err, result
    assert "internal error" not in result.err, result
    if result.code not in (0, 1):
        assert len(result.error_lines()) == 1, result


def bad_input_folder(d: Path) -> Path:
    """``d`` with what bad command lines need: ``good.json`` (a small real baseline of
    ``distance`` in 2-D), corrupt baselines, a file ``afile`` and an empty folder ``adir``."""
    old = os.getcwd()
    os.chdir(d)
    try:
        assert main(["--no-entry-points", "baseline", "good.json", "distance", "--dim", "2", "--samples", "2"]) == 0
    finally:
        os.chdir(old)
    (d / "corrupt.json").write_text('{"schema_version": 1, "entries": [')
    (d / "empty.json").write_text("")
    (d / "list.json").write_text("[1, 2, 3]")
    (d / "binary.json").write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff")
    (d / "afile").write_text("not a folder")
    (d / "adir").mkdir()
    return d


def read_fifo(path: Path, into: list) -> threading.Thread:
    """A daemon thread that opens the FIFO ``path`` for reading (so a writer can open it) and
    appends everything it reads to ``into``; join it after the write."""

    def read():
        with open(path, "rb") as f:
            into.append(f.read())

    t = threading.Thread(target=read, daemon=True)
    t.start()
    return t


def cli_process(*argv: str, cwd: Path, env: dict | None = None, timeout: float = 300) -> Result:
    """``python -m constraint_lab ARGV`` in a real process (from ``cwd``), as a user's shell
    runs it: its own file descriptors, signals and exit status."""
    import subprocess
    import sys

    run_env = dict(os.environ if env is None else env)
    run_env.pop("GITHUB_STEP_SUMMARY", None)
    proc = subprocess.run(
        [sys.executable, "-m", "constraint_lab", "--no-entry-points", *argv],
        cwd=cwd,
        env=run_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return Result(proc.returncode, proc.stdout, proc.stderr)
