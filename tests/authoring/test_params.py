"""Params solved from the current pose so that C = 0 there."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=3)
def area(a, b, c, rest):
    e1, e2 = b - a, c - a
    return 0.5 * ops.cross(e1, e2) - rest


@cl.constraint(arity=2)
def log_length(a, b, rest):
    """Nonlinear in the param: needs Newton."""
    return ops.log(ops.norm(a - b)) - ops.log(rest)


@cl.constraint(arity=1, rows=3, dims=(3,))
def attach(p, target: cl.Vector):
    return p - target


@cl.constraint(arity=2)
def two_params(a, b, lo, hi):
    return ops.norm(a - b) - lo - hi


def test_affine_param_solved_exactly(rng):
    X = rng.normal(size=(50, 3, 2))
    params = area.solve_params(X)
    e1, e2 = X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]
    np.testing.assert_allclose(
        params["rest"], 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]), rtol=1e-14, atol=1e-15
    )
    assert np.max(np.abs(area.error(X, **params))) < 1e-14


def test_nonlinear_param_by_newton(rng):
    X = rng.normal(size=(20, 2, 3))
    rest = log_length.solve_params(X)["rest"]
    np.testing.assert_allclose(rest, np.linalg.norm(X[:, 0] - X[:, 1], axis=-1), rtol=1e-12)


def test_vector_param_solved(rng):
    X = rng.normal(size=(6, 1, 3))
    np.testing.assert_allclose(attach.solve_params(X)["target"], X[:, 0], atol=1e-14)


def test_given_params_kept_and_underdetermined_refused(rng):
    X = rng.normal(size=(4, 2, 3))
    out = two_params.solve_params(X, lo=0.25)
    np.testing.assert_allclose(out["lo"], 0.25)
    assert np.max(np.abs(two_params.error(X, **out))) < 1e-13
    with pytest.raises(cl.ConstraintError, match="cannot solve 'lo', 'hi'.*2 unknown"):
        two_params.solve_params(X)


def test_degenerate_pose_reports_instead_of_nan():
    X = np.zeros((2, 2, 3))  # log(0): no finite rest exists
    with pytest.raises(cl.ConstraintError, match="log_length.*NaN or inf"):
        log_length.solve_params(X)


# ----------------------------------------------------------------- given params: one conversion


@cl.constraint(arity=1, dims=(3,))
def above(p, normal: cl.Vector, offset):
    """A half-space, with a vector param and a scalar one (its components read by index, as
    users write them: a list or a float there used to crash inside the function)."""
    return p[..., 0] * normal[..., 0] + p[..., 1] * normal[..., 1] + p[..., 2] * normal[..., 2] - offset


def _entry_points(X):
    """Every way a user hands params to a constraint, as ``name -> call(**params)``."""
    scene_positions = X.reshape(-1, 3)

    def scene_add(**params):
        scene = cl.Scene(scene_positions)
        group = scene.add(above, np.arange(len(scene_positions))[:, None], **params)
        return group.params

    return {
        "c.error": lambda **p: above.error(X, **p),
        "c.gradient": lambda **p: above.gradient(X, **p),
        "c.solve_params": lambda **p: above.solve_params(X, **p),
        "Scene.add": scene_add,
        "c.symbolic(3).error": lambda **p: above.symbolic(3).error(X, **p),
    }


def test_a_list_or_a_scalar_for_a_vector_param_works_everywhere(rng):
    """A list converts like an array, a scalar fills the declared shape (it used to crash
    inside the function in c.error while Scene.add broadcast it)."""
    X = rng.normal(size=(4, 1, 3))
    want_list = X[:, 0] @ np.array([0.0, 0.0, 1.0]) - 0.5
    want_scalar = X[:, 0].sum(axis=-1) * 2.0 - 0.5
    for name, call in _entry_points(X).items():
        if name in ("c.solve_params", "Scene.add"):
            got = call(normal=[0.0, 0.0, 1.0])  # offset solved from the pose
            np.testing.assert_allclose(np.broadcast_to(got["normal"], (4, 3)), [[0.0, 0.0, 1.0]] * 4)
            got = call(normal=2.0, offset=0.5)
            np.testing.assert_array_equal(np.broadcast_to(got["normal"], (4, 3)), np.full((4, 3), 2.0))
            continue
        if name == "c.gradient":
            np.testing.assert_allclose(call(normal=[0.0, 0.0, 1.0], offset=0.5)[:, 0], [[0.0, 0.0, 1.0]] * 4)
            np.testing.assert_allclose(call(normal=2.0, offset=0.5)[:, 0], np.full((4, 3), 2.0), rtol=1e-9)
            continue
        np.testing.assert_allclose(call(normal=[0.0, 0.0, 1.0], offset=0.5), want_list, rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(call(normal=2.0, offset=0.5), want_scalar, rtol=1e-12, err_msg=name)


def test_one_value_per_configuration_broadcasts_and_the_wrong_shape_is_one_sentence(rng):
    X = rng.normal(size=(4, 1, 3))
    normals = rng.normal(size=(4, 3))
    np.testing.assert_allclose(above.error(X, normal=normals, offset=0.0), np.sum(X[:, 0] * normals, axis=-1))
    for name, call in _entry_points(X).items():
        for bad, shape in ((np.ones(2), "(2,)"), (np.ones((3, 3)), "(3, 3)"), (np.ones((4, 2)), "(4, 2)")):
            with pytest.raises(ValueError) as info:
                call(normal=bad, offset=0.0)
            assert str(info.value) == (
                f"constraint 'above': param 'normal' must be a scalar or shaped (3,) or (4, 3), got shape {shape}"
            ), name
        with pytest.raises(ValueError, match=r"param 'offset' must be a scalar or shaped \(4,\), got shape \(3,\)"):
            call(normal=[0.0, 0.0, 1.0], offset=np.ones(3))
        with pytest.raises(ValueError, match=r"param 'offset' is NaN or inf"):
            call(normal=[0.0, 0.0, 1.0], offset=np.inf)
        with pytest.raises(ValueError, match=r"param 'normal' must be numeric, got 'up'"):
            call(normal="up", offset=0.0)
        with pytest.raises(ValueError, match=r"param 'offset' must be real numbers, got complex values"):
            call(normal=[0.0, 0.0, 1.0], offset=1j)


def test_the_errors_are_each_entry_points_own_family(rng):
    X = rng.normal(size=(4, 1, 3))
    calls = _entry_points(X)
    with pytest.raises(cl.ConstraintError):
        calls["c.error"](normal=np.ones(2), offset=0.0)
    with pytest.raises(cl.SceneError):
        calls["Scene.add"](normal=np.ones(2), offset=0.0)
    scene = cl.Scene(X.reshape(-1, 3))
    with pytest.raises(cl.SceneError):
        scene.add(above, [0, 1, 2, 3], normal=np.ones(2))
    assert not scene.groups  # nothing half-added


def test_a_given_param_is_never_the_callers_array_to_write(rng):
    X = rng.normal(size=(4, 1, 3))
    normals = rng.normal(size=(4, 3))
    seen = []

    @cl.constraint(arity=1, dims=(3,))
    def spy(p, normal: cl.Vector):
        seen.append(normal)
        return ops.dot(p, normal)

    seen.clear()  # the decoration-time arity probe called it too
    spy.error(X, normal=normals)
    assert not seen[0].flags.writeable and not np.shares_memory(seen[0], normals)
