"""Tolerances: log-scale errors with a noise floor, linear iterations, overrides by key."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from constraint_lab.regression import tolerances as tol


def t(path, *scopes):
    return tol.resolve(path, list(scopes))


def test_errors_fail_only_beyond_ten_times_worse():
    err = t("gradient.central.median_error")
    assert not err.regressed(1e-10, 9.9e-10)
    assert not err.regressed(1e-10, 1e-9)  # exactly the limit still passes
    assert err.regressed(1e-10, 1.01e-9)
    assert not err.regressed(1e-10, 1e-20)  # better is never a regression


def test_noise_below_the_floor_never_fails():
    err = t("gradient.complex.max_error")
    assert not err.regressed(1e-17, 2e-16)
    assert not err.regressed(0.0, 1e-13)
    assert err.regressed(0.0, 2e-13)
    res = t("convergence.central.final_residual")
    assert not res.regressed(0.0, 1e-10)  # anything that meets the 1e-10 tolerance
    assert res.regressed(0.0, 1e-9)


def test_residual_floor_admits_every_converged_projection():
    from constraint_lab.harness import convergence

    limit = t("convergence.central.final_residual").limit(0.0)
    assert convergence.TOLERANCE < limit <= 10 * convergence.TOLERANCE


def test_iterations_may_grow_by_one():
    it = t("convergence.symbolic.iterations")
    assert not it.regressed(3, 4) and it.regressed(3, 4.5) and it.regressed(3, 5)
    assert it.describe(3) == "<= 4"


def test_higher_is_better_metrics_fail_when_they_drop():
    order = t("gradient.central.order")
    assert not order.regressed(2.0, 1.6) and order.regressed(2.0, 1.4)
    assert not order.regressed(2.0, 7.0)
    assert order.describe(2.0) == ">= 1.5"
    conv = t("convergence.forward.converged")
    assert conv.regressed(1.0, 0.9) and not conv.regressed(1.0, 0.96)


def test_none_and_nan():
    err = t("gradient.central.median_error")
    assert not err.regressed(None, 1.0)  # nothing to hold to
    assert err.regressed(1e-10, None)  # measured before, NaN/nothing now
    assert err.regressed(1e-10, math.nan)
    # orders and rates are None when a sweep has too few points for a slope: not broken
    assert not t("gradient.central.order").regressed(2.0, None)
    assert not t("convergence.central.coupled_rate").regressed(0.5, None)


def test_timings_and_locations_are_not_baselined():
    for path in (
        "gradient.central.seconds_per_gradient",
        "gradient.central.best_step",
        "gradient.central.step",
        "gradient.central.sweep",
    ):
        assert tol.metric_of(path) is None
        with pytest.raises(KeyError):
            t(path)


def test_overrides_most_specific_wins_and_constraint_beats_global():
    glob = {"max_error": {"factor": 100.0}, "gradient.forward.max_error": {"factor": 1000.0}}
    assert t("gradient.central.max_error", glob).factor == 100.0
    assert t("gradient.forward.max_error", glob).factor == 1000.0
    own = {"max_error": {"factor": 3.0}}
    assert t("gradient.forward.max_error", glob, own).factor == 3.0
    # fields a key does not set keep the default
    assert t("gradient.forward.max_error", glob).floor == tol.ERROR_FLOOR
    assert t("gradient.central.order", {"gradient.*.order": {"ignore": True}}).ignore
    assert not t("convergence.central.order", {"gradient.*.order": {"ignore": True}}).ignore
    assert t("convergence.central.iterations", {"central.*": {"slack": 3}}).slack == 3


def test_ignored_metric_never_regresses():
    ig = t("gradient.central.median_error", {"median_error": {"ignore": True}})
    assert not ig.regressed(1e-12, 1.0) and ig.describe(1e-12) == "ignored"


def test_default_table_is_valid_and_names_every_metric():
    table = tol.default_table()
    assert tol.validate_table(table, "tolerances") == table
    for path in tol.known_paths():
        m = tol.metric_of(path)
        assert tol.resolve(path, [table]) == tol.Tolerance(m.scale, m.better, optional=m.optional, **m.default)


@pytest.mark.parametrize(
    "table, words",
    [
        ([], "must be an object"),
        ({"seconds_per_gradient": {"factor": 2}}, "names no baselined metric"),
        ({"max_error": 10}, "must be an object"),
        ({"iterations": {"factor": 2}}, "'factor', which applies to none"),
        ({"max_error": {"slack": 2}}, "'slack', which applies to none"),
        ({"max_error": {"factor": 0.5}}, "at least 1"),
        ({"max_error": {"floor": -1}}, "at least 0"),
        ({"max_error": {"factor": "10"}}, "finite number"),
        ({"max_error": {"factor": True}}, "finite number"),
        ({"max_error": {"ignore": "yes"}}, "true or false"),
    ],
)
def test_bad_tables_are_one_sentence(table, words):
    with pytest.raises(ValueError, match=words) as info:
        tol.validate_table(table, "tolerances")
    assert str(info.value).startswith("tolerances")


@settings(deadline=None, max_examples=200)
@given(base=st.floats(1e-13, 1.0), ratio=st.floats(1e-3, 1e3))
def test_log_scale_regression_is_the_ratio(base, ratio):
    err = t("gradient.central.max_error")
    now = base * ratio
    assert err.regressed(base, now) == (now > 10.0 * base)


@settings(deadline=None, max_examples=200)
@given(base=st.floats(0, 1e-14), now=st.floats(0, 1e-13))
def test_everything_below_ten_floors_is_noise(base, now):
    assert not t("gradient.complex.median_error").regressed(base, now)


def test_format_number():
    from constraint_lab.reports.formatting import format_number as f

    assert (f(3.0), f(3.5), f(12), f(1e-300), f(None), f(False)) == ("3", "3.5", "12", "1e-300", "none", "false")
