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


# --------------------------------------------------------------------------- far from the origin

OFFSETS = (0.0, 1e4, 1e6)
"""Distances from the origin the exact path is held to (issue 15): game worlds live far out."""

_DIRECTION = np.array([0.48, -0.6, 0.64])  # unit in 3D; its first two components in 2D


def translated(X: np.ndarray, offset: float) -> np.ndarray:
    """``X (..., arity, d)`` moved ``offset`` along a fixed oblique direction (every
    coordinate moves, none by a round number)."""
    d = X.shape[-1]
    u = _DIRECTION[:d] / np.linalg.norm(_DIRECTION[:d])
    return X + offset * u


def coordinate_reference(c, d: int, X: np.ndarray, params: dict, dps: int = 40) -> np.ndarray:
    """``dC/dX (n, rows, arity, d)`` at ``dps`` digits, independent of the package's tracer:
    the error function is called on plain coordinate symbols (no difference variables), sympy
    differentiates that expression as it stands, and mpmath evaluates it from the exact
    float64 inputs -- at 40 digits the cancellation of an expanded form 1e6 from the origin
    still leaves ~28 correct digits."""
    import mpmath

    fn, rows = _coordinate_jacobian(c, d)
    n = X.shape[0]
    cols = [np.zeros((n, 0))]
    for name, spec in c.param_specs.items():
        shape = spec.resolved_shape(d)
        cols.append(np.broadcast_to(np.asarray(params[name], dtype=float), (n,) + shape).reshape(n, -1))
    P = np.concatenate(cols, axis=1)
    grad = np.empty((n, rows * c.arity * d))
    with mpmath.workdps(dps):
        for i in range(n):
            args = [mpmath.mpf(float(v)) for v in X[i].reshape(-1)] + [mpmath.mpf(float(v)) for v in P[i]]
            grad[i] = [float(v) for v in fn(*args)]
    return grad.reshape(n, rows, c.arity, d)


_JACOBIANS: dict = {}


def _coordinate_jacobian(c, d: int):
    """The mpmath function of the Jacobian of ``c`` traced on plain coordinates (cached)."""
    key = (id(c), d)
    if key in _JACOBIANS and _JACOBIANS[key][0] is c:
        return _JACOBIANS[key][1:]
    import sympy

    from constraint_lab.ops import TraceArray, register_sympy_pi

    register_sympy_pi()
    points = np.array([[sympy.Symbol(f"q{i}_{j}", real=True) for j in range(d)] for i in range(c.arity)], dtype=object)
    psyms, kwargs = [], {}
    for name, spec in c.param_specs.items():
        shape = spec.resolved_shape(d)
        sym = np.array(
            [sympy.Symbol(f"p_{name}_{k}", real=True) for k in range(int(np.prod(shape, dtype=int)))], dtype=object
        )
        kwargs[name] = sym.reshape(shape).view(TraceArray) if shape else sym[0]
        psyms += list(sym)
    out = c.fn(*[points[i].view(TraceArray) for i in range(c.arity)], **kwargs)
    exprs = sympy.Matrix([sympy.sympify(e) for e in np.asarray(out, dtype=object).reshape(-1)])
    coords = list(points.reshape(-1))
    fn = sympy.lambdify(coords + psyms, list(exprs.jacobian(coords)), modules="mpmath", cse=True)
    _JACOBIANS[key] = (c, fn, exprs.shape[0])
    return fn, exprs.shape[0]


def median_relative_error(g: np.ndarray, g_ref: np.ndarray) -> float:
    """Median over configurations of ``||g - g_ref|| / ||g_ref||`` (the report's metric)."""
    n = g_ref.shape[0]
    g, r = np.reshape(g, (n, -1)), np.reshape(g_ref, (n, -1))
    return float(np.median(np.linalg.norm(g - r, axis=1) / np.linalg.norm(r, axis=1)))
