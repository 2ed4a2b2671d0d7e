"""The layers of docs/architecture.md hold, for folders and for files.

* **Layers.** No module imports a module of a higher layer: not at module level, and not
  inside a function either (the CLI is the top layer, so this also says no library module
  imports the CLI).
* **Files.** No two files import each other, directly or round a longer circle: the modules
  form a stack inside a layer too, and a failure names the circle file by file with the line
  of every import in it.

Imports count wherever they run -- module level, inside a function or a method, under
``try`` -- except inside ``if TYPE_CHECKING:`` blocks, which never run (an annotation may name
a type of any layer).  Importing ``pkg.mod`` counts as importing that module only, not
``pkg/__init__.py`` (Python runs the package first, but the package never needs the module
that is being imported to be loaded); ``from pkg import name`` counts as importing the
submodule ``pkg.name`` when there is one, else ``pkg`` itself.

A plain AST walk rather than import-linter: it runs in milliseconds without a dependency and
a failure names the files, the lines and the layers.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "constraint_lab"

LAYERS: list[tuple[str, ...]] = [
    ("errors", "validation", "io", "names", "text", "version", "precision"),  # foundations: no imports of ours
    ("ops", "sampling", "scale"),  # what error functions, samplers and step rules are written with
    ("authoring",),  # Constraint, params, @cl.constraint (its upper-layer methods are delegates)
    ("registry",),  # plugin discovery: yields constraints and scene builders
    ("gradients",),  # the method table, finite differences, symbolic traces
    ("codegen",),  # printers of the traced expressions (backends compile them)
    ("solver",),  # Scene, Solver, schemes, the kernel seam, solver/backends
    ("harness",),  # measuring constraints: the report document
    ("reports",),  # renderers of report documents and trajectories, formatting
    ("simulation", "warmup"),  # running scenes (cl.simulate); compiling a backend's kernels ahead
    ("regression",),  # baselines, check, theory findings
    ("pytest_plugin", "binding", "__init__"),  # entry points of the library; binding: the delegates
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


def _file_of(module: str, modules: dict[str, Path]) -> str:
    return str(modules[module].relative_to(PACKAGE.parent)) if module in modules else module


def _targets(node: ast.AST, module: str, is_package: bool, modules: dict[str, Path]) -> list[str]:
    """The constraint_lab modules an import statement imports (see the module docstring)."""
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
    return [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]


def _runtime_imports(tree: ast.Module) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement that can run: anywhere but inside ``if TYPE_CHECKING:``."""
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            stack += node.orelse
        else:
            stack += ast.iter_child_nodes(node)


def import_graph() -> tuple[dict[str, Path], dict[str, dict[str, int]]]:
    """The package's modules (name -> file) and, per module, the modules it imports with the
    line of the first such import."""
    modules = {_module_of(p): p for p in sorted(PACKAGE.rglob("*.py"))}
    edges: dict[str, dict[str, int]] = {}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        out = edges.setdefault(module, {})
        for node in _runtime_imports(tree):
            for target in _targets(node, module, path.name == "__init__.py", modules):
                if target != module:
                    out[target] = min(out.get(target, node.lineno), node.lineno)
    return modules, edges


def upward_imports() -> list[str]:
    """``file:line: layer A imports M (layer B)`` for every import of a higher layer."""
    modules, edges = import_graph()
    problems = []
    for module, targets in edges.items():
        here = _layer(module)
        for target, line in sorted(targets.items(), key=lambda t: t[1]):
            there = _layer(target)
            where = f"{_file_of(module, modules)}:{line}"
            if there not in LEVEL:
                problems.append(f"{where}: {target} is in no layer (add it to LAYERS and docs/architecture.md)")
            elif LEVEL[there] > LEVEL[here]:
                problems.append(
                    f"{where}: layer {here} imports {target} (layer {there}, {_file_of(target, modules)}), "
                    "a higher layer"
                )
    return problems


def import_circles() -> list[str]:
    """One line per circle of files importing each other: ``a.py:3 -> b.py:9 -> a.py``."""
    modules, edges = import_graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, {}):
            if w not in modules:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(component)

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(modules)))
    try:
        for v in modules:
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return [_describe_circle(sorted(c), edges, modules) for c in components]


