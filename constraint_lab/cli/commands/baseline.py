"""``constraint-lab baseline PATH [NAMES]``: measure and write a baseline for ``check``.

With NAMES and an existing baseline at PATH, only those constraints are re-measured and the
other entries are kept (with the file's own sampling settings, so the file stays consistent);
an existing file that is not a valid baseline is then refused, since its other entries could
not be kept (without NAMES it is replaced, with a warning).  Hand-tuned tolerances in an
existing file are always kept.

The entries are measured first and merged into the file as it is when the measuring is done,
under the file's lock (:func:`constraint_lab.regression.baseline.update`): two runs for
different constraints on one file at once both land.
"""

from __future__ import annotations

from pathlib import Path

from ...harness.parallel import worker_died
from ...regression import baseline as bl
from ...regression import snapshot
from ..arguments import (
    DEFAULT_SAMPLES,
    DEFAULT_SEED,
    add_run_arguments,
    add_sampling_arguments,
    chosen_dims,
    run_options,
)
from ..context import STDOUT
from ..exitcodes import CLIError, ExitCode

HELP = "measure constraints and write a baseline file for 'check'"


def add_arguments(parser) -> None:
    parser.add_argument("path", metavar="PATH", help="baseline file to write (JSON; '-': stdout)")
    parser.add_argument(
        "names", nargs="*", metavar="NAMES", help="constraint names or shell globs (default: all registered)"
    )
    add_sampling_arguments(parser, defaults=False)  # None when not given: NAMES keep the file's settings
    add_run_arguments(parser)


def _previous(path: str, names: list[str], ctx) -> bl.Baseline | None:
    """The baseline at ``path`` before measuring (None: none, or stdout); a file that is not
    a valid baseline is refused when NAMES would keep its other entries, else replaced (with
    a warning)."""
    if path == STDOUT or not Path(path).exists():
        return None
    try:
        return bl.read(path)
    except bl.BaselineError as exc:
        if names:
            # a merge conflict in the file, then "baseline PATH my_new_constraint": replacing it
            # would drop every other entry, and `check` would stop guarding those constraints
            raise _would_lose(exc, names) from None
        ctx.warn(f"{exc}; writing a new one in its place")
        return None


def _would_lose(exc: bl.BaselineError, names: list[str]) -> CLIError:
    return CLIError(
        ExitCode.USAGE,
        (
            f"{exc}; re-baselining only {', '.join(names)} would lose its other entries: "
            "restore the file, or re-baseline all of it (give no NAMES)"
        ),
    )


def run(args, ctx) -> int:
    ctx.check_outputs({"the baseline": args.path})  # before measuring, which takes a while
    previous = _previous(args.path, args.names, ctx)  # refused now, not after measuring
    partial = bool(args.names) and previous is not None
    given = {"samples": args.samples, "seed": args.seed, "dims": chosen_dims(args)}
    if partial and previous is not None:
        kept = previous.settings
        changed = [k for k, v in given.items() if v is not None and v != kept[k]]
        if changed:
            raise CLIError(
                ExitCode.USAGE,
                (
                    f"{args.path} was measured with {_describe(kept)}; to change "
                    f"{', '.join(changed)} re-baseline all of it (give no NAMES)"
                ),
            )
        settings = dict(kept)
    else:
        settings = {
            "samples": DEFAULT_SAMPLES if args.samples is None else args.samples,
            "seed": DEFAULT_SEED if args.seed is None else args.seed,
            "dims": given["dims"],
        }
    chosen = ctx.select(args.names, settings["dims"])
    from ...harness import run_report

    report = run_report(
        chosen,
        registry=ctx.registry(),
        dims=settings["dims"],
        samples=settings["samples"],
        seed=settings["seed"],
        **run_options(args, ctx.stderr),
    )
    for r in report.get("constraints", []):
        if r.get("status") != "ok":
            ctx.warn(f"constraint '{r['name']}' (dim {r['dim']}) failed: {r.get('failure')}; baselined as failed")
    recorded = {"snapshots": snapshot.for_report(chosen, report), "plugins": bl.plugins_record(ctx.registry())}
    result = _write(args, ctx, report, settings, recorded, previous_existed=previous is not None)
    n_entries = sum(1 for _ in result.entries())
    told = ctx.stderr if args.path == STDOUT else ctx.stdout  # stdout holds only the baseline
    told.write(
        f"wrote {args.path}: {n_entries} entries for {len(result.constraints)} "
        f"constraints ({_describe(result.settings)})\n"
    )
    # a process that died measured nothing: the run is not a clean baseline, whatever it wrote
    return ExitCode.FAILED if any(worker_died(r) for r in report.get("constraints", [])) else ExitCode.OK


def _write(args, ctx, report, settings: dict, recorded: dict, *, previous_existed: bool) -> bl.Baseline:
    """Merge the measured entries into the file as it is *now* and write it, under the
    file's lock (:func:`constraint_lab.regression.baseline.update`): another run may have
    updated it while this one measured; with NAMES its entries are kept.  ``recorded``: the
    snapshots and plugin record :func:`~constraint_lab.regression.baseline.from_report`
    stores beside the entries."""
    if args.path == STDOUT:
        result = bl.from_report(report, **recorded)
        ctx.write_file(args.path, result.dumps())
        return result

    def merge(current: bl.Baseline | None) -> bl.Baseline:
        if args.names and current is not None and current.settings != settings:
            raise CLIError(
                ExitCode.USAGE,
                (
                    f"{args.path} was written with {_describe(current.settings)} by another run while "
                    f"{', '.join(args.names)} were measured with {_describe(settings)}; nothing was "
                    "written: run this command again"
                ),
            )
        return bl.from_report(report, previous=current, keep_unselected=bool(args.names), **recorded)

    def replaced(exc: bl.BaselineError) -> None:  # damaged by another run while this one measured
        if previous_existed:  # the warning before measuring was about a valid file
            ctx.warn(f"{exc}; writing a new one in its place")

    with ctx.writing(args.path):
        try:
            return bl.update(args.path, merge, on_invalid=None if args.names else replaced)
        except bl.BaselineError as exc:
            raise _would_lose(exc, args.names) from None


def _describe(settings: dict) -> str:
    dims = settings.get("dims")
    return (
        f"samples={settings['samples']}, seed={settings['seed']}, dims="
        f"{'declared' if dims is None else '/'.join(map(str, dims))}"
    )
