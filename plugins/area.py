"""Triangle area constraint (Müller et al. 2007, "Position based dynamics", section 4.4 style;
the 2D signed form is the one of Müller's "Ten Minute Physics" 2D soft bodies)."""

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=3, dims=(2, 3))
def area(a, b, c, rest):
    """Triangle area equals rest: C = A(a, b, c) - rest.

    2D: the *signed* area A = cross(b - a, c - a) / 2 (positive counter-clockwise), a
    polynomial -- no singular pose, and an inverted triangle is pushed back rather than
    accepted as a mirror image.  Gradient: dA/da = perp(c - b) / 2 and cyclically, with
    perp(x, y) = (-y, x).

    3D: the unsigned area A = |(b - a) x (c - a)| / 2.  Gradient: dA/da = (n x (c - b)) / 2
    and cyclically, n the unit normal; singular (undefined direction) for a degenerate
    triangle, where the solver skips it.
    """
    e = ops.cross(b - a, c - a)
    if a.shape[-1] == 2:  # branch on the dimension (static), never on a value
        return 0.5 * e - rest
    return 0.5 * ops.norm(e) - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [area]