def _describe_circle(component: list[str], edges: dict[str, dict[str, int]], modules: dict[str, Path]) -> str:
    """The shortest way round the circle from its first module, file by file (and, when more
    files are tangled in it, all of them)."""
    start, members = component[0], set(component)
    paths = {start: [start]}
    queue = [start]
    while queue:  # breadth first: the shortest path back to start
        v = queue.pop(0)
        for w in sorted(edges.get(v, {})):
            if w == start:
                hops = paths[v] + [start]
                text = " -> ".join(f"{_file_of(a, modules)}:{edges[a][b]}" for a, b in zip(hops, hops[1:]))
                text += f" -> {_file_of(start, modules)} (import circle)"
                if len(component) > len(hops) - 1:
                    text += f"; {len(component)} files are tangled: " + ", ".join(
                        _file_of(m, modules) for m in component
                    )
                return text
            if w in members and w not in paths:
                paths[w] = paths[v] + [w]
                queue.append(w)
    raise AssertionError(f"no way round {component}")


def test_every_package_and_module_has_a_layer():
    tops = {_layer(_module_of(p)) for p in PACKAGE.rglob("*.py")}
    assert tops <= set(LEVEL), sorted(tops - set(LEVEL))


def test_no_module_imports_a_higher_layer_not_even_inside_a_function():
    assert upward_imports() == []


def test_no_files_import_each_other():
    assert import_circles() == []


def _fake_package(tmp_path, monkeypatch, files: dict[str, str]) -> None:
    """A throw-away ``constraint_lab`` with ``files`` (path -> source) for the checker."""
    fake = tmp_path / "constraint_lab"
    for rel, source in {"__init__.py": "", **files}.items():
        path = fake / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        for parent in path.relative_to(fake).parents:
            (fake / parent / "__init__.py").touch()
        path.write_text("from __future__ import annotations\n" + source)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)


@pytest.mark.parametrize(
    "source, expected",
    [
        ("from ..cli.main import main\n", "layer gradients imports constraint_lab.cli.main (layer cli"),
        ("from ..solver import Scene\n", "layer gradients imports constraint_lab.solver (layer solver"),
        ("import constraint_lab.harness\n", "layer gradients imports constraint_lab.harness (layer harness"),
        ("def f():\n    from ..codegen import generate\n", ":3: layer gradients imports constraint_lab.codegen"),
        ("try:\n    import constraint_lab\nexcept ImportError:\n    pass\n", "imports constraint_lab (layer __init__"),
    ],
)
def test_the_checker_catches_an_upward_import(tmp_path, monkeypatch, source, expected):
    """The check can fail: a gradients module importing upward, at module level or inside a
    function, is reported with its file and line."""
    _fake_package(tmp_path, monkeypatch, {"gradients/bad.py": source})
    [found] = upward_imports()
    assert found.startswith("constraint_lab/gradients/bad.py:") and expected in found


def test_a_type_checking_import_is_not_an_import(tmp_path, monkeypatch):
    _fake_package(
        tmp_path,
        monkeypatch,
        {
            "authoring/ok.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..solver import Scene\n"
            "else:\n    from ..errors import E\n",
            "errors.py": "",
        },
    )
    assert upward_imports() == [] and import_circles() == []


def test_the_checker_names_a_circle_of_files(tmp_path, monkeypatch):
    """Two harness files importing each other (one inside a function) and a three-file circle
    in solver are each one circle, named file by file with the lines."""
    _fake_package(
        tmp_path,
        monkeypatch,
        {
            "harness/run.py": "from .parallel import measure\n",
            "harness/parallel.py": "def measure():\n    from .run import entry\n",
            "solver/a.py": "from . import b\n",
            "solver/b.py": "from .c import x\n",
            "solver/c.py": "\nimport constraint_lab.solver.a\n",
            "solver/d.py": "from . import a\n",  # imports the circle without being on it
        },
    )
    assert upward_imports() == []
    assert sorted(import_circles()) == [
        "constraint_lab/harness/parallel.py:3 -> constraint_lab/harness/run.py:2 -> "
        "constraint_lab/harness/parallel.py (import circle)",
        "constraint_lab/solver/a.py:2 -> constraint_lab/solver/b.py:2 -> constraint_lab/solver/c.py:3 -> "
        "constraint_lab/solver/a.py (import circle)",
    ]


def test_a_package_and_its_modules_are_no_circle(tmp_path, monkeypatch):
    """``pkg/__init__.py`` re-exporting ``pkg.mod`` while ``pkg.mod`` imports a sibling is no
    circle: importing a submodule is not an import of its package's ``__init__``."""
    _fake_package(
        tmp_path,
        monkeypatch,
        {
            "gradients/__init__.py": "from .finite import f\nfrom .methods import M\n",
            "gradients/finite.py": "from .methods import M\nfrom constraint_lab.gradients.steps import s\n",
            "gradients/methods.py": "",
            "gradients/steps.py": "",
        },
    )
    assert import_circles() == []
