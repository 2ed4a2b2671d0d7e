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
import platform
import queue
import sys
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


FUTEX_NUMBERS = {"x86_64": 202, "amd64": 202, "aarch64": 98, "arm64": 98, "riscv64": 98, "i386": 240, "i686": 240,
                 "armv7l": 240, "ppc64le": 221, "s390x": 238}  # fmt: skip
"""Linux's ``SYS_futex`` per machine (``platform.machine()``): the barrier's sleep."""


@functools.lru_cache(maxsize=1)
def sleep_call() -> tuple[int, int]:
    """``(address of the C library's syscall, SYS_futex)`` for the barrier's sleep on Linux, or
    ``(0, 0)`` elsewhere (the barrier then spins and yields)."""
    number = FUTEX_NUMBERS.get(platform.machine().lower())
    if not sys.platform.startswith("linux") or number is None:
        return 0, 0
    try:
        fn = ctypes.CDLL(None).syscall
        return int(ctypes.cast(fn, ctypes.c_void_p).value or 0), number
    except (OSError, AttributeError):
        return 0, 0


def usable_cpus() -> int:
    """The CPUs this process may run on: its affinity mask where the OS has one (else the CPU
    count), and no more than a cgroup's CPU quota gives it (a container limited to 1.5 CPUs of
    a 64-core host runs one thread well, not 64)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    quota = cgroup_quota()
    if quota is not None:
        cpus = min(cpus, int(quota))
    return max(1, cpus)


CGROUP_ROOT = "/sys/fs/cgroup"


def cgroup_quota(root: str = CGROUP_ROOT, membership: str = "/proc/self/cgroup") -> float | None:
    """The CPUs this process's cgroups allow it, quota over period, the smallest of its own
    cgroup and every parent (``cpu.max`` of cgroup v2; ``cpu.cfs_quota_us`` over
    ``cpu.cfs_period_us`` of v1), or ``None`` without a quota (or without cgroups).
    ``membership`` is the file naming the process's cgroups."""
    try:
        with open(membership) as fh:
            lines = fh.read().splitlines()
    except OSError:
        return None
    found: list[float] = []
    for line in lines:
        _, controllers, path = line.split(":", 2) if line.count(":") >= 2 else ("", "", "")
        if controllers == "":  # v2: one hierarchy
            folders = [os.path.join(root, path.lstrip("/")), os.path.join(root, "unified", path.lstrip("/"))]
            found += [q for f in folders for q in _parents(f, root, _v2_quota)]
        elif "cpu" in controllers.split(","):
            mount = os.path.join(root, controllers)
            if not os.path.isdir(mount):
                mount = os.path.join(root, "cpu")
            found += _parents(os.path.join(mount, path.lstrip("/")), mount, _v1_quota)
    return min(found) if found else None


def _parents(folder: str, top: str, read) -> list[float]:
    """``read(folder)`` for ``folder`` and each parent up to ``top``: the quotas found."""
    out = []
    folder, top = os.path.normpath(folder), os.path.normpath(top)
    while True:
        q = read(folder)
        if q is not None:
            out.append(q)
        if folder == top or not folder.startswith(top):
            return out
        folder = os.path.dirname(folder)


def _v2_quota(folder: str) -> float | None:
    try:
        with open(os.path.join(folder, "cpu.max")) as fh:
            quota, period = (fh.read().split() + ["", ""])[:2]
        return None if quota == "max" else int(quota) / int(period)
    except (OSError, ValueError, ZeroDivisionError):
        return None


def _v1_quota(folder: str) -> float | None:
    try:
        with open(os.path.join(folder, "cpu.cfs_quota_us")) as fh:
            quota = int(fh.read())
        with open(os.path.join(folder, "cpu.cfs_period_us")) as fh:
            period = int(fh.read())
        return None if quota <= 0 else quota / period
    except (OSError, ValueError, ZeroDivisionError):
        return None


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


def forced_thread_count() -> bool:
    """Whether ``$CONSTRAINT_LAB_WARP_THREADS`` sets the count (then no :class:`Gauge`)."""
    return bool(os.environ.get(THREADS_ENV, "").strip())


QUIET_ENV = "CONSTRAINT_LAB_QUIET"


class Gauge:
    """Whether a solver's next call runs on its team or on one thread, from what its calls
    take: the same bits either way, so only the time decides.

    A team loses to one thread when the machine is busy: at every barrier a thread whose
    partner was descheduled waits for the scheduler (a time slice, milliseconds), not for
    the partner's work (microseconds).  So the first calls alternate between the team and
    one thread until each has :data:`WINDOW` timings (seconds per coordinate-sweep, the
    call's first one left out: it warms the caches), and the faster wins; every
    :data:`PROBE_EVERY` calls after that one call goes the other way, so a machine that
    becomes busy (or idle again) is followed.  Going to one thread is said once per process
    on stderr (``$CONSTRAINT_LAB_QUIET=1`` silences it)."""

    WINDOW = 3
    PROBE_EVERY = 24
    said = False  # the process's one notice

    def __init__(self, parties: int):
        self.parties = parties
        self.times: dict[int, list[float]] = {parties: [], 1: []}
        self.choice = parties
        self.calls = 0

    def next(self) -> int:
        """The number of threads the next call runs on."""
        if self.parties == 1:
            return 1
        team, solo = self.times[self.parties], self.times[1]
        if self.calls == 0:
            return self.parties
        if len(team) < self.WINDOW or len(solo) < self.WINDOW:
            return self.parties if len(team) <= len(solo) else 1
        if self.calls % self.PROBE_EVERY == 0:
            return 1 if self.choice == self.parties else self.parties
        return self.choice

    def record(self, parties: int, seconds: float, work: float) -> None:
        """A call on ``parties`` threads took ``seconds`` for ``work`` coordinate-sweeps."""
        self.calls += 1
        if self.parties == 1 or self.calls == 1 or work <= 0:
            return
        times = self.times[parties]
        times.append(seconds / work)
        del times[: -self.WINDOW]
        team, solo = self.times[self.parties], self.times[1]
        if len(team) == len(solo) == self.WINDOW or (len(team) >= self.WINDOW and len(solo) >= self.WINDOW):
            before = self.choice
            self.choice = 1 if _median(solo) < _median(team) else self.parties
            if self.choice == 1 and before != 1:
                self._say(_median(team) / _median(solo))

    def _say(self, ratio: float) -> None:
        if Gauge.said or os.environ.get(QUIET_ENV, "").strip() == "1":
            return
        Gauge.said = True
        print(
            f"constraint_lab: the Warp backend's {self.parties} CPU threads took {ratio:.1f}x the time of one "
            f"on this busy machine, so the solver runs on one thread while that lasts (the same results; "
            f"{THREADS_ENV}=N fixes the count)",
            file=sys.stderr,
        )


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    n = len(ordered)
    return ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])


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
