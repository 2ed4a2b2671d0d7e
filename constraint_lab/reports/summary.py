"""The one-row-per-entry summary the terminal table and the Markdown table share."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..gradients import DEFAULT_METHOD, EXACT_METHOD, METHODS
from ..harness.schema import Document, Entry
from .formatting import fmt_fixed, fmt_iterations, fmt_sci


def headers() -> tuple[str, ...]:
    """Median relative error per FD method of the table (``(ref)`` marks the FD method that is
    the reference of an untraceable constraint); best step and µs per gradient of central
    differences; observed order of forward/central; iterations of the isolated projection
    with central differences and with the reference gradient."""
    return ("constraint", "dim", "reference", *METHODS.fd, "best step", "order f/c", "iters FD/exact", "µs/grad")


COLUMN_HELP: dict[str, str] = {
    "reference": "what the errors are measured against: symbolic (the exact sympy gradient in 40-digit "
    "mpmath), or the best finite difference (FD) of an untraceable constraint, whose own "
    "column then reads (ref)",
    **{
        m: "median relative gradient error ||g - g_ref|| / ||g_ref|| of each finite-difference "
        "method at its default step"
        for m in METHODS.fd
    },
    "best step": "the relative step (h / configuration size) with the smallest central error in the sweep",
    "order f/c": "observed order of the error against the step, forward / central (theory: 1 / 2)",
    "iters FD/exact": "iterations of an isolated projection from perturbed poses to tolerance, with "
    "central differences / with the reference gradient",
    "µs/grad": "microseconds per central-difference gradient of one configuration",
    "coupled rate": "linear convergence rate of a coupled random system (violation ratio per sweep; smaller is faster)",
}
"""What each column means, for the legend under the terminal and Markdown tables and the
``title`` of each HTML header cell (``docs/report.md`` defines every metric)."""

REPORT_DOC = "docs/report.md"

NOISE_FLOOR_TEXT = "at noise floor"
"""What a coupled rate reads where it was not measurable: the first sweep at the scene's
rounding noise already (``coupled_at_noise_floor``)."""


def coupled_rate_text(convergence: Mapping[str, Any]) -> str:
    """A convergence entry's coupled rate as text: the number, or :data:`NOISE_FLOOR_TEXT`."""
    if convergence.get("coupled_at_noise_floor"):
        return NOISE_FLOOR_TEXT
    return fmt_fixed(convergence.get("coupled_rate"), 3)


def documentation_url() -> str | None:
    """The installed package's documentation URL (its ``Documentation`` project URL), or None
    when it declares none: what report links may point at on any machine."""
    from importlib.metadata import PackageNotFoundError, metadata

    try:
        urls = metadata("constraint-lab").get_all("Project-URL") or []
    except PackageNotFoundError:
        return None
    for entry in urls:
        label, _, url = entry.partition(",")
        if label.strip().lower() in ("documentation", "docs") and url.strip().startswith(("https://", "http://")):
            return url.strip()
    return None


def legend_lines(columns) -> list[str]:
    """``column: meaning`` for each column that has a help text; columns that mean the same
    (the methods' errors) share one line.

    >>> legend_lines(["forward", "central", "best step"])[0][:34]
    'forward, central: median relative '
    """
    groups: dict[str, list[str]] = {}
    for c in columns:
        if c in COLUMN_HELP:
            groups.setdefault(COLUMN_HELP[c], []).append(c)
    return [f"{', '.join(cols)}: {text}" for text, cols in groups.items()]


def short_reference(entry: Entry) -> str:
    """``symbolic`` or e.g. ``extrapolated (FD)`` for an untraceable constraint."""
    method = entry.get("reference_method")
    if method is None:
        return "-"
    m = METHODS.get(method)
    label = method if m is None else m.label
    return label if m is not None and m.exact else f"{label} (FD)"


def summary_row(entry: Entry) -> list[str]:
    """The summary cells of one entry (``FAILED`` rows carry only name and dim)."""
    if entry["status"] != "ok":
        return [entry["name"], str(entry["dim"]), "FAILED"] + [""] * (len(headers()) - 3)
    g: Mapping[str, Mapping[str, Any]] = entry["gradient"]
    conv: Mapping[str, Mapping[str, Any]] = entry["convergence"]
    central = g.get(DEFAULT_METHOD, {})
    exact = entry.get("reference_method")
    iters = (
        f"{fmt_iterations(conv.get(DEFAULT_METHOD, {}).get('iterations'))}/"
        f"{fmt_iterations(conv.get(exact, {}).get('iterations')) if exact else '-'}"
    )
    us = central.get("seconds_per_gradient")
    return [
        entry["name"],
        str(entry["dim"]),
        short_reference(entry),
        *("(ref)" if m == exact else fmt_sci(g.get(m, {}).get("median_error")) for m in METHODS.fd),
        fmt_sci(central.get("best_step")),
        f"{fmt_fixed(g.get('forward', {}).get('order'))}/{fmt_fixed(central.get('order'))}",
        iters,
        "-" if us is None else f"{us * 1e6:.2f}",
    ]


def settings_line(doc: Document) -> str:
    """``constraint_lab 0.1.0 · 64 samples · seed 0 · declared dims`` (Markdown and HTML),
    then the backend of the coupled run when it is not numpy (``· coupled on warp (cpu)``)."""
    s = doc["settings"]
    dims = "declared dims" if s["dims"] is None else "dims " + "/".join(map(str, s["dims"]))
    return (
        f"constraint_lab {doc['constraint_lab']} · {s['samples']} samples · seed {s['seed']} · {dims}"
        + backend_note(s, " · ")
    )


