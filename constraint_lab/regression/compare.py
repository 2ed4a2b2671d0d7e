"""Compare a report with a baseline: regressed metrics, missing and unused entries.

Values are compared as data, never as text: each baselined metric of each entry against its
:class:`~.tolerances.Tolerance`, plus two states -- an entry that was ``ok`` and now failed,
and a constraint whose exact (sympy) gradient was available and now is not.

>>> from constraint_lab.regression.baseline import from_report
>>> def report(err):
...     return {"settings": {"samples": 8, "seed": 0, "dims": None}, "constraints": [
...         {"name": "spring", "dim": 2, "status": "ok", "symbolic": {"available": True},
...          "gradient": {"central": {"median_error": err}}}]}
>>> base = from_report(report(1e-10))
>>> compare(base, report(5e-10)).verdict()
'no regressions in 1 constraint'
>>> result = compare(base, report(3e-9))
>>> result.verdict()
'1 regression in 1 constraint'
>>> r = result.regressions[0]
>>> (r.constraint, r.dim, r.metric, r.allowed)
('spring', 2, 'gradient.central.median_error', '<= 1e-09')
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

from . import tolerances as tol
from .baseline import Baseline, entry_of


@dataclass(frozen=True)
class Finding:
    """One compared value: ``metric`` of ``constraint`` in ``dim``, baseline against now.

    ``allowed`` is the accepted range as text (``<= 1e-09``); ``regressed`` whether ``now``
    is outside it; ``improved`` whether it beat the baseline by more than the tolerance (a
    hint to re-baseline and lock the gain in).  ``baseline`` may be a label (``theory``,
    ``exact 3``) when the finding compares with something other than a baseline.
    """

    constraint: str
    dim: int
    metric: str
    baseline: Any
    now: Any
    allowed: str
    regressed: bool
    improved: bool = False
    note: str = ""


@dataclass
class Comparison:
    """The outcome of a check: every finding, plus what could not be compared."""

    findings: list[Finding] = field(default_factory=list)
    compared: list[tuple[str, int]] = field(default_factory=list)
    missing: list[tuple[str, int | None]] = field(default_factory=list)
    unused: list[tuple[str, int]] = field(default_factory=list)
    baseline_path: str | None = None

    @property
    def constraints(self) -> list[str]:
        """Names of the constraints compared (with at least one baseline entry)."""
        return sorted({name for name, _ in self.compared})

    @property
    def regressions(self) -> list[Finding]:
        return [f for f in self.findings if f.regressed]

    @property
    def improvements(self) -> list[Finding]:
        return [f for f in self.findings if f.improved]

    def ok(self, strict: bool = False) -> bool:
        """No regression (and, when ``strict``, no missing or unused entry)."""
        return not self.regressions and not (strict and (self.missing or self.unused))

    def regressed_entries(self) -> dict[tuple[str, int], list[Finding]]:
        out: dict[tuple[str, int], list[Finding]] = {}
        for f in self.regressions:
            out.setdefault((f.constraint, f.dim), []).append(f)
        return out

    def verdict(self) -> str:
        """One line: ``2 regressions in 14 constraints``, then what had nothing to compare."""
        n, m = len(self.regressions), len(self.constraints)
        text = (f"{_count(n, 'regression') if n else 'no regressions'} in "
                f"{_count(m, 'constraint')}")
        if self.missing:
            text += f"; {_count(len(self.missing), 'entry', 'entries')} missing from the baseline"
        if self.unused:
            text += f"; {_count(len(self.unused), 'baseline entry', 'baseline entries')} with no constraint"
        return text


def _count(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else (many or one + 's')}"


def failed_finding(name: str, dim: int, entry: Mapping[str, Any]) -> Finding:
    """The regression of an entry that was measured before and now failed (its reason as note)."""
    return Finding(name, dim, "status", "ok", "failed", "ok", True, note=str(entry.get("failure") or ""))


def compare_entry(name: str, dim: int, base: Mapping[str, Any], now: Mapping[str, Any],
                  tolerance) -> list[Finding]:
    """Findings for one entry.  ``base`` and ``now`` are baseline-shaped entries
    (:func:`~.baseline.entry_of`); ``tolerance(path)`` gives each metric's tolerance."""
    findings: list[Finding] = []
    if base.get("status", "ok") == "ok" and now.get("status", "ok") != "ok":
        return [failed_finding(name, dim, now)]  # a failed entry has no metrics to compare
    if base.get("symbolic") and not now.get("symbolic"):
        findings.append(Finding(name, dim, "symbolic", True, False, "true", True,
                                note="the exact gradient is no longer available"))
    for section in tol.SECTIONS:
        for method, metrics in sorted((base.get(section) or {}).items()):
            current = (now.get(section) or {}).get(method) or {}
            for metric, b in sorted(metrics.items()):
                path = f"{section}.{method}.{metric}"
                if tol.metric_of(path) is None:
                    continue
                t = tolerance(path)
                n = current.get(metric)
                regressed = t.regressed(b, n)
                findings.append(Finding(name, dim, path, b, n, t.describe(b), regressed,
                                        improved=not regressed and _improved(t, b, n)))
    return findings


def _improved(t: tol.Tolerance, base: Any, now: Any) -> bool:
    """Better than the baseline by more than the tolerance (mirror image of a regression)."""
    if t.ignore or base is None or now is None:
        return False
    if t.scale == tol.LOG:
        return max(float(now), t.floor) * t.factor < max(float(base), t.floor)
    if t.slack == 0:
        return False
    delta = float(now) - float(base)
    return -delta > t.slack if t.better == tol.LOWER else delta > t.slack


def compare(baseline: Baseline, report: Mapping[str, Any], *,
            patterns: Iterable[str] = (),
            unmeasured: Iterable[tuple[str, int | None]] = ()) -> Comparison:
    """Compare ``report`` with ``baseline``.

    ``patterns``: the NAMES the check was given (globs; none means everything).  Baseline
    entries within them that the report did not measure are *unused*: the constraint is gone,
    or no longer declares that dimension.  ``unmeasured``: selected constraints that were not
    run because the baseline has no entry for them; they are *missing*, like the report's own
    entries that have no baseline entry.
    """
    patterns = tuple(patterns)
    results = sorted(report.get("constraints", []), key=lambda r: (r["name"], int(r["dim"])))
    measured = {(r["name"], int(r["dim"])) for r in results}
    out = Comparison(baseline_path=baseline.path)
    for r in results:
        name, dim = r["name"], int(r["dim"])
        base = baseline.entry(name, dim)
        if base is None:
            out.missing.append((name, dim))
            continue
        out.compared.append((name, dim))
        out.findings += compare_entry(name, dim, base, entry_of(r),
                                      lambda path, _n=name: baseline.tolerance(_n, path))
    out.missing += [m for m in unmeasured if m not in out.missing]

    def in_scope(name: str) -> bool:
        return not patterns or any(fnmatch.fnmatchcase(name, p) for p in patterns)

    out.unused = [(name, dim) for name, dim, _ in baseline.entries()
                  if in_scope(name) and (name, dim) not in measured]
    return out
