"""Small standard scenes run with ``cl.simulate``, and a helper to vary one field of a
trajectory (the real :class:`constraint_lab.Trajectory` is frozen)."""

from __future__ import annotations

import dataclasses

import constraint_lab as cl

STDLIB = cl.load(plugins_dir=False, entry_points=False)


def run_scene(name: str, frames: int = 30, **params) -> cl.Trajectory:
    """``name`` with builder ``params``: frame 0 the initial pose, then one 1/60 s step per frame."""
    return cl.simulate(name, frames=frames, registry=STDLIB, params=params)


def replace(traj: cl.Trajectory, **changes) -> cl.Trajectory:
    return dataclasses.replace(traj, **changes)
