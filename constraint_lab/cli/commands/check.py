"""``constraint-lab check --baseline PATH [NAMES]``: fail when accuracy regressed.

Re-runs the harness with the baseline's own sampling settings and compares the deterministic
metrics as data.  Never writes the baseline.  Exit 1 on a regression, on a baseline entry whose
constraint is gone (unless NAMES or ``--dim`` selected a subset) and, with ``--strict``, on a
missing or unused entry; 2 when the baseline is missing, unreadable or corrupt.
"""

from __future__ import annotations

from ...regression import baseline as bl
from ...regression import render
from ...regression.check import run_check
from ..arguments import add_run_arguments, run_options
from ..exitcodes import CLIError, ExitCode

HELP = "re-measure and compare with a baseline; exit 1 on a regression (never writes it)"


def add_arguments(parser) -> None:
    parser.add_argument("--baseline", required=True, metavar="PATH", help="baseline file to compare with")
    parser.add_argument(
        "names", nargs="*", metavar="NAMES", help="constraint names or shell globs (default: all registered)"
    )
    parser.add_argument(
        "--dim",
        type=int,
        choices=(2, 3),
        action="append",
        metavar="D",
        help="only check dimension D (2 or 3; repeatable; default: the baseline's)",
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="constraints missing from the baseline, and baseline entries with no constraint, fail the check too",
    )
    parser.add_argument(
        "--verbose", "-v", action="store_true", help="show every compared metric, not only the regressions"
    )
    add_run_arguments(parser)
    parser.add_argument("--markdown", metavar="PATH|-", help="also write the result as Markdown ('-': stdout)")
    parser.add_argument("--junit", metavar="PATH|-", help="also write JUnit XML (a testcase per entry; '-': stdout)")


def run(args, ctx) -> int:
    # the baseline is an input: no output may replace it (check never writes it)
    stdout_taken = ctx.check_outputs(
        {"--markdown": args.markdown, "--junit": args.junit},
        inputs={f"the baseline (--baseline {args.baseline})": args.baseline},
    )
    try:
        baseline = bl.read(args.baseline)
    except bl.BaselineError as exc:
        raise CLIError(ExitCode.USAGE, str(exc)) from None
    dims = sorted(set(args.dim)) if args.dim else None
    chosen = ctx.select(args.names, dims)
    result = run_check(
        baseline, chosen, registry=ctx.registry(), patterns=args.names, only_dims=dims, **run_options(args, ctx.stderr)
    )

    # with an output on stdout the diff table goes to stderr, still in the log
    told = ctx.stderr if stdout_taken else ctx.stdout
    text = render.text(result, verbose=args.verbose, strict=args.strict)
    md = render.markdown(result, strict=args.strict)
    outputs = [(args.markdown, md)] if args.markdown else []
    if args.junit:
        outputs.append((args.junit, render.junit(result, strict=args.strict)))
    told.write(text)
    ctx.write_outputs(outputs)  # all or none, after every one is rendered
    ctx.append_step_summary(md)

    if not result.compared:
        ctx.stderr.write(
            f"constraint-lab: check failed: none of the selected constraints has an entry in {args.baseline}\n"
        )
        return ExitCode.FAILED
    return ExitCode.OK if result.ok(strict=args.strict) else ExitCode.FAILED
