"""A fresh user project per test: an empty folder with a ``plugins/`` folder, driven the way a
user drives it -- the CLI (in-process ``main(argv)`` from the project's folder) and pytest (a
subprocess started in the project's folder)."""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _plugin_registered() -> bool:
    """Is the pytest11 entry point installed (pip install -e .)?  Else the subprocess loads
    the plugin with -p, as an installed copy would load it by itself."""
    return any(ep.value == "constraint_lab.pytest_plugin" for ep in importlib.metadata.entry_points(group="pytest11"))


@dataclass
class Result:
    code: int
    out: str
    err: str


class Project:
    """A user's project folder; ``write`` a plugin, run ``cli``/``pytest`` from ``cwd``."""

    def __init__(self, root: Path, capsys, monkeypatch):
        self.root, self._capsys, self._mp = root, capsys, monkeypatch
        (root / "plugins").mkdir()

    def write(self, relative: str, source: str) -> Path:
        path = self.root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(source))
        return path

    def cli(self, *argv: str, cwd: str | Path = ".") -> Result:
        from constraint_lab.cli.main import main

        self._capsys.readouterr()
        self._mp.chdir(self.root / cwd)
        code = main(["--no-entry-points", *argv])
        captured = self._capsys.readouterr()
        return Result(code, captured.out, captured.err)

    def pytest(self, *args: str, cwd: str | Path = ".", timeout: float = 300) -> Result:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
        env.pop("GITHUB_STEP_SUMMARY", None)
        env.pop("PYTEST_ADDOPTS", None)
        extra = [] if _plugin_registered() else ["-p", "constraint_lab.pytest_plugin"]
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *extra, *args],
            cwd=self.root / cwd,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        return Result(proc.returncode, proc.stdout, proc.stderr)


@pytest.fixture
def project(tmp_path, capsys, monkeypatch) -> Project:
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)
    root = tmp_path / "project"
    root.mkdir()
    return Project(root, capsys, monkeypatch)


@pytest.fixture(scope="session")
def stdlib_ids() -> list[str]:
    """``--deselect`` arguments for every built-in constraint's generated test: the tests
    here are about the user's constraints, and measuring the whole library costs seconds."""
    import constraint_lab as cl

    reg = cl.load(plugins_dir=False, entry_points=False)
    out = []
    for name, c in reg.items():
        for d in c.dims:
            out += ["--deselect", f"constraint_lab::test_constraint[{name}-{d}]"]
    return out
