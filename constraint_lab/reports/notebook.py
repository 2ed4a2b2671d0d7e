"""``cl.report(...)``: the comparison report as a Python object, for scripts and notebooks.

The object holds the JSON document (``.json``, the same as ``constraint-lab report --json``)
and renders it like the CLI: ``to_html()`` (the self-contained page of ``--html``, plots
embedded), ``to_markdown()``, ``str()`` (the terminal table).  In Jupyter it displays itself:
``_repr_html_`` is the same page as a fragment -- summary table, notes and one section with
plots per entry -- its style scoped to the fragment so the notebook's own tables keep theirs.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, cast

from ..harness.schema import Document, Entry

if TYPE_CHECKING:
    from ..registry import Registry

ROOT_CLASS = "constraint-lab-report"


class Report:
    """A comparison report: the JSON document and its renderings.

    >>> import constraint_lab as cl
    >>> r = cl.report("distance", dims=[2], samples=4, registry=cl.load(plugins_dir=False, entry_points=False))
    >>> r.ok, [(e["name"], e["dim"]) for e in r.entries]
    (True, [('distance', 2)])
    >>> "<table" in r._repr_html_() and "data:image/png;base64," in r._repr_html_()
    True
    """

    def __init__(self, doc: Mapping[str, Any]):
        self.json: Document = cast(Document, dict(doc))  # run_report's, or read back from JSON
        """The JSON document (plain data: ``json.dumps`` it, or see docs/report.md)."""

    @property
    def entries(self) -> list[Entry]:
        """One entry per constraint and dimension (``json["constraints"]``)."""
        return self.json["constraints"]

    @property
    def ok(self) -> bool:
        """Whether every entry was measured (none failed)."""
        return all(e.get("status") == "ok" for e in self.entries)

    def entry(self, name: str, dim: int) -> Entry:
        """The entry of constraint ``name`` in ``dim``; KeyError naming what there is."""
        for e in self.entries:
            if e["name"] == name and int(e["dim"]) == int(dim):
                return e
        have = ", ".join(f"{e['name']} {e['dim']}D" for e in self.entries) or "none"
        raise KeyError(f"no entry for constraint '{name}' in {dim}D (entries: {have})")

    def dumps(self) -> str:
        """The JSON text (``--json``)."""
        from ..io import dumps_json

        return dumps_json(self.json)

    def to_html(self) -> str:
        """The self-contained HTML page of ``--html`` (plots embedded as PNG)."""
        from . import html

        return html.render(self.json)

    def to_markdown(self) -> str:
        """The Markdown summary of ``--markdown``."""
        from . import markdown

        return markdown.render(self.json)

    def __str__(self) -> str:
        from . import terminal

        return terminal.render(self.json)

    def __repr__(self) -> str:
        failed = sum(1 for e in self.entries if e.get("status") != "ok")
        return (
            f"<Report {len(self.entries)} entries, {failed} failed, "
            f"{self.json['settings']['samples']} samples, seed {self.json['settings']['seed']}>"
        )

    def _repr_html_(self) -> str:
        """The HTML page as a fragment for a notebook cell, its CSS scoped to the fragment."""
        page = self.to_html()
        style = re.search(r"<style>(.*?)</style>", page, re.S)
        body = re.search(r"<body>(.*)</body>", page, re.S)
        css = _scoped(style.group(1)) if style else ""
        return f'<div class="{ROOT_CLASS}"><style>{css}</style>{body.group(1) if body else page}</div>'


def _scoped(css: str) -> str:
    """Prefix every selector with the fragment's class (``body`` becomes the fragment)."""

    def scope(match: re.Match) -> str:
        selectors = [s.strip() for s in match.group(1).split(",")]
        scoped = [f".{ROOT_CLASS}" if s == "body" else f".{ROOT_CLASS} {s}" for s in selectors if s]
        return ", ".join(scoped) + " {"

    return re.sub(r"([^{}]+)\{", scope, css)


def report(
    names: str | Iterable[str] | None = None,
    dims: Iterable[int] | None = None,
    samples: int = 64,
    seed: int = 0,
    registry: "Registry | None" = None,
    *,
    backend: str = "numpy",
    device: str | None = None,
) -> Report:
    """Measure constraints as ``constraint-lab report`` does and return a :class:`Report`.

    ``names``: a name or shell glob, or several (None: every registered constraint);
    ``dims``: restrict the dimensions; ``registry``: where the names are looked up (default
    ``cl.load()``: the built-in library, entry points and the plugins folder, as the CLI finds
    them); ``backend``/``device``: what runs the coupled-system convergence run (as
    ``--backend``/``--device``).  A name that matches nothing raises ``LookupError`` saying
    what is registered.
    """
    from ..harness import run_report

    if registry is None:
        from ..registry import load

        registry = load()
    patterns = (names,) if isinstance(names, str) else tuple(names or ())
    chosen, unmatched = registry.select(patterns)
    if unmatched:
        raise LookupError(registry.no_match_message(unmatched))
    return Report(
        run_report(chosen, registry=registry, dims=dims, samples=samples, seed=seed, backend=backend, device=device)
    )
