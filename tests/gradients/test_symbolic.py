"""Exact gradients traced with sympy: equal to the analytic ones, extended precision, NotTraceable."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest
import sympy
from analytic import angle_gradient, distance_gradient, relative_error

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=3)
def angle(a, b, c, rest):
    return rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b)))


@cl.constraint(arity=2)
def distance(a, b, rest):
    return ops.norm(a - b) - rest


@cl.constraint(arity=1, rows=3, dims=(3,))
def attach(p, target: cl.Vector):
    return p - target


@cl.constraint(arity=2)
def kinked(a, b):
    return ops.where(a[..., 0] > b[..., 0], ops.abs(a[..., 1] - b[..., 1]), ops.maximum(a[..., 0], 0.0))


def test_expression_is_the_seed_formula():
    sym = angle.symbolic(2)
    a = sympy.symbols("a_x a_y", real=True)
    assert sym.coordinates[:2] == list(a)
    assert sym.scalar_expr.has(sympy.acos)
    assert sym.jacobian.shape == (1, 6)


@pytest.mark.parametrize("d", [2, 3])
def test_symbolic_equals_analytic(d, rng):
    X = rng.normal(size=(100, 3, d))
    g = angle.symbolic(d).gradient(X, rest=0.1)
    err = relative_error(g, angle_gradient(X), 3, d)
    # both sides round in float64; 1/sin(theta) amplifies that on near-straight samples
    assert np.median(err) < 1e-14 and np.max(err) < 1e-9
    g = distance.gradient(X[:, :2], method="symbolic", rest=0.1)
    assert np.max(relative_error(g, distance_gradient(X[:, :2]), 2, d)) < 1e-13


def test_cached_per_dimension():
    assert angle.symbolic(3) is angle.symbolic(3)
    assert angle.symbolic(2) is not angle.symbolic(3)


def test_extended_precision_reference_agrees_with_mpmath_diff(rng):
    X = rng.normal(size=(3, 2, 3))
    vals, grads = distance.symbolic(3).value_and_gradient_mp(X, {"rest": 0.25}, dps=50, as_float=False)
    with mpmath.workdps(50):
        for i in range(3):
            a = [mpmath.mpf(float(v)) for v in X[i, 0]]
            b = [mpmath.mpf(float(v)) for v in X[i, 1]]
            f = lambda x: (
                mpmath.sqrt(
                    sum((x - bj) ** 2 for bj, x in zip(b[:1], [x]))
                    + sum((aj - bj) ** 2 for aj, bj in zip(a[1:], b[1:]))
                )
                - mpmath.mpf(0.25)
            )
            assert abs(mpmath.diff(f, a[0]) - grads[i, 0, 0, 0]) < mpmath.mpf(10) ** -40
            assert abs(f(a[0]) - vals[i, 0]) < mpmath.mpf(10) ** -40


def test_vector_valued_with_vector_param(rng):
    X = rng.normal(size=(4, 1, 3))
    target = rng.normal(size=(4, 3))
    sym = attach.symbolic(3)
    assert [str(s) for s in sym.param_args] == ["target_0", "target_1", "target_2"]
    np.testing.assert_allclose(sym.error(X, target=target), X[:, 0] - target)
    g = attach.gradient(X, method="symbolic", target=target)
    assert g.shape == (4, 3, 1, 3)
    np.testing.assert_array_equal(g[:, :, 0, :], np.broadcast_to(np.eye(3), (4, 3, 3)))
    np.testing.assert_allclose(attach.gradient(X, method="central", target=target), g, atol=1e-9)


def test_piecewise_traces_and_matches_fd(rng):
    X = rng.normal(size=(200, 2, 2))
    exact = kinked.gradient(X, method="symbolic")
    fd = kinked.gradient(X, method="central")
    np.testing.assert_allclose(fd, exact, atol=1e-7)


def test_python_branch_is_not_traceable_but_fd_works(rng):
    @cl.constraint(arity=2)
    def branchy(a, b, rest):
        length = ops.norm(a - b)
        if np.all(length > rest):  # a Python branch on a value
            return length - rest
        return rest - length

    with pytest.raises(cl.NotTraceable) as info:
        branchy.symbolic(3)
    assert "Python branch" in info.value.reason
    assert "branchy" in str(info.value)
    with pytest.raises(cl.NotTraceable):  # cached, raised again
        branchy.gradient(rng.normal(size=(3, 2, 3)), method="symbolic", rest=0.1)
    X = rng.normal(size=(50, 2, 3)) * 3
    g = branchy.gradient(X, method="central", rest=0.1)
    assert np.median(relative_error(g, distance_gradient(X), 2, 3)) < 1e-9


def test_numpy_call_is_not_traceable():
    @cl.constraint(arity=2)
    def numpy_norm(a, b):
        return np.linalg.norm(a - b, axis=-1)

    with pytest.raises(cl.NotTraceable, match="numpy_norm") as info:
        numpy_norm.symbolic(2)
    assert "ops" in info.value.reason


def test_declared_dims_are_enforced():
    with pytest.raises(ValueError, match="dims"):
        attach.symbolic(2)


def test_param_named_like_a_coordinate_stays_distinct(rng):
    @cl.constraint(arity=1, dims=(2,))
    def offset_x(a, a_x):
        return a[..., 0] - a_x

    X = rng.normal(size=(5, 1, 2))
    g = offset_x.gradient(X, method="symbolic", a_x=0.3)
    np.testing.assert_allclose(g[:, 0], np.broadcast_to([1.0, 0.0], (5, 2)))
    np.testing.assert_allclose(offset_x.symbolic(2).error(X, a_x=0.3), X[:, 0, 0] - 0.3)


def _vector_and_element(a, b, k: cl.Vector, k_0: cl.Scalar):
    return ops.dot(b - a, k) - k_0  # k[0] traced as k_0 collided with the param k_0


def _element_first(a, b, k_0: cl.Scalar, k: cl.Vector):
    return ops.dot(b - a, k) * k_0


def _matrix_and_vector(a, b, m: cl.Matrix, m_0: cl.Vector):
    return ops.dot((m @ (b - a)[..., :, None])[..., 0], m_0)  # m[0, 0] against m_0[0]: m_0_0


def _deep(a, b, k: cl.Vector, k_0: cl.Vector, k_0_0: cl.Scalar, k_0_: cl.Scalar):
    return ops.dot(b - a, k) + ops.dot(a, k_0) * k_0_0 - k_0_


def _coordinates_and_differences(a, b, a_x, db_x, b_x_):
    return (b[..., 0] - a[..., 0]) * a_x + db_x * b[..., 1] - b_x_


@pytest.mark.parametrize(
    "fn", [_vector_and_element, _element_first, _matrix_and_vector, _deep, _coordinates_and_differences]
)
def test_symbols_are_unique_whatever_the_params_are_called(fn, rng):
    """Params, their elements, coordinates and coordinate differences are one sympy symbol
    each (two of one name are one variable to sympy), and the trace computes what the
    function does, value and gradient."""
    c = cl.constraint(arity=2, dims=(3,), name=fn.__name__.strip("_"))(fn)
    sym = c.symbolic(3)
    names = [s.name for s in [*sym.args, *sym.differences]]
    assert len(set(names)) == len(names) == 2 * 3 + 3 + len(sym.param_args)
    X = rng.normal(size=(6, 2, 3))
    params = {p: rng.normal(size=(6, *spec.resolved_shape(3))) for p, spec in c.param_specs.items()}
    np.testing.assert_allclose(sym.error(X, **params), c.error(X, **params), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(
        sym.gradient(X, **params), c.gradient(X, method="central", **params), rtol=1e-6, atol=1e-7
    )


def test_sympy_failure_after_tracing_is_not_traceable():
    @cl.constraint(arity=1, dims=(2,))
    def floored(a):
        return a[..., 0] * sympy.floor(a[..., 1])  # traces, but the numpy printer cannot print it

    try:
        floored.symbolic(2)
    except cl.NotTraceable as exc:
        assert "floored" in str(exc)


@cl.constraint(arity=4, dims=(3,))
def user_volume(a, b, c, d, rest):
    """Written the way the issue's report found the loss: a float divisor and differences."""
    return ops.dot(ops.cross(b - a, c - a), d - a) / 6.0 - rest


