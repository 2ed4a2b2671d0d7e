"""Attachment constraint: a point pinned to a target, softly with compliance (Macklin et al.
2016, "XPBD", the vector form of a zero-length spring to a fixed point)."""

import constraint_lab as cl


@cl.constraint(arity=1, rows=3, dims=(3,))
def attachment(p, target: cl.Vector):
    """The point sits at target: C = p - target (vector-valued, rows = d = 3).

    Each row is one coordinate, so the Jacobian is the identity and an XPBD step with
    compliance alpha behaves like a zero-length spring of stiffness 1/alpha to ``target``
    (alpha = 0 pins it, like inverse mass 0, but can be switched on and off per instance).
    Solved from the pose, target is the current position.  Declared for d = 3 only, because
    ``rows`` is fixed per constraint; in 2D pin particles with inverse mass 0 or use
    ``distance`` to a pinned anchor.
    """
    return p - target


@cl.hookimpl
def constraint_lab_constraints():
    return [attachment]
