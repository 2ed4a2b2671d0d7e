"""Trajectory-like objects of small standard scenes, made with the public Scene and Solver."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import constraint_lab as cl


@dataclass
class Group:
    name: str
    kind: str
    arity: int
    indices: np.ndarray
    violation: np.ndarray


@dataclass
class Hints:
    planes: list = field(default_factory=list)


@dataclass
class Trajectory:
    """The attributes of ``cl.simulate``'s result that the player reads."""

    name: str
    dim: int
    times: np.ndarray
    positions: np.ndarray
    inv_mass: np.ndarray
    residual: np.ndarray
    groups: list
    hints: Hints
    settings: dict


def run_scene(name: str, frames: int = 30, dt: float = 1 / 60, planes=(), **params) -> Trajectory:
    """Simulate the standard scene ``name``: frame 0 the initial pose, then one step per frame."""
    reg = cl.load(plugins_dir=False, entry_points=False)
    scene, settings = reg.scenes[name](registry=reg, **params)
    solver = cl.Solver(scene, **settings)
    X, V, R = [scene.positions.copy()], [scene.violations()], [scene.residual()]
    for _ in range(frames - 1):
        solver.step(dt)
        X.append(scene.positions.copy())
        V.append(scene.violations())
        R.append(scene.residual())
    groups = [Group(g.constraint.name, g.constraint.kind, g.constraint.arity, g.indices,
                    np.array([v[j] for v in V])) for j, g in enumerate(scene.groups)]
    return Trajectory(name, scene.dim, dt * np.arange(frames), np.array(X), scene.inv_mass.copy(),
                      np.array(R), groups, Hints(list(planes)), {"scene": name, "params": params})


FLOOR = [(np.zeros(3), np.array([0.0, 1.0, 0.0]))]
