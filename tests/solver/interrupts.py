"""Ctrl-C on demand for the tests of the CPU team and the Warp backend's long calls."""

from __future__ import annotations

import contextlib
import signal
import threading


@contextlib.contextmanager
def ctrl_c_once(condition):
    """Ctrl-C (SIGINT to the main thread) as soon as ``condition()`` holds, polled every
    millisecond while the block runs.  Not a fixed delay: on a loaded machine the moment a
    test waits for (a thread's second launch, two failures) may come later than any delay.
    SIGINT raises KeyboardInterrupt meanwhile, as under a terminal: a suite started in the
    background of a non-interactive shell (``pytest &``) inherits SIGINT ignored, and the
    signal would never arrive (the test then failed after its 30 s wait)."""
    stop = threading.Event()
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)

    def watch():
        while not stop.wait(0.001):
            if condition():
                signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
                return

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        yield
    finally:
        stop.set()
        watcher.join()
        signal.signal(signal.SIGINT, previous)
