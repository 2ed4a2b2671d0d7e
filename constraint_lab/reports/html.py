"""The report as one self-contained HTML file: inline CSS, plots embedded as base64 PNG.

Every piece of text (names, plugin paths, failure reasons, warnings) goes through
:func:`constraint_lab.text.html_text`, like the other formats' escapes: markup escaped, and
control characters and lone surrogates (a plugin file whose name is not UTF-8, an exception
message holding ``\\udc80``) shown as escapes -- the page always encodes as UTF-8."""

from __future__ import annotations

import base64

from ..gradients import METHODS
from ..harness.schema import Document, Entry
from ..text import html_text
from . import plots
from .formatting import fmt_fixed, fmt_iterations, fmt_sci
from .summary import (
    COLUMN_HELP,
    REPORT_DOC,
    coupled_rate_text,
    documentation_url,
    headers,
    legend_lines,
    notes,
    settings_line,
    singularity_note,
    solver_cost_lines,
    summary_row,
    verdict,
)

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f3f3f3; }
td:first-child, th:first-child { text-align: left; }
.failed { color: #b00020; font-weight: bold; }
.warn { color: #8a5a00; }
.note { color: #555; }
th[title] { cursor: help; text-decoration: underline dotted; }
dt { font-weight: bold; margin-top: 0.3em; }
section { border-top: 2px solid #ddd; margin-top: 2em; padding-top: 0.5em; }
img { max-width: 100%; }
code { background: #f6f6f6; padding: 0 0.2em; }
"""


def _doc_reference() -> str:
    """``docs/report.md`` as a link when the installed package declares a documentation URL
    (its ``Documentation`` project URL), else as text: a report is read on other machines,
    where a path of the one that wrote it leads nowhere."""
    url = documentation_url()
    text = f"<code>{html_text(REPORT_DOC)}</code> (in the constraint_lab sources)"
    return f'<a href="{html_text(url)}">{text}</a>' if url else text


def _table(headers, rows) -> str:
    """A table whose header cells carry what the column means as a ``title`` (hover)."""
    head = "".join(
        f'<th title="{html_text(COLUMN_HELP[h])}">{html_text(str(h))}</th>'
        if h in COLUMN_HELP
        else f"<th>{html_text(str(h))}</th>"
        for h in headers
    )
    body = "".join("<tr>" + "".join(f"<td>{html_text(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>\n"


def _anchor(entry: Entry) -> str:
    return html_text(f"{entry['name']}-{entry['dim']}")


def _gradient_table(entry: Entry) -> str:
    rows = []
    for m in METHODS.fd:
        g = entry["gradient"].get(m)
        if g is None:
            continue
        if not g.get("available", True):
            rows.append([m, "not available: " + (g.get("reason") or "")] + [""] * 7)
            continue
        us = g["seconds_per_gradient"]
        rows.append(
            [
                m,
                fmt_sci(g["step"]),
                fmt_sci(g["median_error"], 2),
                fmt_sci(g["max_error"], 2),
                fmt_sci(g["best_step"]),
                fmt_sci(g["best_error"], 2),
                f"{fmt_fixed(g['order'])} ({g['expected_order']})",
                str(g["evaluations"]),
                "-" if us is None else f"{us * 1e6:.2f}",
            ]
        )
    return _table(
        [
            "method",
            "step",
            "median error",
            "max error",
            "best step",
            "best error",
            "order (theory)",
            "evaluations",
            "µs/grad",
        ],
        rows,
    )


def _convergence_table(entry: Entry) -> str:
    conv = entry["convergence"]  # in method order, like the gradient table, whatever the dict's order
    rows = [
        [
            m,
            fmt_iterations(c["iterations"]),
            fmt_fixed(c["converged"]),
            fmt_fixed(c["order"]),
            fmt_sci(c["final_residual"]),
            coupled_rate_text(c),
        ]
        for m, c in ((m, conv[m]) for m in METHODS if m in conv)
    ]
    return _table(["gradient", "iterations", "converged", "order", "final residual", "coupled rate"], rows)


def _degenerate_table(entry: Entry) -> str:
    rows = []
    for kind, p in entry["degenerate"].items():
        if p.get("error"):
            rows.append([kind, p["samples"], p["error"]] + [""] * 3)
            continue
        rows.append(
            [kind, p["samples"]]
            + [
                fmt_sci(p["gradient"][m]["median_error"] if m in p["gradient"] else None)
                + (f" ({p['nonfinite'][m]} non-finite)" if p["nonfinite"].get(m) else "")
                for m in METHODS.fd
            ]
        )
    if not rows:
        return ""
    return "<h3>Degenerate probes (median error)</h3>\n" + _table(["probe", "samples", *METHODS.fd], rows)


def _section(entry: Entry, tolerance: float | None) -> str:
    title = f"{entry['name']} {entry['dim']}D"
    out = [
        f'<section id="{_anchor(entry)}"><h2>{html_text(title)}</h2>\n',
        f"<p>plugin <code>{html_text(str(entry['plugin']))}</code> · arity {entry['arity']} · rows "
        f"{entry['rows']} · {html_text(entry['kind'])} · reference: <b>{html_text(entry.get('reference') or '—')}</b>",
    ]
    reason = entry["symbolic"].get("reason")
    if not entry["symbolic"]["available"] and reason:
        out.append(f" · not traceable: {html_text(reason)}")
    out.append("</p>\n")
    if entry["status"] != "ok":
        out.append(f'<p class="failed">FAILED: {html_text(str(entry["failure"]))}</p></section>\n')
        return "".join(out)
    out.append(_gradient_table(entry))
    out.append(_convergence_table(entry))
    out.append(_degenerate_table(entry))
    if entry["warnings"]:
        out.append("<ul>" + "".join(f'<li class="warn">{html_text(w)}</li>' for w in entry["warnings"]) + "</ul>\n")
    png = base64.b64encode(plots.entry_figure(entry, tolerance)).decode("ascii")
    out.append(
        f'<img alt="{html_text(title)}: error vs step, residual vs iteration" '
        f'src="data:image/png;base64,{png}">\n</section>\n'
    )
    return "".join(out)


def render(doc: Document) -> str:
    """The whole HTML document."""
    tolerance = doc.get("harness", {}).get("tolerance")
    summary = _table(headers(), [summary_row(e) for e in doc["constraints"]])
    listed = notes(doc)
    note_html = (
        "<ul>" + "".join(f"<li><b>{html_text(label)}</b>: {html_text(m)}</li>" for label, m in listed) + "</ul>\n"
        if listed
        else ""
    )
    singular = singularity_note(doc)
    if singular:
        note_html += f'<p class="note">{html_text(singular)}</p>\n'
    cost = solver_cost_lines(doc)
    if cost:
        note_html += (
            f"<p>{html_text(cost[0])}</p><ul>" + "".join(f"<li>{html_text(line)}</li>" for line in cost[1:]) + "</ul>\n"
        )
    legend = (
        "<details><summary>What the columns mean</summary><dl>"
        + "".join(
            f"<dt>{html_text(line.split(': ', 1)[0])}</dt><dd>{html_text(line.split(': ', 1)[1])}</dd>"
            for line in legend_lines(headers()[2:])
        )
        + "</dl></details>\n"
    )
    sections = "".join(_section(e, tolerance) for e in doc["constraints"])
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        "<title>constraint_lab report</title>"
        f"<style>{_CSS}</style></head><body>\n"
        "<h1>constraint_lab report</h1>\n"
        f"<p>{html_text(settings_line(doc))} · {html_text(verdict(doc))}. Errors are relative, "
        "<code>||g − g_ref|| / ||g_ref||</code> per configuration; steps are relative to the "
        "configuration's length scale. Hover a column header for its meaning; "
        f"{_doc_reference()} defines every metric.</p>\n"
        f"{summary}{legend}{note_html}{sections}</body></html>\n"
    )
