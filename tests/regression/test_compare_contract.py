"""``regression/compare.py`` at its edges: what a finding records, which entries are
compared, when a gain is a gain, the verdict's counts and the signature (the survivors of its
mutation run, docs/testing.md)."""

from __future__ import annotations

import copy

import pytest

from constraint_lab.regression import tolerances as tol
from constraint_lab.regression.baseline import entry_of, from_report
from constraint_lab.regression.compare import Comparison, Finding, compare, compare_entry


def defaults(path):
    return tol.resolve(path, [])


def test_a_lost_exact_gradient_records_true_then_false(make_entry, make_report):
    base = from_report(make_report(make_entry()))
    [f] = compare(base, make_report(make_entry(symbolic=False))).regressions
    assert (f.constraint, f.dim, f.metric, f.baseline, f.now, f.allowed) == (
        "spring",
        2,
        "symbolic",
        True,
        False,
        "true",
    )
    assert f.regressed and not f.improved and f.note == "the exact gradient is no longer available"


def test_the_entries_compared_change_of_reference_is_recorded(make_entry, make_report):
    base = from_report(make_report(make_entry("spring"), make_entry("rod")))
    same = compare(base, make_report(make_entry("spring"), make_entry("rod")))
    assert same.reference_changed == []
    now = make_entry("spring", symbolic=False)
    now["reference"] = "complex step"
    lost = compare(base, make_report(now, make_entry("rod")))
    assert lost.reference_changed == [("spring", 2, "symbolic (mpmath 40 digits)", "complex step")]


def test_entries_after_one_with_no_baseline_entry_are_still_compared(make_entry, make_report):
    # "aaa" sorts first and has no baseline entry: it is missing, and spring after it is
    # compared (and its regression found) all the same
    base = from_report(make_report(make_entry("spring"), make_entry("zeta")))
    result = compare(base, make_report(make_entry("aaa"), make_entry("spring", median=1e-7), make_entry("zeta")))
    assert result.missing == [("aaa", 2)]
    assert result.compared == [("spring", 2), ("zeta", 2)]
    assert ("spring", 2, "gradient.central.median_error") in {
        (f.constraint, f.dim, f.metric) for f in result.regressions
    }
    assert result.unused == []


def test_only_baselined_metrics_are_compared_whatever_else_an_entry_holds(make_entry):
    # the report's own method tables hold best_step, step, seconds_per_gradient, sweep, ...:
    # compare_entry skips what is not baselined and still compares the metrics sorted after it
    raw = make_entry(median=1e-11)
    worse = make_entry(median=1e-7)
    findings = compare_entry("spring", 2, raw, worse, defaults)
    assert {f.metric for f in findings} == {
        f"{section}.{method}.{name}"
        for section in tol.SECTIONS
        for method, metrics in entry_of(raw)[section].items()
        for name in metrics
    }
    assert "gradient.central.median_error" in {f.metric for f in findings if f.regressed}
    assert "gradient.central.max_error" in {f.metric for f in findings if f.regressed}


def test_an_ignored_metric_is_never_a_gain(make_entry, make_report):
    base = from_report(make_report(make_entry(median=1e-8)))
    base.tolerances = dict(base.tolerances, median_error={"factor": 10.0, "floor": 1e-14, "ignore": True})
    result = compare(base, make_report(make_entry(median=1e-12)))
    central = next(f for f in result.findings if f.metric == "gradient.central.median_error")
    assert central.allowed == "ignored" and not central.regressed and not central.improved
    # max_error is not ignored: the same gain is listed there
    assert "gradient.central.max_error" in {f.metric for f in result.improvements}


def test_a_metric_with_no_baseline_value_or_no_value_now_is_no_gain():
    path = "gradient.central.order"
    [f] = compare_entry(
        "c", 2, {"gradient": {"central": {"order": None}}}, {"gradient": {"central": {"order": 4.0}}}, defaults
    )
    assert (f.metric, f.regressed, f.improved, f.allowed) == (path, False, False, "-")
    # an optional metric (an order) that is not measurable now: neither regressed nor a gain
    [f] = compare_entry(
        "c", 2, {"gradient": {"central": {"order": 2.0}}}, {"gradient": {"central": {"order": None}}}, defaults
    )
    assert (f.regressed, f.improved) == (False, False)


