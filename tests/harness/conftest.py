"""Fixtures of the harness tests: the known-answer constraints of ``harness_cases.py``."""

import pytest

import harness_cases


@pytest.fixture(scope="session")
def cases():
    return harness_cases
