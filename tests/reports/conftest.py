"""A small report computed once: stdlib distance (2D/3D), an untraceable and a broken
constraint from tests/harness/harness_cases.py."""

from pathlib import Path

import pytest

import constraint_lab as cl
from constraint_lab.harness import run_report

CASES = Path(__file__).parent.parent / "harness" / "harness_cases.py"


@pytest.fixture(scope="session")
def cases_registry():
    return cl.load(plugins=[str(CASES)], plugins_dir=False, entry_points=False)


@pytest.fixture(scope="session")
def doc(cases_registry):
    reg = cases_registry
    return run_report([reg["distance"], reg["npnorm"], reg["raiser"]], registry=reg, samples=8, seed=0)