@pytest.mark.parametrize(
    "metric,base,at,beyond",
    [
        ("gradient.central.order", 2.0, 2.5, 2.5000000000000004),  # higher is better, slack 0.5
        ("convergence.central.converged", 0.5, 0.5625, 0.5625000000000001),  # slack 0.05 on 0.5
        ("convergence.central.iterations", 3.0, 2.0, 1.9999999999999998),  # lower is better, slack 1
    ],
)
def test_a_gain_of_exactly_the_slack_is_not_an_improvement(metric, base, at, beyond):
    section, method, name = metric.split(".")
    t = defaults(metric)
    if name == "converged":  # a slack that makes the boundary exact: 0.0625
        t = tol.resolve(metric, [{"converged": {"slack": 0.0625}}])

    def gain(now):
        [f] = compare_entry("c", 2, {section: {method: {name: base}}}, {section: {method: {name: now}}}, lambda p: t)
        assert not f.regressed
        return f.improved

    assert not gain(at)
    assert gain(beyond)


def test_regressed_entries_groups_the_regressions_by_entry(make_entry, make_report):
    base = from_report(make_report(make_entry("spring", 2), make_entry("spring", 3), make_entry("rod", 2)))
    result = compare(
        base,
        make_report(
            make_entry("spring", 2, iterations=6.0), make_entry("spring", 3), make_entry("rod", 2, status="failed")
        ),
    )
    grouped = result.regressed_entries()
    assert set(grouped) == {("spring", 2), ("rod", 2)}
    assert [f.metric for f in grouped[("rod", 2)]] == ["status"]
    assert grouped[("spring", 2)] and all(
        f.constraint == "spring" and f.dim == 2 and f.regressed and f.metric.endswith(".iterations")
        for f in grouped[("spring", 2)]
    )
    assert sum(map(len, grouped.values())) == len(result.regressions)
    assert Comparison().regressed_entries() == {}


def test_failure_reasons_are_not_strict_by_default():
    missing = Comparison(compared=[("spring", 2)], missing=[("rod", 2)])
    assert missing.failure_reasons() == [] and missing.ok()
    assert missing.failure_reasons(strict=True) == ["1 entry missing from the baseline (--strict)"]
    # a gain is sound advice even with entries missing from the baseline: the check passes
    gain = Finding("spring", 2, "gradient.central.median_error", 1e-8, 1e-10, "<= 1e-07", False, True)
    assert Comparison(findings=[gain], compared=[("spring", 2)], missing=[("rod", 2)]).advise_rebaseline


def test_the_verdict_counts_in_words():
    assert Comparison().verdict() == "no regressions in 0 constraints"
    two = Comparison(
        findings=[Finding("spring", d, "status", "ok", "failed", "ok", True) for d in (2, 3)],
        compared=[("spring", 2), ("spring", 3)],
    )
    assert two.verdict() == "2 regressions in 1 constraint"
    assert two.failure_reasons() == ["2 regressions"]


def test_the_selection_is_keyword_only(make_entry, make_report):
    report = make_report(make_entry())
    base = from_report(report)
    with pytest.raises(TypeError):
        compare(base, report, ["spring"])  # patterns
    assert compare(base, report, patterns=["spring"], unmeasured=(), dims=[2]).subset


def test_the_inputs_are_not_changed(make_entry, make_report):
    report = make_report(make_entry("spring", median=1e-7), make_entry("aaa"))
    base = from_report(make_report(make_entry("spring")))
    before_report, before_base = copy.deepcopy(report), copy.deepcopy(base.constraints)
    compare(base, report, unmeasured=[("fresh", 2)])
    assert report == before_report and base.constraints == before_base
