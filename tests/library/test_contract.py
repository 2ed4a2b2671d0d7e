"""The standard library's names, shapes, documentation and public-API-only plugins."""

from __future__ import annotations

import ast
import io
import json
import re
import sys
from contextlib import redirect_stdout
from pathlib import Path

import pytest
from stdlib_cases import CONTRACT

from constraint_lab.cli.main import main

PLUGINS = Path(__file__).resolve().parents[2] / "plugins"
ALLOWED_IMPORTS = {"constraint_lab", "numpy"}  # and the Python standard library


@pytest.mark.parametrize("name", sorted(CONTRACT))
def test_declared_as_contract(stdlib, name):
    c = stdlib[name]
    spec = CONTRACT[name]
    assert (c.arity, c.kind, c.rows, tuple(c.dims)) == (spec["arity"], spec["kind"], spec["rows"], spec["dims"])
    assert stdlib.plugin_of(name).kind == "builtin"


@pytest.mark.parametrize("name", sorted(CONTRACT))
def test_docstring_has_formula_and_source(stdlib, name):
    c = stdlib[name]
    assert re.search(r"\bC = ", c.doc), f"{name}: the docstring states no formula 'C = ...'"
    module_doc = ast.get_docstring(ast.parse(Path(stdlib.plugin_of(name).source).read_text())) or ""
    assert re.search(r"(19|20)\d\d", module_doc + c.doc), f"{name}: no cited source (author, year)"


@pytest.mark.parametrize("path", sorted(PLUGINS.glob("*.py")), ids=lambda p: p.name)
def test_plugins_use_only_the_public_api(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots = {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path.name}: relative import"
            roots = {node.module}
            if node.module == "constraint_lab":
                assert {a.name for a in node.names} <= {"ops"}, f"{path.name}: imports {node.module} internals"
        else:
            continue
        for root in roots:
            top = root.split(".")[0]
            assert top in ALLOWED_IMPORTS or top in sys.stdlib_module_names, f"{path.name} imports {root}"
            if top == "constraint_lab":
                assert root in ("constraint_lab", "constraint_lab.ops"), f"{path.name} imports {root}"


def test_list_json_shows_all_ten():
    out = io.StringIO()
    with redirect_stdout(out):
        code = main(["--no-entry-points", "--plugins-dir", str(PLUGINS), "list", "--json"])
    assert code == 0
    names = {c["name"] for c in json.loads(out.getvalue())["constraints"]}
    assert set(CONTRACT) <= names
