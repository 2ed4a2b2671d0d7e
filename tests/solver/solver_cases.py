"""Constraints for the solver tests, written exactly as a user would (error function only)."""

from __future__ import annotations

import numpy as np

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


def check_a_box_row_that_pushed_lets_go(stdlib, **solver_settings) -> None:
    """x starts 0.5 outside a box [0, 2]^3; an attachment (added after the box) pulls the point
    to x = 0.5, inside.  Sweep 1: the box pushes (lam_x = -C/g^2 = 0.625/1.5^2 > 0), the
    attachment puts the point on its target.  Sweep 2: the box row is satisfied (C_x = 0.375)
    but still carries its push, so it is active; its Newton step (-0.375/0.5^2 = -1.5) is
    clamped to take back exactly the push, lam_x = 0, and the attachment restores x = 0.5.
    From then on the row is inactive: the point rests on the target and the box carries no
    force.  Without the clamp the box would keep pulling the point to its wall; with a wrong
    active set (C < 0 only) the push would never be released."""

    def pulled(iterations):
        scene = cl.Scene([[-0.5, 1.0, 1.0]], inv_mass=[1.0])
        scene.add(stdlib["box"], [[0]], lower=[0.0, 0.0, 0.0], upper=[2.0, 2.0, 2.0])
        scene.add(stdlib["attachment"], [[0]], target=[[0.5, 1.0, 1.0]])
        solver = cl.Solver(scene, **solver_settings)
        solver.project(iterations=iterations)  # multipliers start at zero in each projection
        return scene.positions[0], solver.lambdas[0][0]

    x, lam = pulled(1)
    np.testing.assert_allclose(x, [0.5, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(lam, [0.625 / 1.5**2, 0.0, 0.0], rtol=1e-9)
    for iterations in (2, 5):
        x, lam = pulled(iterations)
        np.testing.assert_allclose(x, [0.5, 1.0, 1.0], atol=1e-12)
        assert lam.tolist() == [0.0, 0.0, 0.0], iterations
