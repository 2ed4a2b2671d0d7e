"""The eleven constraints of the standard library and how their typical poses are drawn.

Imported by the library and scene tests as ``stdlib_cases`` (tests/library is on the
import path by ``pythonpath`` in pyproject.toml).
"""

from __future__ import annotations

import numpy as np

# Names, kinds, dims and rows are contract.
CONTRACT = {
    "distance": dict(arity=2, kind="equality", rows=1, dims=(2, 3)),
    "angle": dict(arity=3, kind="equality", rows=1, dims=(2, 3)),
    "area": dict(arity=3, kind="equality", rows=1, dims=(2, 3)),
    "volume": dict(arity=4, kind="equality", rows=1, dims=(3,)),
    "dihedral": dict(arity=4, kind="equality", rows=1, dims=(3,)),
    "plane": dict(arity=1, kind="inequality", rows=1, dims=(2, 3)),
    "tether": dict(arity=2, kind="inequality", rows=1, dims=(2, 3)),
    "attachment": dict(arity=1, kind="equality", rows="d", dims=(2, 3)),
    "triangle_collision": dict(arity=4, kind="inequality", rows=1, dims=(3,)),
    "strain_triangle": dict(arity=3, kind="equality", rows=3, dims=(2, 3)),
    "box": dict(arity=1, kind="inequality", rows="d", dims=(2, 3)),
}

CASES = [(name, d) for name, spec in CONTRACT.items() for d in spec["dims"]]

# Constraints of the relative position of their points only (no external plane or target).
INTERNAL = ["distance", "angle", "area", "volume", "dihedral", "tether", "triangle_collision", "strain_triangle"]


def typical_poses(c, d: int, n: int, rng: np.random.Generator, perturb: float = 0.05):
    """``(X, params)``: rest poses (the constraint's sampler, else Gaussian points), params
    solved there, then every coordinate moved by ``perturb`` so that C != 0."""
    if c.sampler is not None:
        out = c.sampler(rng, n, d)
        X, given = out if isinstance(out, tuple) else (out, {})
    else:
        X, given = rng.normal(size=(n, c.arity, d)), {}
    params = c.solve_params(X, **given)
    return X + perturb * rng.normal(size=X.shape), params


def random_rotation(rng: np.random.Generator, d: int) -> np.ndarray:
    """A uniformly random proper rotation (det +1)."""
    q, r = np.linalg.qr(rng.normal(size=(d, d)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q
