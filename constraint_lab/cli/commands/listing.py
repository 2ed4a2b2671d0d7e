"""``constraint-lab list``: the registered constraints (and scenes)."""

from __future__ import annotations

from pathlib import Path

from ...reports.formatting import render_table
from ..exitcodes import ExitCode

HELP = "list the registered constraints and scenes"


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args, ctx) -> int:
    reg = ctx.registry()
    constraints = []
    for c in reg.values():
        info = c.describe()
        info["plugin"] = reg.plugin_of(c.name).source
        constraints.append(info)
    scenes = [
        {
            "name": name,
            "plugin": reg.scene_plugin_of(name).source,
            "doc": ((getattr(b, "__doc__", None) or "").strip().splitlines() or [""])[0],
        }
        for name, b in reg.scenes.items()
    ]
    if args.json:
        ctx.emit_json({"constraints": constraints, "scenes": scenes}, "-")
        return ExitCode.OK
    rows = [
        [
            c["name"],
            c["arity"],
            c["rows"],
            c["kind"],
            ", ".join(c["params"]) or "-",
            "/".join(map(str, c["dims"])),
            _where(c["plugin"]),
            c["doc"],
        ]
        for c in constraints
    ]
    ctx.stdout.write(
        render_table(["constraint", "arity", "rows", "kind", "params", "dims", "plugin", "description"], rows)
    )
    if scenes:
        ctx.stdout.write("\n")
        ctx.stdout.write(
            render_table(
                ["scene", "plugin", "description"], [[s["name"], _where(s["plugin"]), s["doc"]] for s in scenes]
            )
        )
    return ExitCode.OK


def _where(source: str) -> str:
    """A plugin source for the table: the built-in library's files by their short name (their
    full path is an installation detail; ``list --json`` has it), user files as given."""
    from ...registry.loader import builtin_library_dir

    lib = builtin_library_dir()
    if lib is not None:
        try:
            return f"built-in {Path(source).resolve().relative_to(lib.resolve())}"
        except (ValueError, OSError):
            pass
    return source
