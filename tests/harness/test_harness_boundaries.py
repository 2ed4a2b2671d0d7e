"""The harness's metric windows and the isolated projection at their documented boundaries
(docs/report.md): each inequality of a window is tested exactly at its edge."""

from __future__ import annotations

import math

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab.harness import convergence as conv
from constraint_lab.harness import metrics as mt


def test_observed_order_window_includes_its_edges():
    # best error 1e-6 at h = 1e-3; the window takes the larger steps whose error is at least
    # 30x the best and at most 0.1 -- both edges exactly hit here
    best = 1e-6
    steps = np.array([1e-1, 1e-2, 1e-3])
    errors = np.array([mt.ASYMPTOTIC_LIMIT, mt.ROUNDING_MARGIN * best, best])
    want = math.log(errors[1] / errors[0]) / math.log(steps[1] / steps[0])
    assert mt.observed_order(steps, errors) == pytest.approx(want, rel=1e-12)
    # just outside either edge: one point left, no slope
    assert mt.observed_order(steps, errors * [1.0000001, 1, 1]) is None
    assert mt.observed_order(steps, errors * [1, 0.9999999, 1]) is None


def test_observed_order_absolute_floor_edge():
    # best 1e-16: 30x that is below the absolute floor 1e-13, which then bounds the window
    steps = np.array([1e-1, 1e-2, 1e-3])
    errors = np.array([1e-11, mt.ABSOLUTE_FLOOR, 1e-16])
    assert mt.observed_order(steps, errors) == pytest.approx(2.0, rel=1e-12)
    assert mt.observed_order(steps, errors * [1, 0.9999999, 1]) is None
    assert mt.ROUNDING_MARGIN == 30.0 and mt.ASYMPTOTIC_LIMIT == 0.1 and mt.ABSOLUTE_FLOOR == 1e-13


def test_observed_order_uses_only_steps_larger_than_the_best():
    # past the best step the error grows again (rounding): those points are not truncation
    steps = np.array([1e-1, 1e-2, 1e-3, 1e-4, 1e-5])
    errors = np.array([1e-2, 1e-4, 1e-6, 1e-4, 1e-2])
    assert mt.observed_order(steps, errors) == pytest.approx(2.0, rel=1e-12)
    assert mt.observed_order(steps, np.full(5, np.nan)) is None
    assert mt.observed_order(steps, np.zeros(5)) is None


def test_convergence_order_takes_the_last_strictly_decreasing_triple_above_the_floor():
    assert mt.convergence_order(np.array([1e-1, 1e-2, 1e-4, 1e-8])) == pytest.approx(2.0)
    # the last triple stalls (1e-3, 1e-3): the one before it is linear, q = 1
    assert mt.convergence_order(np.array([1e-1, 1e-2, 1e-3, 1e-3])) == pytest.approx(1.0)
    # a residual exactly at the floor is rounding: no triple
    assert mt.convergence_order(np.array([1e-9, 1e-11, mt.RESIDUAL_FLOOR])) is None
    assert mt.convergence_order(np.array([1e-9, 1e-11, 2 * mt.RESIDUAL_FLOOR])) is not None
    assert mt.convergence_order(np.array([1e-2, 1e-4])) is None
    assert mt.convergence_order(np.array([np.nan, 1e-2, 1e-4])) is None


def test_linear_rate_edges():
    assert mt.linear_rate(np.array([1.0])) is None
    assert mt.linear_rate(np.array([np.nan, 1.0])) is None
    assert mt.linear_rate(np.array([mt.RESIDUAL_FLOOR, 1e-14])) == 0.0  # converged already
    assert mt.linear_rate(np.array([1.0, 1e-13])) == 0.0  # below 1e-12 v_1 at once
    # the sweep exactly at the floor max(1e-13, 1e-12 * v_1) = 1e-12 ends the fit
    assert mt.linear_rate(np.array([1.0, 0.5, 0.25, 1e-12])) == pytest.approx(0.5)
    assert mt.linear_rate(np.array([1.0, 0.5, np.nan, 0.1])) == pytest.approx(0.5)
    assert mt.linear_rate(np.array([8.0, 4.0, 1.0])) == pytest.approx(math.sqrt(1 / 8))


def test_counts_and_finite_summaries():
    g = np.zeros((4, 1, 2, 2))
    g[1, 0, 0, 0] = np.nan
    g[3, 0, 1, 1] = -np.inf
    assert mt.nonfinite_count(g) == 2
    assert mt.finite_median(np.array([np.nan, 1.0, 3.0, np.inf])) == 2.0
    assert mt.finite_max(np.array([np.nan, 1.0, 3.0, np.inf])) == 3.0
    assert mt.finite_median(np.array([np.nan])) is None and mt.finite_max(np.array([np.inf])) is None


@cl.constraint(arity=2)
def gap(a, b, rest):
    """Affine: the exact Newton step lands on C = 0 in one iteration."""
    return a[..., 0] - b[..., 0] - rest


