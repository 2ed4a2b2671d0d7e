"""Hand-derived gradients of the standard constraints, against central differences and the
traced (sympy) gradient.  Each formula is written out here independently of the plugin."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import distance_gradient, relative_error
from stdlib_cases import typical_poses


def _dot(u, v):
    return np.sum(u * v, axis=-1, keepdims=True)


def area_gradient(X):
    a, b, c = X[..., 0, :], X[..., 1, :], X[..., 2, :]
    if X.shape[-1] == 2:  # signed area: dA/da = perp(c - b)/2, perp(x, y) = (-y, x)
        perp = lambda v: np.stack([-v[..., 1], v[..., 0]], axis=-1)  # noqa: E731
        return 0.5 * np.stack([perp(c - b), perp(a - c), perp(b - a)], axis=-2)
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    return 0.5 * np.stack([np.cross(n, c - b), np.cross(n, a - c), np.cross(n, b - a)], axis=-2)


def volume_gradient(X):
    a, b, c, d = (X[..., i, :] for i in range(4))
    gb, gc, gd = np.cross(c - a, d - a), np.cross(d - a, b - a), np.cross(b - a, c - a)
    return np.stack([-(gb + gc + gd), gb, gc, gd], axis=-2) / 6.0


def dihedral_gradient(X):
    """Bridson et al. 2003: wings get |e| n/|n|^2, the hinge splits them by position."""
    a, b, c, d = (X[..., i, :] for i in range(4))
    e = b - a
    n1, n2 = np.cross(e, c - a), np.cross(d - a, e)
    le = np.linalg.norm(e, axis=-1, keepdims=True)
    uc, ud = le * n1 / _dot(n1, n1), le * n2 / _dot(n2, n2)
    tc, td = _dot(c - a, e) / le**2, _dot(d - a, e) / le**2
    return np.stack([-(1 - tc) * uc - (1 - td) * ud, -tc * uc - td * ud, uc, ud], axis=-2)


def triangle_collision_gradient(X):
    """C = (p - a) . n: dC/dp = n; the corners by dn = (I - n n^T) d(cross)/|cross|."""
    p, a, b, c = (X[..., i, :] for i in range(4))
    m = np.cross(b - a, c - a)
    lm = np.linalg.norm(m, axis=-1, keepdims=True)
    n = m / lm
    w = p - a
    q = (w - _dot(w, n) * n) / lm  # d/dm of w . m/|m|
    # m = (b - a) x (c - a): d(q . m)/db = (c - a) x q, d/dc = q x (b - a)
    gb, gc = np.cross(c - a, q), np.cross(q, b - a)
    return np.stack([n, -n - gb - gc, gb, gc], axis=-2)


def strain_triangle_gradient(X, M):
    """E_ij = (f_i . f_j - delta_ij)/2, f_i = sum_k e_k M_ki: dE_ij/de_k = (M_ki f_j + M_kj f_i)/2."""
    a, b, c = X[..., 0, :], X[..., 1, :], X[..., 2, :]
    e = [b - a, c - a]
    f = [sum(e[k] * M[..., k, i, None] for k in range(2)) for i in range(2)]
    rows = []
    for i, j in ((0, 0), (1, 1), (0, 1)):
        de = [0.5 * (M[..., k, i, None] * f[j] + M[..., k, j, None] * f[i]) for k in range(2)]
        rows.append(np.stack([-(de[0] + de[1]), de[0], de[1]], axis=-2))
    return np.stack(rows, axis=-3)


def hand_gradient(name, X, params):
    if name == "distance":
        return distance_gradient(X)
    if name == "tether":  # max_length - |a - b|
        return -distance_gradient(X)
    if name == "area":
        return area_gradient(X)
    if name == "volume":
        return volume_gradient(X)
    if name == "dihedral":
        return dihedral_gradient(X)
    if name == "plane":
        n = np.asarray(params["normal"], dtype=float)
        return (n / np.linalg.norm(n, axis=-1, keepdims=True))[..., None, :]
    if name == "attachment":  # identity: row r moves coordinate r
        d = X.shape[-1]
        return np.broadcast_to(np.eye(d)[:, None, :], X.shape[:-2] + (d, 1, d))
    if name == "triangle_collision":
        return triangle_collision_gradient(X)
    if name == "box":  # row i: (upper_i + lower_i - 2 p_i) / (upper_i - lower_i) on coordinate i
        lo, hi = np.asarray(params["lower"]), np.asarray(params["upper"])
        slope = (hi + lo - 2.0 * X[..., 0, :]) / (hi - lo)
        d = X.shape[-1]
        return (slope[..., :, None] * np.eye(d))[..., :, None, :]
    if name == "strain_triangle":
        return strain_triangle_gradient(X, np.asarray(params["rest_inverse"]))
    raise KeyError(name)


HAND = [
    ("distance", 2),
    ("distance", 3),
    ("tether", 2),
    ("tether", 3),
    ("area", 2),
    ("area", 3),
    ("volume", 3),
    ("dihedral", 3),
    ("plane", 2),
    ("plane", 3),
    ("attachment", 2),
    ("attachment", 3),
    ("triangle_collision", 3),
    ("strain_triangle", 2),
    ("strain_triangle", 3),
    ("box", 2),
    ("box", 3),
]


@pytest.mark.parametrize("name,d", HAND)
@pytest.mark.parametrize("method,tol", [("symbolic", 1e-12), ("central", 1e-7)])
def test_gradient_matches_hand_derived(stdlib, name, d, method, tol):
    c = stdlib[name]
    X, params = typical_poses(c, d, 50, np.random.default_rng([3, d]))
    want = hand_gradient(name, X, params)
    got = c.gradient(X, method, **params)
    if c.rows_for(d) == 1:
        err = relative_error(got, want, c.arity, d)
    else:
        err = np.concatenate([relative_error(got[:, r], want[:, r], c.arity, d) for r in range(c.rows_for(d))])
    assert np.median(err) < tol and np.max(err) < 100 * tol


def test_values_by_hand(stdlib):
    """A few poses whose values are known exactly."""
    tri = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 3.0]])
    assert stdlib["area"].error(tri, rest=0.0) == pytest.approx(3.0)
    assert stdlib["area"].error(tri[[0, 2, 1]], rest=0.0) == pytest.approx(-3.0)  # clockwise
    tri3 = np.c_[tri, [5.0, 5.0, 5.0]]
    assert stdlib["area"].error(tri3, rest=1.0) == pytest.approx(2.0)
    tet = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert stdlib["volume"].error(tet, rest=0.0) == pytest.approx(1 / 6)
    assert stdlib["volume"].error(tet[[0, 2, 1, 3]], rest=0.0) == pytest.approx(-1 / 6)
    p = np.array([[1.0, 2.0, 3.0]])
    assert stdlib["plane"].error(p, normal=[0.0, 2.0, 0.0]) == pytest.approx(2.0)
    assert stdlib["plane"].error(p, normal=[0.0, 1.0, 0.0], offset=2.5) == pytest.approx(-0.5)
    assert stdlib["tether"].error(np.array([[0.0, 0], [3, 4]]), max_length=6.0) == pytest.approx(1.0)
    np.testing.assert_allclose(stdlib["attachment"].error(p, target=[1.0, 0.0, 0.0]), [0.0, 2.0, 3.0])
    above = np.array([[0.2, 0.2, 0.7], [0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert stdlib["triangle_collision"].error(above, thickness=0.1) == pytest.approx(0.6)
    assert stdlib["triangle_collision"].error(above[[0, 1, 3, 2]], thickness=0.1) == pytest.approx(-0.8)
    # box [0, 2] x [0, 4] x [-1, 1]: inside on x (C = 1 * 1 / 2), outside on y by 1
    # (C = 5 * -1 / 4), on the wall in z
    np.testing.assert_allclose(
        stdlib["box"].error(np.array([[1.0, 5.0, 1.0]]), lower=[0.0, 0.0, -1.0], upper=[2.0, 4.0, 1.0]),
        [0.5, -1.25, 0.0],
    )
