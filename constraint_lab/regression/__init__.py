"""CI regression of solver accuracy: baselines of the report's deterministic metrics, the
comparison ``check`` runs, and its renderings (terminal, Markdown, JUnit).

>>> from constraint_lab.regression import Baseline, compare, from_report, read, write
"""

from .baseline import Baseline, BaselineError, from_report, read, write
from .compare import Comparison, Finding, compare, compare_entry
from .tolerances import METRICS, Tolerance

__all__ = [
    "Baseline",
    "BaselineError",
    "Comparison",
    "Finding",
    "METRICS",
    "Tolerance",
    "compare",
    "compare_entry",
    "from_report",
    "read",
    "write",
]
