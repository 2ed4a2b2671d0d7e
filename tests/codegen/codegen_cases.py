"""Test constraints for codegen: every printer path the standard library may not reach.

A plain plugin file (the CLI tests load it with ``--plugin``).  Each constraint has a
sampler that returns all of its params, so no param is solved from the pose.
"""

import numpy as np

import constraint_lab as cl
from constraint_lab import ops


def _params(**draw):
    """A sampler: Gaussian points plus ``name=fn(rng, n, d)`` params."""

    def sample(rng, n, d, arity):
        X = rng.normal(size=(n, arity, d))
        return X, {k: fn(rng, n, d) for k, fn in draw.items()}

    return sample


def _unit(rng, n, d):
    v = rng.normal(size=(n, d))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _scalar(rng, n, d):
    return rng.uniform(0.5, 1.5, size=n)


def _with_arity(sample, arity):
    return lambda rng, n, d: sample(rng, n, d, arity)


@cl.constraint(arity=2, kind="inequality", sampler=_with_arity(_params(rest=_scalar), 2))
def kinked(a, b, rest, width=0.75):
    """Every piecewise op at once: where, abs, minimum, maximum, clip and atan2.

    Reads only the x and y components, so in 3D the z inputs are unused.
    """
    u = b - a
    bend = ops.where(u[..., 0] > 0, ops.abs(u[..., 1]), ops.maximum(u[..., 1], -u[..., 0]))
    turn = ops.minimum(ops.atan2(u[..., 1], u[..., 0]), 1.0)
    return ops.clip(bend, -width, width) + turn * ops.abs(u[..., 0] - u[..., 1]) - rest


@cl.constraint(arity=2, sampler=_with_arity(_params(rest=_scalar), 2))
def gated(a, b, rest):
    """A compound where condition (and, or, not) that the gradient rows share."""
    u = b - a
    inside = (u[..., 0] > 0) & ((u[..., 1] < 0.5) | ~(u[..., 0] > 1))
    return ops.where(inside, ops.norm(u), ops.dot(u, u)) - rest


@cl.constraint(arity=1, sampler=_with_arity(_params(), 1))
def steps(a):
    """abs and max alone: the gradient is exactly sign(a_x) and Heaviside(a_y)."""
    return ops.abs(a[..., 0]) + ops.maximum(a[..., 1], 0.0)


@cl.constraint(arity=2, rows=2, sampler=_with_arity(_params(axis=_unit, rest=_scalar), 2))
def pair_rows(a, b, axis: cl.Vector, rest):
    """Two rows and a vector param: C = (|b - a| - rest, (b - a) . axis)."""
    u = b - a
    return ops.stack([ops.norm(u) - rest, ops.dot(u, axis)])


def _near_identity(rng, n, d):
    return np.eye(d) + 0.2 * rng.normal(size=(n, d, d))


@cl.constraint(arity=2, sampler=_with_arity(_params(M=_near_identity, rest=_scalar), 2))
def quadric(a, b, M: cl.Matrix, rest):
    """A matrix param and the constants pi and e: C = u.M.u + pi exp(-|u|^2) / 10 - rest."""
    u = b - a
    Mu = ops.sum(M * u[..., None, :])
    return ops.dot(u, Mu) + ops.pi * ops.exp(-ops.dot(u, u)) / 10 + 0 * ops.tanh(u[..., 0]) - rest


@cl.constraint(arity=3, sampler=_with_arity(_params(), 3))
def powers(a, b, c):
    """Integer, half-integer and float powers: the C printer expands some of them."""
    s = ops.dot(b - a, b - a)
    t = ops.dot(c - b, c - b)
    r = ops.sqrt(s)
    q = s**-2  # used twice: a temporary of its own, not a denominator
    return (
        r**3 - 0.1 * q + t**2.5 / 7 + (1 + t) ** (1.0 / 3.0) - r**5 * t**-1.5 + s * t**-1 / 3 + ops.sin(q) * ops.cos(q)
    )


@cl.constraint(arity=3, sampler=_with_arity(_params(gain=_scalar), 3))
def every_op(a, b, c, gain):
    """Every function of ops in one expression (asin/acos kept inside their domain)."""
    u, v = b - a, c - b
    w = ops.cross(u, v)
    twist = ops.sum(w * w) if u.shape[-1] == 3 else w * w
    squash = 0.9 * ops.tanh(ops.dot(ops.normalize(u), v))
    trig = ops.sin(u[..., 0]) * ops.cos(v[..., 1]) + ops.tan(0.3 * u[..., 1])
    inverse = ops.asin(squash) + ops.acos(0.5 * squash) + ops.atan(v[..., 0])
    hyper = ops.sinh(0.5 * u[..., 0]) + ops.cosh(0.25 * v[..., 0])
    logs = ops.log(1 + ops.norm(u)) + ops.exp(-ops.dot(u, u)) + ops.sqrt(1 + twist)  # norm of a vector:
    # in 2D w is one number per configuration, and norm(w) would reduce over the batch
    picks = ops.clip(ops.abs(u[..., 0]) - ops.minimum(v[..., 1], ops.maximum(u[..., 1], 0.0)), -1, 1)
    angle = ops.atan2(v[..., 1], v[..., 0]) * ops.pi
    rows = ops.stack([trig, inverse, hyper])
    return gain * ops.sum(rows) + logs + ops.where(twist > 0.5, picks, angle)


@cl.constraint(
    arity=2,
    name="sin",
    sampler=_with_arity(
        _params(
            c=_scalar, grad=_scalar, t0=_scalar, fmax=_scalar, pow=_scalar, exp=_scalar, numpy=_scalar, shape=_scalar
        ),
        2,
    ),
)
def clash(x, p, c, grad, t0, fmax, pow, exp, numpy, shape):  # noqa: A002 - the point of the test
    """Names that collide with C, math.h and the generated code's own: points x and p,
    params c, grad, t0, fmax, pow, exp, numpy and shape, constraint name sin."""
    peak = ops.maximum(fmax * x[..., 0], pow) ** 1.5
    return ops.norm(x - p) * c - grad * t0 + exp * ops.exp(peak) - numpy * shape


@cl.constraint(arity=1, name="abs", dims=(2,), sampler=_with_arity(_params(max=_scalar, int=_scalar), 1))
def builtin_names(a, max, int):  # noqa: A002 - the point of the test
    """Named like Python builtins that the numpy printer calls (abs) or that params shadow."""
    return ops.abs(a[..., 0]) * max + int * a[..., 1]


@cl.constraint(arity=2, name="soft-min.2", dims=(2,), sampler=_with_arity(_params(), 2))
def soft_min(a, b):
    """No params (p is unused) and a name (with - and .) that is no identifier in any language."""
    return ops.minimum(ops.norm(a), ops.norm(b)) - ops.log(1 + ops.dot(a, b) ** 2)


@cl.constraint(arity=2)
def untraceable(a, b, rest):
    """A Python branch on the value: runs on floats, cannot be traced."""
    if ops.norm(a - b) > rest:
        return ops.norm(a - b) - rest
    return rest - ops.norm(a - b)


TRACEABLE = [kinked, gated, steps, pair_rows, quadric, powers, every_op, clash, builtin_names, soft_min]


@cl.hookimpl
def constraint_lab_constraints():
    return TRACEABLE + [untraceable]
