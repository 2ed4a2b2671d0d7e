"""Every constraint traces with sympy, and central differences match its exact gradient
(evaluated in extended precision) on typical poses."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import OFFSETS, coordinate_reference, median_relative_error, relative_error, translated
from stdlib_cases import CASES, typical_poses

N = 64


@pytest.mark.parametrize("name,d", CASES)
def test_central_matches_the_extended_precision_gradient(stdlib, name, d):
    c = stdlib[name]
    rng = np.random.default_rng([7, d, len(name)])
    X, params = typical_poses(c, d, N, rng)
    sym = c.symbolic(d)  # raises NotTraceable if the function is not traceable
    value_mp, grad_mp = sym.value_and_gradient_mp(X, params, dps=30)
    values = c.evaluate(X, params)
    np.testing.assert_allclose(values, value_mp, rtol=1e-12, atol=1e-14)
    grad_fd = c.gradient(X, "central", **params).reshape(grad_mp.shape)
    per_row = [
        relative_error(grad_fd[:, r], grad_mp[:, r], c.arity, d)
        for r in range(c.rows_for(d))
        if np.all(np.linalg.norm(grad_mp[:, r].reshape(N, -1), axis=1) > 0)
    ]
    err = np.concatenate(per_row)
    assert np.median(err) < 1e-7, f"{name} {d}D: central median error {np.median(err):.2e}"
    assert np.max(err) < 1e-5
    # the float64 lambdified gradient is exact to rounding
    grad_sym = c.gradient(X, "symbolic", **params).reshape(grad_mp.shape)
    np.testing.assert_allclose(grad_sym, grad_mp, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name,d", CASES)
def test_complex_step_is_exact(stdlib, name, d):
    """No standard constraint uses a piecewise op, so complex step is exact to rounding."""
    c = stdlib[name]
    X, params = typical_poses(c, d, 16, np.random.default_rng([8, d]))
    exact = c.gradient(X, "symbolic", **params)
    np.testing.assert_allclose(c.gradient(X, "complex", **params), exact, rtol=1e-11, atol=1e-13)
    assert not c.nonanalytic


@pytest.mark.parametrize("name,d", CASES)
def test_symbolic_is_exact_far_from_the_origin(stdlib, name, d):
    """The exact gradient keeps every digit 1e4 and 1e6 from the origin (the trace works in
    the coordinate differences b - a): median within 1e-15 at the origin and 1e-14 away from
    it (issue 15 asks 1e-13) of an independent 40-digit reference."""
    c = stdlib[name]
    X, params = typical_poses(c, d, 12, np.random.default_rng([9, d, len(name)]))
    for offset in OFFSETS:
        Xt = translated(X, offset)
        ref = coordinate_reference(c, d, Xt, params)
        err = median_relative_error(c.gradient(Xt, "symbolic", **params), ref)
        assert err <= (1e-15 if offset == 0 else 1e-14), f"{name} {d}D at {offset:g}: {err:.1e}"
