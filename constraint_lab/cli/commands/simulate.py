"""``constraint-lab simulate SCENE``: run a registered scene; save the trajectory or a picture.

Argument parsing and one call: building, validating and running the scene is
:func:`constraint_lab.simulate`; the files are the :class:`~constraint_lab.Trajectory`'s
writers (pictures drawn by :mod:`constraint_lab.reports.animation`).  Solver settings are
layered: the :class:`~constraint_lab.Solver` defaults, then what the builder returns, then
``--substeps``, ``--iterations``, ``--gradient`` and ``--scheme``; ``--backend``/``--device``
choose what runs the solver (``--backend warp --device cpu|cuda[:N]``).  ``--param NAME=VALUE``
passes builder parameters (``--param size=8``).  Frame 0 is the initial pose; frame ``i`` is
the pose after ``i`` steps of ``--dt``.

Outputs, chosen by the extension of ``--out`` (:data:`constraint_lab.simulation.WRITERS`)
and written atomically: ``.npz`` (the trajectory's arrays and a JSON ``settings`` record),
``.gif`` (an animation), ``.png`` (a filmstrip of up to six frames), ``.html`` (the
interactive 3D player, coloured by each constraint instance's violation).

An unknown scene, a builder that fails or returns something that is not a scene, and bad
arguments are usage errors (exit 2).
"""

from __future__ import annotations

import argparse
import ast
import math
import re
import time
from pathlib import Path
from typing import Any

from ...gradients import METHODS
from ...reports.terminal import ProgressBar
from ...simulation import WRITERS, simulate
from ...solver import SCHEMES
from ...solver.solver import MAX_ITERATIONS, MAX_SUBSTEPS
from ..arguments import add_backend_arguments, int_in
from ..exitcodes import CLIError, ExitCode

HELP = (
    "run a scene; save its trajectory (.npz), an animation (.gif), a filmstrip (.png) or an interactive player (.html)"
)

SOLVER_FLAGS = ("substeps", "iterations", "gradient", "scheme")


def _count(minimum: int):
    def parse(text: str) -> int:
        value = int(text)  # argparse turns the ValueError into "invalid <name> value"
        if value < minimum:
            raise ValueError
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def _positive_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise ValueError
    return value


_positive_float.__name__ = "positive number"


