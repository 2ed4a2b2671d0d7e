"""CPU threads for the Warp backend: one program run by several threads that meet in the kernels.

Warp's CPU device runs a launch on the thread that calls it, one instance after the other
(multi-threaded CPU launches are an open upstream request, NVIDIA/warp#1309).  A colored
sweep is independent work within a color, so :class:`~.warp.WarpBackend` splits every
block into contiguous shares, one per thread, and each thread launches the same sequence of
kernels on its own share.  The threads never wait for each other in Python: every kernel ends
in the in-kernel barrier (:mod:`constraint_lab.solver.warp.team`; a color must be complete before the next
one reads its particles), so the only Python-level hand-off is at the start and end of a whole
``project`` or ``step`` call (:meth:`Team.run`).  Box2D v3 synchronizes its solver stages the
same way: worker threads spin briefly on an atomic counter, then yield their core.

Results do not depend on the number of threads: a color's instances share no particle, so
projecting them in shares, in any interleaving, writes the same positions bit for bit; the
residual is a maximum, one slot per thread.  Jacobi's instances do share particles, and
Warp's CPU atomics are plain adds, so there each instance stores its own corrections and a
gather sums them per coordinate in instance order: the sums of one thread's atomic adds.
Serial Gauss-Seidel walks on one thread while the others wait.

The number of threads: ``$CONSTRAINT_LAB_WARP_THREADS`` when it is set (that many, for every
scene), else as many as the process may run on, but no more than one per :data:`MIN_SHARE`
coordinates of an average block (below that a thread's share costs less than the hand-off;
:data:`MIN_SHARE_WHOLE_CALL` when a whole call is one launch per thread).
``CONSTRAINT_LAB_WARP_THREADS=1`` is Warp's own single-threaded behaviour.
"""

from __future__ import annotations

import ctypes
import functools
import os
import queue
import threading
from collections.abc import Callable

from ..errors import SceneError

__all__ = [
    "MAX_THREADS",
    "MIN_SHARE",
    "MIN_SHARE_WHOLE_CALL",
    "THREADS_ENV",
    "TEAM",
    "Team",
    "thread_count",
    "yield_address",
]

THREADS_ENV = "CONSTRAINT_LAB_WARP_THREADS"

MAX_THREADS = 1024
"""The most threads the variable may ask for: more than cores still works (slower), but a
typo of a million would start a million threads."""

MIN_SHARE = 1152
"""Coordinates (instances x arity x d) per thread and block below which one more thread does
not pay: 192 three-dimensional distance constraints.  Measured on 2 cores (docs/performance.md,
Warp section): on 3D cloths of distance constraints (``project(20)``, central differences)
two threads break even at about 270 instances per color and are 1.3x faster at 490; on the
``cloth`` scene's mix of distance and dihedral (12 coordinates an instance) they are 1.05-1.1x
faster at 1,430 coordinates per block and 1.3-1.4x at 2,600.  The hand-off costs a few
microseconds of Python per launch and thread, the barrier about 0.1 us.  This is the share
for plans launched once per sweep (serial Gauss-Seidel's runs)."""

MIN_SHARE_WHOLE_CALL = 576
"""The same when a whole ``project``/``step`` can be one launch per thread (every CPU plan but
serial Gauss-Seidel's runs, ``WarpBackend.whole_calls``; with one thread some still launch
per sweep, at no hand-off cost): only the in-kernel barriers remain, 0.1-1.5 us each on
this 2-vCPU VM depending on where the host runs its vCPUs (96 3D distance constraints; two
threads from 192 per color).  On 3D cloths, ``project(20)``, one thread ->
two, the slower of two sittings (docs/performance.md): 16x16 (116 instances per color)
central 0.70 -> 0.60 ms, symbolic 0.33 -> 0.41; 24x24 (270) central 1.57 -> 1.08, symbolic
0.72 -> 0.63."""


