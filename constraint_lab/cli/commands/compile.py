"""``constraint-lab compile [NAMES...]``: compile the Warp backend's kernels ahead of time.

Argument parsing and one call (:func:`constraint_lab.warmup.warm`): a Warp solver is built for
each selected constraint in each of its declared dimensions and for each selected scene, with
the gradient methods and schemes asked for (default: what a default solver uses -- central,
colored; a scene's builder settings), so the kernels they launch are in Warp's kernel cache
(``$WARP_CACHE_PATH``) before a later process needs them.  NAMES are constraint names (globs
allowed) or scene names; none: every registered constraint and scene.  Each kernel compiled
is a line on stderr with its seconds; each solver a line on stdout.  A constraint the backend
cannot run (not traceable) is said and skipped: exit 1 when one named on the command line is,
0 when it is only one of the registry's.
"""

from __future__ import annotations

import fnmatch
import time

from ...gradients import METHODS
from ...solver import SCHEMES
from ...warmup import warm
from ..exitcodes import CLIError, ExitCode

HELP = "compile the Warp backend's kernels ahead of time into Warp's kernel cache (for CI caches and first runs)"


def add_arguments(parser) -> None:
    parser.add_argument("names", nargs="*", metavar="NAME", help="constraints (globs allowed) or scenes (default: all)")
    parser.add_argument(
        "--dim", type=int, choices=(2, 3), action="append", metavar="D", help="only dimension D (repeatable)"
    )
    parser.add_argument("--device", metavar="D", default="cpu", help="Warp device: cpu (default), cuda, cuda:N")
    parser.add_argument(
        "--gradient",
        choices=[m for m in METHODS if m != "complex"],
        action="append",
        metavar="M",
        help="gradient method (repeatable; default: central, a scene's own)",
    )
    parser.add_argument(
        "--scheme",
        choices=SCHEMES,
        action="append",
        metavar="S",
        help="scheme (repeatable; default: colored, a scene's own)",
    )


def run(args, ctx) -> int:
    reg = ctx.registry()
    names = list(args.names)
    scenes = [n for n in names if n in reg.scenes]
    wanted = [n for n in names if n not in reg.scenes]
    constraints = []
    if wanted or not names:
        constraints = ctx.select(wanted, sorted(set(args.dim)) if args.dim else None)
    if not names:
        scenes = sorted(reg.scenes)
    named = {c.name for c in constraints if any(fnmatch.fnmatchcase(c.name, n) for n in wanted)}
    named |= {f"scene {n}" for n in names if n in reg.scenes}
    start = time.perf_counter()
    failed_named = []

    def said(w) -> None:
        if w.error is None:
            ctx.stdout.write(
                f"{w.what}, {w.gradient}, {w.scheme}: ready ({w.compiled} kernel(s) compiled, {w.seconds:.1f} s)\n"
            )
        else:
            ctx.stdout.write(f"{w.what}: skipped: {w.error}\n")
            if w.what.rsplit(" ", 1)[0] in named or w.what in named:
                failed_named.append(w.what)
        ctx.stdout.flush()

    results = warm(
        reg,
        constraints,
        scenes,
        dims=sorted(set(args.dim)) if args.dim else None,
        gradients=args.gradient,
        schemes=args.scheme,
        device=args.device,
        done=said,
    )
    if not results:
        raise CLIError(ExitCode.NO_MATCH, "nothing to compile: no constraint or scene selected")
    compiled = sum(w.compiled for w in results)
    ctx.stdout.write(
        f"{len(results)} solver(s), {compiled} kernel(s) compiled in {time.perf_counter() - start:.1f} s "
        f"(the rest were in Warp's kernel cache)\n"
    )
    return ExitCode.FAILED if failed_named else ExitCode.OK
