"""Fixtures of the reliability tests: ``cli(*argv)`` runs the CLI in-process."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from constraint_lab.cli import main

sys.path.insert(0, str(Path(__file__).parent))  # the test modules import reliability_helpers

from reliability_helpers import Result  # noqa: E402


@pytest.fixture
def cli(capsys):
    """``cli(*argv)`` runs ``main(argv)`` in-process with captured streams."""

    def run(*argv: str) -> Result:
        capsys.readouterr()
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return Result(int(code), out, err)

    return run
