"""@cl.constraint and the constraint object of the contract."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops


def make_angle():
    @cl.constraint(arity=3)
    def angle(a, b, c, rest):
        """Angle at b between segments ab and bc.

        More text."""
        return rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b)))

    return angle


def test_attributes_and_docstring():
    c = make_angle()
    assert (c.name, c.arity, c.rows, c.kind, c.params, c.dims) == ("angle", 3, 1, "equality", ("rest",), (2, 3))
    assert c.summary == "Angle at b between segments ab and bc."
    assert c.__doc__.startswith("Angle at b")
    assert c.point_names == ("a", "b", "c")
    assert c.describe()["params"] == ["rest"]


def test_decorator_options():
    @cl.constraint(arity=2, name="max_dist", kind="inequality", dims=(3,))
    def f(a, b, limit=1.0):
        return limit - ops.norm(a - b)

    assert (f.name, f.kind, f.dims) == ("max_dist", "inequality", (3,))
    assert f.param_specs["limit"].default == 1.0
    X = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    assert f.error(X) == pytest.approx(0.5)  # default used
    assert f.error(X, limit=2.0) == pytest.approx(1.5)


@pytest.mark.parametrize(
    "arity, fn, message",
    [
        (3, lambda a, b: a, "arity=3 but the function takes 2 point"),
        (0, lambda: 0, "arity must be a positive int"),
        (1, lambda *pts: pts[0], r"\*args"),
    ],
)
def test_arity_checked_against_signature(arity, fn, message):
    with pytest.raises(TypeError, match=message):
        cl.constraint(arity=arity)(fn)


def test_bad_kind_rows_dims():
    with pytest.raises(TypeError, match="kind"):
        cl.constraint(arity=1, kind="soft")(lambda p: p[..., 0])
    with pytest.raises(TypeError, match="rows"):
        cl.constraint(arity=1, rows=0)(lambda p: p[..., 0])
    with pytest.raises(TypeError, match="dims"):
        cl.constraint(arity=1, dims=(4,))(lambda p: p[..., 0])


def test_vector_param_annotation():
    @cl.constraint(arity=1, kind="inequality")
    def plane(p, normal: cl.Vector, offset=0.0):
        return ops.dot(normal, p) - offset

    assert plane.param_specs["normal"].resolved_shape(3) == (3,)
    X = np.array([[[0.0, 0.0, 2.0]], [[0.0, 0.0, -1.0]]])
    np.testing.assert_allclose(plane.error(X, normal=[0.0, 0.0, 1.0]), [2.0, -1.0])


def test_error_shapes():
    c = make_angle()
    X = np.random.default_rng(0).normal(size=(5, 4, 3, 2))
    assert c.error(X, rest=0.1).shape == (5, 4)
    assert c.error(X[0, 0], rest=0.1).shape == ()

    @cl.constraint(arity=1, rows=2, dims=(2,))
    def pin(p, target: cl.Vector):
        return p - target

    assert pin.error(X[..., :1, :], target=[0.0, 0.0]).shape == (5, 4, 2)


def test_constant_output_broadcasts():
    @cl.constraint(arity=1)
    def zero(p):
        return 0.0

    assert zero.error(np.zeros((7, 1, 2))).shape == (7,)


@pytest.mark.parametrize(
    "body, message",
    [
        (lambda a, b: 1 / 0, "raised ZeroDivisionError"),
        (lambda a, b: np.stack([a[..., 0], a[..., 0]], -1), r"returned shape \(4, 2\).*expected \(4,\)"),
        (lambda a, b: ops.sqrt(-ops.norm(a - b) - 1), "NaN or inf for 4 of 4"),
        (lambda a, b: np.full(a.shape[:-1], "x"), "dtype"),
        (lambda a, b: np.array([object()] * 4), "Python objects"),
    ],
)
def test_bad_error_functions_are_named(body, message):
    c = cl.constraint(arity=2, name="broken")(body)
    X = np.random.default_rng(1).normal(size=(4, 2, 3))
    with pytest.raises(cl.ConstraintError, match=message) as info:
        c.error(X)
    assert "'broken'" in str(info.value)
    assert info.value.constraint == "broken"


def test_bad_points_and_params_are_named():
    c = make_angle()
    with pytest.raises(cl.ConstraintError, match=r"takes 3 point\(s\)"):
        c.error(np.zeros((4, 2, 3)), rest=0.0)
    with pytest.raises(cl.ConstraintError, match="declared for dims"):
        c.error(np.zeros((4, 3, 4)), rest=0.0)
    with pytest.raises(cl.ConstraintError, match="no param 'rset'"):
        c.error(np.ones((3, 3)), rset=0.0)
    with pytest.raises(cl.ConstraintError, match="needs param 'rest'"):
        c.error(np.ones((3, 3)))


def test_callable_as_the_raw_function():
    c = make_angle()
    a, b, cc = np.array([0.0, 0]), np.array([1.0, 0]), np.array([1.0, 1])
    assert float(c(a, b, cc, rest=0.0)) == pytest.approx(-np.pi / 2)


def test_rows_per_coordinate():
    @cl.constraint(arity=1, rows="d")
    def pin(p, target: cl.Vector):
        return p - target

    assert pin.rows == "d" and (pin.rows_for(2), pin.rows_for(3)) == (2, 3)
    for d in (2, 3):
        X = np.random.default_rng(d).normal(size=(4, 1, d))
        assert pin.error(X, target=np.zeros(d)).shape == (4, d)
        g = pin.gradient(X, target=np.zeros(d))
        np.testing.assert_allclose(g[:, :, 0, :], np.broadcast_to(np.eye(d), (4, d, d)), atol=1e-9)
        np.testing.assert_allclose(pin.solve_params(X)["target"], X[:, 0])
        assert pin.symbolic(d).jacobian.shape == (d, d)
    with pytest.raises(TypeError, match="rows must be a positive int or 'd'"):
        cl.constraint(arity=1, rows="n")(lambda p: p)


def test_gradient_defaults_to_central_as_the_contract_writes_it():
    # DESIGN.md: c.gradient(X, method="central", step=None, **params); None means the same
    import inspect

    from constraint_lab.gradients import DEFAULT_METHOD

    assert inspect.signature(cl.Constraint.gradient).parameters["method"].default == "central" == DEFAULT_METHOD

    @cl.constraint(arity=2)
    def spring(a, b, rest):
        return ops.norm(a - b) - rest

    X = np.array([[0.1, 0.2, 0.3], [1.0, -0.5, 2.0]])
    central = spring.gradient(X, method="central", rest=1.0)
    np.testing.assert_array_equal(spring.gradient(X, rest=1.0), central)
    np.testing.assert_array_equal(spring.gradient(X, method=None, rest=1.0), central)
    assert not np.array_equal(spring.gradient(X, method="forward", rest=1.0), central)
