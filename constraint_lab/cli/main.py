"""``constraint-lab``: ``main(argv) -> int``.

Each command is a module in :mod:`constraint_lab.cli.commands` with ``HELP``,
``add_arguments(parser)`` and ``run(args, ctx) -> int``; :data:`COMMANDS` lists them in the
order ``--help`` shows.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from typing import NoReturn

from ..errors import ComplexStepWarning, ConstraintLabError, OutputSizeWarning, PluginError, RankDeficientWarning
from ..solver import compile_log
from ..text import printable
from ..version import __version__
from .context import Context
from .exitcodes import CLIError, ExitCode
from .progress import CompileLines

COMMANDS: dict[str, str] = {
    "plugins": "plugins",
    "list": "listing",
    "simulate": "simulate",
    "report": "report",
    "codegen": "codegen",
    "compile": "compile",
    "baseline": "baseline",
    "check": "check",
}


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so ``main`` returns the exit code."""

    def error(self, message: str):
        raise CLIError(ExitCode.USAGE, f"{message} (see '{self.prog} --help')")

    def exit(self, status: int = 0, message: str | None = None):
        if message:
            (sys.stderr if status else sys.stdout).write(message)
        raise _Exit(status)


class _Exit(Exception):
    def __init__(self, status: int):
        self.status = status


