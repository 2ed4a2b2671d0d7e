"""The report as a terminal table, with failures and warnings listed under it."""

from __future__ import annotations

import sys
from typing import TextIO

from ..harness.schema import Document
from ..text import printable
from .formatting import render_table
from .summary import REPORT_DOC, backend_note, closing_sections, headers, legend_lines, summary_row


def render(doc: Document) -> str:
    """Header line, the summary table (median relative errors), notes and a verdict."""
    s = doc["settings"]
    dims = "declared" if s["dims"] is None else "/".join(map(str, s["dims"]))
    out = [
        f"constraint_lab {doc['constraint_lab']} report: {s['samples']} samples, seed {s['seed']}, "
        f"dims {dims}{backend_note(s, ', ')}; median relative gradient error per method\n\n"
    ]
    out.append(render_table(headers(), [summary_row(e) for e in doc["constraints"]]))
    out.append("\n" + "".join(f"  {line}\n" for line in legend_lines(headers()[2:])))
    out.append(f"  (every metric is defined in {REPORT_DOC})\n")
    out += closing_sections(
        doc,
        notes_head="\n",
        note=lambda label, msg: f"{printable(label)}: {printable(msg)}\n",
        paragraph=str,
        item=lambda line: f"  {printable(line)}\n",
    )
    return "".join(out)


class ProgressBar:
    """``progress(done, total, label)`` drawing a one-line bar on ``stream`` -- only when it
    is a terminal, so logs and pipes stay clean."""

    WIDTH = 24

    def __init__(self, stream: TextIO | None = None):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(isatty and isatty())

    def __call__(self, done: int, total: int, label: str) -> None:
        if not self.enabled:
            return
        if done >= total:
            self.stream.write("\r\033[K")
        else:
            fill = int(self.WIDTH * done / max(total, 1))
            bar = "#" * fill + "." * (self.WIDTH - fill)
            self.stream.write(f"\r\033[K[{bar}] {done}/{total} {label}")
        self.stream.flush()
