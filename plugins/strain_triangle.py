"""Green strain of a triangle against its rest shape: the FEM-style cloth constraint of
Müller et al. 2014, "Strain based dynamics" (also Bender et al. 2014, "Position-based
simulation of continuous materials")."""

import numpy as np

import constraint_lab as cl
from constraint_lab import ops


def _sample(rng, n, d):
    """Well-shaped rest triangles (angles well away from 0) at their rest pose (C = 0).

    Each triangle is drawn flat in 2D -- those coordinates are its material frame, so
    ``rest_inverse`` is the inverse of their edge matrix -- then rotated and moved in d.
    """
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.866]])
    flat = corners + rng.uniform(-0.2, 0.2, size=(n, 3, 2))
    edges = np.stack([flat[:, 1] - flat[:, 0], flat[:, 2] - flat[:, 0]], axis=-1)  # Dm, columns
    X = np.zeros((n, 3, d))
    X[..., :2] = flat
    q = cl.sampling.random_rotation(rng, n, d, proper=False)  # strain is reflection-invariant
    X = X @ np.swapaxes(q, 1, 2) + rng.normal(size=(n, 1, d))
    return X, {"rest_inverse": np.linalg.inv(edges)}


@cl.constraint(arity=3, rows=3, dims=(2, 3), sampler=_sample)
def strain_triangle(a, b, c, rest_inverse: (2, 2)):
    """Green strain of the triangle is zero: C = (E00, E11, E01), E = (F^T F - I)/2.

    F = Ds M is the deformation gradient (d x 2): Ds = [b - a, c - a] the current edges and
    M = ``rest_inverse`` = Dm^-1 the inverse of the rest edges in a 2D material frame.
    E00 and E11 are the stretch along the material axes (warp and weft), E01 the shear.
    Written through the edge Gram matrix
    G = Ds^T Ds, so F^T F = M^T G M needs only dot products.

    ``rest_inverse`` (2 x 2 per triangle) cannot be solved from the pose: 4 unknowns, 3
    equations, and the material frame is a modelling choice.  Give it: with (u, v) the rest
    (texture) coordinates of a, b, c, it is inv([[ub - ua, uc - ua], [vb - va, vc - va]]);
    the cloth scene uses the grid coordinates.  Never singular: a polynomial in the
    positions.
    """
    e1, e2 = b - a, c - a
    g00, g01, g11 = ops.dot(e1, e1), ops.dot(e1, e2), ops.dot(e2, e2)
    m00, m01 = rest_inverse[..., 0, 0], rest_inverse[..., 0, 1]
    m10, m11 = rest_inverse[..., 1, 0], rest_inverse[..., 1, 1]
    s00 = m00 * m00 * g00 + 2.0 * m00 * m10 * g01 + m10 * m10 * g11  # f0 . f0
    s11 = m01 * m01 * g00 + 2.0 * m01 * m11 * g01 + m11 * m11 * g11  # f1 . f1
    s01 = m00 * m01 * g00 + (m00 * m11 + m10 * m01) * g01 + m10 * m11 * g11
    return ops.stack([0.5 * (s00 - 1.0), 0.5 * (s11 - 1.0), 0.5 * s01])


@cl.hookimpl
def constraint_lab_constraints():
    return [strain_triangle]
