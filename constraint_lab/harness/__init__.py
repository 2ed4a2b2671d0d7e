"""The comparison harness: for each constraint and dimension, how good finite differences are
against the exact gradient and what that does to convergence.

:func:`run_report` returns the JSON document (``docs/report.md`` defines every field); the
renderers in :mod:`constraint_lab.reports` turn it into a terminal table, Markdown, HTML and
JUnit XML.  Its schema -- every key of the document and which are the contract -- is
:mod:`.schema`.
"""

from .document import run_report
from .run import report_entry
from .schema import SCHEMA_VERSION, Document, Entry

__all__ = ["SCHEMA_VERSION", "Document", "Entry", "report_entry", "run_report"]