@functools.lru_cache(maxsize=1)
def yield_address() -> int:
    """The address of the C library's ``sched_yield`` (Windows: ``SwitchToThread``), or 0:
    the barrier then only spins."""
    try:
        if os.name == "nt":
            fn = ctypes.windll.kernel32.SwitchToThread  # type: ignore[attr-defined]
        else:
            fn = ctypes.CDLL(None).sched_yield
        return int(ctypes.cast(fn, ctypes.c_void_p).value or 0)
    except (OSError, AttributeError):
        return 0


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def thread_count(average_block: float, whole_calls: bool = False) -> int:
    """Threads for sweeps whose blocks hold ``average_block`` coordinates (instances x arity x
    d) on average: ``$CONSTRAINT_LAB_WARP_THREADS`` if set (a :class:`SceneError` naming it
    unless it is a whole number from 1 to :data:`MAX_THREADS`), else ``usable_cpus()`` but at
    most one per :data:`MIN_SHARE` coordinates of the average block (per
    :data:`MIN_SHARE_WHOLE_CALL` with ``whole_calls``: one launch per thread and call), and at
    least one."""
    text = os.environ.get(THREADS_ENV, "").strip()
    if text:
        try:
            value = int(text)
        except ValueError:
            value = 0
        if not 1 <= value <= MAX_THREADS:
            raise SceneError(f"{THREADS_ENV} must be a whole number of threads from 1 to {MAX_THREADS}, got {text!r}")
        return value
    share = MIN_SHARE_WHOLE_CALL if whole_calls else MIN_SHARE
    return max(1, min(usable_cpus(), int(average_block // share)))


class Team:
    """Worker threads (daemons, started on first use, shared by every solver of the process)
    that run one program together with the calling thread.

    :meth:`run` calls ``program(0)`` on the calling thread and ``program(me)`` for ``me`` in
    ``1 .. parties - 1`` on workers, and returns when all have returned.  One run at a time
    (a lock): two callers' programs would otherwise queue on the same workers, each caller
    spinning in its first barrier while a worker serves the other."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._inboxes: list[queue.SimpleQueue] = []
        if hasattr(os, "register_at_fork"):  # a forked child has none of the parent's threads
            os.register_at_fork(after_in_child=self._forget)

    def _forget(self) -> None:
        self._lock = threading.Lock()
        self._inboxes = []

    def _grow(self, workers: int) -> None:
        while len(self._inboxes) < workers:
            inbox: queue.SimpleQueue = queue.SimpleQueue()
            threading.Thread(
                target=self._serve, args=(inbox,), daemon=True, name=f"constraint_lab-warp-cpu-{len(self._inboxes) + 1}"
            ).start()
            self._inboxes.append(inbox)

    @staticmethod
    def _serve(inbox: queue.SimpleQueue) -> None:
        while True:
            inbox.get()()

    def run(self, parties: int, program: Callable[[int], None], abort: Callable[[], None]) -> None:
        """Run ``program`` on ``parties`` threads; ``abort()`` releases the others' barriers
        when one thread raises (the first exception, the caller's before a worker's, is
        re-raised once every thread has stopped)."""
        if parties <= 1:
            program(0)
            return
        with self._lock:
            self._grow(parties - 1)
            errors: list[BaseException] = []
            # Who has finished is state, not messages: a Ctrl-C may land between a wait
            # returning and its bookkeeping, and a count of messages taken would then lose one
            # and wait for ever (it did, once in a few background suites).
            finished: list[int] = []
            all_finished = threading.Event()

            def work(me: int) -> None:
                try:
                    program(me)
                except BaseException as exc:  # reported by the caller, below
                    errors.append(exc)
                    abort()
                finally:
                    finished.append(me)
                    if len(finished) == parties - 1:
                        all_finished.set()

            for me in range(1, parties):
                self._inboxes[me - 1].put(functools.partial(work, me))
            try:
                program(0)
            except BaseException as exc:
                errors.insert(0, exc)
                abort()
            while not all_finished.is_set():  # every worker must be out of its kernels before the next run
                try:
                    all_finished.wait()
                except BaseException as exc:  # Ctrl-C while waiting: stop the others, still wait
                    errors.insert(0, exc)
                    abort()
            if errors:
                raise errors[0]


TEAM = Team()
"""The process's team (its threads are shared: one run at a time)."""
