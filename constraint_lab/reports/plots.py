"""Figures of one report entry, as PNG bytes (matplotlib's object API: no pyplot, no global
backend switch, safe to call from any program).

Three panels: median gradient error against the relative step for every method (log-log,
the default step marked), isolated-projection residual against iteration for every method and
the reference gradient, and the coupled system's largest violation against sweep.
"""

from __future__ import annotations

import io
import math

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullLocator

from ..gradients import METHODS
from ..harness.schema import Entry
from ..text import PLAIN_TEXT, printable

FLOOR = 1e-18
"""Zeros are drawn at this value (a log axis has no zero)."""


def _decade(value: float, _pos=None) -> str:
    return f"1e{math.log10(value):+.0f}".replace("+", "") if value > 0 else ""


def _clip(values):
    return [FLOOR if (v is None or v <= FLOOR) else v for v in values]


def _floor_note(ax, drawn: bool) -> None:
    """Say that values of exactly zero sit on the floor line (a log axis has no zero)."""
    if drawn:
        ax.axhline(FLOOR, color="grey", linewidth=0.6, linestyle="-.")
        ax.set_title(f"{ax.get_title()}\n(a residual of exactly 0 is drawn at {_decade(FLOOR)})", fontsize=8)


def _label(entry: Entry, method: str) -> str:
    m = METHODS.get(method)
    if m is not None and m.exact:
        return m.legend
    if entry.get("reference_method") == method:
        return f"{method} (= reference)"
    return METHODS.legend(method)


def error_vs_step(ax, entry: Entry) -> None:
    for method, g in entry["gradient"].items():
        if not g.get("sweep"):
            continue
        style = METHODS.style(method)
        steps = [p["step"] for p in g["sweep"]]
        ax.loglog(
            steps,
            _clip([p["median_error"] for p in g["sweep"]]),
            color=style["color"],
            marker=style["marker"],
            markersize=3,
            linewidth=1.2,
            label=_label(entry, method),
        )
        if g["median_error"] is not None and g["step"] >= 1e-16:
            ax.loglog(
                [g["step"]],
                _clip([g["median_error"]]),
                color=style["color"],
                marker="*",
                markersize=11,
                markeredgecolor="black",
                linestyle="",
            )
    ax.set_xlabel("relative step h / L")
    ax.set_ylabel("median relative error")
    ax.set_title("gradient error vs step (★ default step)", fontsize=9)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=7)


def residual_vs_iteration(ax, entry: Entry, tolerance: float | None) -> None:
    zeros = False
    for method, c in entry["convergence"].items():
        if not c.get("history"):
            continue
        style = METHODS.style(method)
        zeros |= any(v is not None and v <= FLOOR for v in c["history"])
        ax.semilogy(
            range(len(c["history"])),
            _clip(c["history"]),
            color=style["color"],
            marker=style["marker"] or None,
            markersize=3,
            linestyle=style["linestyle"],
            linewidth=1.2,
            label=_label(entry, method),
        )
    if tolerance:
        ax.axhline(tolerance, color="grey", linewidth=0.8, linestyle=":", label="tolerance")
    ax.set_xlabel("iteration")
    ax.set_ylabel("median residual r_k")
    ax.set_title("isolated projection: FD vs exact", fontsize=9)
    _floor_note(ax, zeros)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)


def coupled_vs_sweep(ax, entry: Entry) -> None:
    drawn = zeros = False
    curves = [(m, c.get("coupled_history") or []) for m, c in entry["convergence"].items()]
    curves = [(m, h) for m, h in curves if h]
    for i, (method, hist) in enumerate(curves):
        drawn = True
        style = METHODS.style(method)
        zeros |= any(v is not None and v <= FLOOR for v in hist)
        # the methods' curves usually coincide: markers at staggered sweeps and thinner lines
        # drawn later keep every one of them visible
        every = max(1, len(hist) // 6)
        ax.semilogy(
            range(1, len(hist) + 1),
            _clip(hist),
            color=style["color"],
            linestyle=style["linestyle"],
            linewidth=2.2 - 0.35 * i,
            alpha=0.85,
            marker=style["marker"] or "x",
            markersize=4,
            markevery=(i * every // max(len(curves), 1), every),
            label=_label(entry, method),
        )
    ax.set_xlabel("sweep (colored Gauss-Seidel)")
    ax.set_ylabel("max violation")
    ax.set_title("coupled random system", fontsize=9)
    _floor_note(ax, zeros)
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "not measured", ha="center", va="center", transform=ax.transAxes)


def entry_figure(entry: Entry, tolerance: float | None = None, dpi: int = 80) -> bytes:
    """The three panels of ``entry`` as PNG bytes."""
    fig = Figure(figsize=(12, 3.6), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    error_vs_step(axes[0], entry)
    residual_vs_iteration(axes[1], entry, tolerance)
    coupled_vs_sweep(axes[2], entry)
    for ax in axes:
        # plain "1e-08" labels: mathtext "10^{-8}" is most of the drawing time; no minor ticks
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "log":
                axis.set_major_formatter(FuncFormatter(_decade))
                axis.set_minor_locator(NullLocator())
    fig.suptitle(
        printable(f"{entry['name']} {entry['dim']}D — reference: {entry.get('reference') or '—'}"),
        fontsize=10,
        **PLAIN_TEXT,
    )  # names and labels are text, never math markup
    fig.subplots_adjust(
        left=0.06, right=0.99, bottom=0.15, top=0.80, wspace=0.28
    )  # not tight_layout: faster (docs/performance.md)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()
