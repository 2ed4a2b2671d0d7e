"""Attachment constraint: a point pinned to a target, softly with compliance (Macklin et al.
2016, "XPBD", the vector form of a zero-length spring to a fixed point)."""

import constraint_lab as cl


@cl.constraint(arity=1, rows="d")
def attachment(p, target: cl.Vector):
    """The point sits at target: C = p - target (vector-valued, one row per coordinate).

    ``rows="d"``: 2 rows in 2D, 3 in 3D.  Each row is one coordinate, so the Jacobian is the
    identity and an XPBD step with compliance alpha behaves like a zero-length spring of
    stiffness 1/alpha to ``target`` (alpha = 0 pins it, like inverse mass 0, but can be
    switched on and off per instance).  Solved from the pose, target is the current position.
    """
    return p - target


@cl.hookimpl
def constraint_lab_constraints():
    return [attachment]
