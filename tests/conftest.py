"""Shared fixtures: hand-written constraints with known analytic gradients."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from reliability_helpers import Result

import constraint_lab as cl
from constraint_lab.cli import main

# Test modules import shared helpers (tests/analytic.py, tests/*/..._cases.py) by name: their
# folders are on the import path by `pythonpath` in pyproject.toml, the one place it is set.

# Fixtures shared across folders: the regression fixtures (spring plugin, hand-built reports,
# a measured baseline) serve tests/regression and the CLI tests in tests/cli; ``cli`` below
# serves tests/cli and tests/reliability.
pytest_plugins = ["regression_fixtures"]

# Subprocesses the tests start (pytester's runpytest_subprocess, the CLI) import the checkout
# under test, not whatever copy of constraint_lab happens to be installed.
_CHECKOUT = str(Path(__file__).resolve().parents[1])
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [_CHECKOUT, os.environ.get("PYTHONPATH")]))

# What the library says on stderr for a person's sake -- a first Warp compile, a busy machine's
# fall back to one thread -- stays out of the tests' streams (and their subprocesses'); the
# tests of those notices unset it.
os.environ["CONSTRAINT_LAB_QUIET"] = "1"


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def cli(capsys):
    """``cli(*argv)`` runs ``main(argv)`` in-process with captured streams -> ``Result``."""

    def run(*argv: str) -> Result:
        capsys.readouterr()
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return Result(int(code), out, err)

    return run


@pytest.fixture(scope="session")
def stdlib():
    """The standard library alone (no ./plugins, no entry points)."""
    return cl.load(plugins_dir=False, entry_points=False)
