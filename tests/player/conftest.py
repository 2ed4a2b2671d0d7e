"""Trajectories of small standard scenes, and one headless Chromium for the browser tests."""

from __future__ import annotations

import chromium
import pytest
from trajectories import run_scene

import constraint_lab as cl


@pytest.fixture(scope="session")
def small_cloth() -> cl.Trajectory:
    return run_scene("cloth", frames=30, size=8)


@pytest.fixture(scope="session")
def small_softbody() -> cl.Trajectory:
    return run_scene("softbody", frames=30, cells=2)  # its builder hints the floor


@pytest.fixture(scope="session")
def chain2d() -> cl.Trajectory:
    return run_scene("chain", frames=20, n=8)


@pytest.fixture(scope="session")
def browser():
    """One headless Chromium for the session; the tests that need it skip, saying why, when
    there is none (``.ci/run`` installs Debian's ``chromium``; ``CONSTRAINT_LAB_CHROMIUM``
    names another executable)."""
    exe = chromium.find()
    if exe is None:
        pytest.skip(
            "no Chromium found (apt-get install chromium, or set CONSTRAINT_LAB_CHROMIUM): "
            "the player's browser tests did not run"
        )
    b = chromium.Browser(exe)
    yield b
    b.close()
