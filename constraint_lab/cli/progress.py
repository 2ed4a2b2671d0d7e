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
