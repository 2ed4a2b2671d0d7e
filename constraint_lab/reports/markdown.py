"""The report as GitHub-flavoured Markdown (for ``--markdown`` and ``$GITHUB_STEP_SUMMARY``)."""

from __future__ import annotations

import os

from ..harness.schema import Document
from ..io import write_text
from .formatting import markdown_cell as _cell, markdown_table
from .summary import (REPORT_DOC, headers, legend_lines, notes, settings_line, singularity_note,
                      summary_row, verdict)


def render(doc: Document) -> str:
    """Heading, settings, the summary table, then failures and warnings as a list."""
    out = [
        "## constraint_lab report\n\n",
        f"{settings_line(doc)}. Errors are the median relative gradient error against the reference "
        "(`||g - g_ref|| / ||g_ref||`); iterations of isolated projection to "
        "tolerance with central differences / with the reference gradient.\n\n",
        markdown_table(headers(), [summary_row(e) for e in doc["constraints"]]),
        "\n<details><summary>What the columns mean</summary>\n\n",
        *(f"- **{_cell(line.split(': ', 1)[0])}**: {_cell(line.split(': ', 1)[1])}\n"
          for line in legend_lines(headers()[2:])),
        f"\nEvery metric is defined in `{REPORT_DOC}`.\n\n</details>\n",
    ]
    listed = notes(doc)
    if listed:
        out.append("\n### Failures and warnings\n\n")
        out.extend(f"- **{_cell(label)}**: {_cell(msg)}\n" for label, msg in listed)
    singular = singularity_note(doc)
    if singular:
        out.append(f"\n{_cell(singular)}\n")
    out.append(f"\n{verdict(doc)}\n")
    return "".join(out)


def append_step_summary(text: str, environ=os.environ) -> str | None:
    """Append ``text`` to ``$GITHUB_STEP_SUMMARY`` when it is set (atomically: the old
    content plus the new is written beside it and renamed).  Returns the path written."""
    path = environ.get("GITHUB_STEP_SUMMARY")
    if not path:
        return None
    try:
        with open(path, encoding="utf-8") as f:
            old = f.read()
    except FileNotFoundError:
        old = ""
    sep = "\n" if old and not old.endswith("\n") else ""
    write_text(path, old + sep + text)
    return path
