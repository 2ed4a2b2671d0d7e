"""Constraints for the solver tests, written exactly as a user would (error function only)."""

from __future__ import annotations

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2)
def distance(a, b, rest):
    """|a - b| = rest."""
    return ops.norm(a - b) - rest


@cl.constraint(arity=3, dims=(2,))
def area(a, b, c, rest):
    """Signed triangle area = rest (affine in rest: solved exactly from the pose)."""
    return 0.5 * ops.cross(b - a, c - a) - rest


@cl.constraint(arity=3)
def angle(a, b, c, rest):
    """The seed's angle constraint."""
    return rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b)))


@cl.constraint(arity=2, kind="inequality")
def tether(a, b, max_length):
    """|a - b| <= max_length."""
    return max_length - ops.norm(a - b)


@cl.constraint(arity=1, kind="inequality")
def half_space(p, normal: cl.Vector, offset=0.0):
    """p . normal >= offset (a floor when normal points up)."""
    return ops.dot(p, normal) - offset


@cl.constraint(arity=2, rows=2, dims=(2,))
def offset(a, b, rest: cl.Vector):
    """b - a = rest: a vector-valued (rows = 2) constraint."""
    return (b - a) - rest
