"""Point-triangle collision constraint (Müller et al. 2007, "Position based dynamics",
section 4.4, "Collision constraints", cloth self-collision)."""

import numpy as np

import constraint_lab as cl
from constraint_lab import ops


def _sample(rng, n, d):
    """Well-shaped triangles (angles well away from 0) with the point above its interior.

    A sliver triangle has an ill-defined normal; this draws the triangle in its plane with
    corners near an equilateral one, then rotates and moves the whole configuration.
    """
    corners = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.866, 0.0]])
    X = np.empty((n, 4, 3))
    X[:, 1:] = corners + rng.uniform(-0.2, 0.2, size=(n, 3, 3)) * [1.0, 1.0, 0.0]
    w = rng.dirichlet([2.0, 2.0, 2.0], size=n)  # inside the triangle
    X[:, 0] = np.einsum("nk,nkj->nj", w, X[:, 1:])
    X[:, 0, 2] = rng.uniform(0.05, 1.0, size=n)  # above it
    q = cl.sampling.random_rotation(rng, n, 3)  # proper rotation: keeps "above"
    return X @ np.swapaxes(q, 1, 2) + rng.normal(size=(n, 1, 3))


@cl.constraint(arity=4, kind="inequality", dims=(3,), sampler=_sample)
def triangle_collision(p, a, b, c, thickness):
    """Point p stays thickness above triangle (a, b, c): C = (p - a) . n - thickness >= 0.

    n = (b - a) x (c - a) / |(b - a) x (c - a)|, the unit normal of the counter-clockwise
    triangle: C is the signed distance of p from the triangle's plane along n, minus the
    cloth thickness.  One-sided, so the side a point is on must be decided before
    projection (by a collision detector; here by the order of a, b, c).  Gradient:
    dC/dp = n; the triangle's corners take -n plus the rotation of the normal.  Singular for
    a degenerate triangle.  Solved from the pose, thickness is the current height.
    """
    n = ops.normalize(ops.cross(b - a, c - a))
    return ops.dot(p - a, n) - thickness


@cl.hookimpl
def constraint_lab_constraints():
    return [triangle_collision]
