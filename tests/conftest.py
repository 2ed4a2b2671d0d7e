"""Shared fixtures: hand-written constraints with known analytic gradients."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops

# Test modules import the shared truth in tests/analytic.py as `analytic`.
sys.path.insert(0, str(Path(__file__).parent))

# Subprocesses the tests start (pytester's runpytest_subprocess, the CLI) import the checkout
# under test, not whatever copy of constraint_lab happens to be installed.
_CHECKOUT = str(Path(__file__).resolve().parents[1])
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [_CHECKOUT, os.environ.get("PYTHONPATH")]))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def stdlib():
    """The standard library alone (no ./plugins, no entry points)."""
    return cl.load(plugins_dir=False, entry_points=False)
