"""docs/errors.md stays true: every message it lists is anchored in the code that formats it
(a run of its words appears in one string literal of constraint_lab, or of pluggy/argparse
whose messages we pass on), and every exit code of the CLI is in its table."""

from __future__ import annotations

import argparse
import ast
import inspect
import re
from pathlib import Path

import pluggy

import constraint_lab
from constraint_lab.cli.exitcodes import ExitCode

ROOT = Path(constraint_lab.__file__).parent
DOC = ROOT.parent / "docs" / "errors.md"
PYTHON_SAYS = (  # quoted from Python, the OS (strerror reasons) and the shell (ulimit -f)
    "No module named",
    "No space left on device",
    "Disk quota exceeded",
    "File too large",
    "ulimit -f",
    "Read-only file system",
)
WINDOW = 3  # consecutive words of a message that must appear in one string of the code

# placeholders in the doc's patterns (NAME, SRC, PATH, X, K, ...), ellipses and doc shorthand
PLACEHOLDER = re.compile(r"\b[A-Z][A-Z0-9]*\b|…|\.\.\.|<[^>]*>|'[a-z]'|\bx\b|\d+")
WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.*+=<>!/-]*|[<>=!]=?|\S")


def words(text: str) -> list[str]:
    return WORD.findall(text)


def string_pieces(tree: ast.AST) -> list[str]:
    """Every string literal of a module; an f-string's literal parts stay apart, since a
    formatted value sits between them."""
    pieces = []
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            pieces += [v.value for v in node.values if isinstance(v, ast.Constant) and isinstance(v.value, str)]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            pieces.append(node.value)
    return pieces


def corpus() -> set[tuple[str, ...]]:
    """All WINDOW-word runs inside the string literals of constraint_lab (and of pluggy and
    argparse, whose messages we pass on)."""
    trees = [ast.parse(p.read_text()) for p in ROOT.rglob("*.py")]
    trees += [ast.parse(inspect.getsource(m)) for m in (pluggy._manager, argparse)]  # noqa: SLF001
    runs = set()
    for tree in trees:
        for piece in string_pieces(tree):
            w = words(piece)
            runs.update(tuple(w[i : i + WINDOW]) for i in range(len(w) - WINDOW + 1))
    return runs


def messages() -> list[str]:
    """Backticked spans in the table rows that look like messages (not code like ``cl.load``)."""
    out = []
    for line in DOC.read_text().splitlines():
        if not line.startswith("|") or line.startswith("|---"):
            continue
        out += [m for m in re.findall(r"`([^`]+)`", line) if " " in m and not m.startswith(("cl.", "--", "return "))]
    return out


def runs_of(message: str) -> list[tuple[str, ...]]:
    out = []
    for chunk in PLACEHOLDER.split(message):
        w = words(chunk)
        out += [tuple(w[i : i + WINDOW]) for i in range(len(w) - WINDOW + 1)]
    return out


def test_the_doc_lists_many_messages():
    assert len(messages()) > 80


def test_every_listed_message_is_produced_by_the_code():
    known = corpus()
    missing = []
    for message in messages():
        runs = runs_of(message)
        if runs and not any(r in known for r in runs) and not any(x in message for x in PYTHON_SAYS):
            missing.append(repr(message))
    assert not missing, "docs/errors.md lists messages the code does not produce:\n" + "\n".join(missing)


def test_every_exit_code_is_documented():
    table = DOC.read_text()
    for code in ExitCode:
        assert re.search(rf"^\| {int(code)} \|", table, re.M), code
