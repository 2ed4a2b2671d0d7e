"""What finite differences should achieve, from their theory, as checks on a report entry.

A difference quotient with relative step ``h`` has truncation error ``O(h^p)`` and rounding
error ``O(eps / h)``; at the default steps of :mod:`constraint_lab.gradients.steps` the two
balance at ``eps^(p/(p+1))``: about 1e-8 for forward (p = 1), 4e-11 for central (p = 2),
3e-13 for Richardson (p = 4), and eps for complex step, which has no cancellation.  The
thresholds below allow the median error a factor of roughly 300 over that for conditioning
(an error function that loses two or three digits on its own is still a good constraint);
a median beyond them means the step rule, the method or the constraint is broken.

Complex step is judged only where it beats central differences: an error worse than
central's means a non-analytic operation, outside complex step's theory (the report warns).

Convergence: with a gradient that good, Gauss-Newton projection loses at most a couple of
iterations to the exact gradient, so FD may need at most ``ITERATION_SLACK`` more.

>>> entry = {"name": "spring", "dim": 2, "status": "ok", "symbolic": {"available": True},
...          "gradient": {"central": {"available": True, "median_error": 2e-7}},
...          "convergence": {"central": {"iterations": 3.0}, "symbolic": {"iterations": 3.0}}}
>>> [(f.metric, f.allowed) for f in theory_findings(entry) if f.regressed]
[('gradient.central.median_error', '<= 1e-08')]
"""

from __future__ import annotations

from typing import Any, Mapping

from .compare import Finding, failed_finding
from .tolerances import format_number

MEDIAN_ERROR_LIMIT: dict[str, float] = {
    "forward": 1e-5,
    "central": 1e-8,
    "richardson": 1e-10,
    "complex": 1e-12,
}
"""Largest acceptable median relative gradient error at the default step, per method."""

ITERATION_SLACK = 2
"""FD projection may take this many more iterations than projection with the exact gradient."""


def theory_findings(entry: Mapping[str, Any]) -> list[Finding]:
    """Findings for one report entry: each FD method's median error against its theoretical
    limit, and each FD method's iterations against the exact gradient's.

    Without the exact gradient the reference is itself a finite difference (complex step or
    Richardson), so no method can be judged finer than Richardson's limit, and there are no
    exact iterations to compare with.
    """
    name, dim = entry["name"], int(entry["dim"])
    if entry.get("status", "ok") != "ok":
        return [failed_finding(name, dim, entry)]
    exact = bool((entry.get("symbolic") or {}).get("available"))
    gradient = entry.get("gradient") or {}
    findings = []
    for method, metrics in sorted(gradient.items()):
        if method not in MEDIAN_ERROR_LIMIT or not metrics.get("available", True):
            continue  # a method that cannot run here (complex step on a real-only op) is reported, not judged
        if method == "complex" and not _analytic(gradient):
            continue  # complex step's theory assumes an analytic function; this one is not
        limit = MEDIAN_ERROR_LIMIT[method] if exact else max(MEDIAN_ERROR_LIMIT[method],
                                                             MEDIAN_ERROR_LIMIT["richardson"])
        now = metrics.get("median_error")
        findings.append(Finding(name, dim, f"gradient.{method}.median_error", "theory", now,
                                f"<= {format_number(limit)}", now is None or now > limit))
    conv = entry.get("convergence") or {}
    ref = (conv.get("symbolic") or {}).get("iterations") if exact else None
    if ref is not None:
        for method, metrics in sorted(conv.items()):
            if method == "symbolic":
                continue
            now = metrics.get("iterations")
            limit = ref + ITERATION_SLACK
            findings.append(Finding(name, dim, f"convergence.{method}.iterations",
                                    f"exact {format_number(ref)}", now, f"<= {format_number(limit)}",
                                    now is None or now > limit))
    return findings


def _analytic(gradient: Mapping[str, Any]) -> bool:
    """Is complex step plausibly valid here?  On an analytic function it beats central
    differences by orders of magnitude (no cancellation); an error *worse* than central's
    means an operation that is not analytic (``np.abs`` of a complex number, ``.real``), for
    which complex step has no theory to hold it to.  The report warns about it."""
    cpx = (gradient.get("complex") or {}).get("median_error")
    central = (gradient.get("central") or {}).get("median_error")
    return cpx is None or central is None or cpx <= central
