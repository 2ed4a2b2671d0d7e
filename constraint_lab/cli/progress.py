"""Progress of a long measurement on stderr (``report``, ``baseline``, ``check``).

On a terminal: a tqdm bar (entries done, elapsed and remaining time, the entry running).
Otherwise -- a CI log, a pipe -- one line per finished entry, so a log shows where a slow job
spends its time and which entry was running when it was cancelled:

    constraint-lab: [3/19] dihedral 3D ok in 1.21 s

stdout never gets any of it (``--json -`` stays pure).
"""

from __future__ import annotations

import sys
from typing import Any, TextIO


class Progress:
    """``progress(done, total, label)`` for :func:`constraint_lab.harness.run_report`.

    ``run_report`` calls it before an entry (``done`` unchanged, ``label`` the entry), after it
    (``done`` one more, ``label`` with the outcome) and once at the end (``done == total``,
    empty label).  ``quiet`` prints nothing.
    """

    def __init__(self, stream: TextIO | None = None, *, quiet: bool = False):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty and isatty())
        self.quiet = quiet
        self._bar: Any = None
        self._done = 0

    def __call__(self, done: int, total: int, label: str) -> None:
        if self.quiet or total == 0:
            return
        if self.tty:
            self._draw(done, total, label)
        elif done > self._done and label:
            width = len(str(total))
            print(f"constraint-lab: [{done:>{width}}/{total}] {label}", file=self.stream, flush=True)
        self._done = done

    def _draw(self, done: int, total: int, label: str) -> None:
        from tqdm import tqdm

        if self._bar is None:
            self._bar = tqdm(
                total=total, file=self.stream, unit="entry", dynamic_ncols=True, leave=False, desc="constraint-lab"
            )
        self._bar.update(done - self._bar.n)
        if label:
            self._bar.set_postfix_str(label, refresh=True)
        if done >= total and not label:
            self.close()

    def close(self) -> None:
        """Remove the bar (the table follows on stdout)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class CompileLines:
    """A :mod:`constraint_lab.solver.compile_log` listener: a line per kernel the backend
    compiles, with its seconds.  On a terminal the line is written when the compile starts and
    completed in place when it ends; in a log (a CI job, a pipe) the start is a line of its own
    so a long compile is never silent, and the end another with the seconds::

        constraint-lab: compiling Warp kernels for distance 3D: the solver's program, central ...
        constraint-lab: compiled Warp kernels for distance 3D: the solver's program, central in 1.9 s
    """

    def __init__(self, stream: TextIO | None = None):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty and isatty())

    def __call__(self, event) -> None:
        text = f"Warp kernels for {event.what}"
        if event.seconds is None:
            line = f"constraint-lab: compiling {text} (once per machine) ..."
            self.stream.write(line if self.tty else line + "\n")
        else:
            done = f"constraint-lab: compiled {text} in {event.seconds:.1f} s\n"
            self.stream.write(("\r\033[K" + done) if self.tty else done)
        self.stream.flush()
