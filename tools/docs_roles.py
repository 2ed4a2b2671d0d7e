"""A griffe extension for the docs site (mkdocs.yml): docstrings read well as Markdown.

The package's docstrings are written for readers of the source and for ``help()``: Sphinx
roles (``:class:`~constraint_lab.Scene```), double-backquoted code and doctest examples.
mkdocstrings renders docstrings as Markdown, where a role would show as raw text and a
doctest as a paragraph.  This extension rewrites each docstring before it is rendered: a role
becomes inline code of its target (the last component after ``~``, the text before
``<target>`` when it has one), and each doctest example becomes a ``pycon`` code block.  The
docstrings in the source are left as they are.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:[a-z]+:)?[a-z]+:`([^`]+)`")


def _target(text: str) -> str:
    named = re.fullmatch(r"(.*?)\s*<([^>]+)>", text, re.S)
    if named:
        return named.group(1)
    return text[1:].rsplit(".", 1)[-1] if text.startswith("~") else text


def plain_roles(text: str) -> str:
    """``text`` with every Sphinx role made inline code and every doctest a code block."""
    text = ROLE.sub(lambda m: f"`{_target(m.group(1))}`", text)
    out: list[str] = []
    in_example = False
    for line in text.split("\n"):
        starts = line.lstrip().startswith(">>>")
        if starts and not in_example:
            out.append("```pycon")
            in_example = True
        elif in_example and not line.strip():
            out.append("```")
            in_example = False
        out.append(line.strip() if in_example else line)
    if in_example:
        out.append("```")
    return "\n".join(out)


class SphinxRoles(griffe.Extension):
    """Rewrite every docstring with :func:`plain_roles` as griffe loads the package."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = plain_roles(obj.docstring.value)
