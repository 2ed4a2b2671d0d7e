"""The layers of docs/architecture.md hold: no module imports a higher layer at module level,
and no library module imports the CLI at all (not even inside a function).

A plain AST walk rather than import-linter: the rule needs "module level only" (a method may
delegate upward with an import inside it, as ``Constraint.gradient`` does) next to "never,
anywhere" for the CLI, it runs in milliseconds without a dependency, and a failure names the
file, the line and the two layers.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "constraint_lab"

LAYERS: list[tuple[str, ...]] = [
    ("errors", "validation", "io", "names", "text"),  # foundations: no constraint_lab imports but each other
    ("ops", "sampling"),  # what error functions and samplers are written with
    ("authoring",),  # Constraint, params, @cl.constraint
    ("registry",),  # plugin discovery: yields constraints and scene builders
    ("gradients",),  # the method table, finite differences, symbolic traces
    ("codegen",),  # printers of the traced expressions (backends compile them)
    ("solver",),  # Scene, Solver, schemes, the kernel seam, solver/backends
    ("harness", "simulation"),  # measuring constraints; running scenes (cl.simulate)
    ("reports",),  # renderers of report documents and trajectories, formatting
    ("regression",),  # baselines, check, theory findings
    ("pytest_plugin", "__init__"),  # entry points of the library: pytest11, `import constraint_lab`
    ("cli", "__main__"),  # the command line, on top of everything
]
LEVEL = {name: i for i, names in enumerate(LAYERS) for name in names}


def _layer(module: str) -> str:
    """``constraint_lab.gradients.finite`` -> ``gradients``; the package itself -> ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _module_of(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _targets(node: ast.AST, module: str, is_package: bool) -> list[str]:
    """The constraint_lab modules an import statement imports."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "constraint_lab"]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level == 0:
        base = node.module or ""
        if base.split(".")[0] != "constraint_lab":
            return []
    else:
        pkg = module.split(".") if is_package else module.split(".")[:-1]
        pkg = pkg[: len(pkg) - node.level + 1]
        base = ".".join(pkg + ([node.module] if node.module else []))
    if base == "constraint_lab":  # `from .. import ops`: the named submodules
        return [f"constraint_lab.{a.name}" for a in node.names]
    return [base]


def _module_level(tree: ast.Module):
    """Import statements that run at import time (``if TYPE_CHECKING:`` blocks excluded)."""
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If):
            if "TYPE_CHECKING" not in ast.unparse(node.test):
                stack += node.body + node.orelse
        elif isinstance(node, ast.Try):
            stack += node.body + node.orelse + node.finalbody + [s for h in node.handlers for s in h.body]
        elif isinstance(node, (ast.With,)):
            stack += node.body


def _sources():
    for path in sorted(PACKAGE.rglob("*.py")):
        module = _module_of(path)
        yield path, module, path.name == "__init__.py", ast.parse(path.read_text(), str(path))


def upward_imports() -> list[str]:
    problems = []
    for path, module, is_package, tree in _sources():
        here = _layer(module)
        for node in _module_level(tree):
            for target in _targets(node, module, is_package):
                there = _layer(target)
                if there not in LEVEL:
                    problems.append(
                        f"{path.name}:{node.lineno}: {target} is in no layer (add it to LAYERS "
                        "and docs/architecture.md)"
                    )
                elif LEVEL[there] > LEVEL[here]:
                    problems.append(
                        f"{path.relative_to(PACKAGE)}:{node.lineno}: layer {here} imports "
                        f"{target} (layer {there}) at module level"
                    )
    return problems


def cli_imports() -> list[str]:
    problems = []
    for path, module, is_package, tree in _sources():
        if _layer(module) in ("cli", "__main__"):
            continue
        for node in ast.walk(tree):
            for target in _targets(node, module, is_package):
                if _layer(target) == "cli":
                    problems.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: a library module imports {target}")
    return problems


def test_every_package_and_module_has_a_layer():
    tops = {_layer(_module_of(p)) for p in PACKAGE.rglob("*.py")}
    assert tops <= set(LEVEL), sorted(tops - set(LEVEL))


def test_no_layer_imports_a_higher_one_at_module_level():
    assert upward_imports() == []


def test_no_library_module_imports_the_cli():
    assert cli_imports() == []


@pytest.mark.parametrize(
    "source, expected",
    [
        ("from ..cli.main import main\n", "layer gradients imports constraint_lab.cli.main"),
        ("from ..solver import Scene\n", "layer gradients imports constraint_lab.solver"),
        ("import constraint_lab.harness\n", "layer gradients imports constraint_lab.harness"),
    ],
)
def test_the_checker_catches_an_upward_import(tmp_path, monkeypatch, source, expected):
    """The check can fail: a gradients module importing upward is reported."""
    fake = tmp_path / "constraint_lab"
    (fake / "gradients").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "gradients" / "__init__.py").write_text("")
    (fake / "gradients" / "bad.py").write_text("from __future__ import annotations\n" + source)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)
    found = upward_imports()
    assert len(found) == 1 and expected in found[0]
    if "cli" in source:
        assert len(cli_imports()) == 1


def test_a_function_level_import_may_delegate_upward(tmp_path, monkeypatch):
    fake = tmp_path / "constraint_lab"
    (fake / "authoring").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "authoring" / "__init__.py").write_text("")
    (fake / "authoring" / "ok.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..solver import Scene\n"
        "def f():\n    from ..gradients import gradient\n    return gradient\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)
    assert upward_imports() == [] and cli_imports() == []
