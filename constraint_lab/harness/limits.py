"""A wall-clock limit per report entry (``--timeout SECONDS``).

A slow error function (a Python loop over the batch, a sleep, an accidental O(n^2)) would keep
a CI job busy until the job's own limit kills it, with nothing in the log.  With a limit the
entry fails with one sentence and the report goes on with the next constraint.

The limit is a ``SIGALRM`` interval timer: Python delivers it between bytecodes, so it stops
Python code (the usual slow error function) promptly and a single long numpy call when that
returns.  Where there is no ``SIGALRM`` (Windows) or outside the main thread the limit cannot
be enforced and :func:`time_limit` raises ``ValueError`` before anything runs.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

from ..errors import StopMeasuring


class EntryTimeout(StopMeasuring):
    """Raised inside an entry's measurement when its time is up.

    A ``BaseException``, like ``KeyboardInterrupt``: an error function's own
    ``except Exception`` must not swallow it, nor the harness's guard that turns the user's
    exceptions into failed entries.
    """


def can_limit_time() -> bool:
    """Whether :func:`time_limit` works here (POSIX, main thread)."""
    return hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`EntryTimeout` in the block after ``seconds`` (None: no limit).

    >>> import time
    >>> try:
    ...     with time_limit(0.05):
    ...         time.sleep(1)
    ... except EntryTimeout:
    ...     print("stopped")
    stopped
    """
    if seconds is None:
        yield
        return
    if not can_limit_time():
        raise ValueError("--timeout needs SIGALRM and the main thread (POSIX); run without it here")

    def expire(signum, frame):
        raise EntryTimeout

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
