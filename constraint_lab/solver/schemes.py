"""Iteration schemes: which instances are projected together, and in what order.

A scheme turns the scene's constraint groups into a :class:`Plan` -- batches of
:class:`~constraint_lab.solver.kernel.Block` -- once per topology, and a sweep walks the
plan calling the kernel.  The schemes differ only in how they cut the instances into blocks:

``gauss-seidel``
    One block per instance, in the order they were added: the serial reference.  Each
    projection sees every correction made before it.  Slow (a Python call per instance);
    kept beside the vectorized path for A/B tests.
``colored``
    Graph-colored Gauss-Seidel.  Groups of the same constraint are merged into one batch,
    the batch is colored so that no two instances of a color share a particle, and each color
    is one vectorized block.  Same fixed point and nearly the same convergence as serial
    Gauss-Seidel (only the order changes), at numpy speed.
``jacobi``
    One block per constraint type holding every instance, all evaluated at the positions of
    the start of the sweep; the corrections are summed per particle and applied together.
    To stay stable, instance ``j`` is scaled by ``min(1, relaxation / n_j)`` where ``n_j`` is
    the largest number of instances touching one of its movable particles (an instance alone
    on its particles takes the full Newton step).  Scaling the multiplier by the same factor
    keeps ``x - x_pred = W J^T lambda`` exact, so ``lambda`` still measures the constraint
    force.  Order-independent; converges more slowly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..authoring.constraint import Constraint
from .coloring import color_classes, greedy_colors
from .kernel import Block, NumpyKernel, element_indices
from .scene import Scene, violation

SCHEMES = ("gauss-seidel", "colored", "jacobi")

RESIDUAL_CHUNK = 4096
"""Instances per error-function call when measuring the residual (see :meth:`Batch.violation`)."""

__all__ = ["SCHEMES", "Batch", "Plan", "build_plan"]


@dataclass(eq=False)
class Batch:
    """Instances of one constraint, concatenated from one or more scene groups.

    ``lam`` is stored in *block order*: row ``r`` belongs to batch instance ``order[r]``, so
    every block's multipliers are a contiguous view.
    """

    constraint: Constraint
    groups: list[tuple[int, int, int]]    # (scene group id, start, stop) in batch order
    indices: np.ndarray                   # (K, arity)
    params: dict[str, np.ndarray]         # name -> (K, *shape)
    compliance: np.ndarray                # (K,)
    order: np.ndarray = field(default=None)
    lam: np.ndarray = field(default=None)
    blocks: list[Block] = field(default_factory=list)
    chunks: list[tuple[np.ndarray, dict]] = field(default_factory=list)  # for the residual

    def violation(self, flat_x: np.ndarray) -> float:
        """The largest violation of the batch at the flat positions (see :func:`violation`).

        Evaluated in chunks of :data:`RESIDUAL_CHUNK` instances: the error function's
        temporaries then stay below glibc's mmap threshold, and are not returned to the OS
        and page-faulted back on every call (measured 1.7x faster than one call at 16k
        instances, 1.5x at 260k)."""
        worst = 0.0
        kind, arity = self.constraint.kind, self.constraint.arity
        for elem, params in self.chunks:
            X = np.take(flat_x, elem).T.reshape(elem.shape[1], arity, -1)
            worst = max(worst, violation(kind, self.constraint.evaluate(X, params, check=False)))
        return worst

    def cut(self, parts: list[np.ndarray], d: int) -> None:
        """Lay the instances out block after block (``parts`` are batch instance ids)."""
        self.order = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
        self.lam = np.zeros((self.order.size, self.constraint.rows_for(d)))
        elem = element_indices(self.indices, d)
        self.chunks = [
            (np.ascontiguousarray(elem[:, at:at + RESIDUAL_CHUNK]),
             {p: v[at:at + RESIDUAL_CHUNK] for p, v in self.params.items()})
            for at in range(0, len(self.indices), RESIDUAL_CHUNK)
        ]
        self.blocks, at = [], 0
        for ids in parts:
            self.blocks.append(Block(
                self.constraint,
                np.ascontiguousarray(self.indices[ids]),
                {name: np.ascontiguousarray(v[ids]) for name, v in self.params.items()},
                self.compliance[ids],
                self.lam[at:at + ids.size],
                d,
            ))
            at += ids.size


def _batch(constraint: Constraint, members: list[tuple[int, object]]) -> Batch:
    groups, at = [], 0
    for gid, g in members:
        groups.append((gid, at, at + len(g)))
        at += len(g)
    gs = [g for _, g in members]
    return Batch(
        constraint,
        groups,
        np.concatenate([g.indices for g in gs]),
        {p: np.concatenate([g.params[p] for g in gs]) for p in constraint.params},
        np.concatenate([g.compliance for g in gs]),
    )


class Plan:
    """The blocks of one scheme for one scene topology, and the sweep over them."""

    def __init__(self, scene: Scene, scheme: str, relaxation: float = 1.5):
        if scheme not in SCHEMES:
            raise ValueError(f"unknown scheme {scheme!r}; choose from {', '.join(SCHEMES)}")
        self.scheme = scheme
        self.relaxation = relaxation
        self.version = scene.version
        self.n, self.d = scene.n, scene.dim
        live = [(i, g) for i, g in enumerate(scene.groups) if len(g)]
        self.sizes = [(len(g), g.constraint.rows_for(self.d)) for g in scene.groups]
        if scheme == "gauss-seidel":
            # one batch per group, in add order: the exact serial order
            self.batches = [_batch(g.constraint, [(i, g)]) for i, g in live]
            for b in self.batches:
                b.cut([np.array([j]) for j in range(len(b.indices))], self.d)
        else:
            by_type: dict[int, list] = {}
            for i, g in live:
                by_type.setdefault(id(g.constraint), []).append((i, g))
            self.batches = [_batch(m[0][1].constraint, m) for m in by_type.values()]
            for b in self.batches:
                if scheme == "colored":
                    b.cut(color_classes(greedy_colors(b.indices)), self.d)
                else:
                    b.cut([np.arange(len(b.indices))], self.d)
        self.blocks = [blk for b in self.batches for blk in b.blocks]
        if scheme == "jacobi":
            every = np.concatenate([b.indices.reshape(-1) for b in self.batches]) if self.batches else np.zeros(0, int)
            self.touching = np.bincount(every, minlength=self.n).astype(float)
            self.accumulator = np.zeros(self.n * self.d)

    # ----------------------------------------------------------------- per projection

    def refresh(self, inv_mass: np.ndarray, inv_dt2: float) -> None:
        """Masses and time step for the coming sweeps; multipliers start at zero (see
        :meth:`reset`)."""
        for blk in self.blocks:
            blk.refresh(inv_mass, inv_dt2)
            if self.scheme == "jacobi":
                count = np.where(blk.w > 0, self.touching[blk.particles], 0.0).max(axis=1)
                blk.scale = np.minimum(1.0, self.relaxation / np.maximum(count, 1.0))
        self.reset()

    def reset(self) -> None:
        """Multipliers to zero: XPBD accumulates them over the iterations of one substep."""
        for b in self.batches:
            b.lam[...] = 0.0

    def sweep(self, kernel: NumpyKernel, x: np.ndarray) -> None:
        """One pass over every instance, in place on the C-contiguous ``x`` ``(n, d)``."""
        flat = x.reshape(-1)
        if x.size and not np.shares_memory(flat, x):  # an empty scene shares no memory
            raise ValueError("solver positions must be a C-contiguous array")
        if self.scheme != "jacobi":
            for blk in self.blocks:
                kernel.project(blk, flat)
            return
        # Jacobi: every block sees the positions of the start of the sweep; the corrections
        # are summed per coordinate (bincount is numpy's fastest scatter-add) and applied once.
        acc = self.accumulator
        acc[...] = 0.0
        for blk in self.blocks:
            dx = kernel.correction(blk, blk.gather(flat))
            acc += np.bincount(blk.elem.reshape(-1), weights=dx.reshape(-1), minlength=acc.size)
        flat += acc

    def residual(self, x: np.ndarray) -> float:
        """:meth:`Scene.residual` for the planned instances, one evaluation per batch."""
        flat = x.reshape(-1)
        worst = 0.0
        for b in self.batches:
            worst = max(worst, b.violation(flat))
        return worst

    # ----------------------------------------------------------------- reporting

    def lambdas(self) -> list[np.ndarray]:
        """Multipliers per scene group, in instance order: ``(k,)`` or ``(k, rows)``."""
        out = [np.zeros((k,) if rows == 1 else (k, rows)) for k, rows in self.sizes]
        for b in self.batches:
            lam = np.empty_like(b.lam)
            lam[b.order] = b.lam
            for gid, start, stop in b.groups:
                out[gid][...] = lam[start:stop, 0] if lam.shape[1] == 1 else lam[start:stop]
        return out

    @property
    def colors(self) -> dict[str, int]:
        """Number of blocks per constraint name (colors, for the colored scheme)."""
        out: dict[str, int] = {}
        for b in self.batches:
            out[b.constraint.name] = out.get(b.constraint.name, 0) + len(b.blocks)
        return out


def build_plan(scene: Scene, scheme: str, relaxation: float = 1.5) -> Plan:
    """The :class:`Plan` of ``scheme`` for the current topology of ``scene``."""
    return Plan(scene, scheme, relaxation)
