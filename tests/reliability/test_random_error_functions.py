"""Hypothesis writes the error functions: random compositions of ``ops`` (out-of-domain sqrt,
log, acos included) must never escape as a bare numpy/sympy exception or a silent NaN.

For every generated constraint:

* ``c.error`` returns finite float values or raises ``ConstraintError`` naming it;
* ``c.gradient`` (every FD method) returns finite values or raises ``ConstraintError``;
* ``c.symbolic(d)`` returns an expression or raises ``NotTraceable`` with a reason;
* a scene using it, stepped under a random scheme and gradient, keeps finite positions.
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients import METHODS
from constraint_lab.solver import SCHEMES

UNARY = {
    "sqrt": ops.sqrt,
    "log": ops.log,
    "exp": ops.exp,
    "sin": ops.sin,
    "cos": ops.cos,
    "tan": ops.tan,
    "asin": ops.asin,
    "acos": ops.acos,
    "atan": ops.atan,
    "abs": ops.abs,
    "tanh": ops.tanh,
    "neg": lambda x: -x,
    "square": lambda x: x * x,
}
BINARY = {
    "+": lambda x, y: x + y,
    "-": lambda x, y: x - y,
    "*": lambda x, y: x * y,
    "/": lambda x, y: x / y,
    "atan2": ops.atan2,
    "min": ops.minimum,
    "max": ops.maximum,
}
LEAVES = {
    "ax": lambda a, b: a[..., 0],
    "ay": lambda a, b: a[..., 1],
    "bx": lambda a, b: b[..., 0],
    "by": lambda a, b: b[..., 1],
    "|a-b|": lambda a, b: ops.norm(a - b),
    "a.b": lambda a, b: ops.dot(a, b),
    "one": lambda a, b: 1.0,
    "half": lambda a, b: 0.5,
}

Tree = st.recursive(
    st.sampled_from(sorted(LEAVES)).map(lambda k: ("leaf", k)),
    lambda inner: st.one_of(
        st.tuples(st.just("unary"), st.sampled_from(sorted(UNARY)), inner),
        st.tuples(st.just("binary"), st.sampled_from(sorted(BINARY)), inner, inner),
    ),
    max_leaves=6,
)


def evaluate(tree, a, b):
    kind = tree[0]
    if kind == "leaf":
        return LEAVES[tree[1]](a, b)
    if kind == "unary":
        return UNARY[tree[1]](evaluate(tree[2], a, b))
    return BINARY[tree[1]](evaluate(tree[2], a, b), evaluate(tree[3], a, b))


def show(tree) -> str:
    if tree[0] == "leaf":
        return tree[1]
    if tree[0] == "unary":
        return f"{tree[1]}({show(tree[2])})"
    return f"({show(tree[2])} {tree[1]} {show(tree[3])})"


def make(tree) -> cl.Constraint:
    def generated(a, b, rest):
        return evaluate(tree, a, b) - rest

    generated.__doc__ = show(tree)
    return cl.constraint(arity=2, name="generated", dims=(2, 3))(generated)


SETTINGS = settings(
    max_examples=120, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
)


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", cl.ComplexStepWarning)
        yield


@SETTINGS
@given(tree=Tree, d=st.sampled_from((2, 3)), seed=st.integers(0, 2**16))
def test_generated_error_functions_fail_clearly(tree, d, seed):
    c = make(tree)
    X = np.random.default_rng(seed).normal(size=(5, 2, d))
    try:
        values = c.error(X, rest=0.25)
    except cl.ConstraintError as exc:
        assert "'generated'" in str(exc), (show(tree), exc)
    else:
        assert values.shape == (5,) and values.dtype == float and np.all(np.isfinite(values)), show(tree)
    for method in METHODS.fd:
        try:
            g = c.gradient(X, method=method, rest=0.25)
        except cl.ConstraintError as exc:
            assert "'generated'" in str(exc), (show(tree), method, exc)
        else:
            assert g.shape == (5, 2, d) and np.all(np.isfinite(g)), (show(tree), method)
    try:
        sym = c.symbolic(d)
    except cl.NotTraceable as exc:
        assert exc.reason, show(tree)
    else:
        assert sym.jacobian.shape == (1, 2 * d)


@settings(SETTINGS, max_examples=60)
@given(
    tree=Tree,
    seed=st.integers(0, 2**16),
    scheme=st.sampled_from(tuple(SCHEMES)),
    method=st.sampled_from(tuple(METHODS)),
)  # every registered scheme and method
def test_generated_constraints_never_poison_a_scene(tree, seed, scheme, method):
    c = make(tree)
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(6, 2))
    scene = cl.Scene(x, inv_mass=rng.choice([0.0, 1.0, 1e6], size=6))
    pairs = list(itertools.combinations(range(6), 2))[::3]
    scene.add(c, pairs, rest=rng.normal(size=len(pairs)))
    try:
        solver = cl.Solver(scene, gradient=method, scheme=scheme, iterations=3, gravity=[0.0, -9.81])
        for _ in range(3):
            solver.step(1 / 60)
    except cl.NotTraceable:
        pass  # symbolic requested for an untraceable function: said so
    except cl.ConstraintError as exc:  # complex step on a function that drops the imaginary part
        assert "'generated'" in str(exc) and method == "complex", (show(tree), exc)
    assert np.all(np.isfinite(scene.positions)) and np.all(np.isfinite(scene.velocities)), show(tree)
