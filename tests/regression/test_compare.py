"""Comparison: regressions, improvements, missing and unused entries, state changes."""

from __future__ import annotations

from constraint_lab.regression.baseline import from_report
from constraint_lab.regression.compare import compare


def test_identical_report_has_no_regressions(make_entry, make_report):
    report = make_report(make_entry("spring", 2), make_entry("spring", 3), make_entry("rod", 2))
    result = compare(from_report(report), report)
    assert result.ok(strict=True)
    assert result.findings and not result.regressions and not result.improvements
    assert result.compared == [("rod", 2), ("spring", 2), ("spring", 3)]
    assert result.verdict() == "no regressions in 2 constraints"


def test_a_baseline_claiming_better_accuracy_names_constraint_and_metric(make_entry, make_report):
    base = from_report(make_report(make_entry("spring", median=1e-17), make_entry("rod")))
    result = compare(base, make_report(make_entry("spring", median=1e-11), make_entry("rod")))
    assert not result.ok()
    bad = {(f.constraint, f.dim, f.metric) for f in result.regressions}
    assert ("spring", 2, "gradient.central.median_error") in bad
    assert all(f.constraint == "spring" for f in result.regressions)
    # the complex-step numbers scale with median too, but stay under the noise floor
    assert not any(f.metric.startswith("gradient.complex") for f in result.regressions)
    assert result.verdict() == f"{len(result.regressions)} regressions in 2 constraints"


def test_worse_within_tolerance_passes_and_big_gains_are_flagged(make_entry, make_report):
    base = from_report(make_report(make_entry(median=1e-11, iterations=3.0)))
    assert compare(base, make_report(make_entry(median=9e-11, iterations=4.0))).ok()
    better = compare(base, make_report(make_entry(median=1e-13, iterations=1.0)))
    assert better.ok() and {f.metric for f in better.improvements} >= {
        "gradient.central.median_error",
        "convergence.central.iterations",
    }


def test_iterations_regression(make_entry, make_report):
    base = from_report(make_report(make_entry(iterations=3.0)))
    result = compare(base, make_report(make_entry(iterations=5.0)))
    metrics = {f.metric for f in result.regressions}
    assert "convergence.symbolic.iterations" in metrics and "convergence.forward.iterations" in metrics
    f = next(f for f in result.regressions if f.metric == "convergence.symbolic.iterations")
    assert (f.baseline, f.now, f.allowed) == (3.0, 5.0, "<= 4")


def test_timings_never_regress(make_entry, make_report):
    base = from_report(make_report(make_entry()))
    slow = make_entry()
    for m in slow["gradient"].values():
        m["seconds_per_gradient"] *= 1e6
        m["best_step"] = 0.5
    assert compare(base, make_report(slow)).ok()


def test_failed_and_lost_symbolic_are_regressions(make_entry, make_report):
    base = from_report(make_report(make_entry()))
    failed = compare(base, make_report(make_entry(status="failed")))
    [f] = failed.regressions
    assert (f.metric, f.baseline, f.now, f.note) == ("status", "ok", "failed", "it raised")
    lost = compare(base, make_report(make_entry(symbolic=False)))
    assert [f.metric for f in lost.regressions] == ["symbolic"]
    # failing then and now is not a regression (it is baselined as failed)
    was_failed = from_report(make_report(make_entry(status="failed")))
    assert compare(was_failed, make_report(make_entry(status="failed"))).ok()
    assert compare(was_failed, make_report(make_entry())).ok()


def test_metric_that_disappears_is_a_regression(make_entry, make_report):
    base = from_report(make_report(make_entry()))
    now = make_entry()
    del now["gradient"]["richardson"]
    now["gradient"]["central"]["max_error"] = None
    result = compare(base, make_report(now))
    metrics = {f.metric for f in result.regressions}
    assert "gradient.central.max_error" in metrics and "gradient.richardson.median_error" in metrics
    assert "gradient.richardson.order" not in metrics  # an order may be unmeasurable


def test_missing_and_unused(make_entry, make_report):
    base = from_report(make_report(make_entry("spring", 2), make_entry("spring", 3), make_entry("gone", 2)))
    now = make_report(make_entry("spring", 2), make_entry("spring", 4))
    result = compare(base, now, unmeasured=[("fresh", 2)])
    assert result.missing == [("spring", 4), ("fresh", 2)]
    assert result.unused == [("gone", 2), ("spring", 3)]
    assert not result.ok()  # a baselined constraint that is gone fails, like an unused snapshot
    assert result.verdict() == (
        "no regressions in 1 constraint; 2 entries missing from the baseline; "
        "2 baseline entries with no constraint; check failed: 2 baseline entries "
        "with no constraint (re-baseline if it was removed on purpose)"
    )
    # NAMES (a subset): unused entries are reported and fail only --strict
    subset = compare(base, now, unmeasured=[("fresh", 2)], patterns=["*"])
    assert subset.ok() and not subset.ok(strict=True)
    # entries outside the NAMES given are neither checked nor unused
    scoped = compare(base, make_report(make_entry("spring", 2), make_entry("spring", 3)), patterns=["spr*"])
    assert scoped.unused == [] and scoped.ok(strict=True)


