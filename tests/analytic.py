"""Hand-derived gradients, the independent truth the FD and sympy gradients are tested against."""

from __future__ import annotations

import numpy as np


def distance_gradient(X: np.ndarray) -> np.ndarray:
    """d|a - b|/d(a, b) = (n, -n), n = (a - b)/|a - b|."""
    diff = X[..., 0, :] - X[..., 1, :]
    n = diff / np.linalg.norm(diff, axis=-1, keepdims=True)
    return np.stack([n, -n], axis=-2)


def angle_gradient(X: np.ndarray) -> np.ndarray:
    """Gradient of rest - acos(u . v), u = (b - a)/|b - a|, v = (c - b)/|c - b|.

    d(u.v)/da = -(I - u u^T) v / |b - a|,  d(u.v)/dc = (I - v v^T) u / |c - b|,
    d/db = -(d/da + d/dc) (translation invariance); dC = d(u.v) / sin(theta).
    """
    a, b, c = X[..., 0, :], X[..., 1, :], X[..., 2, :]
    e1, e2 = b - a, c - b
    l1 = np.linalg.norm(e1, axis=-1, keepdims=True)
    l2 = np.linalg.norm(e2, axis=-1, keepdims=True)
    u, v = e1 / l1, e2 / l2
    cos = np.sum(u * v, axis=-1, keepdims=True)
    sin = np.sqrt(1.0 - cos**2)
    da = -(v - cos * u) / l1
    dc = (u - cos * v) / l2
    db = -(da + dc)
    return np.stack([da, db, dc], axis=-2) / sin[..., None]


def relative_error(g: np.ndarray, ref: np.ndarray, arity: int, d: int) -> np.ndarray:
    """Per-configuration ||g - ref|| / ||ref||."""
    g = g.reshape(-1, arity * d)
    ref = ref.reshape(-1, arity * d)
    return np.linalg.norm(g - ref, axis=1) / np.linalg.norm(ref, axis=1)
