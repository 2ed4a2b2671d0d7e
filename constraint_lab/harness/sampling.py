"""Seeded random configurations for the comparison harness.

Every measurement starts from the same three steps (see ``docs/report.md``):

1. draw a **rest pose** -- the constraint's own ``sampler(rng, n, d)`` when it has one, else
   well-shaped random points (no two points close, no three nearly collinear, no four nearly
   flat: those are the *degenerate probes*, measured separately);
2. **solve the params** at the rest pose (``c.solve_params``), so ``C = 0`` there; params the
   sampler returned are kept, missing ones solved;
3. **perturb** every point by ``PERTURBATION`` times the pose's length scale, so ``C != 0``
   and there is something to project.

The random stream of one constraint and dimension depends only on ``(seed, name, d)``: a
report of one constraint gives the same numbers as the same constraint inside a full report.
"""

from __future__ import annotations

import itertools
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..authoring.params import read_only
from ..errors import PASS_THROUGH, ConstraintError
from ..gradients.steps import length_scale

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

PERTURBATION = 0.05
"""RMS displacement of each coordinate from the rest pose, relative to the length scale."""

DEGENERATE_OFFSET = 1e-7
"""How far (relative to the length scale) a degenerate probe sits from the exact singularity."""

DEGENERATE_SAMPLES = 8
"""Configurations per degenerate probe kind."""

# Rejection thresholds of the default rest-pose sampler, relative to the length scale.
_MIN_SEPARATION = 0.3
_MIN_TRIANGLE = 0.08  # 2 * area / longest edge^2 of every triple (0 = collinear)
_MIN_TETRAHEDRON = 0.05  # 6 * volume / longest edge^3 of every quadruple (0 = flat)


