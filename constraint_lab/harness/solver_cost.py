"""Solver cost: what one constraint-iteration of the real solver costs, per gradient method.

The figure a user needs before shipping a constraint into a compiled engine is finite
differences against the exact gradient *at compiled speed* (``report --backend warp``).  The
coupled system of :mod:`.convergence` alone is far too small to time -- 24 instances, so a
sweep is launch overhead -- so it is copied side by side (disjoint particles, the same
colors) until there are about ``COST_INSTANCES`` instances, perturbed as the coupled run is,
and ``cl.Solver(..., scheme="colored")`` projects it ``COST_SWEEPS`` sweeps after one warm-up
projection (compiling and first-touch costs excluded).  The best wall time over repeats,
divided by instances × sweeps, is ``solver_seconds_per_constraint_iteration`` (a timing, like
every ``seconds`` field: it varies between machines and runs, and is never compared by
``check``).  It includes what a sweep costs in the solver: gather, gradient, the XPBD update,
scatter, and the residual after every sweep.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ComplexStepWarning
from ..gradients.steps import length_scale
from ..solver.backends import backend_class
from ..solver.scene import Scene
from ..solver.solver import Solver
from .convergence import COUPLED_INSTANCES, coupled_layout
from .gradient_error import seconds_per_gradient
from .sampling import PERTURBATION, Samples, rng_for

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

COST_INSTANCES = 4096
"""About this many instances in the timed scene (copies of the coupled system)."""

COST_SWEEPS = 10
"""Sweeps per timed projection."""

COST_REPEATS = 5
"""Timed projections per method (the best counts: a busy machine only slows some)."""


def tiled_layout(c: "Constraint", samples: Samples, seed: int, instances: int = COST_INSTANCES):
    """The coupled layout (:func:`.convergence.coupled_layout`) copied side by side to about
    ``instances`` instances: rest positions ``(P, d)``, indices ``(m, arity)``, given params
    (per-instance ones repeated with their copy)."""
    rest, indices, given = coupled_layout(c, samples, seed)
    m = len(indices)
    copies = max(1, math.ceil(instances / max(m, 1)))
    big_rest = np.concatenate([rest] * copies)
    big_indices = np.concatenate([indices + k * len(rest) for k in range(copies)])
    big_given = {}
    for name, v in given.items():
        a = np.asarray(v)
        big_given[name] = np.concatenate([a] * copies) if a.ndim and a.shape[0] == m else v
    return big_rest, big_indices, big_given


def solver_cost(
    c: "Constraint", samples: Samples, methods: list[str], seed: int, *, backend: str, device: str | None = None
) -> dict[str, float]:
    """``{method: seconds per constraint-iteration}`` of ``cl.Solver`` on ``backend`` for each
    of ``methods`` (those the backend has; :class:`~constraint_lab.NotTraceable` when it
    cannot compile ``c``)."""
    available = getattr(backend_class(backend), "GRADIENTS", None)
    rest, indices, given = tiled_layout(c, samples, seed)
    rng = rng_for(seed, c.name, rest.shape[1], stream=12)
    L = float(length_scale(samples.rest[:COUPLED_INSTANCES]).mean())  # as the coupled run
    start = rest + PERTURBATION * L * rng.normal(size=rest.shape)
    out = {}
    for method in methods:
        if available is not None and method not in available:
            continue
        scene = Scene(rest.copy(), inv_mass=np.ones(len(rest)))
        scene.add(c, indices, **given)
        solver = Solver(scene, gradient=method, scheme="colored", backend=backend, device=device)

        def project(scene=scene, solver=solver) -> None:
            scene.positions[...] = start
            solver.project(iterations=COST_SWEEPS)

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ComplexStepWarning)
            project()  # compiles (once per constraint and dimension) and warms the caches
            # the harness's timing rule: the best of the runs
            out[method] = seconds_per_gradient(project, len(indices) * COST_SWEEPS, repeats=COST_REPEATS)
    return out
