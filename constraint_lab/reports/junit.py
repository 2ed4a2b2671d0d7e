"""The report as JUnit XML: one testcase per constraint and dimension.

A testcase fails when its entry failed (the error function raised, returned NaN/inf or the
wrong shape, ...); its metrics and warnings go to ``<system-out>``, so CI test views show
them.  Accuracy thresholds and regressions are ``check``'s business (baselines).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from ..harness.schema import Document, Entry
from ..text import xml_tree
from .summary import headers, summary_row, verdict

SUITE = "constraint_lab.report"


def testcase_name(entry: Entry) -> str:
    """``distance[2D]``."""
    return f"{entry['name']}[{entry['dim']}D]"


def render(doc: Document) -> str:
    entries = doc["constraints"]
    failures = sum(e["status"] != "ok" for e in entries)
    total = sum(float(e.get("seconds") or 0.0) for e in entries)
    root = ET.Element(
        "testsuites",
        name="constraint-lab report",
        tests=str(len(entries)),
        failures=str(failures),
        errors="0",
        time=f"{total:.3f}",
    )
    suite = ET.SubElement(
        root,
        "testsuite",
        name=SUITE,
        tests=str(len(entries)),
        failures=str(failures),
        errors="0",
        skipped="0",
        time=f"{total:.3f}",
    )
    props = ET.SubElement(suite, "properties")
    for k, v in doc["settings"].items():
        ET.SubElement(props, "property", name=k, value="declared" if v is None else str(v))
    for e in entries:
        case = ET.SubElement(
            suite,
            "testcase",
            classname=f"{SUITE}.{e['name']}",
            name=testcase_name(e),
            time=f"{float(e.get('seconds') or 0.0):.3f}",
        )
        if e["status"] != "ok":
            fail = ET.SubElement(case, "failure", message=str(e["failure"]), type="ConstraintError")
            fail.text = str(e["failure"])
            continue
        lines = [f"{h}: {c}" for h, c in zip(headers(), summary_row(e))]
        lines += [f"warning: {w}" for w in e["warnings"]]
        ET.SubElement(case, "system-out").text = "\n".join(lines)
    ET.SubElement(suite, "system-out").text = verdict(doc)
    xml_tree(root)  # messages come from user code: only characters XML 1.0 allows
    ET.indent(root)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
