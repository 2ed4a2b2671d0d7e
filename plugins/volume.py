"""Tetrahedron volume constraint (Müller et al. 2007, "Position based dynamics", section 4.3;
Macklin et al. 2016 XPBD soft bodies)."""

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=4, dims=(3,))
def volume(a, b, c, d, rest):
    """Signed tetrahedron volume equals rest: C = ((b - a) x (c - a)) . (d - a) / 6 - rest.

    Positive when d lies on the side of the right-handed normal of (a, b, c).  A cubic
    polynomial: no singular pose, and an inverted tetrahedron (negative volume) is pushed back
    through zero instead of settling as a mirror image.  Gradient:
    dC/db = ((c - a) x (d - a)) / 6, dC/dc = ((d - a) x (b - a)) / 6,
    dC/dd = ((b - a) x (c - a)) / 6, dC/da = -(dC/db + dC/dc + dC/dd).
    """
    return ops.dot(ops.cross(b - a, c - a), d - a) / 6.0 - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [volume]