def backend_note(settings: Mapping[str, Any], sep: str) -> str:
    """``sep + "coupled on warp (cpu)"`` when a backend other than numpy ran the coupled
    system, else ``""`` (a report of an older schema has no such setting)."""
    backend = settings.get("backend") or "numpy"
    if backend == "numpy":
        return ""
    device = settings.get("device")
    return f"{sep}coupled on {backend}" + (f" ({device})" if device else "")


def notes(doc: Document) -> list[tuple[str, str]]:
    """``(entry label, message)`` for every failure and warning, in report order."""
    out = []
    for e in doc["constraints"]:
        label = f"{e['name']} {e['dim']}D"
        if e["status"] != "ok":
            out.append((label, f"FAILED: {e['failure']}"))
            continue
        out.extend((label, w) for w in e["warnings"])
    return out


SINGULAR_KINDS = {
    "coincident": "where two points coincide",
    "near-collinear": "at collinear points",
    "near-flat": "at coplanar points",
}


def singularity_note(doc: Document) -> str | None:
    """One line for the expected singularities of the formulas (not warnings): which entries
    are singular where, and what it means.

    >>> singularity_note({"constraints": [{"name": "angle", "dim": 2, "status": "ok",
    ...                                     "singularities": ["coincident"]}]}).split(" -- ")[0]
    'expected singularities (not problems): where two points coincide: angle 2D'
    """
    by_kind: dict[str, list[str]] = {}
    for e in doc["constraints"]:
        for kind in e.get("singularities") or []:
            by_kind.setdefault(kind, []).append(f"{e['name']} {e['dim']}D")
    if not by_kind:
        return None
    where = "; ".join(f"{SINGULAR_KINDS.get(k, k)}: {', '.join(v)}" for k, v in by_kind.items())
    return (
        f"expected singularities (not problems): {where} -- there the exact gradient is "
        "undefined, or changes on a scale far below any finite-difference step, so finite "
        "differences are inaccurate close to those poses, as theory says"
    )


def solver_cost_lines(doc: Document) -> list[str]:
    """A heading and one line per measured entry of the compiled solver's cost per method
    (``report --backend warp``), or ``[]`` when the report ran on numpy.

    >>> doc = {"settings": {"backend": "warp", "device": "cpu"}, "constraints": [
    ...     {"name": "distance", "dim": 3, "status": "ok", "convergence": {
    ...         "central": {"solver_seconds_per_constraint_iteration": 4.1e-8},
    ...         "symbolic": {"solver_seconds_per_constraint_iteration": 1.7e-8},
    ...         "complex": {"solver_seconds_per_constraint_iteration": None}}}]}
    >>> print("\\n".join(solver_cost_lines(doc)))
    solver cost on warp (cpu), ns per constraint-iteration (colored sweeps, compile excluded):
    distance 3D: central 41, symbolic 17 (exact 2.4x faster than central)
    """
    note = backend_note(doc["settings"], "")
    if not note:
        return []
    lines = []
    for e in doc["constraints"]:
        timed = {m: c.get("solver_seconds_per_constraint_iteration") for m, c in (e.get("convergence") or {}).items()}
        cost = {m: v for m, v in timed.items() if v is not None}
        if e.get("status") != "ok" or not cost:
            continue
        line = f"{e['name']} {e['dim']}D: " + ", ".join(f"{m} {v * 1e9:.0f}" for m, v in cost.items())
        fd, exact = cost.get(DEFAULT_METHOD), cost.get(EXACT_METHOD)
        if fd and exact:
            line += f" (exact {fd / exact:.1f}x faster than {DEFAULT_METHOD})"
        lines.append(line)
    if not lines:
        return []
    head = note.replace("coupled on ", "solver cost on ")
    return [f"{head}, ns per constraint-iteration (colored sweeps, compile excluded):", *lines]


def verdict(doc: Document) -> str:
    """``"20 entries, 0 failed, 7 warnings"``."""
    entries = doc["constraints"]
    failed = sum(e["status"] != "ok" for e in entries)
    warned = sum(len(e["warnings"]) for e in entries if e["status"] == "ok")
    return (
        f"{len(entries)} entr{'y' if len(entries) == 1 else 'ies'}, {failed} failed, "
        f"{warned} warning{'' if warned == 1 else 's'}"
    )


def closing_sections(doc: Document, *, notes_head: str, note, paragraph, item, list_gap: str = "") -> list[str]:
    """What every text report puts under its table, in one order: the failures and warnings,
    the expected singularities, the compiled solver's cost, the verdict.  The format differs
    only in how text is written, so each renderer passes its own: ``note(label, message)``
    for one failure or warning (under ``notes_head``), ``paragraph(text)`` for a line of
    ours, ``item(text)`` for one line of a list (after ``list_gap``: Markdown wants a blank line).

    >>> doc = {"settings": {"backend": "numpy"},
    ...        "constraints": [{"name": "area", "dim": 2, "status": "failed", "failure": "no"}]}
    >>> closing_sections(doc, notes_head="", note=lambda k, m: f"{k}: {m}", paragraph=str, item=str)
    ['', 'area 2D: FAILED: no', '\\n1 entry, 1 failed, 0 warnings\\n']
    """
    out = []
    listed = notes(doc)
    if listed:
        out.append(notes_head)
        # messages come from user code: each renderer's ``note`` writes them as literal text
        out.extend(note(label, msg) for label, msg in listed)
    singular = singularity_note(doc)
    if singular:
        out.append(f"\n{paragraph(singular)}\n")
    cost = solver_cost_lines(doc)
    if cost:
        out.append(f"\n{paragraph(cost[0])}\n{list_gap}" + "".join(item(line) for line in cost[1:]))
    out.append(f"\n{verdict(doc)}\n")
    return out
