"""A :class:`~.compare.Comparison` as a terminal diff table, Markdown, or JUnit XML.

The same table serves ``check`` and the pytest plugin's failures, so a CI log reads the same
whichever ran: constraint, dim, metric, baseline, now, allowed.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence

from ..reports.formatting import format_number, markdown_table, render_table
from ..text import markdown_code, markdown_text, printable, xml_tree
from .compare import Comparison, Finding

HEADERS = ("constraint", "dim", "metric", "baseline", "now", "allowed")


def _cells(f: Finding) -> list:
    return [f.constraint, f.dim, f.metric, format_number(f.baseline), format_number(f.now), f.allowed]


def findings_table(findings: Sequence[Finding]) -> str:
    """The diff table, with each finding's note (a failure reason) on a line below it.

    >>> print(findings_table([Finding("spring", 2, "gradient.central.median_error",
    ...                               1e-10, 3e-9, "<= 1e-09", True)]), end="")
    constraint  dim  metric                         baseline  now    allowed
    ----------  ---  -----------------------------  --------  -----  --------
    spring        2  gradient.central.median_error  1e-10     3e-09  <= 1e-09
    """
    text = render_table(HEADERS, [_cells(f) for f in findings])
    notes = [f"  {f.constraint} (dim {f.dim}) {f.metric}: {printable(f.note)}" for f in findings if f.note]
    return text + "".join(n + "\n" for n in notes)


def entry_list(items: Iterable[tuple[str, int | None]]) -> str:
    """``spring (dim 2), branchy`` (a None dim: the constraint as a whole)."""
    return ", ".join(name if dim is None else f"{name} (dim {dim})" for name, dim in items)


def text(result: Comparison, *, verbose: bool = False, strict: bool = False) -> str:
    """What ``check`` prints: the regressions (every comparison when ``verbose``), the
    entries that could not be compared, and the verdict last (saying why the check failed
    when that is not a regression)."""
    out = []
    shown = result.findings if verbose else result.regressions
    if shown:
        out.append(findings_table(shown))
    if result.missing:
        out.append(
            f"missing from the baseline: {entry_list(result.missing)} (add them with "
            f"'constraint-lab baseline {result.baseline_path or 'PATH'} NAMES')\n"
        )
    if result.unused:
        out.append(
            f"baseline entries with no constraint: {entry_list(result.unused)} (the "
            "constraint was removed or renamed, lost that dimension, or its plugin no longer "
            "loads)\n"
        )
        if result.discovery:
            out.append(result.discovery + "\n")
    out += [note + "\n" for note in result.notes]
    for name, dim, was, now in result.reference_changed:
        out.append(
            f"{name} (dim {dim}) was baselined against the reference {was or '—'} and is now "
            f"measured against {now or '—'}: its errors are not comparable\n"
        )
    if result.advise_rebaseline and not verbose:
        n = len(result.improvements)
        out.append(
            f"{n} metric{'s are' if n > 1 else ' is'} better than the baseline by more than "
            "the tolerance; re-baseline to lock the gain in\n"
        )
    out.append(result.verdict(strict) + "\n")
    return printable("".join(out), newlines=True)  # paths and notes may hold escape sequences


def markdown(result: Comparison, *, strict: bool = False) -> str:
    """A GitHub-flavoured Markdown section (for ``$GITHUB_STEP_SUMMARY``)."""
    icon = ":white_check_mark:" if result.ok(strict) else ":x:"
    where = f" against {markdown_code(result.baseline_path)}" if result.baseline_path else ""
    lines = [f"## constraint_lab check{where}", "", f"{icon} {result.verdict(strict)}", ""]
    if result.regressions:
        rows = []
        for f in result.regressions:
            cells = [str(c) for c in _cells(f)]
            cells[2] = f"`{f.metric}`"
            rows.append(cells)
        lines.append(markdown_table(HEADERS, rows))
        lines += [
            f"- **{markdown_text(f.constraint)}** (dim {f.dim}) `{f.metric}`: {markdown_text(f.note)}"
            for f in result.regressions
            if f.note
        ]
    if result.missing:
        lines += [f"Missing from the baseline: {markdown_text(entry_list(result.missing))}", ""]
    if result.unused:
        lines += [f"Baseline entries with no constraint: {markdown_text(entry_list(result.unused))}", ""]
        if result.discovery:
            lines += [markdown_text(result.discovery), ""]
    lines += [f"> {markdown_text(note)}\n" for note in result.notes]
    return "\n".join(lines).rstrip("\n") + "\n\n"


def junit(result: Comparison, *, strict: bool = False, suite: str = "constraint_lab.check") -> str:
    """JUnit XML: a testcase per compared entry (failed when it regressed), and a skipped one
    per missing or unused entry -- failed when ``strict``, and for an unused entry also when the
    check covered the whole registry (its constraint is gone)."""
    root = ET.Element("testsuites")
    ts = ET.SubElement(root, "testsuite", name=suite)
    failures = skipped = tests = 0
    by_entry = result.regressed_entries()
    for name, dim in result.compared:
        tests += 1
        case = ET.SubElement(ts, "testcase", classname=suite, name=f"test_constraint[{name}-{dim}]")
        bad = by_entry.get((name, dim))
        if bad:
            failures += 1
            message = "; ".join(f"{f.metric} {format_number(f.now)} (allowed {f.allowed})" for f in bad)
            ET.SubElement(case, "failure", message=message).text = findings_table(bad)
    for items, why, fails in (
        (result.missing, "no baseline entry", strict),
        (result.unused, "baseline entry with no constraint", strict or not result.subset),
    ):
        for name, maybe_dim in items:  # a missing entry may have no dimension
            tests += 1
            shown_dim = "?" if maybe_dim is None else maybe_dim
            case = ET.SubElement(ts, "testcase", classname=suite, name=f"test_constraint[{name}-{shown_dim}]")
            if fails:
                failures += 1
                ET.SubElement(case, "failure", message=why)
            else:
                skipped += 1
                ET.SubElement(case, "skipped", message=why)
    ts.set("tests", str(tests))
    ts.set("failures", str(failures))
    ts.set("errors", "0")
    ts.set("skipped", str(skipped))
    xml_tree(root)  # notes come from user code: only characters XML 1.0 allows
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"
