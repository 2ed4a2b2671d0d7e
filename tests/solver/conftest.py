"""Fixtures for the solver tests (the constraints themselves live in solver_cases.py)."""

from __future__ import annotations

import numpy as np
import pytest
from solver_cases import distance

import constraint_lab as cl


@pytest.fixture
def chain():
    """A horizontal chain of n unit links, particle 0 pinned, the last one lifted."""

    def build(n=6, lift=0.5):
        x = np.stack([np.arange(n + 1, dtype=float), np.zeros(n + 1)], axis=1)
        w = np.ones(n + 1)
        w[0] = 0.0
        scene = cl.Scene(x, inv_mass=w)
        scene.add(distance, np.stack([np.arange(n), np.arange(1, n + 1)], axis=1))
        scene.positions[1:, 1] += lift * np.linspace(0.0, 1.0, n) ** 2
        return scene

    return build
