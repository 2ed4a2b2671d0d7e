"""One check: re-measure the baselined constraints at the baseline's settings and compare.

Shared by ``constraint-lab check`` and the pytest fixture.  Only constraints that have a
baseline entry are measured; the others are reported as missing without spending a harness
run on them.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Sequence

from .baseline import Baseline
from .compare import Comparison, compare


def run_check(baseline: Baseline, constraints: Sequence[Any], *, registry=None,
              patterns: Iterable[str] = (),
              progress: Callable[[int, int, str], None] | None = None) -> Comparison:
    """Compare ``constraints`` (the selected ones) with ``baseline``; ``patterns`` are the
    NAMES they were selected by (none: everything), which bounds the unused entries."""
    from ..harness import run_report

    dims = baseline.settings["dims"]
    measured = [c for c in constraints if c.name in baseline.constraints]
    unmeasured = [(c.name, d) for c in constraints if c.name not in baseline.constraints
                  for d in c.dims if dims is None or d in dims]
    report: dict[str, Any] = {"constraints": []}
    if measured:
        report = run_report(measured, registry=registry, dims=dims, samples=baseline.settings["samples"],
                            seed=baseline.settings["seed"], progress=progress)
    return compare(baseline, report, patterns=patterns, unmeasured=unmeasured)
