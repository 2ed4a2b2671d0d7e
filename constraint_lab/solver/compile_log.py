"""What a compiled backend says while it compiles its kernels, and who listens.

A first Warp solver on a machine compiles its kernels (seconds each, then Warp's disk cache
serves every later process).  Silence for that long reads as a hang, so the backend reports
each kernel it compiles here (:func:`started`, :func:`finished`): the command line listens and
prints a line per kernel with its seconds (:func:`listening`); from Python, with nobody
listening, a compile that takes longer than :data:`NOTICE_AFTER` seconds says once per process
on stderr what it compiles, that it is a one-time cost per machine and where the cache lives
(``$CONSTRAINT_LAB_QUIET=1`` silences it).  :data:`COMPILES` counts what this process
compiled: ``constraint-lab compile`` warms the cache, after which a new process compiles
nothing (the tests read the count).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass

QUIET_ENV = "CONSTRAINT_LAB_QUIET"

NOTICE_AFTER = 1.0
"""Seconds of compiling before the one-time notice (nobody listening)."""


@dataclass(frozen=True)
class Compile:
    """One kernel compiling: ``what`` it is for (``"distance 3D, central"``), where the cache
    keeps it, and once it is done the seconds it took (``None`` while it runs)."""

    what: str
    cache: str
    seconds: float | None = None


_listeners: list[Callable[[Compile], None]] = []
_lock = threading.Lock()
_said = False
COMPILES = 0
"""Kernels this process has compiled (not loaded from the cache)."""


def quiet() -> bool:
    return os.environ.get(QUIET_ENV, "").strip() == "1"


@contextlib.contextmanager
def listening(listener: Callable[[Compile], None]) -> Iterator[None]:
    """``listener(event)`` for every kernel compiled meanwhile: when it starts (``seconds``
    None) and when it is done.  A listener replaces the one-time notice."""
    with _lock:
        _listeners.append(listener)
    try:
        yield
    finally:
        with _lock:
            _listeners.remove(listener)


def started(what: str, cache: str) -> threading.Timer | None:
    """A kernel starts compiling: tell the listeners, or arm the one-time notice (the timer
    to cancel in :func:`finished`)."""
    event = Compile(what, cache)
    with _lock:
        listeners = list(_listeners)
    for listener in listeners:
        listener(event)
    if listeners or _said or quiet():
        return None
    timer = threading.Timer(NOTICE_AFTER, _notice, args=(event,))
    timer.daemon = True
    timer.start()
    return timer


def finished(what: str, cache: str, seconds: float, timer: threading.Timer | None) -> None:
    """The kernel of :func:`started` is compiled, in ``seconds``."""
    global COMPILES
    if timer is not None:
        timer.cancel()
    with _lock:
        COMPILES += 1
        listeners = list(_listeners)
    for listener in listeners:
        listener(Compile(what, cache, seconds))


def _notice(event: Compile) -> None:
    global _said
    with _lock:
        if _said:
            return
        _said = True
    print(
        f"constraint_lab: compiling Warp kernels ({event.what}); this is a one-time cost on this machine: "
        f"they are kept in {event.cache} for every later run ({QUIET_ENV}=1 silences this)",
        file=sys.stderr,
        flush=True,
    )
