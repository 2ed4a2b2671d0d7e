"""Iteration schemes: which instances are projected together, and in what order.

A scheme is a small class with three jobs, and :data:`SCHEMES` maps its name to it (the
way :data:`constraint_lab.codegen.LANGUAGES` maps a language to its generator):

* **partition** (once per topology): :meth:`Scheme.batches` merges the scene's constraint
  groups into :class:`Batch` es and :meth:`Scheme.partition` cuts each batch into blocks
  (instance ids; inside a block no particle repeats).  The result is a :class:`Plan`.
* **refresh** (once per projection, when masses or the time step may have changed):
  :meth:`Scheme.refresh` sets per-block factors the kernel applies (``Block.scale``).
* **sweep**: :meth:`Scheme.sweep` walks the blocks calling the kernel
  (:class:`~constraint_lab.solver.kernel.NumpyKernel`).  Schemes that project block after
  block (each block sees the corrections before it) keep the default; a scheme whose blocks
  all start from the positions of the start of the sweep sets ``simultaneous = True`` and
  sums the corrections.  Device backends (see :mod:`.backends`) read ``simultaneous`` and
  the blocks of the plan instead of calling :meth:`Scheme.sweep`.

A new scheme is one subclass here with a ``name``, registered in :data:`SCHEMES`
(``cl.Solver(scene, scheme=name)`` then finds it, and so do the CLI's ``--scheme`` choices
and the tests that run every scheme).  The standard ones:

:class:`GaussSeidel`
    One batch per scene group, the instances in the order they were added: the serial
    reference.  Each projection sees every correction made before it (a block holds only a
    run of consecutive instances that share no particle, which is the same thing).  Slow (a
    Python call per instance of a chain); kept beside the vectorized path for A/B tests.
:class:`Colored`
    Graph-colored Gauss-Seidel.  Groups of the same constraint are merged into one batch,
    the batch is colored so that no two instances of a color share a particle, and each color
    is one vectorized block.  Same fixed point and nearly the same convergence as serial
    Gauss-Seidel (only the order changes), at numpy speed.
:class:`Jacobi`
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
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..authoring.constraint import Constraint
from ..authoring.params import read_only
from ..errors import SceneError
from ..validation import number
from .coloring import color_classes, greedy_colors
from .kernel import Block, element_indices
from .scene import largest_violation

if TYPE_CHECKING:
    from .kernel import NumpyKernel
    from .scene import Scene

RESIDUAL_CHUNK = 4096
"""Instances per error-function call when measuring the residual (see :meth:`Batch.violation`)."""

__all__ = ["Batch", "Colored", "GaussSeidel", "Jacobi", "Plan", "SCHEMES", "Scheme", "make_scheme", "scheme_class"]


@dataclass(eq=False)
class Batch:
    """Instances of one constraint, concatenated from one or more scene groups.

    ``lam`` is stored in *block order*: row ``r`` belongs to batch instance ``order[r]``, so
    every block's multipliers are a contiguous view.
    """

    constraint: Constraint
    groups: list[tuple[int, int, int]]  # (scene group id, start, stop) in batch order
    indices: np.ndarray  # (K, arity)
    params: dict[str, np.ndarray]  # name -> (K, *shape)
    compliance: np.ndarray  # (K,)
    order: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))  # laid out by cut
    lam: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    blocks: list[Block] = field(default_factory=list)
    chunks: list[tuple[np.ndarray, dict]] = field(default_factory=list)  # for the residual

    @classmethod
    def of(cls, constraint: Constraint, members: list[tuple[int, Any]]) -> "Batch":
        """The batch of the scene groups ``members`` (``(group id, group)``, all of
        ``constraint``), concatenated in the given order."""
        groups, at = [], 0
        for gid, g in members:
            groups.append((gid, at, at + len(g)))
            at += len(g)
        gs = [g for _, g in members]
        return cls(
            constraint,
            groups,
            np.concatenate([g.indices for g in gs]),
            {p: read_only(np.concatenate([g.params[p] for g in gs])) for p in constraint.params},
            np.concatenate([g.compliance for g in gs]),
        )

    def violation(self, flat_x: np.ndarray) -> float:
        """The largest violation of the batch at the flat positions (see
        :func:`~.scene.largest_violation`).

        Evaluated in chunks of :data:`RESIDUAL_CHUNK` instances: the error function's
        temporaries then stay below glibc's mmap threshold, and are not returned to the OS
        and page-faulted back on every call (see docs/performance.md)."""
        worst = 0.0
        kind, arity = self.constraint.kind, self.constraint.arity
        for elem, params in self.chunks:
            X = np.take(flat_x, elem).T.reshape(elem.shape[1], arity, -1)
            worst = max(worst, largest_violation(kind, self.constraint.evaluate(X, params, check=False)))
        return worst

    def cut(self, parts: list[np.ndarray], d: int) -> None:
        """Lay the instances out block after block (``parts`` are batch instance ids)."""
        self.order = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
        self.lam = np.zeros((self.order.size, self.constraint.rows_for(d)))
        elem = element_indices(self.indices, d)
        self.chunks = [
            (
                np.ascontiguousarray(elem[:, at : at + RESIDUAL_CHUNK]),
                {p: v[at : at + RESIDUAL_CHUNK] for p, v in self.params.items()},
            )
            for at in range(0, len(self.indices), RESIDUAL_CHUNK)
        ]
        self.blocks, at = [], 0
        for ids in parts:
            self.blocks.append(
                Block(
                    self.constraint,
                    np.ascontiguousarray(self.indices[ids]),
                    # read-only (once per plan): an error function that edits a param in place
                    # (rest += 1e-3) is an error, not a solve that drifts step after step
                    {name: read_only(np.ascontiguousarray(v[ids])) for name, v in self.params.items()},
                    self.compliance[ids],
                    self.lam[at : at + ids.size],
                    d,
                )
            )
            at += ids.size


# --------------------------------------------------------------------------- the protocol


class Scheme:
    """The scheme protocol; subclass it, set ``name`` and register it in :data:`SCHEMES`.

    An instance serves one :class:`Plan` (the solver makes a new one per topology), so it may
    keep per-topology state set in :meth:`prepare`.
    """

    name: ClassVar[str]
    serial: ClassVar[bool] = False
    """``True``: each batch's blocks are consecutive runs of the batch's own order, so walking
    the batch instance by instance in that order is the same sweep -- what a device backend
    does instead of one launch per block (see ``GaussSeidel``)."""
    simultaneous: ClassVar[bool] = False
    """``False``: blocks are projected one after the other, each seeing the corrections of
    the blocks before it.  ``True``: every block starts from the positions of the start of the
    sweep and the corrections (scaled by ``Block.scale``) are summed, then applied at once."""
    scaled: ClassVar[bool] = False
    """``True``: :meth:`refresh` sets per-instance factors (``Block.scale``) the kernel
    multiplies each multiplier update by (Jacobi's relaxation); a device backend then copies
    them and its kernels read them.  ``False``: every factor is 1 and nothing is read."""

    @classmethod
    def from_settings(cls, **settings: Any) -> "Scheme":
        """The scheme for the solver's settings (:func:`make_scheme`); the default takes none."""
        return cls()

    def batches(self, scene: "Scene") -> list[Batch]:
        """The scene's non-empty groups merged per constraint type (first-added type first),
        so each type is cut into as few blocks as possible."""
        by_type: dict[int, list] = {}
        for i, g in enumerate(scene.groups):
            if len(g):
                by_type.setdefault(id(g.constraint), []).append((i, g))
        return [Batch.of(m[0][1].constraint, m) for m in by_type.values()]

    def partition(self, batch: Batch) -> list[np.ndarray]:
        """Batch instance ids per block, in sweep order; no particle may repeat in a block
        unless the scheme is ``simultaneous``."""
        raise NotImplementedError

    def prepare(self, plan: "Plan") -> None:
        """Per-topology state, once the plan's blocks exist (default: none)."""

    def refresh(self, plan: "Plan") -> None:
        """Per-block factors after ``Block.refresh`` (masses, time step); default: none."""

    def sweep(self, plan: "Plan", kernel: "NumpyKernel", flat_x: np.ndarray) -> None:
        """One pass over every block, in place on the flat positions ``x.reshape(-1)``."""
        for blk in plan.blocks:
            kernel.project(blk, flat_x)

    def __repr__(self) -> str:
        return f"<scheme {self.name}>"


class GaussSeidel(Scheme):
    """Serial Gauss-Seidel: every instance in the order added, each seeing every correction
    before it."""

    name = "gauss-seidel"
    serial = True

    def batches(self, scene: "Scene") -> list[Batch]:
        # one batch per group, in add order: the exact serial order
        return [Batch.of(g.constraint, [(i, g)]) for i, g in enumerate(scene.groups) if len(g)]

    def partition(self, batch: Batch) -> list[np.ndarray]:
        # Consecutive instances that share no particle read nothing the others write, so
        # projecting them in one block IS projecting them one after the other (to rounding:
        # numpy may sum a block's products in another order than one instance's): a floor
        # plane under every particle, or a row of pins, is one numpy call instead of one per
        # instance.  Any shared particle starts a new block, so the serial order is kept.
        blocks: list = []
        run: list[int] = []
        used: set[int] = set()
        for j, row in enumerate(batch.indices.tolist()):
            if used.intersection(row):
                blocks.append(np.array(run))
                run, used = [], set()
            run.append(j)
            used.update(row)
        if run:
            blocks.append(np.array(run))
        return blocks


class Colored(Scheme):
    """Graph-colored Gauss-Seidel: one vectorized block per color."""

    name = "colored"

    def partition(self, batch: Batch) -> list[np.ndarray]:
        return color_classes(greedy_colors(batch.indices))


def check_relaxation(value: Any) -> float:
    """Jacobi's relaxation factor ``omega`` as a float, or :class:`SceneError`: ``0 < omega < 2``."""
    omega = number("solver relaxation", value, low=0.0, low_open=True)
    if omega >= 2.0:
        raise SceneError(f"solver relaxation must be below 2, got {value!r}")
    return omega


class Jacobi(Scheme):
    """Jacobi with under-relaxation ``min(1, relaxation / n_j)`` per instance."""

    name = "jacobi"
    simultaneous = True
    scaled = True

    def __init__(self, relaxation: float = 1.5):
        self.relaxation = check_relaxation(relaxation)

    @classmethod
    def from_settings(cls, relaxation: float = 1.5, **settings: Any) -> "Jacobi":
        return cls(relaxation)

    def partition(self, batch: Batch) -> list[np.ndarray]:
        return [np.arange(len(batch.indices))]

    def prepare(self, plan: "Plan") -> None:
        every = np.concatenate([b.indices.reshape(-1) for b in plan.batches]) if plan.batches else np.zeros(0, int)
        self.touching = np.bincount(every, minlength=plan.n).astype(float)
        self.accumulator = np.zeros(plan.n * plan.d)

    def refresh(self, plan: "Plan") -> None:
        for blk in plan.blocks:
            count = np.where(blk.w > 0, self.touching[blk.particles], 0.0).max(axis=1)
            blk.scale = np.minimum(1.0, self.relaxation / np.maximum(count, 1.0))

    def sweep(self, plan: "Plan", kernel: "NumpyKernel", flat_x: np.ndarray) -> None:
        # every block sees the positions of the start of the sweep; the corrections are
        # summed per coordinate (bincount is numpy's fastest scatter-add) and applied once
        acc = self.accumulator
        acc[...] = 0.0
        for blk in plan.blocks:
            dx = kernel.correction(blk, blk.gather(flat_x))
            acc += np.bincount(blk.elem.reshape(-1), weights=dx.reshape(-1), minlength=acc.size)
        flat_x += acc

    def __repr__(self) -> str:
        return f"<scheme {self.name} relaxation={self.relaxation:g}>"


SCHEMES: dict[str, type[Scheme]] = {s.name: s for s in (GaussSeidel, Colored, Jacobi)}
"""``name`` -> scheme class; ``Solver(scheme=...)`` and the CLI's ``--scheme`` choices."""


def scheme_class(name: Any) -> type[Scheme]:
    """The registered scheme called ``name``; :class:`~constraint_lab.SceneError` (one
    sentence with the choices) for any other value."""
    try:
        return SCHEMES[name]
    except (KeyError, TypeError):
        raise SceneError(f"unknown scheme {name!r}; choose from {', '.join(SCHEMES)}") from None


def make_scheme(name: Any, **settings: Any) -> Scheme:
    """The registered scheme ``name`` built from the solver's settings (``relaxation``)."""
    return scheme_class(name).from_settings(**settings)


# --------------------------------------------------------------------------- the plan


class Plan:
    """The host-side layout of one scene topology under one scheme: batches, blocks (colors
    for the colored scheme), indices, params, compliance and the multiplier storage.

    Built once per topology (``scene.version``); backends receive it (see :mod:`.backends`).
    """

    def __init__(self, scene: "Scene", scheme: Scheme):
        self.scheme = scheme
        self.version = scene.version
        self.n, self.d = scene.n, scene.dim
        self.sizes = [(len(g), g.constraint.rows_for(self.d)) for g in scene.groups]
        self.batches = scheme.batches(scene)
        for b in self.batches:
            b.cut(scheme.partition(b), self.d)
        self.blocks = [blk for b in self.batches for blk in b.blocks]
        scheme.prepare(self)

    def refresh(self, inv_mass: np.ndarray, inv_dt2: float) -> None:
        """Masses and time step for the coming sweeps (``Block.refresh``, then the scheme's
        factors); multipliers start at zero (see :meth:`reset`)."""
        for blk in self.blocks:
            blk.refresh(inv_mass, inv_dt2)
        self.scheme.refresh(self)
        self.reset()

    def reset(self) -> None:
        """Multipliers to zero: XPBD accumulates them over the iterations of one substep."""
        for b in self.batches:
            b.lam[...] = 0.0

    def residual(self, flat_x: np.ndarray) -> float:
        """:meth:`Scene.residual` for the planned instances at the flat positions, one
        evaluation per chunk of a batch."""
        worst = 0.0
        for b in self.batches:
            worst = max(worst, b.violation(flat_x))
        return worst

    def lambdas(self, lams: list[np.ndarray] | None = None) -> list[np.ndarray]:
        """Multipliers per scene group, in instance order: ``(k,)`` or ``(k, rows)``.

        ``lams`` are the multipliers per batch in block order (default: the plan's own
        ``Batch.lam``; a device backend passes the arrays it copied back)."""
        lams = [b.lam for b in self.batches] if lams is None else lams
        out = [np.zeros((k,) if rows == 1 else (k, rows)) for k, rows in self.sizes]
        for b, blam in zip(self.batches, lams):
            lam = np.empty_like(blam)
            lam[b.order] = blam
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
