"""Dihedral bending constraint in the robust atan2 form.

The classic PBD bending constraint (Müller et al. 2007, "Position based dynamics",
appendix A) is ``acos(n1 . n2) - rest``: its sign is lost (a fold up and the same fold down
look alike), its gradient is infinite at 0 and pi, and rest angles past 90 degrees drift
towards the mirror fold.  Measuring the signed angle with ``atan2(sin, cos)`` (as in
Tamstorf and Grinspun 2013, "Discrete bending forces and their Jacobians") is smooth and
exact over the whole circle.
"""

import numpy as np

import constraint_lab as cl
from constraint_lab import ops


def _sample(rng, n, d):
    """Hinges with every bending angle in (-0.9 pi, 0.9 pi), obtuse folds included.

    Random poses would give wings almost on the hinge line now and then, where the angle is
    undefined; here each wing stands at least 0.5 from the hinge, and the whole hinge is
    randomly rotated and moved.
    """
    theta = rng.uniform(-0.9 * np.pi, 0.9 * np.pi, size=n)
    t_c, t_d = rng.uniform(-0.5, 1.5, size=(2, n))
    h_c, h_d = rng.uniform(0.5, 1.5, size=(2, n))
    X = np.zeros((n, 4, 3))
    X[:, 1, 0] = 1.0  # hinge a=(0,0,0) .. b=(1,0,0)
    X[:, 2] = np.stack([t_c, h_c, 0 * h_c], axis=-1)  # wing c in the plane z = 0
    # wing d: flat (theta = 0) is y = -h_d; folding by theta rotates it about the hinge
    X[:, 3] = np.stack([t_d, -h_d * np.cos(theta), h_d * np.sin(theta)], axis=-1)
    q = cl.sampling.random_rotation(rng, n, 3)  # proper: keeps the sign of theta
    return X @ np.swapaxes(q, 1, 2) + rng.normal(size=(n, 1, 3))


@cl.constraint(arity=4, dims=(3,), sampler=_sample)
def dihedral(a, b, c, d, rest):
    """Signed bending angle across the hinge a-b equals rest: C = wrap(theta - rest).

    Faces (a, b, c) and (a, d, b), normals n1 = (b - a) x (c - a), n2 = (d - a) x (b - a)
    (equal when the hinge is flat, theta = 0);
    theta = atan2((n2 x n1) . e/|e|, n1 . n2) with e = b - a, positive when the wing d is
    folded towards the side n1 points to, in (-pi, pi].

    The difference is wrapped into (-pi, pi] without a branch,
    C = atan2(s cos(rest) - k sin(rest), k cos(rest) + s sin(rest)) with s, k the sine and
    cosine terms above, so the only cut is at the fold opposite to rest -- obtuse rest angles
    (up to +-pi) are as well behaved as flat ones.  Gradient (Bridson et al. 2003):
    u_c = dC/dc = |e| n1/|n1|^2, u_d = dC/dd = |e| n2/|n2|^2, and with t_w = (w - a).e/|e|^2
    the position of wing w along the hinge, dC/da = -(1 - t_c) u_c - (1 - t_d) u_d,
    dC/db = -t_c u_c - t_d u_d (they sum to zero, with zero torque).  Singular when a wing
    lies on the hinge line (n1 or n2 = 0) or a = b.
    """
    e, u = b - a, c - a
    n1 = ops.cross(e, u)
    n2 = ops.cross(d - a, e)
    # (n2 x n1) . e/|e| = |e| (n2 . u): n2 x n1 = e (n2 . u) since n1 = e x u
    s = ops.norm(e) * ops.dot(n2, u)
    k = ops.dot(n1, n2)
    cr, sr = ops.cos(rest), ops.sin(rest)
    return ops.atan2(s * cr - k * sr, k * cr + s * sr)


@cl.hookimpl
def constraint_lab_constraints():
    return [dihedral]
