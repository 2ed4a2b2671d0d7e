"""Box constraint: a point kept inside an axis-aligned box, one inequality row per axis
(static collision with the walls of a container, Müller et al. 2007, "Position based
dynamics", section 3.5, the box as the intersection of half-spaces)."""

import constraint_lab as cl


def _sample(rng, n, d):
    """Random boxes (sides 0.5 to 2) and points anywhere from inside to just outside them."""
    lower = rng.normal(size=(n, d))
    upper = lower + rng.uniform(0.5, 2.0, size=(n, d))
    t = rng.uniform(-0.1, 1.1, size=(n, d))
    p = lower + t * (upper - lower)
    return p[:, None, :], {"lower": lower, "upper": upper}


@cl.constraint(arity=1, kind="inequality", rows="d", dims=(2, 3), sampler=_sample)
def box(p, lower: cl.Vector, upper: cl.Vector):
    """The point stays inside the box lower <= p <= upper: C = (p - lower)(upper - p) / (upper - lower) >= 0, per axis.

    One row per axis ``i``, ``C_i = (p_i - lower_i)(upper_i - p_i) / (upper_i - lower_i)``.
    ``rows="d"``, ``kind="inequality"``: each axis is its own inequality, so the solver
    projects only the axes on which the point is outside (the active set) and pushes them
    back, never pulls.  The product form is a polynomial (no ``min``, so complex step is
    exact); at either wall it is the signed distance to that wall to first order, with
    dC_i/dp_i = (upper_i + lower_i - 2 p_i) / (upper_i - lower_i) = +1 at the lower wall and
    -1 at the upper one (0 at the centre, where C_i is largest).  ``lower`` and ``upper``
    cannot be solved from a pose: give them (``upper > lower`` on every axis).
    """
    below = p - lower  # how far inside from the lower wall (negative: outside)
    above = upper - p  # ... and from the upper one
    # below + above is upper - lower, written through p so that it is an array (or a sympy
    # expression when traced) even when the params are given as lists
    return below * above / (below + above)


@cl.hookimpl
def constraint_lab_constraints():
    return [box]
