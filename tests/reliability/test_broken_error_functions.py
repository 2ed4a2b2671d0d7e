"""Half-written error functions: every failure is a ``ConstraintError`` (or ``NotTraceable``)
naming the constraint, never a bare numpy exception, never a silent NaN or a wrong dtype."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.authoring.determinism import check_deterministic, nondeterminism
from constraint_lab.gradients import METHODS

FD = METHODS.fd  # every finite-difference method, a new one included


@pytest.fixture
def X():
    return np.random.default_rng(7).normal(size=(6, 2, 2))


def make(fn, **kw):
    return cl.constraint(arity=2, **kw)(fn)


# name -> (error function, fragment of the message)
BROKEN = {
    "raises": (lambda a, b: 1 / 0, "the error function raised ZeroDivisionError"),
    "key_error": (lambda a, b: {}["rest"], "the error function raised KeyError"),
    "exits": (lambda a, b: sys.exit("not yet"), "the error function raised SystemExit: not yet"),
    "nan": (lambda a, b: a[..., 0] * np.nan, "returned NaN or inf for 6 of 6"),
    "inf": (lambda a, b: ops.log(a[..., 0] * 0.0), "returned NaN or inf for 6 of 6"),
    "some_nan": (lambda a, b: ops.sqrt(a[..., 0]), "returned NaN or inf for"),
    "point_shape": (lambda a, b: a, "returned shape"),
    "fixed_length": (lambda a, b: np.zeros(7), "returned shape (7,)"),
    "list": (lambda a, b: [1.0, 2.0], "returned shape (2,)"),
    "string": (lambda a, b: "oops", "returned dtype <U4, not numbers"),
    "none": (lambda a, b: None, "returned Python objects, not numbers"),
    "boolean": (lambda a, b: a[..., 0] > b[..., 0], "returned booleans"),
    "complex_out": (lambda a, b: np.emath.sqrt(a[..., 0] - 10.0), "returned complex values"),
    "in_place": (lambda a, b: a.__isub__(b)[..., 0], "modified its input points or params in place"),
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_error_names_the_constraint(name, X):
    fn, fragment = BROKEN[name]
    c = make(fn, name=f"broken_{name}")
    before = X.copy()
    with pytest.raises(cl.ConstraintError) as info:
        c.error(X)
    assert f"'broken_{name}'" in str(info.value) and fragment in str(info.value), str(info.value)
    assert info.value.constraint == f"broken_{name}"
    assert "\n" not in str(info.value)
    np.testing.assert_array_equal(X, before)  # the caller's points are never touched


@pytest.mark.parametrize("method", FD)
@pytest.mark.parametrize("name", sorted(BROKEN))
def test_gradient_names_the_constraint(name, method, X):
    fn, _ = BROKEN[name]
    c = make(fn, name=f"broken_{name}")
    with pytest.raises(cl.ConstraintError) as info:
        c.gradient(X, method=method)
    assert f"'broken_{name}'" in str(info.value)


@pytest.mark.parametrize("name", ["raises", "point_shape", "string", "none", "boolean"])
def test_symbolic_says_why_not(name):
    c = make(BROKEN[name][0], name=f"broken_{name}")
    with pytest.raises(cl.NotTraceable) as info:
        c.symbolic(2)
    assert info.value.constraint == f"broken_{name}" and info.value.reason
    with pytest.raises((cl.NotTraceable, cl.ConstraintError)):  # C itself is checked first
        c.gradient(np.zeros((1, 2, 2)) + [[0.0, 0.0], [1.0, 2.0]], method="symbolic")


def test_a_stray_symbol_is_not_traceable():
    """``return "abc"`` sympifies to a free Symbol: the 'exact' gradient would be 0."""
    c = make(lambda a, b: "rest_length", name="stringly")
    with pytest.raises(cl.NotTraceable, match="not its points or params"):
        c.symbolic(2)


def test_unchecked_evaluation_returns_nan_for_the_solver(X):
    c = make(BROKEN["some_nan"][0], name="partly_nan")
    values = c.evaluate(c.check_points(X), {}, check=False)
    assert values.shape == (6, 1) and values.dtype == float
    assert np.isnan(values).any() and np.isfinite(values).any()


def test_complex_values_for_real_points_become_nan_unchecked(X):
    c = make(lambda a, b: np.emath.sqrt(a[..., 0]), name="half_complex")
    values = c.evaluate(c.check_points(X), {}, check=False)
    assert values.dtype == float
    real = X[:, 0, 0] >= 0
    np.testing.assert_allclose(values[real, 0], np.sqrt(X[real, 0, 0]))
    assert np.all(np.isnan(values[~real, 0]))


def test_complex_with_zero_imaginary_part_is_accepted(X):
    c = make(lambda a, b: a[..., 0] + 0j, name="complex_zero")
    assert c.error(X).dtype == float


def test_integer_output_is_fine(X):
    c = make(lambda a, b: np.zeros(a.shape[:-1], dtype=int), name="int_out")
    assert c.error(X).dtype == float


# ----------------------------------------------------------------- params and points


@pytest.fixture
def distance():
    return make(lambda a, b, rest: ops.norm(a - b) - rest, name="dist")


@pytest.mark.parametrize(
    "value, fragment",
    [
        ("abc", "param 'rest' must be numeric"),
        (None, "param 'rest' must be numeric"),
        (np.nan, "param 'rest' is NaN or inf"),
        ([1.0, np.inf], "param 'rest' is NaN or inf"),
    ],
)
def test_bad_param_values(distance, X, value, fragment):
    for call in (distance.error, distance.gradient):
        with pytest.raises(cl.ConstraintError, match=fragment) as info:
            call(X, rest=value)
        assert "'dist'" in str(info.value)


def test_unknown_and_missing_params(distance, X):
    with pytest.raises(cl.ConstraintError, match=r"'dist' has no param 'rest_length' \(its params: rest\)"):
        distance.error(X, rest_length=1.0)
    with pytest.raises(cl.ConstraintError, match="'dist' needs param 'rest'"):
        distance.error(X)


@pytest.mark.parametrize(
    "points, fragment",
    [
        (None, "X must be shaped"),
        (3.0, "X must be shaped"),
        ([[0.0, 0.0]], "X must be shaped"),
        (np.zeros((4, 3, 2)), "takes 2 point(s)"),
        (np.zeros((4, 2, 4)), "declared for dims (2, 3), got d=4"),
        (np.zeros((4, 2, 1)), "declared for dims (2, 3), got d=1"),
        ([["a", "b"], ["c", "d"]], "positions must be numeric"),
        (np.array([{}, {}], dtype=object), "X must be shaped"),
    ],
)
def test_bad_points(distance, points, fragment):
    with pytest.raises(cl.ConstraintError) as info:
        distance.error(points, rest=1.0)
    assert fragment in str(info.value) and "'dist'" in str(info.value)


def test_nan_points_are_named(distance):
    with pytest.raises(cl.ConstraintError, match="'dist' returned NaN or inf for 1 of 2"):
        distance.error(np.array([[[0.0, 0.0], [1.0, 0.0]], [[np.nan, 0.0], [1.0, 0.0]]]), rest=1.0)


def test_empty_batch(distance):
    assert distance.error(np.zeros((0, 2, 2)), rest=1.0).shape == (0,)
    assert distance.gradient(np.zeros((0, 2, 2)), rest=1.0).shape == (0, 2, 2)


@pytest.mark.parametrize(
    "kw, fragment",
    [
        (dict(method="bogus"), "unknown gradient method 'bogus'"),
        (dict(step=0.0), "step must be a positive finite number"),
        (dict(step=-1e-6), "step must be a positive finite number"),
        (dict(step=float("nan")), "step must be a positive finite number"),
        (dict(step="big"), "step must be a positive finite number"),
    ],
)
def test_bad_gradient_options(distance, X, kw, fragment):
    with pytest.raises(ValueError, match=fragment):
        distance.gradient(X, rest=1.0, **kw)


def test_coincident_points_central_gradient_is_finite_zero(distance):
    """|a - b| is not differentiable at a = b; central differences see a symmetric kink and
    return 0, a gradient the solver skips -- never NaN."""
    g = distance.gradient(np.zeros((1, 2, 2)), rest=1.0)
    np.testing.assert_array_equal(g, 0.0)


def test_unsolvable_param_is_named():
    c = make(lambda a, b, rest: ops.norm(a - b) * 0.0 + 1.0 + rest * 0.0, name="flat")
    with pytest.raises(cl.ConstraintError, match="'flat'"):
        c.solve_params(np.random.default_rng(1).normal(size=(3, 2, 2)))


def test_decorator_misuse_is_a_clear_type_error():
    with pytest.raises(TypeError, match="arity must be a positive int"):
        cl.constraint(arity=0)(lambda: 0)
    with pytest.raises(TypeError, match="kind must be one of"):
        cl.constraint(arity=1, kind="soft")(lambda a: 0)
    with pytest.raises(TypeError, match="rows must be a positive int"):
        cl.constraint(arity=1, rows=0)(lambda a: 0)
    with pytest.raises(TypeError, match="dims must be drawn from"):
        cl.constraint(arity=1, dims=(4,))(lambda a: 0)
    with pytest.raises(TypeError, match="constraint name must be a plain identifier"):
        cl.constraint(arity=1, name=" padded ")(lambda a: 0)
    with pytest.raises(TypeError, match="is not callable"):
        cl.constraint(arity=1, name="x")(42)


# ----------------------------------------------------------------- non-determinism


def test_nondeterministic_function_is_detected(X):
    rng = np.random.default_rng(0)
    noisy = make(lambda a, b: ops.norm(a - b) + 1e-9 * rng.random(a.shape[:-1]), name="noisy")
    assert nondeterminism(noisy, X, {}) > 1e-12
    with pytest.raises(cl.ConstraintError, match="'noisy' is not deterministic"):
        check_deterministic(noisy, X, {})


def test_global_state_is_detected(X):
    calls = []

    def counter(a, b):
        calls.append(1)
        return ops.norm(a - b) + len(calls)

    c = make(counter, name="counter")
    with pytest.raises(cl.ConstraintError, match="'counter' is not deterministic"):
        check_deterministic(c, X, {})


def test_deterministic_functions_pass(stdlib, X):
    for c in stdlib.values():
        if 2 not in c.dims:
            continue
        Xc = np.random.default_rng(3).normal(size=(8, c.arity, 2))
        params = {n: np.ones(s.resolved_shape(2)) for n, s in c.param_specs.items() if s.required}
        assert nondeterminism(c, Xc, params) == 0.0, c.name
    nan_both = make(lambda a, b: a[..., 0] * np.nan, name="always_nan")
    assert nondeterminism(nan_both, X, {}) == 0.0
