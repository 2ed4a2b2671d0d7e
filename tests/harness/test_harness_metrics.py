"""The metric definitions on inputs with known answers."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from constraint_lab.harness import metrics


def test_relative_error_is_frobenius_norm_ratio_per_configuration():
    ref = np.array([[[3.0, 4.0]], [[1.0, 0.0]]])[:, None]  # (2, rows=1, arity=1, d=2)
    g = ref.copy()
    g[0, 0, 0, 0] += 0.5
    err = metrics.relative_errors(g, ref)
    assert err == pytest.approx([0.1, 0.0])


def test_relative_error_is_nan_where_not_finite_or_reference_zero():
    ref = np.ones((3, 1, 2, 2))
    ref[2] = 0.0
    g = ref.copy()
    g[1, 0, 0, 0] = np.nan
    err = metrics.relative_errors(g, ref)
    assert err[0] == 0.0 and np.isnan(err[1]) and np.isnan(err[2])
    assert metrics.finite_median(err) == 0.0
    assert metrics.finite_median(np.array([np.nan])) is None


@settings(max_examples=30, deadline=None)
@given(order=st.floats(0.5, 5.0), scale=st.floats(1e-3, 1e3))
def test_observed_order_recovers_the_power_of_a_truncation_law(order, scale):
    steps = np.logspace(-1, -13, 25)
    rounding = 1e-16 / steps
    errors = np.minimum(scale * steps**order, 1.0) + rounding  # saturates above the window
    fitted = metrics.observed_order(steps, errors)
    if fitted is None:  # the whole curve is rounding or saturated: no window to fit
        assert np.sum((errors > 30 * errors.min()) & (errors < 0.1) & (steps > steps[np.argmin(errors)])) < 2
    else:
        assert fitted == pytest.approx(order, abs=0.15)


def test_observed_order_is_none_without_truncation_error():
    steps = np.logspace(-1, -13, 25)
    assert metrics.observed_order(steps, 1e-16 / steps * 1e-3 + 1e-16) is None
    assert metrics.observed_order(steps, np.zeros_like(steps)) is None
    assert metrics.observed_order(steps, np.full_like(steps, 1e-16)) is None


def test_convergence_order_of_linear_and_quadratic_sequences():
    assert metrics.convergence_order(np.array([1e-1, 1e-2, 1e-3, 1e-4, 1e-5])) == pytest.approx(1.0)
    quad = [0.1]
    for _ in range(4):
        quad.append(quad[-1] ** 2)
    assert metrics.convergence_order(np.array(quad)) == pytest.approx(2.0)
    # below the floor after one step: no triple to measure
    assert metrics.convergence_order(np.array([0.1, 1e-17, 0.0])) is None


def test_linear_rate():
    assert metrics.linear_rate(0.3 ** np.arange(10)) == pytest.approx(0.3)
    assert metrics.linear_rate(np.array([1.0, 1e-20, 0.0])) == 0.0
    assert metrics.linear_rate(np.array([1.0])) is None
    # stalls at a floor: only the part above the floor counts
    v = np.maximum(0.5 ** np.arange(60), 1e-14)
    assert metrics.linear_rate(v) == pytest.approx(0.5)
