"""Terminal, Markdown, HTML, JUnit and JSON renderings of one report."""

import base64
import io
import json
import re
import xml.etree.ElementTree as ET

from constraint_lab.reports import html, json_report, junit, markdown, terminal
from constraint_lab.reports.summary import headers


def _entries(doc):
    return [(e["name"], e["dim"]) for e in doc["constraints"]]


def test_terminal_table_has_a_row_per_entry_and_lists_failures(doc):
    text = terminal.render(doc)
    lines = text.splitlines()
    assert lines[2].split()[:3] == ["constraint", "dim", "reference"]
    for name, dim in _entries(doc):
        assert any(re.match(rf"{name}\s+{dim}\s", line) for line in lines), (name, dim)
    assert "npnorm      2    extrapolated (FD)" in text
    assert "raiser 2D: FAILED: constraint 'raiser': the error function raised RuntimeError: boom" in text
    warned = sum(len(e["warnings"]) for e in doc["constraints"] if e["status"] == "ok")
    assert lines[-1] == f"6 entries, 2 failed, {warned} warnings"


def test_terminal_marks_the_fd_reference_and_shows_iterations_fd_vs_exact(doc):
    text = terminal.render(doc)
    row = next(l for l in text.splitlines() if l.startswith("npnorm") and " 2 " in l)
    assert "(ref)" in row
    row = next(l for l in text.splitlines() if l.startswith("distance") and " 3 " in l)
    assert re.search(r"\s\d+/\d+\s", row)  # iterations central/exact


class _Stream(io.StringIO):
    def __init__(self, tty):
        super().__init__()
        self._tty = tty

    def isatty(self):
        return self._tty


def test_progress_bar_draws_only_on_a_terminal():
    quiet = _Stream(False)
    bar = terminal.ProgressBar(quiet)
    bar(0, 2, "distance 2D")
    bar(2, 2, "")
    assert quiet.getvalue() == ""
    tty = _Stream(True)
    bar = terminal.ProgressBar(tty)
    bar(1, 2, "distance 3D")
    assert "1/2 distance 3D" in tty.getvalue() and "#" in tty.getvalue()
    bar(2, 2, "")
    assert tty.getvalue().endswith("\r\033[K")


def test_markdown_has_a_table_and_the_warnings(doc):
    md = markdown.render(doc)
    rows = [l for l in md.splitlines() if l.startswith("|")]
    assert rows[0] == "| " + " | ".join(headers()) + " |"
    assert set(rows[1]) <= set("|-:")
    assert len(rows) == 2 + len(doc["constraints"])
    assert "- **raiser 2D**: FAILED:" in md
    assert md.startswith("## constraint_lab report")


def test_step_summary_is_appended_not_overwritten(doc, tmp_path):
    summary = tmp_path / "summary.md"
    summary.write_text("# earlier step\n")
    md = markdown.render(doc)
    assert markdown.append_step_summary(md, {"GITHUB_STEP_SUMMARY": str(summary)}) == str(summary)
    text = summary.read_text()
    assert text.startswith("# earlier step\n") and text.endswith(md)
    assert markdown.append_step_summary(md, {}) is None


def test_html_is_self_contained_with_a_plot_per_measured_entry(doc):
    page = html.render(doc)
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    images = re.findall(r'<img [^>]*src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    ok = [e for e in doc["constraints"] if e["status"] == "ok"]
    assert len(images) == len(ok)
    for data in images:
        assert base64.b64decode(data)[:8] == b"\x89PNG\r\n\x1a\n"
    # nothing fetched from elsewhere, and no link that works only on the machine that wrote
    # it: the package declares no documentation URL, so docs/report.md is named, not linked
    assert not re.search(r'src="(?!data:)', page)
    assert not re.findall(r'href="([^"#][^"]*)"', page)
    assert "file:" not in page and "http://" not in page and "https://" not in page
    assert "<code>docs/report.md</code> (in the constraint_lab sources) defines every metric" in page
    assert 'class="failed">FAILED: constraint &#x27;raiser&#x27;' in page
    assert "extrapolated (FD, labeled: not traceable)" in page


def test_plot_has_three_panels_worth_of_content(doc):
    from constraint_lab.reports import plots

    png = plots.entry_figure(doc["constraints"][0], tolerance=1e-10)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000


def test_junit_has_a_testcase_per_constraint_and_dimension(doc):
    root = ET.fromstring(junit.render(doc))
    suite = root.find("testsuite")
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == [f"{n}[{d}D]" for n, d in _entries(doc)]
    failed = [c for c in cases if c.find("failure") is not None]
    assert [c.get("name") for c in failed] == ["raiser[2D]", "raiser[3D]"]
    assert suite.get("tests") == str(len(cases)) and suite.get("failures") == "2"
    assert "boom" in failed[0].find("failure").get("message")
    ok = next(c for c in cases if c.get("name") == "distance[2D]")
    assert "central:" in ok.find("system-out").text


def test_json_round_trips_and_has_the_contract_keys(doc):
    text = json_report.dumps(doc)
    again = json.loads(text)
    assert json_report.check_document(again) == []
    assert json_report.dumps(again) == text  # deterministic, floats round-trip
    broken = json.loads(text)
    del broken["constraints"][0]["gradient"]["central"]["order"]
    del broken["constraints"][0]["warnings"]
    assert json_report.check_document(broken) == [
        "distance 2D: missing warnings",
        "distance 2D: missing gradient.central.order",
    ]


def test_a_declared_documentation_url_is_the_one_link(doc, monkeypatch):
    from constraint_lab.reports import summary

    monkeypatch.setattr(summary, "documentation_url", lambda: "https://example.org/constraint-lab/report")
    monkeypatch.setattr(html, "documentation_url", summary.documentation_url)
    page = html.render(doc)
    assert set(re.findall(r'href="([^"#][^"]*)"', page)) == {"https://example.org/constraint-lab/report"}


def test_documentation_url_reads_the_installed_metadata(monkeypatch):
    from email.message import Message

    from constraint_lab.reports import summary

    meta = Message()
    meta["Project-URL"] = "Homepage, https://example.org"
    meta["Project-URL"] = "Documentation, https://example.org/docs"
    monkeypatch.setattr("importlib.metadata.metadata", lambda name: meta)
    assert summary.documentation_url() == "https://example.org/docs"
    monkeypatch.setattr("importlib.metadata.metadata", lambda name: Message())
    assert summary.documentation_url() is None


def test_a_coupled_rate_at_the_noise_floor_reads_so_and_stays_null_in_json():
    from constraint_lab.reports.summary import coupled_rate_text

    assert coupled_rate_text({"coupled_rate": None, "coupled_at_noise_floor": True}) == "at noise floor"
    assert coupled_rate_text({"coupled_rate": 0.5071, "coupled_at_noise_floor": False}) == "0.507"
