"""The solver's residual is measured in chunks of ``RESIDUAL_CHUNK`` instances; wherever the
worst instance sits (first, last, either side of a chunk boundary) it is the scene's residual,
with per-instance params sliced with their instances."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.solver import schemes


@cl.constraint(arity=2)
def spring(a, b, rest):
    return ops.norm(a - b) - rest


def chain_scene(n, worst_at, rest):
    x = np.stack([np.arange(n + 1.0), np.zeros(n + 1)], axis=1)
    scene = cl.Scene(x)
    rests = np.full(n, 1.0) if rest == "per-instance" else 1.0
    if rest == "per-instance":
        rests = rests.copy()
        rests[worst_at] = 0.25  # the worst instance by its param: C = 0.75
    else:
        scene.positions[worst_at + 1 :, 0] += 0.75  # the worst by its pose
    scene.add(spring, np.stack([np.arange(n), np.arange(1, n + 1)], axis=1), rest=rests)
    return scene


@pytest.mark.parametrize("rest", ["per-instance", "shared"])
@pytest.mark.parametrize("where", ["first", "before", "after", "last"])
def test_residual_across_chunks_finds_the_worst_instance(rest, where):
    chunk = schemes.RESIDUAL_CHUNK
    n = 2 * chunk + 5
    worst_at = {"first": 0, "before": chunk - 1, "after": chunk, "last": n - 1}[where]
    scene = chain_scene(n, worst_at, rest)
    solver = cl.Solver(scene, scheme="jacobi")  # one batch of every instance
    got = solver.plan.residual(scene.positions.reshape(-1))
    assert got == pytest.approx(0.75, rel=1e-12)
    assert got == pytest.approx(scene.residual(), rel=1e-15)
