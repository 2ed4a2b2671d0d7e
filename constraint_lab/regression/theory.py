"""What finite differences should achieve, from their theory, as checks on a report entry.

A difference quotient with relative step ``h`` has truncation error ``O(h^p)`` and rounding
error ``O(eps / h)``; at the default steps the two balance at ``eps^(p/(p+1))``.  Each
method's limit, ``error_limit`` in :data:`constraint_lab.gradients.METHODS`, allows the median
error a factor of roughly 300 over that for conditioning; a median beyond it means the step
rule, the method or the constraint is broken.  A method of the report that the table does
not know is a regressed finding, never silently skipped.

A method whose theory assumes an analytic function (complex step) is judged only where it
beats the default method (central differences): an error worse than that means a
non-analytic operation, outside its theory (the report warns).

Convergence: with a gradient that good, Gauss-Newton projection loses at most a couple of
iterations to the exact gradient, so FD may need at most ``ITERATION_SLACK`` more.

>>> entry = {"name": "spring", "dim": 2, "status": "ok", "symbolic": {"available": True},
...          "gradient": {"central": {"available": True, "median_error": 2e-7}},
...          "convergence": {"central": {"iterations": 3.0}, "symbolic": {"iterations": 3.0}}}
>>> [(f.metric, f.allowed) for f in theory_findings(entry) if f.regressed]
[('gradient.central.median_error', '<= 1e-08')]
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..gradients import DEFAULT_METHOD, EXACT_METHOD, METHODS, REFERENCE_CANDIDATES
from ..harness.schema import Entry
from ..reports.formatting import format_number
from .compare import Finding, failed_finding

ITERATION_SLACK = 2
"""FD projection may take this many more iterations than projection with the exact gradient."""


def theory_findings(entry: Entry) -> list[Finding]:
    """Findings for one report entry: each FD method's median error against its theoretical
    limit, and each FD method's iterations against the exact gradient's.

    Without the exact gradient the reference is itself a finite difference (complex step or
    extrapolated, ``REFERENCE_CANDIDATES``), so no method can be judged finer than the coarsest
    reference candidate's limit (extrapolated's), and there are no exact iterations to compare with.
    """
    name, dim = entry["name"], int(entry["dim"])
    if entry.get("status", "ok") != "ok":
        return [failed_finding(name, dim, entry)]
    exact = bool((entry.get("symbolic") or {}).get("available"))
    gradient: Mapping[str, Mapping[str, Any]] = entry.get("gradient") or {}
    findings = []
    reference_floor = max(METHODS[m].error_limit for m in REFERENCE_CANDIDATES)
    for method, metrics in sorted(gradient.items()):
        m = METHODS.get(method)
        now = metrics.get("median_error")
        if m is None or m.exact:
            findings.append(
                Finding(
                    name,
                    dim,
                    f"gradient.{method}.median_error",
                    "theory",
                    now,
                    "a finite-difference method of gradients.METHODS",
                    True,
                    note=f"no theoretical limit for {method!r}: not an FD method of this version",
                )
            )
            continue
        if not metrics.get("available", True):
            continue  # a method that cannot run here (complex step on a real-only op) is reported, not judged
        if m.analytic_only and not _analytic(gradient, method):
            continue  # the method's theory assumes an analytic function; this one is not
        limit = m.error_limit if exact else max(m.error_limit, reference_floor)
        findings.append(
            Finding(
                name,
                dim,
                f"gradient.{method}.median_error",
                "theory",
                now,
                f"<= {format_number(limit)}",
                now is None or now > limit,
            )
        )
    conv: Mapping[str, Mapping[str, Any]] = entry.get("convergence") or {}
    ref = (conv.get(EXACT_METHOD) or {}).get("iterations") if exact else None
    if ref is not None:
        for method, metrics in sorted(conv.items()):
            if method == EXACT_METHOD:
                continue
            now = metrics.get("iterations")
            limit = ref + ITERATION_SLACK
            findings.append(
                Finding(
                    name,
                    dim,
                    f"convergence.{method}.iterations",
                    f"exact {format_number(ref)}",
                    now,
                    f"<= {format_number(limit)}",
                    now is None or now > limit,
                )
            )
    return findings


def _analytic(gradient: Mapping[str, Any], method: str) -> bool:
    """Is ``method`` (complex step) plausibly valid here?  On an analytic function it beats
    central differences by orders of magnitude (no cancellation); an error *worse* than
    central's means an operation that is not analytic (``np.abs`` of a complex number,
    ``.real``), for which complex step has no theory to hold it to.  The report warns."""
    cpx = (gradient.get(method) or {}).get("median_error")
    central = (gradient.get(DEFAULT_METHOD) or {}).get("median_error")
    return cpx is None or central is None or cpx <= central
