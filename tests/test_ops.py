"""ops: the same function on float64, complex128, sympy and mpmath."""

from __future__ import annotations

import math
import warnings

import mpmath
import numpy as np
import pytest
import sympy

from constraint_lab import ops

UNARY = ["sqrt", "sin", "cos", "tan", "asin", "acos", "atan", "exp", "log", "sinh", "cosh", "tanh"]


@pytest.mark.parametrize("name", UNARY)
def test_unary_agrees_across_backends(name):
    x = 0.37
    fn = getattr(ops, name)
    ref = float(getattr(mpmath, name)(mpmath.mpf(x)))
    assert float(fn(np.array(x))) == pytest.approx(ref, rel=1e-15)
    assert float(fn(mpmath.mpf(x))) == pytest.approx(ref, rel=1e-15)
    s = sympy.Symbol("s", real=True)
    assert float(fn(s).subs(s, x)) == pytest.approx(ref, rel=1e-14)
    # complex step: imag part / h is the derivative
    h = 1e-30
    deriv = float(mpmath.diff(getattr(mpmath, name), mpmath.mpf(x)))
    assert np.imag(fn(np.array(x + 1j * h))) / h == pytest.approx(deriv, rel=1e-14)


def test_vector_ops_batched():
    a = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    b = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 3.0]])
    np.testing.assert_allclose(ops.dot(a, b), [0.0, 0.0])
    np.testing.assert_allclose(ops.cross(a, b), np.cross(a, b))
    np.testing.assert_allclose(ops.norm(a), [1.0, 2.0])
    np.testing.assert_allclose(ops.normalize(a), [[1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(ops.cross(a[:, :2], b[:, :2]), [1.0, 0.0])
    np.testing.assert_allclose(ops.stack([ops.norm(a), 1.0]), [[1.0, 1.0], [2.0, 1.0]])


def test_norm_is_analytic_under_complex_step():
    # np.linalg.norm would return the modulus and lose the derivative; ops.norm keeps it
    v = np.array([3.0 + 1e-20j, 4.0])
    assert np.imag(ops.norm(v)) / 1e-20 == pytest.approx(3.0 / 5.0)


def test_atan2_complex_step_derivative():
    y, x = 0.3, -0.8
    h = 1e-25
    dy = np.imag(ops.atan2(np.array(y + 1j * h), np.array(x))) / h
    dx = np.imag(ops.atan2(np.array(y), np.array(x + 1j * h))) / h
    assert dy == pytest.approx(x / (x * x + y * y))
    assert dx == pytest.approx(-y / (x * x + y * y))
    assert np.real(ops.atan2(np.array(y + 0j), np.array(x + 0j))) == pytest.approx(math.atan2(y, x))


@pytest.mark.parametrize("name", ["abs", "minimum", "maximum", "clip", "where"])
def test_piecewise_ops_are_flagged_and_right_away_from_kink(name):
    z = np.array([-0.5 + 1e-20j])
    calls = {
        "abs": lambda: ops.abs(z),
        "minimum": lambda: ops.minimum(z, 0.0),
        "maximum": lambda: ops.maximum(z, -1.0),
        "clip": lambda: ops.clip(z, -1.0, 1.0),
        "where": lambda: ops.where(z.real < 0, -z, z),
    }
    expected_slope = {"abs": -1.0, "minimum": 1.0, "maximum": 1.0, "clip": 1.0, "where": -1.0}
    with ops.nonanalytic_ops() as used:
        out = calls[name]()
    assert used, "a piecewise op under complex step must be flagged"
    assert np.imag(out)[0] / 1e-20 == pytest.approx(expected_slope[name])


def test_sympy_where_becomes_piecewise():
    x = sympy.Symbol("x", real=True)
    arr = np.array([x], dtype=object).view(ops.TraceArray)
    out = ops.where(arr[..., 0] > 0, arr[..., 0], -arr[..., 0])
    assert isinstance(out, sympy.Piecewise)
    assert out.subs(x, -2) == 2


def test_pi_is_exact_in_sympy():
    import constraint_lab as cl

    @cl.constraint(arity=1, dims=(2,))
    def half_turn(p):
        return ops.atan2(p[..., 1], p[..., 0]) - ops.pi

    assert half_turn.symbolic(2).scalar_expr.has(sympy.pi)
    assert sympy.sympify(ops.pi) is sympy.pi
    assert float(ops.pi) == math.pi


def test_mpmath_backend_keeps_precision():
    with mpmath.workdps(50):
        a = np.array([mpmath.mpf(1), mpmath.mpf(2)], dtype=object)
        n = ops.norm(a)
        assert isinstance(n, mpmath.mpf)
        assert abs(n - mpmath.sqrt(5)) < mpmath.mpf(10) ** -45


def test_no_warnings_on_real_batches():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ops.norm(np.ones((5, 3)))
