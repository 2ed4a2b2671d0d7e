"""``constraint-lab report``: gradient error and convergence of each constraint, FD vs exact.

Prints the terminal table (unless an output given as ``-`` claims stdout), writes the requested files
atomically, and appends Markdown to ``$GITHUB_STEP_SUMMARY`` when that is set.  Exit 0 when
every entry was measured, 1 when a constraint failed (its function raised, returned NaN or
the wrong shape), 2 for bad arguments, 5 when no constraint matches.
"""

from __future__ import annotations

from ...reports import FORMATS
from ..arguments import add_backend_arguments, add_run_arguments, add_sampling_arguments, chosen_dims, run_options
from ..exitcodes import ExitCode

HELP = "compare finite-difference gradients with exact ones: error, step sweep, convergence"


def add_arguments(parser) -> None:
    parser.add_argument(
        "names",
        nargs="*",
        metavar="NAMES",
        help="constraint names or shell globs (default: every registered constraint)",
    )
    add_sampling_arguments(parser)
    add_run_arguments(parser)
    add_backend_arguments(parser, what="the coupled-system convergence run (the real solver)")
    for f in FORMATS.values():
        parser.add_argument(f"--{f.name}", metavar="PATH|-", help=f.help)


def run(args, ctx) -> int:
    from ...harness import run_report
    from ...reports import markdown, terminal

    formats = [(f, getattr(args, f.name, None)) for f in FORMATS.values()]
    formats = [(f, dest) for f, dest in formats if dest is not None]
    # before measuring, which takes a while: writable, one path each, none an input; an
    # output on stdout ('-') replaces the terminal table
    to_stdout = ctx.check_outputs({f"--{f.name}": dest for f, dest in formats})
    dims = chosen_dims(args)
    constraints = ctx.select(args.names, dims)
    doc = run_report(
        constraints,
        registry=ctx.registry(),
        dims=dims,
        samples=args.samples,
        seed=args.seed,
        backend=args.backend,
        device=args.device,
        **run_options(args, ctx.stderr),
    )

    # every output rendered before any is written, and all written or none: a renderer that
    # fails, or a full disk, leaves no JSON of a run whose HTML is missing
    rendered = [(dest, f.render(doc)) for f, dest in formats]
    summary = markdown.render(doc)
    table = None if to_stdout else terminal.render(doc)
    ctx.write_outputs(rendered)  # '-' is stdout
    ctx.append_step_summary(summary)
    if table is not None:
        ctx.stdout.write(table)
    failed = [e for e in doc["constraints"] if e["status"] != "ok"]
    return ExitCode.FAILED if failed else ExitCode.OK
