"""Theory thresholds of the pytest plugin's generated tests."""

from __future__ import annotations

from constraint_lab.gradients import METHODS
from constraint_lab.gradients.steps import EPS
from constraint_lab.regression.theory import ITERATION_SLACK, theory_findings


def test_limits_sit_above_the_attainable_error_of_each_method():
    for name in METHODS.fd:
        m = METHODS[name]
        # no cancellation (complex step): rounding only; else truncation balanced with rounding
        attainable = EPS if m.dtype is complex else EPS ** (m.order / (m.order + 1))
        assert 30 * attainable < m.error_limit < 1e4 * attainable, name


def test_a_method_the_table_does_not_know_is_a_finding_not_a_skip(make_entry):
    e = make_entry()
    e["gradient"]["from_the_future"] = {"available": True, "median_error": 1e-12}
    bad = [f for f in theory_findings(e) if f.regressed]
    assert [f.metric for f in bad] == ["gradient.from_the_future.median_error"]
    assert "no theoretical limit" in bad[0].note


def test_good_entry_passes(make_entry):
    findings = theory_findings(make_entry())
    assert findings and not [f for f in findings if f.regressed]
    assert {f.metric for f in findings} >= {"gradient.forward.median_error", "convergence.forward.iterations"}


def test_each_method_is_held_to_its_own_limit(make_entry):
    e = make_entry(median=1e-10)
    e["gradient"]["forward"]["median_error"] = 2e-5
    e["gradient"]["complex"]["median_error"] = 1e-11
    bad = {f.metric: f for f in theory_findings(e) if f.regressed}
    assert set(bad) == {"gradient.forward.median_error", "gradient.complex.median_error"}
    assert bad["gradient.forward.median_error"].allowed == "<= 1e-05"
    assert bad["gradient.complex.median_error"].baseline == "theory"


def test_fd_iterations_within_slack_of_exact(make_entry):
    e = make_entry(iterations=3.0)
    e["convergence"]["central"]["iterations"] = 3.0 + ITERATION_SLACK
    assert not [f for f in theory_findings(e) if f.regressed]
    e["convergence"]["central"]["iterations"] = 3.0 + ITERATION_SLACK + 1
    [f] = [f for f in theory_findings(e) if f.regressed]
    assert (f.metric, f.baseline, f.allowed) == ("convergence.central.iterations", "exact 3", "<= 5")


def test_fd_reference_relaxes_to_richardson_and_skips_iterations(make_entry):
    e = make_entry(symbolic=False)
    del e["convergence"]["symbolic"]
    e["gradient"]["complex"]["median_error"] = 5e-11  # vs a Richardson reference
    assert not [f for f in theory_findings(e) if f.regressed]
    assert not [f for f in theory_findings(e) if f.metric.startswith("convergence")]


def test_unavailable_method_and_failed_entry(make_entry):
    e = make_entry()
    e["gradient"]["complex"] = {"available": False, "median_error": None}
    assert not [f for f in theory_findings(e) if f.regressed]
    [f] = theory_findings(make_entry(status="failed"))
    assert f.regressed and f.note == "it raised"
    e = make_entry()
    e["gradient"]["central"]["median_error"] = None  # NaN gradients everywhere
    assert [f.metric for f in theory_findings(e) if f.regressed] == ["gradient.central.median_error"]


def test_complex_step_on_a_non_analytic_function_is_not_judged(make_entry):
    e = make_entry(median=1e-11)
    e["gradient"]["complex"]["median_error"] = 0.3  # np.abs of a complex number, say
    assert not [f for f in theory_findings(e) if f.regressed]
    assert "gradient.complex.median_error" not in {f.metric for f in theory_findings(e)}
