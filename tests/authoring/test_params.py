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
