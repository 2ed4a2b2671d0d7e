"""One check: re-measure the baselined constraints at the baseline's settings and compare.

Shared by ``constraint-lab check`` and the pytest fixture.  Only constraints that have a
baseline entry are measured; the others are reported as missing without spending a harness
run on them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from .baseline import Baseline
from .compare import Comparison, compare


def run_check(
    baseline: Baseline,
    constraints: Sequence[Any],
    *,
    registry=None,
    patterns: Iterable[str] = (),
    only_dims: Iterable[int] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    jobs: int = 1,
    timeout: float | None = None,
) -> Comparison:
    """Compare ``constraints`` (the selected ones) with ``baseline``; ``patterns`` are the
    NAMES they were selected by (none: everything) and ``only_dims`` the dimensions the check
    is restricted to (none: the baseline's), which bound the unused entries."""
    from ..harness import run_report

    dims = baseline.settings["dims"]
    if only_dims is not None:
        only = sorted({int(d) for d in only_dims})
        dims = only if dims is None else [d for d in dims if d in only]
    measured = [c for c in constraints if c.name in baseline.constraints]
    unmeasured = [
        (c.name, d)
        for c in constraints
        if c.name not in baseline.constraints
        for d in c.dims
        if dims is None or d in dims
    ]
    report: Mapping[str, Any] = {"constraints": []}
    if measured:
        report = run_report(
            measured,
            registry=registry,
            dims=dims,
            samples=baseline.settings["samples"],
            seed=baseline.settings["seed"],
            progress=progress,
            jobs=jobs,
            timeout=timeout,
        )
    return compare(baseline, report, patterns=patterns, unmeasured=unmeasured, dims=only_dims)