def test_isolated_projection_counts_iterations_and_the_converged_fraction():
    # four configurations; the last has a NaN rest (never valid): it counts in the fraction's
    # denominator, not in the medians
    X0 = np.array([[[0.0, 0.0], [1.0, 0.0]]] * 4)
    rest = np.array([1.0, 2.0, 0.5, np.nan])
    g_ref = gap.gradient(X0[:3], "symbolic", rest=rest[:3])[:, None]
    g_ref = np.concatenate([g_ref, g_ref[:1]])
    out = conv.isolated_projection(gap, X0, {"rest": rest}, "symbolic", g_ref)
    assert out["iterations"] == 1.0  # r_0 > tolerance, r_1 = 0
    assert out["converged"] == 0.75
    assert out["final_residual"] == 0.0
    assert len(out["history"]) == conv.MAX_ITERATIONS + 1 == 21
    # residual r_0 = |C| / (L |grad C_ref|): C = -2, -3, -1.5, L = 1/2, |grad| = sqrt(2)
    assert out["history"][0] == pytest.approx(2.0 / (0.5 * math.sqrt(2.0)))
    assert conv.TOLERANCE == 1e-10


def test_isolated_projection_with_nothing_valid():
    X0 = np.array([[[0.0, 0.0], [1.0, 0.0]]] * 2)
    g_ref = np.full((2, 1, 2, 2), np.nan)
    out = conv.isolated_projection(gap, X0, {"rest": 1.0}, "central", g_ref)
    assert out == {
        "iterations": None,
        "converged": 0.0,
        "order": None,
        "final_residual": None,
        "final_residual_infinite": False,
        "nonfinite": 2,
        "history": [None] * 21,
    }


def test_a_configuration_that_never_converges_counts_max_iterations():
    # C = (a_x - b_x)^2 + 1 has no zero: the residual never reaches the tolerance, and the
    # iteration count of a configuration that did not converge is MAX_ITERATIONS
    @cl.constraint(arity=2)
    def never(a, b, rest):
        return (a[..., 0] - b[..., 0]) ** 2 + 1.0 + 0.0 * rest  # never zero

    X0 = np.array([[[0.0, 0.0], [1.0, 0.0]]] * 3)
    g_ref = never.gradient(X0, "symbolic", rest=0.0)[:, None]
    out = conv.isolated_projection(never, X0, {"rest": 0.0}, "symbolic", g_ref)
    assert out["iterations"] == conv.MAX_ITERATIONS
    assert out["converged"] == 0.0


def test_relative_errors_are_nan_exactly_where_they_mean_nothing():
    ref = np.ones((4, 1, 1, 2))
    g = np.ones((4, 1, 1, 2))
    g[1, 0, 0, 0] = np.inf  # gradient not finite, reference fine
    ref[2] = 0.0  # reference zero: no relative error
    ref[3, 0, 0, 1] = np.inf  # reference not finite
    with np.errstate(all="ignore"):
        err = mt.relative_errors(g, ref)
    assert err[0] == 0.0 and np.isnan(err[1:]).all()


def test_nonfinite_count_counts_configurations():
    g = np.zeros((5, 1, 2, 3))
    g[[0, 2, 3], 0, 1, 2] = np.nan
    assert mt.nonfinite_count(g) == 3


def test_order_window_and_triples_reject_what_they_must():
    steps = np.array([1e-1, 1e-2, 1e-3])
    # an exactly-zero error is not the best error (log 0): only one step is left above 1e-4
    assert mt.observed_order(steps, np.array([1e-2, 1e-4, 0.0])) is None
    # no strictly decreasing triple: not increasing first, not rising at the end, no wrap-around
    assert mt.convergence_order(np.array([1e-3, 1e-2, 1e-4])) is None
    assert mt.convergence_order(np.array([1e-1, 1e-2, 1e-1])) is None
    assert mt.convergence_order(np.array([1e-2, 1e-3, 1e-3, 1.0])) is None
    # a history that starts below the floor converged already, whatever follows
    assert mt.linear_rate(np.array([1e-14, 1.0])) == 0.0


def test_counts_follow_the_leading_axis_and_the_floor_edge():
    g = np.zeros((4, 2))
    g[0, 1] = np.inf  # one configuration of four; a wrong axis would count 1 of 2 pairs
    g2 = np.zeros((2, 3))
    g2[1, 0] = np.nan
    assert mt.nonfinite_count(g) == 1 and mt.nonfinite_count(g2) == 1
    g3 = np.zeros((2, 4))
    g3[0, 0] = g3[0, 3] = np.nan  # two bad entries, one configuration
    assert mt.nonfinite_count(g3) == 1
    assert mt.linear_rate(np.array([mt.RESIDUAL_FLOOR, 1.0])) == 0.0  # exactly at the floor


def test_a_stalled_pair_is_not_a_strictly_decreasing_triple():
    # two equal residuals (a stall) end no triple and start none: the triple before counts,
    # and with none before, there is no order (never a division by log 1 = 0)
    assert mt.convergence_order(np.array([1e-1, 1e-2, 1e-2, 1e-3])) is None
    assert mt.convergence_order(np.array([1e-1, 1e-2, 1e-3, 1e-3, 1e-4])) == pytest.approx(1.0)


def test_linear_rate_floor_is_relative_to_the_first_violation():
    # the floor is max(RESIDUAL_FLOOR, 1e-12 * v_1): 1e-9 for v_1 = 1e3, so 1e-10 ends the fit
    assert mt.linear_rate(np.array([1e3, 1.0, 1e-10])) == pytest.approx(1e-3, rel=1e-12)
    # ... and RESIDUAL_FLOOR = 1e-13 for v_1 = 1e-3, so 1e-10 (above it) is still fitted
    assert mt.linear_rate(np.array([1e-3, 1e-6, 1e-10, 1e-10])) == pytest.approx(10 ** (-7 / 3), rel=1e-12)
