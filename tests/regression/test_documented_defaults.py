"""The default tolerances of ``regression/`` held against the table in docs/ci.md (parsed
here, so code and doc cannot drift apart), each at its exact limit, and what counts as an
improvement."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from constraint_lab.gradients import METHODS
from constraint_lab.regression import tolerances as tol
from constraint_lab.regression.compare import compare_entry

DOC = Path(__file__).resolve().parents[2] / "docs" / "ci.md"


def documented() -> dict[tuple[str, str], dict]:
    """``(section, metric) -> {scale, better, default}`` from the "a regression is" table."""
    lines = DOC.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| metric |") and "a regression is" in line)
    out = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        names, section, scale, rule, default = [c.strip() for c in line.strip("|").split("|")]
        if scale == "state":
            continue
        if "now >" in rule:
            better = tol.LOWER
        elif "now <" in rule:
            better = tol.HIGHER
        else:
            raise AssertionError(f"docs/ci.md: cannot read the rule {rule!r}")
        values = {k: float(v) for k, v in re.findall(r"(factor|floor|slack) ([0-9.e+-]+)", default)}
        for name in re.findall(r"`(\w+)`", names):
            assert (section, name) not in out, f"docs/ci.md lists {section}.{name} twice"
            out[(section, name)] = {"scale": scale, "better": better, "default": values}
    return out


DOCUMENTED = documented()


def test_the_table_lists_every_baselined_metric_and_nothing_else():
    assert set(DOCUMENTED) == {(m.section, m.name) for m in tol.METRICS}
    assert len(DOCUMENTED) == 11


@pytest.mark.parametrize("metric", tol.METRICS, ids=lambda m: f"{m.section}.{m.name}")
def test_default_matches_the_documented_one(metric):
    doc = DOCUMENTED[(metric.section, metric.name)]
    assert metric.scale == doc["scale"]
    assert metric.better == doc["better"]
    assert dict(metric.default) == doc["default"]
    # what resolve gives with no baseline table at all, and the table a new baseline stores
    for method in METHODS.fd if metric.section == "gradient" else tuple(METHODS):
        t = tol.resolve(f"{metric.section}.{method}.{metric.name}", [])
        got = {"factor": t.factor, "floor": t.floor} if t.scale == tol.LOG else {"slack": t.slack}
        assert got == doc["default"], method
        assert not t.ignore
    assert tol.default_table()[metric.key] == doc["default"]


def test_the_documented_noise_floors_are_the_named_constants():
    assert DOCUMENTED[("gradient", "median_error")]["default"]["floor"] == tol.ERROR_FLOOR == 1e-14
    assert DOCUMENTED[("convergence", "final_residual")]["default"]["floor"] == tol.RESIDUAL_FLOOR == 2e-11


def above(x: float) -> float:
    return math.nextafter(x, math.inf)


def below(x: float) -> float:
    return math.nextafter(x, -math.inf)


@pytest.mark.parametrize("metric", tol.METRICS, ids=lambda m: f"{m.section}.{m.name}")
def test_exactly_at_the_limit_passes_one_ulp_beyond_fails(metric):
    t = tol.resolve(f"{metric.section}.central.{metric.name}", [])
    doc = DOCUMENTED[(metric.section, metric.name)]["default"]
    if metric.scale == tol.LOG:
        for base in (1e-9, 0.0, doc["floor"] / 100):  # above the floor, zero, under it
            limit = doc["factor"] * max(base, doc["floor"])
            assert t.limit(base) == limit
            assert not t.regressed(base, limit) and t.regressed(base, above(limit)), base
            assert not t.regressed(base, 0.0)
    else:
        base = 3.0 if metric.name in ("iterations", "evaluations", "nonfinite") else 0.5
        if metric.better == tol.LOWER:
            limit = base + doc["slack"]
            worse = above(limit)
        else:
            limit = base - doc["slack"]
            worse = below(limit)
        assert t.limit(base) == limit
        assert not t.regressed(base, limit)
        assert t.regressed(base, worse)
        # integers: the slack-0 metrics fail on one more, iterations on two more
        if metric.name in ("evaluations", "nonfinite"):
            assert not t.regressed(3, 3) and t.regressed(3, 4) and not t.regressed(3, 2)
        if metric.name == "iterations":
            assert not t.regressed(3, 4) and t.regressed(3, 5)


def improved(metric: tol.Metric, base, now) -> bool:
    path = f"{metric.section}.central.{metric.name}"
    [f] = compare_entry(
        "c",
        2,
        {metric.section: {"central": {metric.name: base}}},
        {metric.section: {"central": {metric.name: now}}},
        lambda p: tol.resolve(p, []),
    )
    assert f.metric == path and not f.regressed
    return f.improved


@pytest.mark.parametrize("metric", tol.METRICS, ids=lambda m: f"{m.section}.{m.name}")
def test_an_improvement_is_the_mirror_image_of_a_regression(metric):
    doc = DOCUMENTED[(metric.section, metric.name)]["default"]
    if metric.scale == tol.LOG:
        base = 1e-8
        gain = base / doc["factor"]
        assert not improved(metric, base, gain)  # exactly a factor better: not beyond it
        assert improved(metric, base, below(gain))
        # below the floor nothing is a gain: both numbers are noise
        assert not improved(metric, doc["floor"], 0.0)
        assert not improved(metric, base, base)
    elif doc["slack"] == 0:
        # evaluations, nonfinite: integers compared with no slack are never flagged as gains
        # (any drop is a change of the constraint or the method: re-baseline when meant)
        assert not improved(metric, 5, 4) and not improved(metric, 5, 0)
    else:
        base = 10.0 if metric.name == "iterations" else 0.5
        s = doc["slack"] if metric.better == tol.HIGHER else -doc["slack"]
        assert not improved(metric, base, base + 0.99 * s)  # within the slack: noise
        assert improved(metric, base, base + 1.01 * s)
        assert not improved(metric, base, base)
    if metric.name == "iterations":
        assert not improved(metric, 3, 2) and improved(metric, 3, 1)  # one fewer is noise


def test_a_missing_value_counts_only_for_the_non_optional_metrics():
    for metric in tol.METRICS:
        t = tol.resolve(f"{metric.section}.central.{metric.name}", [])
        assert t.regressed(1.0, None) is (not metric.optional)
        assert t.regressed(1.0, float("nan")) is (not metric.optional)
    optional = {(m.section, m.name) for m in tol.METRICS if m.optional}
    assert optional == {("gradient", "order"), ("convergence", "order"), ("convergence", "coupled_rate")}


def test_the_defaults_table_names_shared_metrics_by_section():
    # "order" is in both sections: its keys carry the section, every other key is the bare name
    assert set(tol.default_table()) == {
        "median_error",
        "max_error",
        "best_error",
        "gradient.*.order",
        "evaluations",
        "nonfinite",
        "iterations",
        "converged",
        "convergence.*.order",
        "final_residual",
        "coupled_rate",
        # the numeric diagnostic findings' factors, beside the metrics
        "singular_configurations",
        "conditioning_growth",
        "rank_deficient",
    }


def test_a_bare_tolerance_has_no_floor_and_no_slack():
    assert tol.Tolerance(tol.LOG, tol.LOWER).limit(0.0) == 0.0
    assert tol.Tolerance(tol.LOG, tol.LOWER).limit(1e-9) == 1e-8
    assert tol.Tolerance(tol.LINEAR, tol.LOWER).limit(3.0) == 3.0
    assert tol.Tolerance(tol.LINEAR, tol.HIGHER).limit(3.0) == 3.0
    bare = tol.Tolerance(tol.LOG, tol.LOWER)
    assert bare.regressed(1e-9, None) and not bare.ignore  # not optional unless said so
    # tolerances and metrics are values: shared by every lookup, so they cannot be changed
    with pytest.raises(AttributeError):
        bare.factor = 100.0
    with pytest.raises(AttributeError):
        tol.METRICS[0].default = {"factor": 1.0}


def test_ignore_does_not_skip_checking_the_other_fields():
    with pytest.raises(ValueError, match="'max_error'.factor must be at least 1, got 0.5"):
        tol.validate_table({"max_error": {"ignore": True, "factor": 0.5}}, "baseline.json")
    with pytest.raises(ValueError, match="'iterations'.slack must be at least 0, got -1"):
        tol.validate_table({"iterations": {"ignore": False, "slack": -1}}, "baseline.json")
    assert tol.validate_table({"max_error": {"ignore": True, "factor": 2}}, "b") == {
        "max_error": {"ignore": True, "factor": 2}
    }


def test_the_smallest_allowed_factor_and_slack_are_accepted():
    # factor 1 (no worse at all) and slack 0 are the documented minimums, and allowed
    table = {"max_error": {"factor": 1}, "iterations": {"slack": 0}, "median_error": {"floor": 0}}
    assert tol.validate_table(table, "b") == table
    with pytest.raises(ValueError, match="'max_error'.factor must be at least 1, got 0.999"):
        tol.validate_table({"max_error": {"factor": 0.999}}, "b")
    with pytest.raises(ValueError, match="'median_error'.floor must be at least 0"):
        tol.validate_table({"median_error": {"floor": -1e-20}}, "b")


def test_metric_paths_have_exactly_three_parts():
    assert tol.metric_of("gradient.central.median_error").name == "median_error"
    assert tol.metric_of("gradient.median_error") is None
    assert tol.metric_of("gradient.central.median_error.x") is None
    with pytest.raises(KeyError, match="is not a baselined metric"):
        tol.resolve("gradient.median_error", [])


@pytest.mark.parametrize(
    "table,want",
    [
        # more components win, whatever order the table lists them in
        ({"central.max_error": {"factor": 50}, "max_error": {"factor": 20}}, 50),
        ({"max_error": {"factor": 20}, "central.max_error": {"factor": 50}}, 50),
        ({"gradient.central.max_error": {"factor": 70}, "max_error": {"factor": 20}}, 70),
        ({"gradient.central.max_error": {"factor": 70}, "central.max_error": {"factor": 50}}, 70),
        # the same number of components: fewer wildcards win
        ({"gradient.central.max_error": {"factor": 70}, "gradient.*.max_error": {"factor": 30}}, 70),
        ({"gradient.*.max_error": {"factor": 30}, "*.*.max_error": {"factor": 40}}, 30),
        ({"*.*.max_error": {"factor": 40}, "gradient.*.max_error": {"factor": 30}}, 30),
    ],
)
def test_the_more_specific_key_wins_in_any_order(table, want):
    assert tol.resolve("gradient.central.max_error", [table]).factor == want


def documented_findings() -> dict[str, dict]:
    """``finding -> {kind, default}`` from docs/ci.md's "| finding | kind |" table."""
    lines = DOC.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| finding | kind |"))
    out = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        name, kind, _, default = [c.strip() for c in line.strip("|").split("|")]
        factor = re.findall(r"factor ([0-9.]+)", default)
        out[name.strip("`")] = {"kind": kind, "default": {"factor": float(factor[0])} if factor else {}}
    return out


def test_the_findings_table_is_the_findings_of_the_code():
    doc = documented_findings()
    assert list(doc) == [f.name for f in tol.FINDINGS]
    for f in tol.FINDINGS:
        assert doc[f.name] == {"kind": f.kind, "default": dict(f.default)}, f.name
        t = tol.resolve_finding(f.name, [])
        assert not t.ignore and t.factor == f.default.get("factor", 1.0)
        if f.default:
            assert tol.default_table()[f.name] == dict(f.default)
    # and the report's findings object has exactly these keys
    from constraint_lab.harness.diagnostics import no_findings

    assert set(no_findings()) == set(doc)
