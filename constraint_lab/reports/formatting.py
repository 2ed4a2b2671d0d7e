"""Every table renderer and number formatter of the reports, the regression check and the CLI.

One home, in the reporting layer, so that the report renderers (:mod:`.terminal`,
:mod:`.markdown`, :mod:`.html`), ``regression/`` and the CLI (``plugins``, ``list``) format
alike without a library module importing the CLI (see ``docs/architecture.md``).

>>> fmt_sci(3.14159e-11), fmt_sci(None), fmt_sci(0.0)
('3.1e-11', '-', '0')
>>> format_number(1.23456e-11), format_number(3.0), format_number(None), format_number(True)
('1.23e-11', '3', 'none', 'true')
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..text import printable

__all__ = ["fmt_fixed", "fmt_iterations", "fmt_sci", "format_number", "markdown_cell", "markdown_table", "render_table"]


# ----------------------------------------------------------------------------- numbers


def fmt_sci(x: Any, digits: int = 1) -> str:
    """``1.2e-08`` style; ``-`` for missing values (report tables)."""
    if x is None:
        return "-"
    if x == 0:
        return "0"
    return f"{x:.{digits}e}"


def fmt_fixed(x: Any, digits: int = 2) -> str:
    """``0.75`` style; ``-`` for missing values (report tables)."""
    return "-" if x is None else f"{x:.{digits}f}"


def fmt_iterations(x: Any) -> str:
    """An iteration count (a median may be fractional): ``3``, ``2.5``; ``-`` when missing."""
    if x is None:
        return "-"
    return str(int(x)) if float(x).is_integer() else f"{x:.1f}"


def format_number(v: Any) -> str:
    """Short, unambiguous numbers for the check's tables: 3 significant digits, integers as
    integers, ``none``/``true``/``false`` spelled out (a baseline value may be any of them)."""
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v.is_integer() and abs(v) < 1e6:
            return str(int(v))
        return f"{v:.3g}"
    return str(v)


# ----------------------------------------------------------------------------- tables


def render_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain-text table for the terminal (stable widths): left-aligned text, right-aligned
    numbers, a rule under the header.

    >>> print(render_table(["a", "n"], [["x", 1], ["yy", 22]]), end="")
    a    n
    --  --
    x    1
    yy  22
    """
    # cells hold plugin text (docstrings, sources): control characters shown as escapes
    cells = [[printable(h) for h in headers]] + [["" if v is None else printable(v) for v in r] for r in rows]
    numeric = [all(_is_number(r[i]) for r in rows) and bool(rows) for i in range(len(headers))]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]

    def line(r):
        parts = [(c.rjust(w) if num else c.ljust(w)) for c, w, num in zip(r, widths, numeric)]
        return "  ".join(parts).rstrip()

    out = [line(cells[0]), "  ".join("-" * w for w in widths)]
    out += [line(r) for r in cells[1:]]
    return "\n".join(out) + "\n"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def markdown_cell(text: str) -> str:
    """A table cell the caller formatted (numbers, names, `code`): kept on one line, its pipes
    escaped, control characters shown as escapes.  Free text (messages, docstrings) goes
    through :func:`constraint_lab.text.markdown_text` first."""
    return printable(" ".join(str(text).splitlines())).replace("|", "\\|")


def markdown_table(headers, rows) -> str:
    """A GitHub pipe table: the first three columns (names) left-aligned, the others
    (numbers) right."""
    out = [
        "| " + " | ".join(markdown_cell(h) for h in headers) + " |",
        "|" + "|".join("---" if i < 3 else "---:" for i in range(len(headers))) + "|",
    ]
    out += ["| " + " | ".join(markdown_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(out) + "\n"
