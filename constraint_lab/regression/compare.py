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
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ..reports.formatting import format_number
from . import tolerances as tol
from .baseline import Baseline, entry_of
from .finding import Finding


@dataclass
class Comparison:
    """The outcome of a check: every finding, plus what could not be compared."""

    findings: list[Finding] = field(default_factory=list)
    compared: list[tuple[str, int]] = field(default_factory=list)
    missing: list[tuple[str, int | None]] = field(default_factory=list)
    unused: list[tuple[str, int]] = field(default_factory=list)
    baseline_path: str | None = None
    subset: bool = False
    """NAMES (or dims) selected part of the registry: then an unused entry may simply be
    outside the selection, and fails only with ``strict``."""
    reference_changed: list[tuple[str, int, Any, Any]] = field(default_factory=list)
    """Entries whose reference (the truth the errors are measured against) is not the
    baseline's: (constraint, dim, baseline reference, now)."""
    notes: list[str] = field(default_factory=list)
    """What the reader should know beside the findings: an older baseline that guards less
    (:attr:`.baseline.Baseline.notes`), where discovery looked when it found no plugins
    folder and entries have no constraint (:attr:`discovery`)."""
    discovery: str | None = None
    """Set when entries have no constraint and no plugins folder was found: one sentence
    saying where discovery looked and what the baseline was made with."""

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
        """No regression, no baseline entry whose constraint is gone (unless NAMES selected a
        subset), and, when ``strict``, no missing or unused entry at all."""
        return not self.failure_reasons(strict)

    def failure_reasons(self, strict: bool = False) -> list[str]:
        """Why the check fails, one phrase each (empty: it passes).

        A baseline entry with no constraint fails like an unused snapshot: the constraint
        was removed, renamed, lost a dimension or its plugin no longer loads -- exactly what a
        CI check must not pass over.  Only a run restricted by NAMES or ``--dim`` is exempt,
        since the entry may just be outside the selection.
        """
        return ([_count(len(self.regressions), "regression")] if self.regressions else []) + self._entry_failures(
            strict
        )

    def _entry_failures(self, strict: bool) -> list[str]:
        """The failure reasons other than regressions (gone and, strictly, missing entries)."""
        out = []
        if self.unused and (strict or not self.subset):
            out.append(
                f"{_count(len(self.unused), 'baseline entry', 'baseline entries')} "
                "with no constraint (re-baseline if it was removed on purpose)"
            )
        if self.missing and strict:
            out.append(f"{_count(len(self.missing), 'entry', 'entries')} missing from the baseline (--strict)")
        return out

    @property
    def advise_rebaseline(self) -> bool:
        """Whether "better than the baseline, re-baseline to lock the gain in" is sound advice:
        only when something improved, nothing regressed and every entry was measured against
        the reference it was baselined with -- a gain because the exact gradient was lost
        (a finite difference became the reference) is no gain."""
        return bool(self.improvements) and not self.failure_reasons() and not self.reference_changed

    def regressed_entries(self) -> dict[tuple[str, int], list[Finding]]:
        out: dict[tuple[str, int], list[Finding]] = {}
        for f in self.regressions:
            out.setdefault((f.constraint, f.dim), []).append(f)
        return out

    def verdict(self, strict: bool = False) -> str:
        """One line: ``2 regressions in 14 constraints``, then what had nothing to compare,
        then -- when the check fails for something other than a regression -- why.

        >>> Comparison(compared=[("spring", 2)], missing=[("rod", 2)]).verdict(strict=True)
        'no regressions in 1 constraint; 1 entry missing from the baseline; check failed: 1 entry missing from the baseline (--strict)'
        """
        n, m = len(self.regressions), len(self.constraints)
        text = f"{_count(n, 'regression') if n else 'no regressions'} in {_count(m, 'constraint')}"
        if self.missing:
            text += f"; {_count(len(self.missing), 'entry', 'entries')} missing from the baseline"
        if self.unused:
            text += f"; {_count(len(self.unused), 'baseline entry', 'baseline entries')} with no constraint"
        reasons = self._entry_failures(strict)
        if reasons:
            text += "; check failed: " + ", ".join(reasons)
        return text


def _count(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else (many or one + 's')}"


def failed_finding(name: str, dim: int, entry: Mapping[str, Any]) -> Finding:
    """The regression of an entry that was measured before and now failed (its reason as note)."""
    return Finding(name, dim, "status", "ok", "failed", "ok", True, note=str(entry.get("failure") or ""))


def compare_entry(
    name: str, dim: int, base: Mapping[str, Any], now: Mapping[str, Any], tolerance, finding_tolerance=None
) -> list[Finding]:
    """Findings for one entry.  ``base`` and ``now`` are baseline-shaped entries
    (:func:`~.baseline.entry_of`); ``tolerance(path)`` gives each metric's tolerance and
    ``finding_tolerance(name)`` each diagnostic finding's (default: the built-in ones); a base
    without ``findings`` (an older baseline) compares none."""
    findings: list[Finding] = []
    if base.get("status", "ok") == "ok" and now.get("status", "ok") != "ok":
        return [failed_finding(name, dim, now)]  # a failed entry has no metrics to compare
    if base.get("symbolic") and not now.get("symbolic"):
        findings.append(
            Finding(name, dim, "symbolic", True, False, "true", True, note="the exact gradient is no longer available")
        )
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
                findings.append(
                    Finding(
                        name, dim, path, b, n, t.describe(b), regressed, improved=not regressed and _improved(t, b, n)
                    )
                )
    if base.get("findings") is not None and now.get("status", "ok") == "ok":
        resolve = finding_tolerance or (lambda f: tol.resolve_finding(f, []))
        found = compare_findings(name, dim, base["findings"], now.get("findings") or {}, resolve)
        if base.get("symbolic") and not now.get("symbolic"):  # said once, as the lost exact gradient
            found = [f for f in found if f.metric != "findings.reference"]
        findings += found
    return findings