def rng_for(seed: int, name: str, d: int, stream: int = 0) -> np.random.Generator:
    """The generator of constraint ``name`` in dimension ``d`` (``stream`` separates uses)."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode("utf-8")), int(d), stream])


@dataclass
class Samples:
    """Configurations of one constraint in one dimension.

    ``rest`` and ``X`` are ``(n, arity, d)``; ``params`` maps every param to an array whose
    leading axis is ``n`` (or a broadcastable scalar).  ``C(rest) = 0`` for the solved params,
    ``C(X) != 0``.
    """

    rest: np.ndarray
    X: np.ndarray
    params: dict[str, Any]
    given: tuple[str, ...] = ()  # params not solved from the pose (sampler's, random vectors)
    notes: list[str] = field(default_factory=list)  # warnings about how they were drawn

    @property
    def n(self) -> int:
        return self.X.shape[0]

    def take(self, idx) -> dict[str, Any]:
        """The params of the configurations ``idx`` (broadcast scalars stay as they are)."""
        return take_params(self.params, idx, self.n)


def take_params(params: dict[str, Any], idx, n: int) -> dict[str, Any]:
    """Index every per-configuration param (leading axis ``n``) with ``idx``."""
    out = {}
    for k, v in params.items():
        a = np.asarray(v)
        out[k] = a[idx] if a.ndim and a.shape[0] == n else v
    return out


def _shape_ok(X: np.ndarray, relax: float = 1.0) -> np.ndarray:
    """Per configuration: no near-coincident pairs, near-collinear triples, near-flat quads
    (thresholds scaled by ``relax``)."""
    n, arity, d = X.shape
    scale = length_scale(X)
    ok = np.ones(n, dtype=bool)
    for i, j in itertools.combinations(range(arity), 2):
        ok &= np.linalg.norm(X[:, i] - X[:, j], axis=-1) >= relax * _MIN_SEPARATION * scale
    for i, j, k in itertools.combinations(range(arity), 3) if d >= 2 else ():
        e1, e2 = X[:, j] - X[:, i], X[:, k] - X[:, i]
        edge = np.max([np.linalg.norm(e, axis=-1) for e in (e1, e2, X[:, k] - X[:, j])], axis=0)
        ok &= _parallelogram(e1, e2) >= relax * _MIN_TRIANGLE * edge**2
    for q in itertools.combinations(range(arity), 4) if d == 3 else ():
        i, j, k, m = q
        e1, e2, e3 = X[:, j] - X[:, i], X[:, k] - X[:, i], X[:, m] - X[:, i]
        vol6 = np.abs(np.einsum("ni,ni->n", e1, np.cross(e2, e3)))
        pts = X[:, list(q)]
        edge = np.max(np.linalg.norm(pts[:, :, None] - pts[:, None, :], axis=-1), axis=(1, 2))
        ok &= vol6 >= relax * _MIN_TETRAHEDRON * edge**3
    return ok


def _parallelogram(e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    if e1.shape[-1] == 2:
        return np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return np.linalg.norm(np.cross(e1, e2), axis=-1)


def random_rest_poses(rng: np.random.Generator, n: int, arity: int, d: int) -> np.ndarray:
    """``n`` well-shaped random configurations: standard normal points around a random
    centre in ``[-1, 1]^d``, rejecting near-degenerate ones (vectorized, in rounds).  Many
    points rarely pass every test, so a round that keeps under a quarter of what is needed
    halves the thresholds."""
    kept: list[np.ndarray] = []
    have, relax = 0, 1.0
    for _ in range(40):
        batch = rng.normal(size=(4 * n + 8, arity, d)) + rng.uniform(-1.0, 1.0, size=(4 * n + 8, 1, d))
        good = batch[_shape_ok(batch, relax)]
        kept.append(good)
        have += len(good)
        if have >= n:
            break
        if len(good) < n / 4:
            relax *= 0.5
    else:  # thresholds down to nothing: take what the last round drew
        kept.append(batch)
    return np.concatenate(kept)[:n]


def _from_sampler(c: "Constraint", sampler: Callable, rng: np.random.Generator, n: int, d: int):
    try:
        out = sampler(rng, n, d)
    except PASS_THROUGH:
        raise
    except BaseException as exc:  # any exception of the user's sampler fails the entry
        raise ConstraintError(
            f"constraint '{c.name}': its sampler raised {type(exc).__name__}: {exc}", constraint=c.name
        ) from exc
    given: dict[str, Any] = {}
    if isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], dict):
        out, given = out
    try:
        X = np.asarray(out)
    except ValueError as exc:  # ragged: a tuple or list numpy cannot make one array of
        raise ConstraintError(
            f"constraint '{c.name}': its sampler returned a {type(out).__name__} that is not one "
            f"array, expected a float array shaped ({n}, {c.arity}, {d}) (or a pair (X, params))",
            constraint=c.name,
        ) from exc
    if X.dtype.kind not in "fiu" or X.shape != (n, c.arity, d):
        raise ConstraintError(
            f"constraint '{c.name}': its sampler returned {X.dtype} {X.shape}, expected a float "
            f"array shaped ({n}, {c.arity}, {d}) (or a pair (X, params))",
            constraint=c.name,
        )
    X = X.astype(float)
    if not np.all(np.isfinite(X)):
        raise ConstraintError(f"constraint '{c.name}': its sampler returned NaN or inf positions", constraint=c.name)
    return X, given


def _default_params(c: "Constraint", rng: np.random.Generator, n: int, d: int, given: dict) -> tuple[dict, str | None]:
    """Values for the params the pose cannot determine, and a note when some had to be guessed.

    ``C`` has ``rows`` equations, so exactly ``rows`` unknown param entries can be solved from
    a pose.  With more, vector params get random unit vectors and matrix params the identity
    plus 0.1 noise (declared order), then scalar params 1.0 (last declared first: a rest
    value usually comes first) until ``rows`` are left.  With fewer (but some), every missing
    param is guessed that way and the rest pose does not satisfy ``C = 0``.
    """
    missing = [p for p in c.params if p not in given and c.param_specs[p].required]
    shapes = {p: c.param_specs[p].resolved_shape(d) for p in missing}
    sizes = {p: int(np.prod(shapes[p], dtype=int)) for p in missing}
    total = sum(sizes.values())
    rows = c.rows_for(d)
    if total in (0, rows):
        return {}, None

    def guess(p):
        shape = shapes[p]
        if not shape:
            return np.ones(n)
        if len(shape) == 1:
            v = rng.normal(size=(n,) + shape)
            return v / np.linalg.norm(v, axis=-1, keepdims=True)
        rows, cols = shape[-2:]
        return np.eye(rows, cols) + 0.1 * rng.normal(size=(n,) + shape)

    order = [p for p in missing if shapes[p]] + [p for p in reversed(missing) if not shapes[p]]
    out: dict[str, Any] = {}
    for p in order:
        if total == rows:
            break
        out[p] = guess(p)
        total -= sizes[p]
    note = None
    scalars = sorted(p for p in out if not shapes[p])
    if total != rows or scalars:
        note = (
            f"param{'s' if len(out) > 1 else ''} {', '.join(sorted(out))} cannot be solved from "
            f"the pose ({rows} equation(s)); sampled with "
            + ("random unit vectors" if not scalars else "1.0 for scalars")
            + " (give a sampler= to choose them)"
        )
    return out, note


def draw_samples(c: "Constraint", d: int, n: int, seed: int) -> Samples:
    """Rest poses, solved params and perturbed poses for ``c`` in dimension ``d``."""
    rng = rng_for(seed, c.name, d)
    if c.sampler is not None:
        rest, given = _from_sampler(c, c.sampler, rng, n, d)
    else:
        rest, given = random_rest_poses(rng, n, c.arity, d), {}
    rest = c.check_points(rest)
    given = dict(given)
    guessed, note = _default_params(c, rng, n, d, given)
    given.update(guessed)
    params = c.solve_params(rest, **given)
    scale = length_scale(rest)
    X = rest + PERTURBATION * scale[:, None, None] * rng.normal(size=rest.shape)
    # read-only: an error function editing a param in place fails clearly instead of moving
    # every later measurement of the entry
    params = {k: read_only(v) for k, v in params.items()}
    return Samples(rest=rest, X=X, params=params, given=tuple(given), notes=[note] if note else [])


# --------------------------------------------------------------------------- degenerate probes


DEGENERATE_KINDS = ("coincident", "near-collinear", "near-flat")
"""Every probe kind, in order (the order also numbers their random streams)."""


def degenerate_kinds(arity: int, d: int) -> list[str]:
    """The probe kinds that exist for ``arity`` points in ``d`` dimensions."""
    least_arity = {"coincident": 2, "near-collinear": 3, "near-flat": 4}
    return [k for k in DEGENERATE_KINDS if arity >= least_arity[k] and (k != "near-flat" or d == 3)]


def degenerate_probe(
    kind: str, samples: Samples, seed: int, name: str, *, offset: float = DEGENERATE_OFFSET
) -> tuple[np.ndarray, dict]:
    """``DEGENERATE_SAMPLES`` configurations a relative ``DEGENERATE_OFFSET`` away from a
    singular pose of ``kind``, built from the first rest poses (their params kept):

    * ``coincident``: point 1 moved to within the offset of point 0;
    * ``near-collinear``: every point projected onto a random line through the centroid;
    * ``near-flat``: every point projected onto a random plane through the centroid.
    """
    if kind not in DEGENERATE_KINDS:
        raise ValueError(f"unknown degenerate probe {kind!r} (one of {', '.join(DEGENERATE_KINDS)})")
    m = min(DEGENERATE_SAMPLES, samples.n)
    rest = samples.rest[:m]
    _, arity, d = rest.shape
    rng = rng_for(seed, name, d, stream=1 + DEGENERATE_KINDS.index(kind))
    scale = length_scale(rest)[:, None, None]
    centre = rest.mean(axis=1, keepdims=True)
    noise = offset * scale * rng.normal(size=rest.shape)  # offset 0: the singular pose itself
    if kind == "coincident":
        X = rest.copy()
        X[:, 1] = X[:, 0]
    elif kind == "near-collinear":
        u = rng.normal(size=(m, 1, d))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        X = centre + np.sum((rest - centre) * u, axis=-1, keepdims=True) * u
    else:  # near-flat
        nrm = rng.normal(size=(m, 1, d))
        nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
        X = rest - np.sum((rest - centre) * nrm, axis=-1, keepdims=True) * nrm
    return X + noise, samples.take(slice(0, m))
