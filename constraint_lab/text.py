"""Free text (docstrings, exception messages, plugin strings, file names) made safe for each
output format.

Names of constraints and scenes are plain identifiers (:mod:`constraint_lab.names`), but the
text around them comes from user code and untrusted files: an exception message holding a
terminal escape sequence, a docstring holding ``*/`` or a NUL, a baseline path holding a
backtick.  Each writer passes such text through the function of its format:

* :func:`printable` -- terminal, CI logs and comments of generated code: control characters,
  invisible format characters (zero-width spaces, bidi overrides) and lone surrogates are
  shown as escapes (``\\x1b``, ``\\u200b``, ``\\udcff``);
* :func:`xml_text` -- JUnit XML: the characters XML 1.0 forbids are shown as escapes (the
  file stays well-formed);
* :func:`markdown_text` -- Markdown and ``$GITHUB_STEP_SUMMARY``: Markdown and HTML syntax is
  escaped (no fake heading, link, image or table cell), and :func:`printable` applied;
* :func:`html_text` -- HTML pages (the report, notebook cells): markup escaped and
  :func:`printable` applied (a lone surrogate from a file name is shown, never an encoding
  error);
* :func:`script_json` -- JSON data inlined in an HTML ``<script>`` (the player): ``<``, ``>``
  and ``&`` written as JSON's ``\u003c`` escapes, so no text can close the element, open a
  comment or start a tag, and the data still parses as the same JSON;
* matplotlib labels: :data:`PLAIN_TEXT` (keyword arguments of a ``Text``: no math markup,
  no TeX, whatever the user's matplotlibrc says) with :func:`printable`.

>>> printable("red \\x1b[31m alert")
'red \\\\x1b[31m alert'
>>> markdown_text("# big ![x](http://e/x.png) | cell")
'\\\\# big \\\\!\\\\[x\\\\](http://e/x.png) \\\\| cell'
"""

from __future__ import annotations

import html
import re
import unicodedata
from typing import Any

PLAIN_TEXT = {"parse_math": False, "usetex": False}
"""Keyword arguments that make a matplotlib text literal: ``a$x$b`` is drawn as typed."""

_HIDDEN = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}
"""Unicode categories never written raw: controls, format characters (zero-width, bidi),
surrogates, private use, unassigned, line and paragraph separators."""


def _escape(ch: str) -> str:
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


def printable(text: Any, *, newlines: bool = False) -> str:
    """``text`` with every control, format or surrogate character shown as an escape
    (``newlines=True`` keeps ``\\n``: multi-line tables).  Tabs are kept."""
    text = str(text)
    if text.isprintable():
        return text
    keep = "\t\n" if newlines else "\t"
    return "".join(
        ch if ch in keep or (ch.isprintable() or ch == " ") or unicodedata.category(ch) not in _HIDDEN else _escape(ch)
        for ch in text
    )


def _xml_ok(ch: str) -> bool:
    code = ord(ch)
    return (
        code in (0x9, 0xA, 0xD) or 0x20 <= code <= 0xD7FF or 0xE000 <= code <= 0xFFFD or 0x10000 <= code <= 0x10FFFF
    ) and not 0x7F <= code <= 0x9F


def xml_text(text: Any) -> str:
    """``text`` with the characters XML 1.0 does not allow (C0 controls but tab and newlines,
    surrogates, U+FFFE/U+FFFF -- and C1 controls, discouraged) shown as escapes."""
    text = str(text)
    if all(_xml_ok(ch) for ch in text):
        return text
    return "".join(ch if _xml_ok(ch) else _escape(ch) for ch in text)


def xml_tree(root) -> None:
    """Apply :func:`xml_text` to every text, tail and attribute of an ElementTree, in place."""
    for el in root.iter():
        if el.text:
            el.text = xml_text(el.text)
        if el.tail:
            el.tail = xml_text(el.tail)
        for key, value in list(el.attrib.items()):
            el.attrib[key] = xml_text(value)


_MARKDOWN_SPECIAL = re.compile(r"[\\`*\[\]<>|!#~&]|(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])")


def markdown_text(text: Any) -> str:
    """``text`` as literal Markdown on one line: emphasis, links, images, headings, HTML, table
    pipes and code spans are escaped (``_`` inside a word, as in ``strain_triangle``, is left
    as it is: GitHub does not read it as emphasis)."""
    text = printable(" ".join(str(text).splitlines()))
    return _MARKDOWN_SPECIAL.sub(lambda m: "&amp;" if m.group() == "&" else "\\" + m.group(), text)


def markdown_code(text: Any) -> str:
    """``text`` as an inline code span (a path, a metric), or as escaped text when it holds a
    backtick that would end the span."""
    text = printable(" ".join(str(text).splitlines()))
    return f"`{text}`" if "`" not in text else markdown_text(text)


def html_text(text: Any, *, quote: bool = True) -> str:
    """``text`` for an HTML page: control, format and surrogate characters shown as escapes
    (:func:`printable`, newlines kept), then ``& < > " '`` escaped."""
    return html.escape(printable(text, newlines=True), quote=quote)


_SCRIPT_UNSAFE = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}


def script_json(text: str) -> str:
    """JSON text made safe inside ``<script type="application/json">``: every ``<``, ``>``,
    ``&`` (and the line separators U+2028/U+2029) becomes its ``\\uXXXX`` escape.  Outside
    strings JSON has none of these characters, inside them the escape means the same
    character, so ``JSON.parse`` reads the very same data -- and no ``</script``, ``<!--`` or
    tag can appear (escaping it as ``<\\!--`` instead would not be valid JSON).

    >>> script_json('{"a": "</script><!--"}')
    '{"a": "\\\\u003c/script\\\\u003e\\\\u003c!--"}'
    """
    return re.sub("[<>&\u2028\u2029]", lambda m: _SCRIPT_UNSAFE[m.group()], text)
