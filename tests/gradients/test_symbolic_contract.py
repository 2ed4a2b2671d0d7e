"""The contract of ``gradients/symbolic.py`` (its module docstring, docs/gradients.md) at
the edges: which constants become fractions (the denominator limit, doubles only), the chain
rule through ``b = a + db`` for a function *not* written in differences, shapes and
broadcasting of constant outputs and shared params, the 40-digit path taking the coordinates
exactly, each reason of ``NotTraceable``, and the cache of failures."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
import sympy

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients.symbolic import SMALL_DENOMINATOR, exact_constants, traced

# -- exact constants ------------------------------------------------------------------------


def test_the_denominator_limit():
    assert SMALL_DENOMINATOR == 10**6
    at = exact_constants(sympy.Float(1 / 10**6) * sympy.Symbol("x"))
    assert at.has(sympy.Rational(1, 10**6)) and not at.atoms(sympy.Float)
    past = exact_constants(sympy.Float(1 / (10**6 + 1)) * sympy.Symbol("x"))
    assert [float(f) for f in past.atoms(sympy.Float)] == [1 / (10**6 + 1)]
    assert exact_constants(sympy.Float(999_999 / 1_000_000)) == sympy.Rational(999_999, 1_000_000)


@pytest.mark.parametrize(
    "value, exact",
    [
        (2.0, sympy.Integer(2)),
        (0.5, sympy.Rational(1, 2)),
        (-0.25, sympy.Rational(-1, 4)),
        (1 / 3, sympy.Rational(1, 3)),
        (1 / 6, sympy.Rational(1, 6)),
        (0.1, sympy.Rational(1, 10)),
        (123456.0, sympy.Integer(123456)),
        (0.0, sympy.Integer(0)),
    ],
)
def test_doubles_nearest_a_small_fraction_become_it(value, exact):
    x = sympy.Symbol("x")
    assert exact_constants(sympy.Float(value) * x + x**2) == exact * x + x**2


def test_other_constants_stay_what_they_are():
    x = sympy.Symbol("x")
    for digits in ("0.1", "0.3"):  # not doubles: more digits than 53 bits (0.1 rounds up, 0.3 down)
        precise = sympy.Float(digits, 30)
        assert exact_constants(precise * x).atoms(sympy.Float) == {precise}
    for special in (sympy.Float("inf"), sympy.Float("nan")):
        assert exact_constants(special + x).atoms(sympy.Float) == (special + x).atoms(sympy.Float)
    odd = sympy.Float(np.pi)
    assert exact_constants(odd * x).atoms(sympy.Float) == {odd}
    plain = x**2 + sympy.Rational(1, 3)
    assert exact_constants(plain) is plain


def test_every_double_becomes_its_fraction_beside_constants_that_stay():
    """A constant that is not a double is kept, and the doubles after it are still made
    fractions (whatever order sympy keeps its atoms in)."""
    x, y, z = sympy.symbols("x y z")
    precise = [sympy.Float("0.1", 30), sympy.Float("0.3", 30), sympy.Float("1.7", 25)]
    doubles = [0.125, 0.25, 1.5, 2.5, 0.75]
    expr = (
        precise[0] * x
        + precise[1] * y
        + precise[2] * z
        + sum(sympy.Float(v) * t for v, t in zip(doubles, [z**2, x * y, x * z, y * z, x**3]))
    )
    exact = exact_constants(expr)
    assert exact.atoms(sympy.Float) == set(precise)
    assert exact == precise[0] * x + precise[1] * y + precise[2] * z + sum(
        sympy.Rational(v) * t for v, t in zip(doubles, [z**2, x * y, x * z, y * z, x**3])
    )


# -- the chain rule through b = a + db --------------------------------------------------------


@cl.constraint(arity=2)
def pair_dot(a, b):
    """Not written in differences: ``a`` stays in the traced expression."""
    return ops.dot(a, b)


@cl.constraint(arity=3)
def moment(a, b, c):
    return ops.dot(a, b - c) + 0.5 * ops.dot(c, c)


@pytest.mark.parametrize("d", [2, 3])
def test_a_function_not_in_differences_gets_both_terms_of_the_chain_rule(d):
    rng = np.random.default_rng(4)
    X = rng.normal(size=(6, 2, d))
    C, G = pair_dot.symbolic(d).value_and_gradient(X, {})
    np.testing.assert_allclose(C[..., 0], np.sum(X[:, 0] * X[:, 1], axis=-1), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(G[:, 0, 0], X[:, 1], rtol=1e-14)  # dC/da = b
    np.testing.assert_allclose(G[:, 0, 1], X[:, 0], rtol=1e-14)  # dC/db = a

    X = rng.normal(size=(6, 3, d))
    G = moment.gradient(X, "symbolic")
    a, b, c = X[:, 0], X[:, 1], X[:, 2]
    np.testing.assert_allclose(G[:, 0], b - c, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(G[:, 1], a, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(G[:, 2], c - a, rtol=1e-13, atol=1e-15)
    mp = moment.symbolic(d).value_and_gradient_mp(X[:2], {})[1][:, 0]
    np.testing.assert_allclose(mp, G[:2], rtol=1e-14, atol=1e-15)


def test_the_jacobian_columns_are_point_major():
    sym = moment.symbolic(2)
    a_x, a_y = sym.point_symbols[0]
    b_x, b_y = sym.point_symbols[1]
    c_x, c_y = sym.point_symbols[2]
    expected = [b_x - c_x, b_y - c_y, a_x, a_y, c_x - a_x, c_y - a_y]
    assert [sympy.simplify(g - e) for g, e in zip(sym.jacobian, expected)] == [0] * 6
    assert sym.variables[:2] == [a_x, a_y] and [str(v) for v in sym.variables[2:]] == ["db_x", "db_y", "dc_x", "dc_y"]


@cl.constraint(arity=1, dims=(2,))
def height(p, level):
    return p[..., 1] - level


def test_one_point_has_no_differences():
    sym = height.symbolic(2)
    assert sym.differences == {} and sym.variables == list(sym.point_symbols[0]) + sym.param_args
    X = np.array([[[3.0, 5.0]], [[1.0, -2.0]]])
    C, G = sym.value_and_gradient(X, {"level": 1.0})
    np.testing.assert_array_equal(C[..., 0], [4.0, -3.0])
    np.testing.assert_array_equal(G, np.broadcast_to([[[0.0, 1.0]]], (2, 1, 1, 2)))
    assert repr(sym) == "<SymbolicConstraint 'height' d=2: -level + p_y>"


# -- shapes and broadcasting ---------------------------------------------------------------------


@cl.constraint(arity=2, rows=2, dims=(2,))
def offsets(a, b, shift: cl.Vector):
    return b - a - shift


def test_constant_gradients_broadcast_to_the_batch():
    X = np.random.default_rng(5).normal(size=(4, 3, 2, 2))  # a 2-D batch
    sym = offsets.symbolic(2)
    C, G = sym.value_and_gradient(X, {"shift": np.array([0.5, -1.0])})  # one shared vector
    assert C.shape == (4, 3, 2) and G.shape == (4, 3, 2, 2, 2)
    np.testing.assert_allclose(C, X[..., 1, :] - X[..., 0, :] - [0.5, -1.0], rtol=1e-15)
    eye = np.eye(2)
    np.testing.assert_array_equal(G[..., :, 0, :], np.broadcast_to(-eye, (4, 3, 2, 2)))
    np.testing.assert_array_equal(G[..., :, 1, :], np.broadcast_to(eye, (4, 3, 2, 2)))
    per_instance = np.random.default_rng(6).normal(size=(4, 3, 2))
    np.testing.assert_allclose(
        sym.error(X, shift=per_instance), X[..., 1, :] - X[..., 0, :] - per_instance, rtol=1e-14, atol=1e-15
    )
    assert sym.gradient(X, shift=per_instance).shape == (4, 3, 2, 2, 2)  # rows kept: rows > 1
    assert sym.scalar_expr.shape == (2, 1)


def test_a_matrix_param_s_symbols_and_values():
    @cl.constraint(arity=1, dims=(2,))
    def sheared(p, M: cl.Matrix):
        pm = ops.stack(
            [p[..., 0] * M[..., 0, 0] + p[..., 1] * M[..., 1, 0], p[..., 0] * M[..., 0, 1] + p[..., 1] * M[..., 1, 1]],
            axis=-1,
        )  # p M
        return ops.dot(pm, p)

    sym = sheared.symbolic(2)
    assert [str(s) for s in sym.param_args] == ["M_0_0", "M_0_1", "M_1_0", "M_1_1"]
    M = np.array([[2.0, 1.0], [0.0, 3.0]])
    X = np.array([[[1.0, 2.0]], [[-1.0, 0.5]]])
    expected = np.einsum("ni,ij,nj->n", X[:, 0], M, X[:, 0])
    np.testing.assert_allclose(sym.error(X, M=M), expected, rtol=1e-15)
    np.testing.assert_allclose(sym.gradient(X, M=M)[:, 0], X[:, 0] @ (M + M.T), rtol=1e-15)


# -- the extended-precision path ----------------------------------------------------------------


def test_the_reference_takes_the_coordinates_exactly_far_from_the_origin():
    """The mpmath path differences the exact coordinates itself: at 1e17, where float64
    cannot hold ``b - a`` of 1 + 2**-40, the 40-digit value still sees it."""
    big = 1e17
    X = np.array([[[big, 0.0], [big + 16.0, 0.0]]])  # 16 = 2 ulps at 1e17: exact in float64
    vals, grads = pair_dot.symbolic(2).value_and_gradient_mp(X, {}, dps=50, as_float=False)
    with mpmath.workdps(50):
        assert vals[0, 0] == mpmath.mpf(big) * mpmath.mpf(big + 16.0)
        assert isinstance(vals[0, 0], mpmath.mpf) and isinstance(grads[0, 0, 0, 0], mpmath.mpf)
        assert grads[0, 0, 0, 0] == mpmath.mpf(big + 16.0) and grads[0, 0, 1, 0] == mpmath.mpf(big)
    floats = pair_dot.symbolic(2).value_and_gradient_mp(X, {})
    assert floats[0].dtype == float and floats[0][0, 0] == float(mpmath.mpf(big) * mpmath.mpf(big + 16.0))


def test_the_reference_precision_is_the_one_asked_for():
    @cl.constraint(arity=1, dims=(2,))
    def third(p):
        return p[..., 0] / 3.0

    X = np.array([[[1.0, 0.0]]])
    v20 = third.symbolic(2).value_and_gradient_mp(X, {}, dps=20, as_float=False)[0][0, 0]
    v60 = third.symbolic(2).value_and_gradient_mp(X, {}, dps=60, as_float=False)[0][0, 0]
    with mpmath.workdps(80):
        assert abs(v20 - mpmath.mpf(1) / 3) > mpmath.mpf(10) ** -30
        assert abs(v60 - mpmath.mpf(1) / 3) < mpmath.mpf(10) ** -55


def test_the_reference_has_the_batch_shape():
    X = np.random.default_rng(8).normal(size=(2, 3, 2, 2))
    vals, grads = offsets.symbolic(2).value_and_gradient_mp(X, {"shift": np.zeros(2)})
    assert vals.shape == (2, 3, 2) and grads.shape == (2, 3, 2, 2, 2)
    np.testing.assert_allclose(vals, X[..., 1, :] - X[..., 0, :], rtol=1e-15)


# -- NotTraceable ----------------------------------------------------------------------------


def _reason(fn, arity=1, **kw) -> str:
    c = cl.constraint(arity=arity, dims=(2,), **kw)(fn)
    with pytest.raises(cl.NotTraceable) as info:
        c.symbolic(2)
    assert str(info.value).startswith(f"constraint '{c.name}' cannot be traced with sympy: ")
    return info.value.reason


def test_a_float_conversion_is_named():
    def as_float(p):
        return float(p[..., 0][0]) * p[..., 1]

    reason = _reason(as_float)
    assert reason.startswith("a conversion of a traced value to a number (float(), math.*) at ")
    assert "float(p[..., 0][0])" in reason


def _float_of_a_coordinate(p):
    return float(p[..., 0]) * p[..., 1]


def _math_sqrt_of_a_coordinate(p):
    return math.sqrt(p[..., 0]) * p[..., 1]


def _int_of_a_coordinate(p):
    return int(p[..., 0]) * p[..., 1]


def _np_float64_of_a_coordinate(p):
    return np.float64(p[..., 0]) * p[..., 1]


@pytest.mark.parametrize(
    "fn, call",
    [
        (_float_of_a_coordinate, "float(p[..., 0])"),
        (_math_sqrt_of_a_coordinate, "math.sqrt(p[..., 0])"),
        (_int_of_a_coordinate, "int(p[..., 0])"),
        (_np_float64_of_a_coordinate, "np.float64(p[..., 0])"),
    ],
)
def test_a_number_conversion_of_a_traced_array_is_named_too(fn, call):
    # what users write: float(a[..., 0]), math.sqrt(...) on a coordinate -- an array of
    # symbols while traced, which numpy refuses to turn into one number
    reason = _reason(fn)
    assert reason.startswith("a conversion of a traced value to a number (float(), math.*) at "), reason
    assert call in reason


@pytest.mark.parametrize(
    "message",
    [
        "Cannot convert expression to float",  # sympy
        "float() argument must be a string or a real number, not 'Mul'",  # Python
        "only 0-dimensional arrays can be converted to Python scalars",  # numpy
    ],
)
def test_each_conversion_message_is_recognised(message):
    from constraint_lab.gradients.symbolic import _why

    assert _why(TypeError(message)).startswith("a conversion of a traced value to a number")
    assert _why(TypeError("unsupported operand")).startswith("a numpy or math call that rejects symbols")


def test_any_other_exception_is_the_function_raising():
    def raises(p):
        raise RuntimeError("no thanks")

    reason = _reason(raises)
    assert reason.startswith("the error function raised RuntimeError: no thanks at ")


def test_a_type_error_is_a_call_that_rejects_symbols():
    def typed(p):
        return np.exp(p[..., 0])

    assert _reason(typed).startswith("a numpy or math call that rejects symbols at ")


@pytest.mark.parametrize(
    "fn, words",
    [
        (lambda p: ops.stack([p[..., 0], p[..., 1]], axis=-1), "expected () per configuration"),
        (lambda p: sympy.I * p[..., 0], "not a finite real expression"),
        (lambda p: p[..., 0] * ops.asin(p[..., 0] * 0 + 2.0), "not a finite real expression"),
        (lambda p: p[..., 0] + sympy.Symbol("stranger"), "depends on stranger, which are not its points or params"),
        (
            lambda p: sympy.Function("g")(p[..., 0]) + sympy.Function("f")(p[..., 1]),
            "calls f, g, a sympy function without a definition (no value, no derivative); write it with "
            "constraint_lab.ops",
        ),
    ],
)
def test_outputs_that_are_not_exact_values(fn, words):
    assert words in _reason(fn)


def test_a_vector_constraint_s_wrong_shape_names_the_rows():
    assert "expected (3,) per configuration" in _reason(lambda p: ops.stack([p[..., 0], p[..., 1]], axis=-1), rows=3)


def test_the_right_shapes_are_accepted():
    two = cl.constraint(arity=1, rows=2, dims=(2,))(lambda p: p)
    np.testing.assert_array_equal(two.symbolic(2).error(np.array([[[2.0, 3.0]]])), [[2.0, 3.0]])


def test_failures_are_cached_and_raised_again_without_tracing_again():
    calls = []

    @cl.constraint(arity=1, dims=(2, 3))
    def once(p):
        calls.append(1)
        raise RuntimeError("boom")

    calls.clear()  # (registration may have called it)
    with pytest.raises(cl.NotTraceable) as first:
        traced(once, 2)
    with pytest.raises(cl.NotTraceable) as second:
        traced(once, 2)
    assert first.value is second.value
    assert len(calls) == 1
    with pytest.raises(cl.NotTraceable):
        traced(once, 3)  # another dimension is traced on its own
    assert len(calls) == 2
    with pytest.raises(ValueError, match=r"constraint 'once' is declared for dims \(2, 3\), not 4"):
        traced(once, 4)


def test_a_difference_symbol_never_takes_a_param_s_name():
    @cl.constraint(arity=2, dims=(2,))
    def shifted(a, b, db_x):
        return b[..., 0] - a[..., 0] - db_x

    sym = shifted.symbolic(2)
    assert [str(s) for s in sym.differences] == ["db_x_", "db_y"]
    X = np.array([[[1.0, 0.0], [4.0, 0.0]]])
    np.testing.assert_allclose(sym.error(X, db_x=0.5), [2.5])
    np.testing.assert_array_equal(sym.gradient(X, db_x=0.5)[0], [[-1.0, 0.0], [1.0, 0.0]])


def test_one_value_for_a_vector_constraint_is_every_row_as_in_the_float_path():
    """A function returning one value per configuration for ``rows = 2`` (the float path
    broadcasts it to both rows): the traced expression is that value in every row."""
    const = cl.constraint(arity=1, rows=2, dims=(2,), name="const_rows")(lambda p: 1.5)
    X = np.random.default_rng(9).normal(size=(4, 1, 2))
    np.testing.assert_array_equal(const.error(X), np.full((4, 2), 1.5))
    sym = const.symbolic(2)
    np.testing.assert_array_equal(sym.error(X), np.full((4, 2), 1.5))
    np.testing.assert_array_equal(sym.gradient(X), np.zeros((4, 2, 1, 2)))
    assert sym.expr.shape == (2, 1)


def test_a_param_named_like_an_mpmath_function_does_not_shadow_it():
    @cl.constraint(arity=2, dims=(2,))
    def uses_exp(a, b, exp):
        return ops.exp(ops.norm(b - a)) * exp

    X = np.array([[[0.0, 0.0], [3.0, 4.0]]])
    sym = uses_exp.symbolic(2)
    np.testing.assert_allclose(sym.value_and_gradient_mp(X, {"exp": 2.0})[0], [[2 * np.exp(5.0)]], rtol=1e-15)
    np.testing.assert_allclose(sym.error(X, exp=2.0), [2 * np.exp(5.0)], rtol=1e-15)


@pytest.mark.parametrize("of", ["a point", "a param"])
def test_a_sympy_function_without_a_definition_is_not_traceable(of):
    """``sympy.Function("g")`` traces, but has neither a value nor a derivative: of a point
    the exact gradient could not be printed, of a param evaluating it raised ``NameError``."""
    g = sympy.Function("g")

    @cl.constraint(arity=1, dims=(2,))
    def unknown(p, k):
        x = p[..., 0]
        if x.dtype != object:
            return x
        return g(x[0]) if of == "a point" else g(k[0]) * x[0]

    with pytest.raises(cl.NotTraceable) as info:
        unknown.symbolic(2)
    assert info.value.reason == (
        "the traced output calls g, a sympy function without a definition (no "
        "value, no derivative); write it with constraint_lab.ops"
    )


def test_an_expression_sympy_cannot_compile_is_not_traceable():
    class Opaque(sympy.Function):  # defined, but with no derivative the numpy printer can print
        @classmethod
        def eval(cls, x):
            return None

        def fdiff(self, argindex=1):
            raise sympy.ArgumentIndexError(self, argindex)

    def unknown(p):
        x = p[..., 0]
        return Opaque(x[0]) if x.dtype == object else x

    reason = _reason(unknown)
    assert reason.startswith("sympy could not differentiate or compile the traced expression (")


@pytest.mark.parametrize(
    "fn, rows, words",
    [
        (lambda p: p[0], 1, "traced output has shape (2,), expected () per configuration"),
        (lambda p: ops.norm(p), 2, "traced output has shape (1,), expected (2,) per configuration"),
        (lambda p: p[..., :0], 1, "traced output has shape (0,), expected () per configuration"),
        (lambda p: p[:0, 0], 1, "traced output has shape (0,), expected () per configuration"),  # no batch axis
        (lambda p: p[:0], 2, "traced output has shape (0, 2), expected (2,) per configuration"),
    ],
)
def test_too_many_or_too_few_values_per_configuration(fn, rows, words):
    """Two values for a scalar constraint, one unbroadcast value for two rows, or none at all:
    refused (the float path refuses them too), never silently cut or stretched."""
    assert words in _reason(fn, rows=rows)


def test_a_scalar_constraint_with_a_trailing_row_axis_traces():
    """``C`` shaped ``(..., 1)`` is a scalar constraint on the float path; the trace takes it
    too, and its exact gradient is the one of the same constraint without the axis."""

    @cl.constraint(arity=2)
    def with_axis(a, b, rest):
        return (ops.norm(b - a) - rest)[..., None]

    @cl.constraint(arity=2)
    def without_axis(a, b, rest):
        return ops.norm(b - a) - rest

    X = np.random.default_rng(2).normal(size=(5, 2, 3))
    exact = with_axis.gradient(X, method="symbolic", rest=0.5)
    np.testing.assert_allclose(exact, without_axis.gradient(X, method="symbolic", rest=0.5), rtol=1e-15)
    np.testing.assert_allclose(exact, with_axis.gradient(X, method="central", rest=0.5), rtol=1e-8)


@cl.constraint(arity=1, dims=(2,))
def third_of_x(p):
    return p[..., 0] / 3.0


def test_the_reference_is_40_digits_unless_asked():
    """docs/gradients.md: ``value_and_gradient_mp(X, params, dps=40)`` -- 40 digits by default."""
    sym = third_of_x.symbolic(2)
    X = np.array([[[1.0, 0.0]]])
    value = {dps: sym.value_and_gradient_mp(X, {}, dps=dps, as_float=False)[0][0, 0] for dps in (39, 40, 41)}
    default = sym.value_and_gradient_mp(X, {}, as_float=False)[0][0, 0]
    with mpmath.workdps(80):
        assert default == value[40] and default != value[39] and default != value[41]


def test_an_output_naming_a_later_point_s_coordinate_is_refused():
    """Every point after the first is traced as ``a + db``: a symbol ``b_x`` in the output did
    not come from the points (a string sympify made a Symbol, say), and its exact gradient
    would be 0 -- refused like any other stray symbol."""
    reason = _reason(lambda a, b: a[..., 0] * sympy.Symbol("b_x", real=True), arity=2)
    assert "depends on b_x, which are not its points or params" in reason


@cl.constraint(arity=1, dims=(2,))
def scaled_kinks(p, k, v: cl.Vector):
    return ops.abs(k * p[..., 0]) + ops.abs(v[..., 0] * p[..., 1])


def test_params_are_real_symbols_so_a_kink_has_the_zero_subgradient():
    """Params are traced as real symbols, like the points: ``|k x|`` differentiates to
    ``|k| sign(x)``, which is 0 at the kink (central differences' zero subgradient too), not
    the ``re(k)``/``im(k)`` form of a complex ``k`` that is 0/0 there."""
    sym = scaled_kinks.symbolic(2)
    assert all(s.is_real for s in sym.param_args)
    params = {"k": -2.0, "v": np.array([3.0, 5.0])}
    X = np.array([[[0.0, 0.0]], [[0.5, -0.25]]])
    grad = sym.gradient(X, **params)
    np.testing.assert_array_equal(grad[:, 0], [[0.0, 0.0], [2.0, -3.0]])
    np.testing.assert_allclose(scaled_kinks.gradient(X, "central", **params), grad, atol=1e-9)
    mp = sym.value_and_gradient_mp(X, params)[1][:, 0, 0]
    np.testing.assert_array_equal(mp, [[0.0, 0.0], [2.0, -3.0]])


@cl.constraint(arity=3, dims=(2,))
def bend(a, b, c, rest):
    return rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b)))


def test_the_reference_is_real_where_40_digits_round_a_cosine_past_one():
    """A straight pose along the diagonal: the normalised directions' dot product rounds to
    1 + 1e-40 or so at 40 digits, where mpmath's ``acos`` is complex.  The reference is still
    ``mpf`` (``as_float=False``) or float64, the real part: the angle 0."""
    X = np.array([[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]])
    vals, grads = bend.symbolic(2).value_and_gradient_mp(X, {"rest": 0.25}, as_float=False)
    assert all(isinstance(v, mpmath.mpf) for v in [*vals.reshape(-1), *grads.reshape(-1)])
    with mpmath.workdps(40):
        assert abs(vals[0, 0] - mpmath.mpf(0.25)) < mpmath.mpf(10) ** -19
    vals, grads = bend.symbolic(2).value_and_gradient_mp(X, {"rest": 0.25})
    assert vals.dtype == float and grads.dtype == float and vals[0, 0] == 0.25


def test_a_python_branch_on_a_whole_point_is_named_a_branch():
    """``if b > a:`` compares arrays of symbols: numpy's "truth value of an array ... is
    ambiguous", not sympy's Relational message -- a Python branch all the same."""

    def branch_on_points(a, b):
        return ops.norm(b - a) if b > a else -ops.norm(b - a)

    reason = _reason(branch_on_points, arity=2)
    assert reason.startswith("a Python branch (if/and/or/min/max/bool) on a traced value at "), reason
    assert "truth value of an array" in reason


def test_a_function_lambdify_can_evaluate_is_evaluated_as_lambdify_would():
    """The printer is lambdify's own but for floats: a sympy function with a numeric
    implementation (``implemented_function``) of a param prints as a call to it, in both
    evaluators."""
    from sympy.utilities.lambdify import implemented_function

    doubled = implemented_function("doubled", lambda t: 2 * t)

    @cl.constraint(arity=1, dims=(2,))
    def scaled(p, k):
        traced = getattr(k, "dtype", None) == object  # (the float path doubles k itself)
        return (doubled(k[0]) if traced else 2 * k) * p[..., 0]

    sym = scaled.symbolic(2)
    X = np.array([[[1.5, 0.0]], [[-2.0, 1.0]]])
    np.testing.assert_array_equal(sym.error(X, k=3.0), [9.0, -12.0])
    np.testing.assert_array_equal(sym.gradient(X, k=3.0)[:, 0], [[6.0, 0.0], [6.0, 0.0]])
    np.testing.assert_array_equal(sym.value_and_gradient_mp(X, {"k": 3.0})[0][:, 0], [9.0, -12.0])
