"""The comparison harness: for each constraint and dimension, how good finite differences are
against the exact gradient and what that does to convergence.

:func:`run_report` returns the JSON document (``docs/report.md`` defines every field); the
renderers in :mod:`constraint_lab.reports` turn it into a terminal table, Markdown, HTML and
JUnit XML.
"""

from .run import SCHEMA_VERSION, report_entry, run_report

__all__ = ["SCHEMA_VERSION", "report_entry", "run_report"]
