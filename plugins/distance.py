"""Distance constraint: keep two points at a rest length (Müller et al. 2006, eq. 9)."""

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2)
def distance(a, b, rest):
    """Distance between a and b equals rest: C = |a - b| - rest.

    The seed's ``restlength - |A - B|`` with the sign flipped so that C > 0 means stretched.
    Gradient: dC/da = (a - b)/|a - b| = -dC/db.  Singular when a = b.
    """
    return ops.norm(a - b) - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [distance]
