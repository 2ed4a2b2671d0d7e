"""Tether constraint: a maximum distance (Kim, Chentanez and Müller 2012, "Long range
attachments -- a method to simulate inextensible clothing in computer games")."""

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2, kind="inequality", dims=(2, 3))
def tether(a, b, max_length):
    """Points stay within max_length of each other: C = max_length - |a - b| >= 0.

    Slack below the maximum, rigid at it: the long-range attachment that keeps cloth from
    stretching, with b usually a pinned anchor.  Gradient: dC/da = -(a - b)/|a - b| =
    -dC/db; singular when a = b (but then it is satisfied and never projected).  Solved from
    the pose, max_length is the current distance.
    """
    return max_length - ops.norm(a - b)


@cl.hookimpl
def constraint_lab_constraints():
    return [tether]
