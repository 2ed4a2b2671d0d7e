"""Renderings of the harness report (:func:`constraint_lab.harness.run_report`).

Each module turns the JSON document into one format: :mod:`.terminal` (table and progress
bar), :mod:`.json_report`, :mod:`.markdown`, :mod:`.html` (with :mod:`.plots`), :mod:`.junit`.
Every renderer is a pure ``render(doc) -> str``; files are written atomically by the caller.
Tables and numbers are formatted by :mod:`.formatting` alone.

The file formats ``constraint-lab report`` can write are :data:`FORMATS`: a new format is one
module with ``render(doc) -> str`` plus one :class:`Format` line (the CLI's ``--NAME PATH``
option follows from it).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["FORMATS", "Format"]


@dataclass(frozen=True)
class Format:
    """A report file format: ``--NAME PATH`` writes ``module.render(doc)`` to PATH.

    ``module`` is a module name, relative to this package when it starts with a dot; it is
    imported only when the format is written (HTML pulls in matplotlib).  Every format is
    text, so PATH may be ``-``: the document goes to standard output, which then holds only it
    (at most one format per run can claim it)."""

    name: str
    module: str
    help: str

    @property
    def render(self) -> Callable[[Any], str]:
        return importlib.import_module(self.module, __name__).render


FORMATS: dict[str, Format] = {
    f.name: f
    for f in (
        Format("json", ".json_report", "write the JSON report to PATH ('-': stdout, which then holds only JSON)"),
        Format("markdown", ".markdown", "write a Markdown summary to PATH ('-': stdout)"),
        Format("html", ".html", "write a self-contained HTML report with plots ('-': stdout)"),
        Format("junit", ".junit", "write JUnit XML, one testcase per constraint and dimension ('-': stdout)"),
    )
}
"""Report file formats by CLI option name, in the order they are written."""
