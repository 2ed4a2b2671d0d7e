"""Fixtures of the harness tests: the known-answer constraints of ``harness_cases.py``."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import harness_cases  # noqa: E402


@pytest.fixture(scope="session")
def cases():
    return harness_cases
