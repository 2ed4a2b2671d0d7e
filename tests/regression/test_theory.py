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


def test_fd_reference_skips_iterations(make_entry):
    e = make_entry(symbolic=False)
    del e["convergence"]["symbolic"]
    e["gradient"]["complex"]["median_error"] = 5e-11  # worse than central: not judged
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


def regressed(entry) -> set[str]:
    return {f.metric for f in theory_findings(entry) if f.regressed}


def test_every_method_after_a_skipped_or_unknown_one_is_still_judged(make_entry):
    # the methods are judged in sorted order (central, complex, forward, richardson): one that
    # is unknown, cannot run or is not analytic here is reported or skipped, and each method
    # after it is still held to its limit
    for skipped in (
        {"available": False, "median_error": None},  # cannot run here
        {"available": True, "median_error": 0.3},
    ):  # complex step, not analytic
        e = make_entry(median=1e-11)
        e["gradient"]["complex"] = skipped
        e["gradient"]["forward"]["median_error"] = 2e-5
        e["gradient"]["richardson"]["median_error"] = 2e-10
        assert regressed(e) == {"gradient.forward.median_error", "gradient.richardson.median_error"}
    e = make_entry(median=1e-11)
    e["gradient"]["aaa_future"] = {"available": True, "median_error": 1e-12}  # sorts first
    e["gradient"]["central"]["median_error"] = 2e-8
    assert regressed(e) == {"gradient.aaa_future.median_error", "gradient.central.median_error"}


def test_a_method_that_does_not_say_whether_it_ran_is_judged(make_entry):
    e = make_entry(median=1e-11)
    for metrics in e["gradient"].values():
        del metrics["available"]
    e["gradient"]["central"]["median_error"] = 2e-8
    assert regressed(e) == {"gradient.central.median_error"}
    assert {f.metric for f in theory_findings(e) if f.metric.startswith("gradient")} == {
        f"gradient.{m}.median_error" for m in ("central", "complex", "forward", "richardson")
    }


def test_exactly_at_the_limit_passes(make_entry):
    for method in ("forward", "central", "richardson"):
        e = make_entry(median=1e-11)
        e["gradient"][method]["median_error"] = METHODS[method].error_limit
        assert not regressed(e), method
        e["gradient"][method]["median_error"] = METHODS[method].error_limit * (1 + 2**-52)
        assert regressed(e) == {f"gradient.{method}.median_error"}, method


def test_complex_step_as_good_as_central_is_judged(make_entry):
    # only an error *worse* than central's puts complex step outside its theory
    e = make_entry(median=1e-11)
    e["gradient"]["complex"]["median_error"] = e["gradient"]["central"]["median_error"]
    [f] = [f for f in theory_findings(e) if f.metric == "gradient.complex.median_error"]
    assert f.regressed and f.allowed == "<= 1e-12"


def test_without_the_exact_gradient_no_limit_is_finer_than_the_reference_candidates():
    # the reference is then complex step or extrapolated: limits below the coarsest
    # candidate's (extrapolated's 1e-11) are raised to it
    from constraint_lab.gradients import REFERENCE_CANDIDATES

    floor = max(METHODS[m].error_limit for m in REFERENCE_CANDIDATES)
    assert floor == METHODS["extrapolated"].error_limit == 1e-11
    for exact in (True, False):
        e = {
            "name": "c",
            "dim": 2,
            "status": "ok",
            "symbolic": {"available": exact},
            "gradient": {"central": {"median_error": 1e-9}, "complex": {"median_error": 5e-12}},
        }
        allowed = {f.metric: f.allowed for f in theory_findings(e)}
        assert allowed["gradient.complex.median_error"] == ("<= 1e-12" if exact else "<= 1e-11")
        assert allowed["gradient.central.median_error"] == "<= 1e-08"
        assert regressed(e) == ({"gradient.complex.median_error"} if exact else set())


def test_every_fd_method_iterations_are_judged_and_the_exact_one_is_not(make_entry):
    # a method named after "symbolic" (a registered one, say) is judged too
    e = make_entry(iterations=3.0)
    e["convergence"]["upwind"] = {"iterations": 3.0 + ITERATION_SLACK + 1}
    findings = [f for f in theory_findings(e) if f.metric.startswith("convergence")]
    assert {f.metric for f in findings} == {
        f"convergence.{m}.iterations" for m in ("forward", "central", "complex", "richardson", "upwind")
    }
    assert regressed(e) == {"convergence.upwind.iterations"}
