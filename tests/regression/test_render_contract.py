"""The renderings of a comparison against their docstrings and docs/ci.md: the diff table and
its notes, the lists of entries that could not be compared, the re-baseline advice, the
verdict, Markdown and JUnit XML.  Comparisons are built by hand (public dataclasses), so each
test states exactly what it renders."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from constraint_lab.regression import render
from constraint_lab.regression.compare import Comparison, Finding

METRIC = "gradient.central.median_error"


def _bad(name="spring", dim=2, metric=METRIC, now=3e-9, note=""):
    return Finding(name, dim, metric, 1e-10, now, "<= 1e-09", True, note=note)


def _good(name="rod", dim=2, metric=METRIC, improved=False):
    return Finding(name, dim, metric, 1e-10, 1e-10 if not improved else 1e-14, "<= 1e-09", False, improved=improved)


# -- findings_table, entry_list -------------------------------------------------------------


def test_findings_table_has_a_note_line_per_finding_with_a_note_in_order():
    out = render.findings_table([_bad("a", note="first"), _bad("b"), _bad("c", 3, note="third")])
    lines = out.splitlines()
    assert len(lines) == 2 + 3 + 2
    assert lines[-2:] == [f"  a (dim 2) {METRIC}: first", f"  c (dim 3) {METRIC}: third"]
    assert out.endswith("third\n")


def test_findings_table_without_notes_is_the_table_alone():
    out = render.findings_table([_bad()])
    assert len(out.splitlines()) == 3 and out.endswith("\n") and not out.endswith("\n\n")


def test_a_note_with_escape_sequences_is_shown_escaped():
    out = render.findings_table([_bad(note="boom\x1b[2J\nnext")])
    assert "\x1b" not in out
    assert out.splitlines()[-1].startswith(f"  spring (dim 2) {METRIC}: boom")
    assert len(out.splitlines()) == 4  # the note's newline escaped: one line


def test_entry_list():
    assert render.entry_list([]) == ""
    assert render.entry_list([("spring", 2), ("branchy", None), ("rod", 3)]) == "spring (dim 2), branchy, rod (dim 3)"


# -- text -------------------------------------------------------------------------------------


def test_text_of_a_clean_check_is_the_verdict_alone():
    result = Comparison(findings=[_good()], compared=[("rod", 2)])
    assert render.text(result) == "no regressions in 1 constraint\n"


def test_text_shows_regressions_only_unless_verbose():
    result = Comparison(findings=[_good(), _bad()], compared=[("rod", 2), ("spring", 2)])
    quiet = render.text(result).splitlines()
    assert [line.split()[0] for line in quiet[2:-1]] == ["spring"]
    loud = render.text(result, verbose=True).splitlines()
    assert [line.split()[0] for line in loud[2:-1]] == ["rod", "spring"]
    assert quiet[-1] == loud[-1] == "1 regression in 2 constraints"


def test_text_verbose_with_no_regressions_shows_the_table():
    result = Comparison(findings=[_good()], compared=[("rod", 2)])
    assert render.text(result, verbose=True).splitlines()[0].split() == list(render.HEADERS)


def test_text_missing_names_the_baseline_path_or_PATH():
    result = Comparison(compared=[("rod", 2)], missing=[("new", 2), ("newer", None)])
    line = render.text(result).splitlines()[0]
    assert line == (
        "missing from the baseline: new (dim 2), newer (add them with 'constraint-lab baseline PATH NAMES')"
    )
    result.baseline_path = "tests/accuracy.json"
    assert "'constraint-lab baseline tests/accuracy.json NAMES'" in render.text(result)


def test_text_unused_entries_are_listed():
    result = Comparison(compared=[("rod", 2)], unused=[("old_spring", 2)])
    lines = render.text(result).splitlines()
    assert lines[0].startswith(
        "baseline entries with no constraint: old_spring (dim 2) (the constraint was removed or renamed"
    )
    assert lines[-1].startswith("no regressions in 1 constraint; ")
    assert "check failed" in lines[-1]


def test_text_names_the_entries_whose_reference_changed():
    result = Comparison(compared=[("rod", 2)], reference_changed=[("rod", 2, "symbolic", None)])
    lines = render.text(result).splitlines()
    assert lines[0] == (
        "rod (dim 2) was baselined against the reference symbolic and is now "
        "measured against —: its errors are not comparable"
    )
    result.reference_changed = [("rod", 3, None, "extrapolated")]
    assert (
        render.text(result)
        .splitlines()[0]
        .startswith("rod (dim 3) was baselined against the reference — and is now measured against extrapolated")
    )


@pytest.mark.parametrize("n, phrase", [(1, "1 metric is better"), (2, "2 metrics are better")])
def test_text_advises_rebaselining_an_improvement_counted(n, phrase):
    findings = [_good(metric=f"m{i}", improved=True) for i in range(n)]
    result = Comparison(findings=findings, compared=[("rod", 2)])
    lines = render.text(result).splitlines()
    assert lines == [
        f"{phrase} than the baseline by more than the tolerance; re-baseline to lock the gain in",
        "no regressions in 1 constraint",
    ]
    assert "re-baseline" not in render.text(result, verbose=True)


def test_text_does_not_advise_rebaselining_when_the_reference_changed_or_something_regressed():
    gain = _good(improved=True)
    changed = Comparison(
        findings=[gain], compared=[("rod", 2)], reference_changed=[("rod", 2, "symbolic", "extrapolated")]
    )
    assert "re-baseline to lock" not in render.text(changed)
    regressed = Comparison(findings=[gain, _bad()], compared=[("rod", 2), ("spring", 2)])
    assert "re-baseline to lock" not in render.text(regressed)


def test_text_verdict_is_last_and_follows_strict():
    result = Comparison(compared=[("rod", 2)], missing=[("new", 2)])
    assert render.text(result).splitlines()[-1] == result.verdict(False)
    assert render.text(result, strict=True).splitlines()[-1] == result.verdict(True)
    assert result.verdict(True) != result.verdict(False)
    assert render.text(result, verbose=True, strict=True).splitlines()[-1] == result.verdict(True)


def test_text_escapes_control_characters_but_keeps_its_lines():
    result = Comparison(compared=[("rod", 2)], missing=[("new", 2)], baseline_path="b\x1b[31m.json")
    out = render.text(result)
    assert "\x1b" not in out and len(out.splitlines()) == 2 and out.endswith("\n")


def test_text_options_are_keyword_only():
    with pytest.raises(TypeError):
        render.text(Comparison(), True)


# -- markdown ---------------------------------------------------------------------------------


def test_markdown_of_a_clean_check():
    result = Comparison(findings=[_good()], compared=[("rod", 2)])
    assert render.markdown(result) == (
        "## constraint_lab check\n\n:white_check_mark: no regressions in 1 constraint\n\n"
    )


def test_markdown_icon_and_verdict_follow_strict():
    result = Comparison(compared=[("rod", 2)], missing=[("new", None)], baseline_path="b.json")
    assert render.markdown(result).splitlines()[2] == f":white_check_mark: {result.verdict(False)}"
    strict = render.markdown(result, strict=True)
    assert strict.splitlines()[0] == "## constraint_lab check against `b.json`"
    assert strict.splitlines()[2] == f":x: {result.verdict(True)}"
    assert "Missing from the baseline: new" in strict


def test_markdown_table_notes_and_unused():
    result = Comparison(
        findings=[_bad(note="it *raised*"), _bad("rod"), _good("ok")],
        compared=[("spring", 2), ("rod", 2), ("ok", 2)],
        unused=[("old", 3)],
    )
    md = render.markdown(result)
    assert md.splitlines()[2].startswith(":x: 2 regressions in 3 constraints")
    assert f"| spring | 2 | `{METRIC}` | 1e-10 | 3e-09 | <= 1e-09 |" in md
    assert f"| rod | 2 | `{METRIC}` | 1e-10 | 3e-09 | <= 1e-09 |" in md
    assert "| ok |" not in md
    notes = [line for line in md.splitlines() if line.startswith("- ")]
    assert notes == [f"- **spring** (dim 2) `{METRIC}`: it \\*raised\\*"]
    assert "Baseline entries with no constraint: old (dim 3)" in md
    assert md.endswith("old (dim 3)\n\n")


def test_markdown_strict_is_keyword_only():
    with pytest.raises(TypeError):
        render.markdown(Comparison(), True)


# -- junit ------------------------------------------------------------------------------------


def _suite(xml):
    assert xml.startswith("<?xml") and xml.endswith("\n")
    root = ET.fromstring(xml)
    assert root.tag == "testsuites"
    return root.find("testsuite")


def _cases(suite):
    return {c.get("name"): c for c in suite.iter("testcase")}


def test_junit_failure_lists_every_regressed_metric_of_the_entry():
    bad = [_bad(metric="m.a", now=3e-9), _bad(metric="m.b", now=5e-9, note="why")]
    result = Comparison(findings=bad + [_good()], compared=[("spring", 2), ("rod", 2)])
    suite = _suite(render.junit(result))
    assert suite.get("name") == "constraint_lab.check"
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors"), suite.get("skipped")) == (
        "2",
        "1",
        "0",
        "0",
    )
    cases = _cases(suite)
    assert {c.get("classname") for c in cases.values()} == {"constraint_lab.check"}
    failure = cases["test_constraint[spring-2]"].find("failure")
    assert failure.get("message") == "m.a 3e-09 (allowed <= 1e-09); m.b 5e-09 (allowed <= 1e-09)"
    assert failure.text.strip() == render.findings_table(bad).strip()
    assert list(cases["test_constraint[rod-2]"]) == []


def test_junit_suite_name():
    result = Comparison(compared=[("rod", 2)])
    suite = _suite(render.junit(result, suite="accuracy"))
    assert suite.get("name") == "accuracy"
    assert _cases(suite)["test_constraint[rod-2]"].get("classname") == "accuracy"


def test_junit_missing_entries_are_skipped_unless_strict():
    result = Comparison(compared=[("rod", 2)], missing=[("new", 2), ("newer", None)])
    suite = _suite(render.junit(result))
    cases = _cases(suite)
    assert set(cases) == {"test_constraint[rod-2]", "test_constraint[new-2]", "test_constraint[newer-?]"}
    assert cases["test_constraint[newer-?]"].find("skipped").get("message") == "no baseline entry"
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("3", "0", "2")
    strict = _suite(render.junit(result, strict=True))
    assert _cases(strict)["test_constraint[new-2]"].find("failure").get("message") == "no baseline entry"
    assert (strict.get("tests"), strict.get("failures"), strict.get("skipped")) == ("3", "2", "0")


def test_junit_unused_entries_fail_unless_a_subset_was_checked():
    whole = Comparison(compared=[("rod", 2)], unused=[("old", 2)])
    suite = _suite(render.junit(whole))
    failure = _cases(suite)["test_constraint[old-2]"].find("failure")
    assert failure.get("message") == "baseline entry with no constraint"
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("2", "1", "0")
    subset = Comparison(compared=[("rod", 2)], unused=[("old", 2)], subset=True)
    suite = _suite(render.junit(subset))
    assert _cases(suite)["test_constraint[old-2]"].find("skipped") is not None
    assert (suite.get("failures"), suite.get("skipped")) == ("0", "1")
    suite = _suite(render.junit(subset, strict=True))
    assert (suite.get("failures"), suite.get("skipped")) == ("1", "0")


def test_junit_of_notes_with_characters_xml_refuses_parses():
    result = Comparison(findings=[_bad(note="nul\x00 and \x1b")], compared=[("spring", 2)])
    suite = _suite(render.junit(result))
    assert "nul" in _cases(suite)["test_constraint[spring-2]"].find("failure").text


def test_junit_options_are_keyword_only():
    with pytest.raises(TypeError):
        render.junit(Comparison(), True)
