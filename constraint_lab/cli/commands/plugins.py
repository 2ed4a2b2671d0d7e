"""``constraint-lab plugins``: every plugin found, where from, what it registered, or why it failed."""

from __future__ import annotations

from ...reports.formatting import render_table
from ...text import printable
from ..exitcodes import ExitCode

HELP = "list the plugins found, their sources and what each registered"


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args, ctx) -> int:
    reg = ctx.registry(warn=False)
    infos = [p.describe() for p in reg.plugins]
    if args.json:
        ctx.emit_json({"plugins": infos}, "-")
    else:
        rows = [
            [
                p["name"],
                p["kind"],
                ("ok" if not p["warnings"] else "WARNING") if p["ok"] else "FAILED",
                ", ".join(p["constraints"] + [f"scene {s}" for s in p["scenes"]]) or "-",
                p["source"],
            ]
            for p in infos
        ]
        ctx.stdout.write(render_table(["plugin", "kind", "status", "provides", "source"], rows))
        for p in infos:
            if not p["ok"]:
                ctx.stdout.write(f"  {printable(p['error'])}\n")
            for warning in p["warnings"]:
                ctx.stdout.write(f"  {printable(warning)}\n")
        ctx.stdout.write(f"{reg.plugins_dir_note()}\n")
    return ExitCode.OK