def compare_findings(name: str, dim: int, base: Mapping[str, Any], now: Mapping[str, Any], tolerance) -> list[Finding]:
    """The diagnostic findings of one entry against the baseline's (:data:`.tolerances.FINDINGS`):
    a set finding regresses on an element that is new and improves on one that went away; a
    numeric one regresses when new (none in the baseline) or above ``factor`` times the
    baseline, per probe kind for the singular configurations.  The note is the report's
    advice; ``tolerance(name)`` gives each finding's tolerance."""
    out: list[Finding] = []
    for spec in tol.FINDINGS:
        if spec.name not in base:
            continue
        t = tolerance(spec.name)
        if t.ignore:
            continue
        b, n = base.get(spec.name), now.get(spec.name)
        path = spec.path
        if spec.kind == tol.SET:
            before, after = _as_set(b), _as_set(n)
            new, gone = sorted(after - before), sorted(before - after)
            if new or gone:
                out.append(
                    Finding(
                        name,
                        dim,
                        path,
                        _listed(before),
                        _listed(after),
                        "no new" if new else "-",
                        bool(new),
                        improved=not new,
                        note=(f"new: {', '.join(new)} -- {spec.advice}" if new else f"gone: {', '.join(gone)}"),
                    )
                )
            continue
        per_kind = spec.kind == tol.COUNT and (isinstance(b, Mapping) or isinstance(n, Mapping))
        pairs = (
            [(f"{path}.{k}", (b or {}).get(k), (n or {}).get(k)) for k in sorted(set(b or {}) | set(n or {}))]
            if per_kind
            else [(path, b, n)]
        )
        for where, was, got in pairs:
            found_before, found_now = bool(was), bool(got)  # 0 or None: not a finding
            if not (found_before or found_now):
                continue
            limit = t.factor * float(was) if was else 0.0
            regressed = got is not None and bool(got) and (not was or float(got) > limit)
            allowed = f"<= {format_number(limit)}" if found_before else "none"
            note = ("new -- " if not found_before else "worse -- ") + spec.advice if regressed else ""
            out.append(
                Finding(
                    name,
                    dim,
                    where,
                    was,
                    got,
                    allowed,
                    regressed,
                    improved=found_before and not found_now,
                    note=note,
                )
            )
    return out


def _as_set(v: Any) -> set:
    if v is None:
        return set()
    if isinstance(v, (list, tuple, set)):
        return {str(x) for x in v}
    return {str(v)}


def _listed(items: set) -> str:
    return ", ".join(sorted(items)) if items else "none"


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


def compare(
    baseline: Baseline,
    report: Mapping[str, Any],
    *,
    patterns: Iterable[str] = (),
    unmeasured: Iterable[tuple[str, int | None]] = (),
    dims: Iterable[int] | None = None,
) -> Comparison:
    """Compare ``report`` with ``baseline``.

    ``patterns``: the NAMES the check was given (globs; none means everything).  Baseline
    entries within them that the report did not measure are *unused*: the constraint is gone,
    or no longer declares that dimension.  ``unmeasured``: selected constraints that were not
    run because the baseline has no entry for them; they are *missing*, like the report's own
    entries that have no baseline entry.  ``dims``: the dimensions the check was restricted to
    (none: all); with ``patterns`` it makes the comparison a *subset*
    (:attr:`Comparison.subset`).
    """
    patterns = tuple(patterns)
    dims = None if dims is None else {int(d) for d in dims}
    results = sorted(report.get("constraints", []), key=lambda r: (r["name"], int(r["dim"])))
    measured = {(r["name"], int(r["dim"])) for r in results}
    out = Comparison(baseline_path=baseline.path, subset=bool(patterns) or dims is not None, notes=list(baseline.notes))
    for r in results:
        name, dim = r["name"], int(r["dim"])
        base = baseline.entry(name, dim)
        if base is None:
            out.missing.append((name, dim))
            continue
        out.compared.append((name, dim))
        now = entry_of(r)
        out.findings += compare_entry(
            name,
            dim,
            base,
            now,
            lambda path, _n=name: baseline.tolerance(_n, path),
            lambda finding, _n=name: baseline.finding_tolerance(_n, finding),
        )
        if _reference_changed(base, now):
            out.reference_changed.append((name, dim, base.get("reference"), now.get("reference")))
    out.missing += [m for m in unmeasured if m not in out.missing]

    def in_scope(name: str, dim: int) -> bool:
        return (not patterns or any(fnmatch.fnmatchcase(name, p) for p in patterns)) and (dims is None or dim in dims)

    out.unused = [
        (name, dim) for name, dim, _ in baseline.entries() if in_scope(name, dim) and (name, dim) not in measured
    ]
    return out


def _reference_changed(base: Mapping[str, Any], now: Mapping[str, Any]) -> bool:
    """Were the two entries measured against different truths?  The exact gradient gained or
    lost, or another reference method (its label where the entry has no method)."""
    if now.get("status", "ok") != "ok" or base.get("status", "ok") != "ok":
        return False
    if bool(base.get("symbolic")) != bool(now.get("symbolic")):
        return True
    for key in ("reference_method", "reference"):
        b, n = base.get(key), now.get(key)
        if b is not None and n is not None:
            return b != n
    return False
