"""The report as JSON, and the keys other tools rely on (``docs/report.md``): the keys marked
``Contract`` in the schema, :mod:`constraint_lab.harness.schema`.

Failed entries have the same keys (metrics null), so consumers never need a special case to
read them; ``status`` says whether the numbers mean anything.

``check_document(doc)`` lists what a document lacks; tests and consumers use it rather than
repeating the key lists.
"""

from __future__ import annotations

from typing import Any

from ..gradients import METHODS
from ..harness.schema import ConvergenceEntry, Document, Entry, GradientEntry, SymbolicInfo, contract_keys
from ..io import dumps_json

TOP_KEYS = contract_keys(Document)
ENTRY_KEYS = contract_keys(Entry)
SYMBOLIC_KEYS = contract_keys(SymbolicInfo)
GRADIENT_KEYS = contract_keys(GradientEntry)
CONVERGENCE_KEYS = contract_keys(ConvergenceEntry)


def render(doc: Document) -> str:
    """Deterministic JSON text (sorted keys, round-trip floats, non-finite as null)."""
    return dumps_json(doc)


dumps = render


def check_document(doc: Any) -> list[str]:
    """Every contract key missing from ``doc`` (empty when it is complete).

    >>> check_document({"schema_version": 1})
    ['missing constraint_lab', 'missing settings', 'missing constraints']
    """
    problems = [f"missing {k}" for k in TOP_KEYS if k not in doc]
    for e in doc.get("constraints", []):
        where = f"{e.get('name')} {e.get('dim')}D"
        problems += [f"{where}: missing {k}" for k in ENTRY_KEYS if k not in e]
        for k in SYMBOLIC_KEYS:
            if k not in e.get("symbolic", {}):
                problems.append(f"{where}: missing symbolic.{k}")
        for m in METHODS.fd:
            g = e.get("gradient", {}).get(m)
            if g is None:
                problems.append(f"{where}: missing gradient.{m}")
                continue
            problems += [f"{where}: missing gradient.{m}.{k}" for k in GRADIENT_KEYS if k not in g]
        conv = e.get("convergence", {})
        if not conv:
            problems.append(f"{where}: missing convergence")
        for m, c in conv.items():
            problems += [f"{where}: missing convergence.{m}.{k}" for k in CONVERGENCE_KEYS if k not in c]
    return problems
