"""Plane (half-space) constraint: collision with a static floor or wall (Müller et al. 2007,
"Position based dynamics", section 3.5, static collision constraints)."""

import numpy as np

import constraint_lab as cl
from constraint_lab import ops


def _sample(rng, n, d):
    """Random unit normals, each point on its plane (C = 0): a contact pose."""
    p = rng.normal(size=(n, 1, d))
    normal = rng.normal(size=(n, d))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    return p, {"normal": normal, "offset": np.sum(p[:, 0] * normal, axis=-1)}


@cl.constraint(arity=1, kind="inequality", dims=(2, 3), sampler=_sample)
def plane(p, normal: cl.Vector, offset=0.0):
    """The point stays on the positive side of a plane: C = p . n/|n| - offset >= 0.

    ``normal`` need not be unit length (it is normalized, so C is a true distance);
    ``offset`` is the plane's distance from the origin along it: ``normal=(0, 1, 0)`` with
    the default ``offset=0`` is the floor y = 0.  Gradient: dC/dp = n/|n|.  ``normal`` cannot
    be solved from a pose (d unknowns, one equation): give it.
    """
    return ops.dot(p, ops.normalize(normal)) - offset


@cl.hookimpl
def constraint_lab_constraints():
    return [plane]
