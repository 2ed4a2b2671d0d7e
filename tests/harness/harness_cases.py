"""Constraints with known answers for the harness and report tests (also a plugin file:
``--plugin tests/harness/harness_cases.py``)."""

import numpy as np

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2)
def affine(a, b, rest):
    """Linear in every coordinate: central differences have no truncation error at all."""
    return 2.0 * a[..., 0] - b[..., 1] + 0.5 * a[..., 1] - rest


@cl.constraint(arity=2)
def wavy(a, b, rest):
    """Smooth, with non-vanishing derivatives of every order."""
    return ops.sin(a[..., 0] - b[..., 0]) * ops.cosh(0.5 * a[..., 1]) + ops.exp(0.3 * b[..., 1]) - rest


@cl.constraint(arity=2)
def npnorm(a, b, rest):
    """Untraceable (np.linalg.norm rejects symbols) and complex step drops the imaginary part."""
    return np.linalg.norm(a - b, axis=-1) - rest


@cl.constraint(arity=2)
def hyp(a, b, rest):
    """Untraceable (np.sqrt rejects symbols) but analytic: complex step is a valid reference."""
    d = a - b
    return np.sqrt(np.sum(d * d, axis=-1)) - rest


@cl.constraint(arity=2)
def raiser(a, b, rest):
    raise RuntimeError("boom")


@cl.constraint(arity=2)
def nanny(a, b):
    return ops.log(a[..., 0] - 100.0)


@cl.constraint(arity=2)
def badshape(a, b):
    return np.zeros(3)


@cl.constraint(arity=2)
def kinky(a, b, rest):
    """Manhattan distance: piecewise (Abs)."""
    return ops.abs(a[..., 0] - b[..., 0]) + ops.abs(a[..., 1] - b[..., 1]) - rest


@cl.constraint(arity=2)
def conj(a, b, rest):
    """np.conj is non-analytic and not flagged: complex step is silently wrong."""
    d = a - b
    return ops.sqrt(ops.dot(d, np.conj(d))) - rest


@cl.constraint(arity=1, dims=(2,))
def ripple(p, rest):
    """sin(1e9 x): float64 cannot evaluate even the exact gradient well (ill-conditioned)."""
    return ops.sin(1e9 * p[..., 0]) + p[..., 1] - rest


def _sample_circle(rng, n, d):
    """Points on a circle of radius 2 about a given centre (the centre is a param)."""
    centre = rng.normal(size=(n, d))
    u = rng.normal(size=(n, d))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return (centre + 2.0 * u)[:, None, :], {"centre": centre}


@cl.constraint(arity=1, sampler=_sample_circle)
def circle(p, centre: cl.Vector, radius):
    """p on the circle about centre: the sampler gives centre, radius is solved (= 2)."""
    return ops.norm(p - centre) - radius


@cl.hookimpl
def constraint_lab_constraints():
    return [affine, wavy, npnorm, hyp, raiser, nanny, badshape, kinky, conj, ripple, circle]