_UNITS = {"": 1, "K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}


def byte_size(text: str) -> int:
    """``--memory-limit``: bytes, or a number with K, M, G or T (binary: 1K = 1024 bytes, an
    optional trailing B or iB).

    >>> byte_size("1.5G"), byte_size("512MiB"), byte_size("1000")
    (1610612736, 536870912, 1000)
    """
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([KMGT]?)(?:I?B)?\s*", text.upper())
    value = float(match.group(1)) * _UNITS[match.group(2)] if match else 0.0
    if not match or not 1 <= value < 2**63:
        raise argparse.ArgumentTypeError(
            f"--memory-limit must be a size such as 2G, 500M or 1000000 (bytes), got {text!r}"
        )
    return int(value)


def add_arguments(parser) -> None:
    parser.add_argument("scene", help="scene name (see 'constraint-lab list')")
    parser.add_argument(
        "--frames",
        type=_count(1),
        default=60,
        metavar="N",
        help="frames to record, the initial pose included (default 60)",
    )
    parser.add_argument(
        "--dt", type=_positive_float, default=1.0 / 60.0, metavar="SECONDS", help="time step per frame (default 1/60)"
    )
    parser.add_argument(
        "--substeps",
        type=int_in("--substeps", 1, MAX_SUBSTEPS),
        metavar="N",
        help=f"substeps per step, 1 to {MAX_SUBSTEPS} (default: the scene's)",
    )
    parser.add_argument(
        "--iterations",
        type=int_in("--iterations", 1, MAX_ITERATIONS),
        metavar="N",
        help=f"solver iterations per substep, 1 to {MAX_ITERATIONS} (default: the scene's)",
    )
    parser.add_argument(
        "--memory-limit",
        type=byte_size,
        metavar="SIZE",
        help="most memory the recording may take, e.g. 2G, 500M or bytes (default: half of this machine's)",
    )
    parser.add_argument("--gradient", choices=METHODS, help="gradient method (default: central)")
    parser.add_argument("--scheme", choices=SCHEMES, help="iteration scheme (default: colored)")
    add_backend_arguments(parser, what="the solver")
    parser.add_argument(
        "--param",
        "-p",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a scene parameter, e.g. size=8 or stretch=strain (repeatable)",
    )
    parser.add_argument("--out", metavar="PATH", help=f"write PATH{', PATH'.join(WRITERS)}")


def parse_params(items: list[str]) -> dict[str, Any]:
    """``--param NAME=VALUE`` items: values read as Python literals, else kept as strings.
    Whether the scene has such a parameter is :func:`constraint_lab.simulate`'s check."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise CLIError(ExitCode.USAGE, f"--param needs NAME=VALUE, got {item!r}")
        try:
            out[key] = ast.literal_eval(raw.strip())
        except (ValueError, SyntaxError):
            out[key] = raw.strip()
    return out


def run(args, ctx) -> int:
    out = Path(args.out) if args.out else None
    if out is not None:
        if args.out == "-":
            raise CLIError(
                ExitCode.USAGE,
                f"--out -: simulate picks the format from the file extension "
                f"({', '.join(WRITERS)}), so it cannot write to stdout; give a file name",
            )
        if out.suffix.lower() not in WRITERS:
            raise CLIError(ExitCode.USAGE, f"--out {args.out}: the extension must be one of {', '.join(WRITERS)}")
        ctx.check_outputs({"--out": args.out})  # before simulating, which takes a while
    params = parse_params(args.param)
    flags = {key: getattr(args, key) for key in SOLVER_FLAGS if getattr(args, key) is not None}
    progress = ProgressBar(ctx.stderr)
    started = time.perf_counter()
    # SceneError (a ConstraintLabError) is one exit-2 sentence naming the scene, via main()
    traj = simulate(
        args.scene,
        args.frames,
        args.dt,
        registry=ctx.registry(),
        params=params,
        progress=progress,
        backend=args.backend,
        device=args.device,
        memory_limit=args.memory_limit,
        **flags,
    )
    seconds = time.perf_counter() - started
    if out is not None:
        with ctx.writing(args.out):
            traj.save(out, progress=progress)
    used = traj.settings["solver"]
    ran_on = ""
    if args.backend != "numpy":
        threads = traj.settings.get("threads", 1)
        ran_on = (
            f", {args.backend} backend"
            + (f" on {args.device}" if args.device else "")
            + (f" ({threads} threads)" if threads > 1 else "")
        )
    groups = ", ".join(f"{g.name} x{len(g.indices)}" for g in traj.groups) or "no constraints"
    for name, k in traj.overflowed().items():
        ctx.warn(
            f"scene '{args.scene}': constraint '{name}' has {k} instance(s) whose C is infinite at the "
            "last frame (it overflowed, so the solver cannot project them): the final residual is inf"
        )
    nonfinite = int(traj.nonfinite[-1])
    ctx.stdout.write(
        f"{args.scene}: {traj.positions.shape[1]} particles in {traj.dim}D ({groups}); {args.frames} frames of "
        f"{args.dt:.4g} s, {used['substeps']} substeps x {used['iterations']} iterations, "
        f"{used['gradient']} gradient, {used['scheme']}{ran_on}"
        f"; final residual {traj.residual[-1]:.3g}"
        + (f" (nonfinite: {nonfinite}, instances whose C is NaN, left out)" if nonfinite else "")
        + "; "
        f"{seconds:.2f} s" + (f"; wrote {out}" if out is not None else "") + "\n"
    )
    return ExitCode.OK
