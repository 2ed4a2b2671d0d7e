"""Angle constraint, exactly the seed's form (Macklin, "Constraining", 2008)."""

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=3)
def angle(a, b, c, rest):
    """Angle at b between segments ab and bc: C = rest - acos(n(b - a) . n(c - b)).

    The angle measured is between the direction a->b and b->c (0 for a straight line).
    acos is singular at 0 and pi: the gradient blows up for a straight or folded pose.
    """
    return rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b)))


@cl.hookimpl
def constraint_lab_constraints():
    return [angle]
