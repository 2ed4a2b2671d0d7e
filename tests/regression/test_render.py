"""Renderings of a comparison: the diff table, Markdown and JUnit XML."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from constraint_lab.regression import render
from constraint_lab.regression.baseline import from_report
from constraint_lab.regression.compare import compare


def _regressed(make_entry, make_report):
    base = from_report(make_report(make_entry("spring", median=1e-15), make_entry("rod")))
    base.path = "tests/b.json"
    now = make_report(make_entry("spring", median=1e-11), make_entry("rod"), make_entry("new"))
    return compare(base, now, unmeasured=[])


def test_text_has_the_table_lists_and_verdict_last(make_entry, make_report):
    out = render.text(_regressed(make_entry, make_report))
    lines = out.splitlines()
    assert lines[0].split() == ["constraint", "dim", "metric", "baseline", "now", "allowed"]
    row = next(line for line in lines if "gradient.central.median_error" in line)
    assert row.split() == ["spring", "2", "gradient.central.median_error", "1e-15", "1e-11", "<=", "1e-13"]
    assert "missing from the baseline: new (dim 2)" in out
    assert "'constraint-lab baseline tests/b.json NAMES'" in out
    assert lines[-1].endswith("regressions in 2 constraints; 1 entry missing from the baseline")
    assert "rod" not in out.split("missing")[0]  # only regressions are tabulated


def test_verbose_shows_every_comparison(make_entry, make_report):
    result = _regressed(make_entry, make_report)
    out = render.text(result, verbose=True)
    assert sum(1 for line in out.splitlines() if line.startswith("rod ")) == len(
        [f for f in result.findings if f.constraint == "rod"]
    )


def test_failure_note_is_printed_under_the_table(make_entry, make_report):
    base = from_report(make_report(make_entry()))
    out = render.text(compare(base, make_report(make_entry(status="failed"))))
    assert "spring (dim 2) status: it raised" in out


def test_markdown(make_entry, make_report):
    md = render.markdown(_regressed(make_entry, make_report))
    assert md.startswith("## constraint_lab check against `tests/b.json`")
    assert ":x:" in md and "| constraint | dim | metric | baseline | now | allowed |" in md
    assert "| spring | 2 | `gradient.central.median_error` | 1e-15 | 1e-11 | <= 1e-13 |" in md
    assert "Missing from the baseline: new (dim 2)" in md
    ok = render.markdown(compare(from_report(make_report()), make_report()))
    assert ":white_check_mark: no regressions in 1 constraint" in ok and "|" not in ok


def test_junit_parses_with_a_testcase_per_entry(make_entry, make_report):
    result = _regressed(make_entry, make_report)
    root = ET.fromstring(render.junit(result))
    suite = root.find("testsuite")
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert set(cases) == {"test_constraint[spring-2]", "test_constraint[rod-2]", "test_constraint[new-2]"}
    assert cases["test_constraint[spring-2]"].find("failure") is not None
    assert "gradient.central.median_error" in cases["test_constraint[spring-2]"].find("failure").get("message")
    assert cases["test_constraint[rod-2]"].find("failure") is None
    assert cases["test_constraint[new-2]"].find("skipped") is not None
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("3", "1", "1")
    strict = ET.fromstring(render.junit(result, strict=True)).find("testsuite")
    assert strict.get("failures") == "2" and strict.get("skipped") == "0"