def test_per_constraint_override_applies_to_that_constraint_only(make_entry, make_report):
    base = from_report(make_report(make_entry("spring"), make_entry("rod")))
    base.constraints["spring"]["tolerances"] = {"gradient.central.median_error": {"factor": 1000.0}}
    result = compare(base, make_report(make_entry("spring", median=1e-9), make_entry("rod", median=1e-9)))
    bad = {(f.constraint, f.metric) for f in result.regressions}
    assert ("rod", "gradient.central.median_error") in bad
    assert ("spring", "gradient.central.median_error") not in bad
    assert ("spring", "gradient.central.max_error") in bad  # 100x worse, default tolerance


def test_bools_compare_as_numbers(make_entry, make_report):
    e = make_entry()
    for m in e["convergence"].values():
        m["converged"] = True
    base = from_report(make_report(e))
    now = make_entry()
    for m in now["convergence"].values():
        m["converged"] = False
    assert {f.metric for f in compare(base, make_report(now)).regressions} == {
        f"convergence.{m}.converged" for m in ("forward", "central", "complex", "richardson", "symbolic")
    }


# -- diagnostic findings (tolerances.FINDINGS) ---------------------------------------------------


def _findings(**changes):
    from constraint_lab.harness.diagnostics import no_findings

    out = no_findings()
    out.update(reference="symbolic", expected_singularities=["coincident"])
    out.update(changes)
    return out


def _regressed(base, now, tolerance=None):
    from constraint_lab.regression import tolerances as tol
    from constraint_lab.regression.compare import compare_findings

    got = compare_findings("bend", 2, base, now, tolerance or (lambda f: tol.resolve_finding(f, [])))
    return {f.metric: f for f in got}


def test_a_new_categorical_finding_regresses_with_the_reports_advice_and_a_gone_one_improves():
    got = _regressed(_findings(), _findings(piecewise=["Abs"], nonanalytic=["abs"]))
    assert set(got) == {"findings.piecewise", "findings.nonanalytic"}
    f = got["findings.piecewise"]
    assert f.regressed and (f.baseline, f.now) == ("none", "Abs")
    assert f.note.startswith("new: Abs -- gradients are undefined on the switching surface")
    back = _regressed(_findings(piecewise=["Abs"]), _findings())
    assert back["findings.piecewise"].improved and not back["findings.piecewise"].regressed
    assert back["findings.piecewise"].note == "gone: Abs"
    assert _regressed(_findings(kinks=["rest poses"]), _findings(kinks=["rest poses"])) == {}


def test_the_reference_kind_compares_as_a_set():
    got = _regressed(_findings(), _findings(reference="extrapolated"))
    assert got["findings.reference"].regressed and "new: extrapolated" in got["findings.reference"].note


def test_numeric_findings_regress_when_new_or_beyond_their_factor():
    grow = _regressed(_findings(), _findings(conditioning_growth=2.1e7))["findings.conditioning_growth"]
    assert grow.regressed and grow.allowed == "none"
    assert grow.note.startswith("new -- the function loses digits far from the origin")
    # both found: worse beyond the default factor 10, not within it
    assert not _regressed(_findings(conditioning_growth=1e3), _findings(conditioning_growth=1e4))[
        "findings.conditioning_growth"
    ].regressed
    worse = _regressed(_findings(conditioning_growth=1e3), _findings(conditioning_growth=1.0001e4))
    assert worse["findings.conditioning_growth"].regressed and worse["findings.conditioning_growth"].note.startswith(
        "worse -- "
    )
    gone = _regressed(_findings(conditioning_growth=1e3), _findings())["findings.conditioning_growth"]
    assert gone.improved and not gone.regressed
    # counts per probe kind: a new kind regresses, more than twice as many too
    singular = _regressed(
        _findings(singular_configurations={"near-collinear": 2}),
        _findings(singular_configurations={"near-collinear": 5, "coincident": 1}),
    )
    assert singular["findings.singular_configurations.coincident"].regressed
    assert singular["findings.singular_configurations.near-collinear"].regressed
    assert not _regressed(
        _findings(singular_configurations={"near-collinear": 2}),
        _findings(singular_configurations={"near-collinear": 4}),
    )["findings.singular_configurations.near-collinear"].regressed
    assert _regressed(_findings(rank_deficient=0), _findings(rank_deficient=3))["findings.rank_deficient"].regressed


def test_a_finding_tolerance_is_overridden_per_entry_as_metrics_are(make_report, make_entry):
    from constraint_lab.regression.baseline import from_report

    base_entry, now_entry = make_entry(), make_entry()
    base_entry["findings"] = _findings(conditioning_growth=1e3)
    now_entry["findings"] = _findings(conditioning_growth=5e4, kinks=["perturbed poses"])
    baseline = from_report(make_report(base_entry))
    result = compare(baseline, make_report(now_entry))
    assert {f.metric for f in result.regressions} == {"findings.conditioning_growth", "findings.kinks"}
    baseline.constraints["spring"]["tolerances"] = {"conditioning_growth": {"factor": 100}, "kinks": {"ignore": True}}
    assert compare(baseline, make_report(now_entry)).regressions == []
    baseline.tolerances["conditioning_growth"] = {"factor": 1.0}  # the constraint's own table still wins
    assert compare(baseline, make_report(now_entry)).regressions == []


def test_an_entry_without_findings_compares_none(make_report, make_entry):
    """An older baseline's entry: nothing to compare the findings with (the note says so)."""
    from constraint_lab.regression.baseline import from_report

    old_entry, now_entry = make_entry(), make_entry()
    del old_entry["findings"]
    now_entry["findings"] = _findings(kinks=["perturbed poses"])
    result = compare(from_report(make_report(old_entry)), make_report(now_entry))
    assert result.regressions == []
