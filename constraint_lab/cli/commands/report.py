"""``constraint-lab report``: gradient error and convergence of each constraint, FD vs exact.

Prints the terminal table (unless ``--json -`` claims stdout), writes the requested files
atomically, and appends Markdown to ``$GITHUB_STEP_SUMMARY`` when that is set.  Exit 0 when
every entry was measured, 1 when a constraint failed (its function raised, returned NaN or
the wrong shape), 2 for bad arguments, 5 when no constraint matches.
"""

from __future__ import annotations

from ..arguments import add_sampling_arguments, chosen_dims
from ..exitcodes import ExitCode

HELP = "compare finite-difference gradients with exact ones: error, step sweep, convergence"


def add_arguments(parser) -> None:
    parser.add_argument("names", nargs="*", metavar="NAMES",
                        help="constraint names or shell globs (default: every registered constraint)")
    add_sampling_arguments(parser)
    parser.add_argument("--json", metavar="PATH|-",
                        help="write the JSON report to PATH ('-': stdout, which then holds only JSON)")
    parser.add_argument("--markdown", metavar="PATH", help="write a Markdown summary to PATH")
    parser.add_argument("--html", metavar="PATH", help="write a self-contained HTML report with plots")
    parser.add_argument("--junit", metavar="PATH", help="write JUnit XML, one testcase per constraint and dimension")


def run(args, ctx) -> int:
    from ...harness import run_report
    from ...reports import html, junit, markdown, terminal

    for opt in ("json", "markdown", "html", "junit"):  # before measuring, which takes a while
        dest = getattr(args, opt)
        if dest is not None and not (opt == "json" and dest == "-"):
            ctx.check_destination(dest, f"--{opt}")
    dims = chosen_dims(args)
    constraints = ctx.select(args.names, dims)
    doc = run_report(constraints, registry=ctx.registry(), dims=dims, samples=args.samples,
                     seed=args.seed, progress=terminal.ProgressBar(ctx.stderr))

    if args.json is not None:
        ctx.emit_json(doc, args.json)
    md = markdown.render(doc)
    if args.markdown:
        ctx.write_file(args.markdown, md)
    if args.html:
        ctx.write_file(args.html, html.render(doc))
    if args.junit:
        ctx.write_file(args.junit, junit.render(doc))
    ctx.append_step_summary(md)
    if args.json != "-":
        ctx.stdout.write(terminal.render(doc))
    failed = [e for e in doc["constraints"] if e["status"] != "ok"]
    return ExitCode.FAILED if failed else ExitCode.OK
