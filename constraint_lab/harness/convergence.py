"""Convergence: what a gradient's error does to position-based projection.

**Isolated projection.**  Every sampled configuration is its own one-constraint system with
unit masses, projected from its perturbed pose with the solver kernel's update (the PBD
step of Müller et al. 2007; XPBD with zero compliance is the same step)::

    x <- x - J^T (J J^T)^-1 C        (rows = 1:  x <- x - C grad C / |grad C|^2)

which is Gauss-Newton on ``C(x) = 0``: quadratic with the exact gradient, linear with rate
about the gradient's relative error with finite differences.  All configurations go through
one batched gradient call per iteration.  The residual is dimensionless::

    r_k = ||C(x_k)|| / (L * ||grad C_ref(x_0)||_F)

(a first-order distance to the constraint surface relative to the configuration's length scale
``L``), so one tolerance ``TOLERANCE`` fits every constraint.  Inequalities are projected as
if active (onto ``C = 0``), which is what the solver does while they are violated.

**Coupled system.**  ``COUPLED_INSTANCES`` instances glued into a tree (each shares one
particle with an earlier one), unit masses, solved by the real solver (``cl.Solver``,
scheme ``colored``) for ``COUPLED_SWEEPS`` sweeps; its linear rate
(:func:`~.metrics.linear_rate`) per gradient method.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ComplexStepWarning
from ..gradients.steps import length_scale
from ..solver.backends import backend_class
from ..solver.kernel import xpbd_update
from ..solver.scene import Scene
from ..solver.solver import Solver
from .gradient_error import quiet_value_and_gradient
from .metrics import at_noise_floor, convergence_order, linear_rate
from .sampling import PERTURBATION, Samples, rng_for, take_params

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

TOLERANCE = 1e-10
"""Isolated projection has converged when the residual ``r_k`` is at most this."""

MAX_ITERATIONS = 20
"""Iterations of the isolated projection (all run, so ``final_residual`` shows the floor)."""

COUPLED_INSTANCES = 24
COUPLED_SWEEPS = 30


def pbd_update(values: np.ndarray, grad: np.ndarray, length: np.ndarray) -> np.ndarray:
    """``-J^T (J J^T)^-1 C`` per configuration: ``values (n, rows)``, ``grad (n, rows, arity,
    d)``, ``length (n,)`` the configurations' length scales -> ``(n, arity, d)``; zero where
    the step is singular, not finite, or the gradient zero to rounding.

    This is the solver kernel's own update (:func:`constraint_lab.solver.kernel.xpbd_update`)
    with unit masses, no compliance and every row active, so the report calls converged
    exactly what the solver projects, and skips what the solver skips (a singular block, a
    gradient at rounding level)."""
    n, rows = values.shape
    arity, d = grad.shape[2:]
    dx = xpbd_update(values, grad, np.ones((arity * d, n)), np.zeros((n, rows)), length=length)
    return dx.T.reshape(n, arity, d)


def isolated_projection(
    c: "Constraint", X0: np.ndarray, params: dict, method: str, g_ref: np.ndarray
) -> dict[str, Any]:
    """Project every configuration of ``X0`` on its own with ``method``'s gradient.

    Returns the JSON ``convergence.<method>`` fields (without the coupled rate) plus
    ``history``: the median residual before each iteration and after the last.
    """
    n = X0.shape[0]
    denom = length_scale(X0) * np.linalg.norm(g_ref.reshape(n, -1), axis=1)
    denom = np.where(np.isfinite(denom) & (denom > 0), denom, np.nan)
    X = np.array(X0, dtype=float)
    residuals = np.empty((MAX_ITERATIONS + 1, n))
    for k in range(MAX_ITERATIONS):
        values, grad = quiet_value_and_gradient(c, X, params, method)
        residuals[k] = np.linalg.norm(values, axis=-1) / denom
        X = X + pbd_update(values, grad, length_scale(X))
    residuals[-1] = np.linalg.norm(c.evaluate(X, params, check=False), axis=-1) / denom  # no gradient needed
    # a configuration whose C became NaN (degenerate) is left out and counted; one whose C
    # overflowed stays in: its residual is inf (never converged), not 0 and not dropped
    valid = ~np.any(np.isnan(residuals), axis=0)
    nonfinite = int(n - np.count_nonzero(valid))
    if not np.any(valid):
        return {
            "iterations": None,
            "converged": 0.0,
            "order": None,
            "final_residual": None,
            "final_residual_infinite": False,
            "nonfinite": nonfinite,
            "history": [None] * (MAX_ITERATIONS + 1),
        }
    r = residuals[:, valid]
    hit = r <= TOLERANCE
    converged = hit.any(axis=0)
    first = np.where(converged, np.argmax(hit, axis=0), MAX_ITERATIONS)
    orders = [q for q in (convergence_order(r[:, i]) for i in range(r.shape[1])) if q is not None]
    final = float(np.median(r[-1]))
    return {
        "iterations": float(np.median(first)),
        "converged": float(np.sum(converged) / n),
        "order": float(np.median(orders)) if orders else None,
        "final_residual": final,
        "final_residual_infinite": final == np.inf,
        "nonfinite": nonfinite,
        "history": [float(v) for v in np.median(r, axis=1)],
    }


# --------------------------------------------------------------------------- coupled system


def coupled_layout(c: "Constraint", samples: Samples, seed: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """Rest positions ``(P, d)``, indices ``(m, arity)`` and the given params of a tree of
    instances sharing particles.

    Instance ``j`` keeps the shape of rest pose ``j``, translated so that one of its points
    (chosen at random) lands on a random particle of the instances before it; its other
    points are new particles.  (Arity 1: every other instance reuses a particle.)  Params
    the sampler gave are kept, except scalar ones the pose can determine, which are solved
    again at the glued pose so that the rest pose satisfies every instance.
    """
    m = min(COUPLED_INSTANCES, samples.n)
    rest = samples.rest[:m]
    _, arity, d = rest.shape
    rng = rng_for(seed, c.name, d, stream=10)
    positions: list[np.ndarray] = []
    indices = np.empty((m, arity), dtype=np.int64)
    for j in range(m):
        shape = rest[j]
        share = j > 0 and (arity > 1 or j % 2 == 1)
        if share:
            s = int(rng.integers(arity))
            q = int(rng.integers(len(positions)))
            shape = shape - shape[s] + positions[q]
        for i in range(arity):
            if share and i == s:
                indices[j, i] = q
            else:
                indices[j, i] = len(positions)
                positions.append(shape[i])
    keep = set(samples.given) - _resolvable(c, d, samples.given)
    given = {k: v for k, v in take_params(samples.params, slice(0, m), samples.n).items() if k in keep}
    return np.array(positions), indices, given


def _resolvable(c: "Constraint", d: int, given: tuple[str, ...]) -> set[str]:
    """Given scalar params to solve again at the glued pose (the translation moved it), as
    many as ``C`` has rows, when the params missing anyway leave room for them."""
    missing = sum(int(np.prod(c.param_specs[p].resolved_shape(d), dtype=int)) for p in c.params if p not in given)
    out: set[str] = set()
    for p in given:
        if missing + len(out) >= c.rows_for(d):
            break
        if not c.param_specs[p].resolved_shape(d):
            out.add(p)
    return out if missing + len(out) == c.rows_for(d) else set()


def coupled_rates(
    c: "Constraint",
    samples: Samples,
    methods: list[str],
    seed: int,
    *,
    backend: str = "numpy",
    device: str | None = None,
) -> dict[str, dict]:
    """``{method: {"coupled_rate", "coupled_history", "coupled_infinite", "coupled_nonfinite",
    "coupled_backend"}}`` from the real colored solver (``coupled_infinite``: a sweep left an
    infinite violation, null in JSON; ``coupled_nonfinite``: instances whose C is NaN after
    the last sweep, left out of the history).

    Every method starts from the same perturbed positions of the same scene.  ``backend``
    and ``device`` choose what runs it (``cl.Solver``'s); a method the backend does not
    have (complex step on ``warp``) is left out of the result.
    """
    rest, indices, given = coupled_layout(c, samples, seed)
    rng = rng_for(seed, c.name, rest.shape[1], stream=11)
    L = float(length_scale(samples.rest[: len(indices)]).mean())
    noise = PERTURBATION * L * rng.normal(size=rest.shape)
    out = {}
    if backend != "numpy":
        available = getattr(backend_class(backend), "GRADIENTS", None)
        methods = [m for m in methods if available is None or m in available]
    for method in methods:
        scene = Scene(rest.copy(), inv_mass=np.ones(len(rest)))
        scene.add(c, indices, **given)
        scene.positions[...] = rest + noise
        solver = Solver(scene, gradient=method, scheme="colored", backend=backend, device=device)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ComplexStepWarning)
            history = [float(v) for v in solver.project(iterations=COUPLED_SWEEPS)]
        rounding = violation_noise(scene, rng_for(seed, c.name, rest.shape[1], stream=12))
        out[method] = {
            "coupled_rate": linear_rate(np.array(history), rounding),
            "coupled_at_noise_floor": at_noise_floor(np.array(history), rounding),
            "coupled_history": history,
            "coupled_infinite": np.inf in history,
            "coupled_nonfinite": scene.nonfinite(),
            "coupled_backend": backend,
        }
    return out


NOISE_ULPS = 4
""":func:`violation_noise` moves every coordinate by this many ulps."""


def violation_noise(scene, rng: np.random.Generator, probes: int = 3) -> float:
    """The rounding level of the scene's largest violation at its current positions: the
    largest change of it when every coordinate moves by ``NOISE_ULPS`` ulps (random signs,
    ``probes`` times).  Converged or not, that change is rounding -- of ``C``'s own terms (a
    function that cancels far from the origin) and of the positions -- so a violation within
    reach of it carries no rate.  The scene's positions are left as they were."""
    x = scene.positions.copy()
    base = scene.residual()
    worst = 0.0
    try:
        for _ in range(probes):
            scene.positions = x + NOISE_ULPS * np.spacing(x) * rng.choice((-1.0, 1.0), size=x.shape)
            worst = max(worst, abs(scene.residual() - base))
    finally:
        scene.positions = x
    return worst
