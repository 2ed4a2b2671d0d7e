"""The generated numpy module: vectorized, self-contained, matches the reference."""

from __future__ import annotations

import ast

import codegen_cases
import numpy as np
import pytest
from codegen_support import (
    all_cases,
    assert_batch_matches_the_reference,
    assert_exact_far_from_the_origin,
    assert_matches,
    case_id,
    configurations,
    far_cases,
    flat_inputs,
    load_python,
    reference,
)

import constraint_lab as cl
from constraint_lab import ops

CASES = all_cases()


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_values_and_gradients_match_the_reference(tmp_path, case):
    c, d = case
    assert_batch_matches_the_reference(load_python(c.codegen("python", d), tmp_path / f"gen_{d}d.py"), c, d)


@pytest.mark.parametrize("case", far_cases(), ids=case_id)
def test_exact_far_from_the_origin(tmp_path, case):
    """1e4 and 1e6 from the origin the module keeps every digit (it works in b - a)."""
    c, d = case
    fn = load_python(c.codegen("python", d), tmp_path / f"far_{d}d.py")
    assert_exact_far_from_the_origin(c, d, lambda x, p: fn(x, p)[1])


def test_only_numpy_is_imported():
    for c, d in CASES:
        tree = ast.parse(c.codegen("python", d))
        imports = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
        assert [a.name for n in imports for a in n.names] == ["numpy"], c.name


def test_leading_axes_and_broadcast_params(tmp_path):
    """x (2, 3, n) with one shared p (n_params,), and a single configuration."""
    c, d = codegen_cases.pair_rows, 3
    fn = load_python(c.codegen("python", d), tmp_path / "pair_rows.py")
    X, params = configurations(c, d)
    x, p = flat_inputs(c, d, X[:6], {k: np.asarray(v)[:6] for k, v in params.items()})
    p_shared = p[0]
    values, grad = fn(x.reshape(2, 3, -1), p_shared)
    assert values.shape == (2, 3, 2) and grad.shape == (2, 3, 2 * 2 * d)
    shared = {"axis": p_shared[:d], "rest": p_shared[d]}
    ref_values, ref_grad = reference(c, d, X[:6], shared)
    assert_matches(c, values.reshape(6, -1), grad.reshape(6, -1), ref_values, ref_grad)
    one_value, one_grad = fn(x[4], p_shared)
    assert one_value.shape == (2,) and np.array_equal(one_grad, grad[1, 1])


def test_no_params_accepts_none(tmp_path):
    c = codegen_cases.soft_min
    fn = load_python(c.codegen("python", 2), tmp_path / "soft_min.py")
    X, params = configurations(c, 2)
    x, _ = flat_inputs(c, 2, X, params)
    values, grad = fn(x, None)
    assert_matches(c, values, grad, *reference(c, 2, X, params))


def test_wrong_shapes_are_one_sentence(tmp_path):
    fn = load_python(codegen_cases.quadric.codegen("python", 2), tmp_path / "quadric.py")
    with pytest.raises(ValueError, match=r"quadric: x must be shaped \(\.\.\., 4\) \(2 points in 2D\), got \(5, 3\)"):
        fn(np.zeros((5, 3)), np.zeros(5))
    with pytest.raises(ValueError, match=r"p must be shaped \(\.\.\., 5\)"):
        fn(np.zeros((5, 4)), np.zeros((5, 4)))


def test_untaken_where_branch_does_not_warn(tmp_path, recwarn):
    """numpy.where evaluates both branches; the invalid one must not leak a warning."""

    @cl.constraint(arity=1, dims=(2,))
    def guarded(a):
        return ops.where(a[..., 0] > 0, ops.sqrt(a[..., 0]), a[..., 1])

    fn = load_python(guarded.codegen("python"), tmp_path / "guarded.py")
    values, grad = fn(np.array([[4.0, 1.0], [-4.0, 2.0]]))
    np.testing.assert_array_equal(values[:, 0], [2.0, 2.0])
    np.testing.assert_array_equal(grad, [[0.25, 0.0], [0.0, 1.0]])
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_steps_at_zero_and_nan(tmp_path):
    """sign(0) = 0, Heaviside(0) = 1/2 as in sympy; NaN stays NaN."""
    fn = load_python(codegen_cases.steps.codegen("python", 2), tmp_path / "steps.py")
    values, grad = fn(np.array([[0.0, 0.0], [-2.0, 3.0], [np.nan, np.nan]]))
    np.testing.assert_array_equal(grad[:2], [[0.0, 0.5], [-1.0, 1.0]])
    np.testing.assert_array_equal(values[:2, 0], [0.0, 5.0])
    assert np.isnan(values[2]).all() and np.isnan(grad[2]).all()


def test_condition_on_a_param_broadcasts(tmp_path):
    """A compound condition mixing a per-configuration coordinate and one shared param."""

    @cl.constraint(arity=1, dims=(2,))
    def lever(a, k):
        return ops.where((a[..., 0] > 0) & (k > 1), a[..., 0] * k, a[..., 1])

    fn = load_python(lever.codegen("python"), tmp_path / "lever.py")
    values, grad = fn(np.array([[1.0, 5.0], [-1.0, 5.0]]), [2.0])
    np.testing.assert_array_equal(values[:, 0], [2.0, 5.0])
    np.testing.assert_array_equal(grad, [[2.0, 0.0], [0.0, 1.0]])
