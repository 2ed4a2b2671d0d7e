"""Fixtures of the harness tests: the known-answer constraints of ``harness_cases.py``."""

import harness_cases
import pytest


@pytest.fixture(scope="session")
def cases():
    return harness_cases