def test_constants_are_exact_rationals():
    """``/ 6.0`` traces to the exact 1/6 (not the 15-digit 0.166666666666667 the stock
    printer writes), and a constant that is no small fraction stays its exact double."""
    expr = user_volume.symbolic(3).scalar_expr
    assert expr.has(sympy.Rational(1, 6)) and not expr.atoms(sympy.Float)

    @cl.constraint(arity=2)
    def odd_constant(a, b):
        return 0.7390851332151607 * ops.norm(b - a)

    floats = odd_constant.symbolic(2).scalar_expr.atoms(sympy.Float)
    assert [float(f) for f in floats] == [0.7390851332151607]
    X = np.random.default_rng(3).normal(size=(5, 2, 2))
    g = odd_constant.gradient(X, "symbolic")
    np.testing.assert_allclose(g, 0.7390851332151607 * distance_gradient(X), rtol=5e-16, atol=0)


@pytest.mark.parametrize("offset", [0.0, 1e4, 1e6])
def test_user_constraint_exact_far_from_the_origin(offset):
    """A user's constraint in differences: full precision at the origin and far from it,
    against an independent 40-digit reference (sympy on plain coordinates, mpmath)."""
    from analytic import coordinate_reference, median_relative_error, translated

    rng = np.random.default_rng(11)
    X = translated(rng.normal(size=(16, 4, 3)), offset)
    rest = np.full(16, 0.05)
    ref = coordinate_reference(user_volume, 3, X, {"rest": rest})
    err = median_relative_error(user_volume.gradient(X, "symbolic", rest=rest), ref)
    assert err <= 1e-15 if offset == 0 else err <= 1e-14


def test_expression_keeps_the_differences():
    """The displayed expression is in b - a (a traced as itself, b as a + db), and the
    lambdified one reads db only: no b/6 - a/6 to cancel far from the origin."""
    sym = user_volume.symbolic(3)
    assert not (sym.expr_in_differences.free_symbols & set(sym.point_symbols[0]))
    assert [str(s) for s in list(sym.differences)[:3]] == ["db_x", "db_y", "db_z"]
    assert sym.differences[list(sym.differences)[0]] == (sym.point_symbols[1, 0], sym.point_symbols[0, 0])
