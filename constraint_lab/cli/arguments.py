"""Options shared by the commands that measure (``report``, ``baseline``): one set of names,
rules and messages, so ``--samples 0`` is refused the same way by both."""

from __future__ import annotations

import argparse

from ..harness.run import MAX_SAMPLES, MAX_SEED

DEFAULT_SAMPLES = 64
DEFAULT_SEED = 0


def int_in(name: str, lo: int, hi: int):
    """An argparse ``type``: an integer in ``lo..hi``, else one sentence naming ``name``.

    >>> int_in("--samples", 1, 9)("3")
    3
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{name} must be between {lo} and {hi}, got {value}")
        return value

    return parse


def add_sampling_arguments(parser: argparse.ArgumentParser, *, defaults: bool = True) -> None:
    """``--dim`` (repeatable), ``--samples`` and ``--seed``.

    Without ``defaults`` an option not given is None, so a command can tell it from one given
    with the default value (``baseline`` keeps an existing file's own settings).
    """
    parser.add_argument(
        "--dim",
        type=int,
        choices=(2, 3),
        action="append",
        metavar="D",
        help="only dimension D (2 or 3; repeatable; default: each constraint's declared dims)",
    )
    parser.add_argument(
        "--samples",
        type=int_in("--samples", 1, MAX_SAMPLES),
        default=DEFAULT_SAMPLES if defaults else None,
        metavar="N",
        help=f"random configurations per constraint and dimension (default {DEFAULT_SAMPLES})",
    )
    parser.add_argument(
        "--seed",
        type=int_in("--seed", 0, MAX_SEED),
        default=DEFAULT_SEED if defaults else None,
        metavar="S",
        help=f"random seed; the same seed gives the same numbers (default {DEFAULT_SEED})",
    )


def positive_seconds(text: str) -> float:
    """An argparse ``type`` for ``--timeout``: a positive, finite number of seconds.

    >>> positive_seconds("2.5")
    2.5
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--timeout must be a number of seconds, got {text!r}") from None
    if not 0 < value < 1e9:
        raise argparse.ArgumentTypeError(f"--timeout must be a positive number of seconds, got {text}")
    return value


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """``--jobs N`` and ``--timeout SECONDS``: how the entries are measured (never what)."""
    parser.add_argument(
        "--jobs",
        "-j",
        type=int_in("--jobs", 0, 1024),
        default=1,
        metavar="N",
        help="measure entries in N parallel processes (0: one per core; results are "
        "identical to a serial run; default 1)",
    )
    parser.add_argument(
        "--timeout",
        type=positive_seconds,
        default=None,
        metavar="SECONDS",
        help="fail an entry (constraint and dimension) that takes longer than this "
        "instead of hanging (default: no limit)",
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def add_backend_arguments(parser: argparse.ArgumentParser, *, what: str) -> None:
    """``--backend NAME`` and ``--device D``: what runs ``what`` (a solver's choices)."""
    from ..solver import BACKENDS

    parser.add_argument(
        "--backend",
        choices=list(BACKENDS),
        default="numpy",
        help=f"backend of {what}: numpy (the reference, default) or warp (compiled kernels; needs the [warp] extra)",
    )
    parser.add_argument(
        "--device", metavar="D", help="backend device, e.g. cpu, cuda, cuda:1 (warp; default: Warp's default)"
    )


def run_options(args: argparse.Namespace, stderr) -> dict:
    """``run_report`` keywords from :func:`add_run_arguments`' options: jobs, timeout and the
    progress display on ``stderr``."""
    from ..harness.limits import can_limit_time
    from ..harness.parallel import default_jobs
    from .exitcodes import CLIError, ExitCode
    from .progress import Progress

    if args.timeout is not None and not can_limit_time():
        raise CLIError(ExitCode.USAGE, "--timeout needs SIGALRM (POSIX) and the main thread; run without it here")
    return {
        "jobs": args.jobs or default_jobs(),
        "timeout": args.timeout,
        "progress": Progress(stderr, quiet=args.quiet),
    }


def chosen_dims(args: argparse.Namespace) -> list[int] | None:
    """The ``--dim`` values, sorted and once each; None when none was given."""
    return sorted(set(args.dim)) if args.dim else None