def _global_options(parser: argparse.ArgumentParser, defaults: bool) -> None:
    d = (lambda v: v) if defaults else (lambda v: argparse.SUPPRESS)
    g = parser.add_argument_group("plugin options")
    g.add_argument(
        "--plugin",
        action="append",
        metavar="PATH|MODULE",
        default=d(None),
        help="load a plugin file, folder or importable module (repeatable)",
    )
    g.add_argument(
        "--plugins-dir", metavar="DIR", default=d(None), help="folder of plugin files (default: ./plugins when present)"
    )
    g.add_argument(
        "--no-entry-points",
        action="store_true",
        default=d(False),
        help="do not load plugins from installed entry points",
    )
    g.add_argument(
        "--strict-plugins", action="store_true", default=d(False), help="a plugin that fails to load is fatal (exit 3)"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="constraint-lab",
        description="Prototype PBD constraints from their error function and "
        "compare finite-difference gradients with exact ones.",
    )
    parser.add_argument("--version", action="version", version=f"constraint-lab {__version__}")
    _global_options(parser, defaults=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"{__package__}.commands.{module_name}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        _global_options(p, defaults=False)  # global options also after the command
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (never raises, never prints a traceback)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    previous_hook = threading.excepthook
    threading.excepthook = _thread_failed  # a plugin's thread: one warning line, no traceback
    try:
        with _terminate_as_interrupt():
            return _run(argv)
    except KeyboardInterrupt:
        _fail("interrupted")
        return ExitCode.INTERRUPTED
    finally:
        threading.excepthook = previous_hook


@contextlib.contextmanager
def stdout_for_output_only() -> Iterator[None]:
    """File descriptor 1 carries only what the command itself writes.

    Redirecting Python's ``print`` is not enough: a plugin that runs a subprocess at import,
    an error function calling ``os.write(1, ...)`` or writing to ``sys.__stdout__``, a C
    extension's ``printf`` -- all write to descriptor 1, and would land in ``report --json
    -``, ``codegen`` or ``baseline -``.  So for the whole run descriptor 1 is made a copy of
    descriptor 2 (``os.dup2``; subprocesses and forked ``--jobs`` workers inherit that), and
    ``sys.stdout`` becomes a stream on a saved copy of the real standard output, which only
    the command writes to.  Descriptor 1 is left on stderr until the process ends, so what a
    C library still holds in its buffers is flushed there at exit, never into the output.
    Without a descriptor 2 nothing is changed; without a descriptor 1 (``>&-``) the output
    goes to ``os.devnull``, as the shell asked.  Only the console script does
    this: in-process callers (``main(argv)`` from tests, notebooks, pytest) own their
    descriptors, and only ``print`` is redirected there."""
    original = sys.stdout
    if original is None:  # started with descriptor 1 closed (>&-): the output goes nowhere
        with open(os.devnull, "w") as nowhere:
            sys.stdout = nowhere
            try:
                yield
            finally:
                sys.stdout = original
        return
    try:
        original.flush()
        saved = os.dup(1)  # non-inheritable: a plugin's subprocess never gets it
    except (AttributeError, OSError, ValueError):
        yield
        return
    try:
        os.dup2(2, 1)
    except OSError:
        os.close(saved)
        yield
        return
    sys.stdout = open(  # noqa: SIM115 -- closed below, after the command's last write
        saved,
        "w",
        buffering=1 if getattr(original, "line_buffering", False) else -1,  # a terminal's: by line
        encoding=getattr(original, "encoding", None) or "utf-8",
        errors=getattr(original, "errors", None) or "strict",
    )
    try:
        yield
    finally:
        reserved, sys.stdout = sys.stdout, original
        with contextlib.suppress(OSError, ValueError):  # a reader that went away (| head)
            reserved.close()


def console_main() -> NoReturn:
    """The ``constraint-lab`` script and ``python -m constraint_lab``: :func:`main` with
    descriptor 1 kept for the command's output (:func:`stdout_for_output_only`), then exit
    without waiting for threads a plugin left running.  Python would wait for every
    non-daemon thread at exit, so a plugin's stray worker kept the finished CLI alive; here
    the command's output is flushed and the process ends (a warning names the threads)."""
    with stdout_for_output_only():
        code = main()
    threading.excepthook = _thread_failed  # threads that fail after main() returned
    stray = [t for t in threading.enumerate() if t is not threading.main_thread() and t.is_alive() and not t.daemon]
    if not stray:
        sys.exit(code)
    names = ", ".join(printable(t.name) for t in stray[:5]) + (" …" if len(stray) > 5 else "")
    print(
        f"constraint-lab: warning: {len(stray)} thread(s) started by a plugin still running "
        f"({names}); exiting without waiting for them",
        file=sys.stderr,
    )
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(int(code))


def _thread_failed(args) -> None:
    """``threading.excepthook``: an exception in a thread (a plugin's) is one warning line."""
    if args.exc_type is SystemExit:
        return
    name = getattr(args.thread, "name", "?")
    print(
        f"constraint-lab: warning: thread {printable(name)} raised "
        f"{args.exc_type.__name__}: {printable(' '.join(str(args.exc_value).split()))}",
        file=sys.stderr,
    )


class _Interrupted(KeyboardInterrupt):
    """What SIGINT and SIGTERM raise under the CLI.  A subclass on purpose: CPython remembers
    a plain ``KeyboardInterrupt`` that passed through ``exec``/``eval`` of a string (sympy's
    lambdify imports its modules that way) and then kills the process with SIGINT at exit,
    even after the CLI caught it -- exit status -2 instead of 130.  It checks the exact type."""


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM (a CI job cancelled, ``kill``) unwinds like Ctrl-C, so the atomic writers remove
    their temporary files instead of the process vanishing mid-write."""

    def handler(signum, frame):
        raise _Interrupted

    try:
        previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, handler)}
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not when ignored (nohup, &)
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread (main() called from a worker): leave it alone
        yield
        return
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _run(argv: list[str]) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "command", None) is None:
            parser.print_usage(sys.stderr)
            raise CLIError(
                ExitCode.USAGE, f"a command is required: {', '.join(COMMANDS)} (see 'constraint-lab --help')"
            )
        ctx = Context(args)  # binds the real stdout: the command's own output goes there
        # whatever user code prints (plugins, error functions, scene builders) goes to stderr,
        # so `--json -` and `codegen` output stay clean
        with (
            contextlib.redirect_stdout(sys.stderr),
            warnings.catch_warnings(),
            compile_log.listening(CompileLines(ctx.stderr)),
        ):
            warnings.showwarning = _show_warning
            return int(args._run(args, ctx))
    except _Exit as exc:
        return exc.status
    except CLIError as exc:
        _fail(str(exc))
        return exc.code
    except PluginError as exc:
        _fail(str(exc))
        return ExitCode.PLUGIN
    except ConstraintLabError as exc:
        _fail(str(exc))
        return ExitCode.USAGE
    except KeyboardInterrupt:
        _fail("interrupted")
        return ExitCode.INTERRUPTED
    except BrokenPipeError:
        return ExitCode.OK
    except Exception as exc:  # a bug of ours: one sentence, traceback only on request
        if os.environ.get("CONSTRAINT_LAB_DEBUG"):
            raise
        _fail(f"internal error (please report; set CONSTRAINT_LAB_DEBUG=1 for details): {type(exc).__name__}: {exc}")
        return ExitCode.INTERNAL


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings (ours already read as sentences; numpy's, a plugin's) as one line, like
    every other warning of the CLI."""
    ours = issubclass(category, (ComplexStepWarning, OutputSizeWarning, RankDeficientWarning))
    text = str(message) if ours else f"{category.__name__}: {message}"
    print(f"constraint-lab: warning: {printable(' '.join(text.split()))}", file=sys.stderr)


def _fail(message: str) -> None:
    """One line on stderr; control characters, escape sequences and undecodable bytes of file
    names shown as escapes (never raw on the terminal or CI log, never an encoding error)."""
    print(f"constraint-lab: error: {printable(message)}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
