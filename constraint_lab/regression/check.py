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
    result = compare(baseline, report, patterns=patterns, unmeasured=unmeasured, dims=only_dims)
    result.findings += snapshot_findings(baseline, {c.name: c for c in measured}, result.compared, report)
    if result.unused and registry is not None:
        result.discovery = discovery_note(registry, baseline)
    return result


def snapshot_findings(baseline: Baseline, constraints: Mapping[str, Any], compared, report) -> list:
    """The value-snapshot regressions of the compared entries (:func:`.snapshot.compare`),
    skipping entries that failed now (their failure is the finding)."""
    from . import snapshot

    ok = {(r["name"], int(r["dim"])) for r in report.get("constraints", []) if r.get("status", "ok") == "ok"}
    out = []
    for name, dim in compared:
        entry = baseline.entry(name, dim) or {}
        if "snapshot" in entry and (name, dim) in ok and name in constraints:
            out += snapshot.compare(constraints[name], dim, entry["snapshot"])
    return out


def discovery_note(registry, baseline: Baseline) -> str | None:
    """Where discovery looked, when it found no plugins folder (the usual reason for baseline
    entries without a constraint: ``check`` run from another folder), and the plugins folder
    the baseline was made with; None when a folder was loaded."""
    from ..registry.registry import describe_search

    if getattr(registry, "plugins_dir", None) is not None:
        return None
    searched = getattr(registry, "plugins_dir_searched", None) or []
    looked = f"searched {describe_search(searched)} for plugins/*.py" if searched else "none was given or searched"
    record = baseline.plugins or {}
    made = record.get("folder")
    names = sorted({n for p in record.get("loaded", []) if p.get("kind") == "directory" for n in p["constraints"]})
    with_ = ""
    if made:
        holding = f" (holding {', '.join(names[:8])}{', ...' if len(names) > 8 else ''})" if names else ""
        with_ = f"; the baseline was made with the plugins folder {made}{holding}, relative to where it was written"
    return (
        f"no plugins folder was found ({looked}){with_}: run check from the project's folder, "
        "or give --plugins-dir (pytest: the constraint_lab_plugins_dir ini option)"
    )
