"""The report as GitHub-flavoured Markdown (for ``--markdown`` and ``$GITHUB_STEP_SUMMARY``)."""

from __future__ import annotations

import os

from ..harness.schema import Document
from ..io import append_once
from ..text import markdown_text
from .formatting import markdown_cell as _cell
from .formatting import markdown_table
from .summary import REPORT_DOC, closing_sections, headers, legend_lines, settings_line, summary_row


def render(doc: Document) -> str:
    """Heading, settings, the summary table, then failures and warnings as a list."""
    out = [
        "## constraint_lab report\n\n",
        f"{settings_line(doc)}. Errors are the median relative gradient error against the reference "
        "(`||g - g_ref|| / ||g_ref||`); iterations of isolated projection to "
        "tolerance with central differences / with the reference gradient.\n\n",
        markdown_table(headers(), [summary_row(e) for e in doc["constraints"]]),
        "\n<details><summary>What the columns mean</summary>\n\n",
        *(
            f"- **{_cell(line.split(': ', 1)[0])}**: {_cell(line.split(': ', 1)[1])}\n"
            for line in legend_lines(headers()[2:])
        ),
        f"\nEvery metric is defined in `{REPORT_DOC}`.\n\n</details>\n",
    ]
    # messages come from user code: literal text, no heading, link or image of theirs
    out += closing_sections(
        doc,
        notes_head="\n### Failures and warnings\n\n",
        note=lambda label, msg: f"- **{markdown_text(label)}**: {markdown_text(msg)}\n",
        paragraph=_cell,
        item=lambda line: f"- {markdown_text(line)}\n",
        list_gap="\n",
    )
    return "".join(out)


def append_step_summary(text: str, environ=os.environ, warn=None) -> str | None:
    """Append ``text`` to ``$GITHUB_STEP_SUMMARY`` when it is set, in one ``O_APPEND`` write
    (concurrent steps appending to one summary never lose each other's sections).  A summary
    file whose existing content is not UTF-8 gets ``warn(sentence)`` -- the section is
    appended anyway.  Returns the path written; ``OSError`` when it cannot be written."""
    path = environ.get("GITHUB_STEP_SUMMARY")
    if not path:
        return None

    def section(tail: bytes) -> bytes:
        if warn is not None and not _is_utf8(tail):
            warn(f"$GITHUB_STEP_SUMMARY {path} is not UTF-8 text; appended this section anyway")
        sep = "\n" if tail and not tail.endswith(b"\n") else ""
        return (sep + text).encode("utf-8")

    append_once(path, section, tail_bytes=SUMMARY_CHECKED_BYTES)
    return path


SUMMARY_CHECKED_BYTES = 1 << 16
"""How much of an existing step summary is read to check it is UTF-8 (its end)."""


def _is_utf8(data: bytes) -> bool:
    start = 0
    while start < min(3, len(data)) and 0x80 <= data[start] <= 0xBF:
        start += 1  # the tail may begin inside a multi-byte character
    try:
        data[start:].decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True
