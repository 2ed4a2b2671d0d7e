"""The contract of ``names.py`` and ``text.py`` (their docstrings, docs/errors.md) at the
edges: the longest name, every separator rule, ``shown``'s cut, each escape's width, the
exact XML 1.0 ranges, every Markdown character and where ``_`` is left alone."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from constraint_lab.names import MAX_NAME_LENGTH, RULE, check_name, shown
from constraint_lab.text import PLAIN_TEXT, markdown_code, markdown_text, printable, xml_text, xml_tree

# -- names ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["a", "_", "A", "a1", "a_b", "a-b", "a.b", "a-1.b_2", "_-_", "x.y.z", "a" * MAX_NAME_LENGTH, "Z9-0"]
)
def test_plain_identifiers(name):
    assert check_name(name) is None


@pytest.mark.parametrize(
    "name", ["", "1a", "-a", ".a", "a-", "a.", "a--b", "a.-b", "a b", "a\n", "a\t", "é", "a+b", "a/b", "a:b", "a\u200b"]
)
def test_not_plain_identifiers(name):
    assert check_name(name) == f"must be {RULE}, got {shown(name)}"


def test_the_longest_name():
    assert MAX_NAME_LENGTH == 100
    assert check_name("a" * 100) is None
    assert check_name("a" * 101) == "must be at most 100 characters, got 101"
    assert check_name("é" * 101) == "must be at most 100 characters, got 101"  # length first


@pytest.mark.parametrize("value, kind", [(None, "NoneType"), (3, "int"), (b"abc", "bytes"), (["a"], "list")])
def test_a_name_must_be_a_string(value, kind):
    assert check_name(value) == f"must be a string, got {kind}"


def test_shown_quotes_in_printable_ascii():
    assert shown("abc") == "'abc'"
    assert shown("a\x1b\u200b\udcffé") == "'a\\x1b\\u200b\\udcff\\xe9'"
    assert shown(None) == "None" and shown(5) == "5"


def test_shown_cuts_at_its_limit():
    exact = "a" * 58  # quoted: 60 characters, the default limit
    assert shown(exact) == repr(exact) and len(shown(exact)) == 60
    longer = "a" * 59
    assert shown(longer) == "'" + "a" * 55 + "...'" and len(shown(longer)) == 60
    assert shown("abcdefghij", 10) == "'abcde...'" and len(shown("abcdefghij", 10)) == 10
    assert shown("abcdefgh", 10) == "'abcdefgh'"
    assert shown("abcdefghi", 10) == "'abcde...'"


# -- printable ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "ch, escaped",
    [
        ("\x00", "\\x00"),
        ("\x1b", "\\x1b"),
        ("\r", "\\x0d"),
        ("\x7f", "\\x7f"),
        ("\x9f", "\\x9f"),
        ("\xad", "\\xad"),  # soft hyphen: a format character below 0x100
        ("\u200b", "\\u200b"),
        ("\u202e", "\\u202e"),
        ("\u2028", "\\u2028"),
        ("\u2029", "\\u2029"),
        ("\ufeff", "\\ufeff"),
        ("\ue000", "\\ue000"),
        ("\uffff", "\\uffff"),
        ("\ud800", "\\ud800"),
        ("\U000e0001", "\\U000e0001"),
        ("\U000f0000", "\\U000f0000"),
        ("\U0010ffff", "\\U0010ffff"),
    ],
)
def test_printable_escapes_each_hidden_character_at_its_width(ch, escaped):
    assert printable(f"a{ch}b") == f"a{escaped}b"


@pytest.mark.parametrize(
    "text",
    ["plain", "tab\there", "ünïcödé", "\u00a0nbsp", "ideographic\u3000space", "emoji \U0001f600", "CJK 漢字", ""],
)
def test_printable_keeps_visible_text_and_spaces(text):
    assert printable(text) == text


def test_printable_newlines_and_non_strings():
    assert printable("a\nb") == "a\\x0ab"
    assert printable("a\nb\tc\x1b", newlines=True) == "a\nb\tc\\x1b"
    assert printable("a\rb", newlines=True) == "a\\x0db"
    assert printable(12) == "12" and printable(None) == "None"


# -- XML 1.0 ----------------------------------------------------------------------------------


@pytest.mark.parametrize("code", [0x9, 0xA, 0xD, 0x20, 0x7E, 0xA0, 0xD7FF, 0xE000, 0xFFFD, 0x10000, 0x10FFFF])
def test_xml_keeps_what_xml_allows(code):
    assert xml_text(f"a{chr(code)}b") == f"a{chr(code)}b"


@pytest.mark.parametrize(
    "code, escaped",
    [
        (0x0, "\\x00"),
        (0x8, "\\x08"),
        (0xB, "\\x0b"),
        (0xC, "\\x0c"),
        (0xE, "\\x0e"),
        (0x1F, "\\x1f"),
        (0x7F, "\\x7f"),
        (0x80, "\\x80"),
        (0x9F, "\\x9f"),
        (0xD800, "\\ud800"),
        (0xDFFF, "\\udfff"),
        (0xFFFE, "\\ufffe"),
        (0xFFFF, "\\uffff"),
    ],
)
def test_xml_escapes_what_xml_forbids(code, escaped):
    assert xml_text(f"a{chr(code)}b") == f"a{escaped}b"
    assert xml_text(f"{chr(code)}") == escaped


def test_xml_text_of_non_strings():
    assert xml_text(3.5) == "3.5"


def test_xml_tree_escapes_text_tails_and_attributes_in_place():
    root = ET.Element("suite", {"name": "a\x00b", "ok": "plain"})
    case = ET.SubElement(root, "case", {"msg": "\x1b[31m"})
    case.text = "text\x0c"
    case.tail = "tail\ufffe"
    empty = ET.SubElement(root, "empty")
    assert xml_tree(root) is None
    assert root.attrib == {"name": "a\\x00b", "ok": "plain"}
    assert case.attrib == {"msg": "\\x1b[31m"} and case.text == "text\\x0c" and case.tail == "tail\\ufffe"
    assert empty.text is None and empty.tail is None and root.text is None
    ET.fromstring(ET.tostring(root))  # well-formed


# -- Markdown -----------------------------------------------------------------------------------


@pytest.mark.parametrize("ch", list("\\`*[]<>|!#~"))
def test_markdown_escapes_each_special_character(ch):
    assert markdown_text(f"a{ch}b") == f"a\\{ch}b"


def test_markdown_ampersand_is_an_entity():
    assert markdown_text("a & b &amp;") == "a &amp; b &amp;amp;"


@pytest.mark.parametrize(
    "text, expected",
    [
        ("strain_triangle", "strain_triangle"),
        ("a_1", "a_1"),
        ("1_a", "1_a"),
        ("_a", "\\_a"),
        ("a_", "a\\_"),
        ("_", "\\_"),
        ("__init__", "\\_\\_init\\_\\_"),
        ("a _b", "a \\_b"),
        ("a_ b", "a\\_ b"),
        ("a__b", "a\\_\\_b"),
        ("é_a", "é\\_a"),
    ],
)
def test_markdown_underscore_only_at_a_word_s_edge(text, expected):
    assert markdown_text(text) == expected


@pytest.mark.parametrize("text", ["plain text", "a-b+c=d", "(x){y}.z,", "'quote' \"double\"", "50%", "a/b", ""])
def test_markdown_leaves_other_text_alone(text):
    assert markdown_text(text) == text


def test_markdown_is_one_line_and_printable():
    assert markdown_text("one\ntwo\r\nthree") == "one two three"
    assert markdown_text("a\x1bb") == "a\\\\x1bb"  # the escape shown, then its backslash escaped
    assert markdown_text(7) == "7"


def test_markdown_code_spans():
    assert markdown_code("docs/ci.md") == "`docs/ci.md`"
    assert markdown_code("a_b *c*") == "`a_b *c*`"  # nothing escaped inside a code span
    assert markdown_code("two\nlines") == "`two lines`"
    assert markdown_code("a\x1b") == "`a\\x1b`"
    assert markdown_code("a`b") == "a\\`b"  # a backtick would end the span: escaped text
    assert markdown_code(3) == "`3`"


def test_plain_text_for_matplotlib():
    assert PLAIN_TEXT == {"parse_math": False, "usetex": False}


def test_printable_s_newlines_is_keyword_only():
    with pytest.raises(TypeError):
        printable("a\nb", True)
