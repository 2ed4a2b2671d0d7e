"""Measure report entries one after the other, or in parallel processes (``--jobs N``).

Every entry draws from its own random stream (seeded by the seed, the constraint's name and
the dimension), so the order and the process an entry runs in change nothing: a parallel run
gives the same numbers as a serial one, timings aside.  Entries come back in the serial order.

With ``jobs`` > 1 every entry is measured in a process of its own, forked from this one: it
inherits the loaded plugins (a user's constraint lives in a module loaded from a file by
path, which a fresh interpreter could not unpickle) and sends its entry back through a pipe.
That is also what ``--jobs`` isolates: an entry whose process dies -- a segfault in a C
extension, ``os._exit``, the kernel's OOM killer -- becomes a failed entry naming how it
died ("the process measuring 'X' (2D) died: SIGSEGV") and the others are measured and
reported.  Serially (``jobs`` 1) everything runs in this process, so such a constraint ends
the whole run.  A worker's descriptor 1 is its stderr: whatever user code writes there is
never the command's output.  Where ``fork`` is not available the entries are measured
serially.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from ..solver.cpu_team import THREADS_ENV, usable_cpus
from . import run
from .limits import EntryTimeout, time_limit
from .schema import Entry

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

Progress = Callable[[int, int, str], None]

_WORK: list[tuple[Any, int, str | None]] = []  # what forked workers measure, by index
_SETTINGS: dict[str, Any] = {}


def timeout_entry(c: "Constraint", d: int, plugin: str | None, seconds: float) -> Entry:
    """The failed entry of a constraint whose measurement outlasted ``--timeout``."""
    entry = run.skeleton(c, d, plugin)
    run.fail(
        entry,
        c,
        d,
        f"constraint '{c.name}' ({d}D): measuring took longer than the "
        f"--timeout of {seconds:g} s and was stopped (a slow error function? a "
        "Python loop over the batch? raise --timeout if it is just big)",
    )
    entry["seconds"] = float(seconds)
    return entry


def measure_one(
    c: "Constraint",
    d: int,
    plugin: str | None,
    *,
    samples: int,
    seed: int,
    timeout: float | None,
    backend: str = "numpy",
    device: str | None = None,
) -> Entry:
    """One entry, within ``timeout`` seconds when given."""
    try:
        with time_limit(timeout):
            return run.report_entry(c, d, samples=samples, seed=seed, plugin=plugin, backend=backend, device=device)
    except EntryTimeout:
        return timeout_entry(c, d, plugin, timeout)  # type: ignore[arg-type]


def _share_cores(jobs: int) -> None:
    """In each forked worker: its share of the cores for the Warp backend's CPU threads, unless
    ``$CONSTRAINT_LAB_WARP_THREADS`` already chose a count -- ``jobs`` processes each starting a
    team of every core would crowd the cores and slow every timing of the report."""
    os.environ.setdefault(THREADS_ENV, str(max(1, usable_cpus() // jobs)))


DIED = "the process measuring"
"""How the failure of an entry whose process died begins (:func:`worker_died`)."""


def died_entry(c: "Constraint", d: int, plugin: str | None, exitcode: int | None, seconds: float) -> Entry:
    """The failed entry of a constraint whose measuring process ended without a result."""
    if exitcode is not None and exitcode < 0:
        try:
            how = signal.Signals(-exitcode).name
        except ValueError:
            how = f"signal {-exitcode}"
    else:
        how = f"it exited with status {exitcode} before sending its result (os._exit? sys.exit in a thread?)"
    entry = run.skeleton(c, d, plugin)
    run.fail(entry, c, d, f"{DIED} '{c.name}' ({d}D) died: {how}")
    entry["seconds"] = float(seconds)
    return entry


def worker_died(entry: Entry | dict[str, Any]) -> bool:
    """Whether ``entry`` failed because its process died (not because it was measured)."""
    return entry.get("status") != "ok" and str(entry.get("failure") or "").startswith(DIED)


def _child(index: int, pipe, jobs: int) -> None:
    """A forked worker: measure entry ``index``, send ``("entry", entry)`` (or ``("raised",
    exception)`` for an error of ours) and end without Python's exit handlers, which belong to
    the parent."""
    code = 0
    try:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            sys.stdout.flush()
            os.dup2(2, 1)  # user code's writes to descriptor 1 are never the command's output
        sys.stdout = sys.stderr
        _share_cores(jobs)
        c, d, plugin = _WORK[index]
        try:
            message: tuple[str, Any] = ("entry", measure_one(c, d, plugin, **_SETTINGS))
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # a bug of ours (user errors are failed entries already)
            message = ("raised", exc)
        try:
            pipe.send(message)
        except Exception as exc:  # not picklable
            pipe.send(("raised", RuntimeError(f"{type(exc).__name__}: {exc}")))
    except KeyboardInterrupt:  # Ctrl-C reaches the whole process group: the parent reports it
        code = 130
    finally:
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        os._exit(code)


def _in_processes(work, settings: dict[str, Any], jobs: int, progress: Progress | None) -> list[Entry]:
    """Every entry of ``work`` in a forked process of its own, at most ``jobs`` at a time."""
    global _WORK, _SETTINGS
    context = multiprocessing.get_context("fork")
    total = len(work)
    results: list[Entry | None] = [None] * total
    waiting = deque(range(total))
    running: dict[int, tuple[Any, Any, float]] = {}  # index -> (process, pipe, start)
    done = 0
    _WORK, _SETTINGS = list(work), settings
    for stream in (sys.stdout, sys.stderr):  # a fork copies unflushed buffers
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        if progress is not None:
            progress(0, total, f"{jobs} processes")
        while waiting or running:
            while waiting and len(running) < jobs:
                i = waiting.popleft()
                reader, writer = context.Pipe(duplex=False)
                process = context.Process(target=_child, args=(i, writer, jobs), daemon=True)
                process.start()
                writer.close()
                running[i] = (process, reader, time.perf_counter())
            handles = [h for process, reader, _ in running.values() for h in (reader, process.sentinel)]
            multiprocessing.connection.wait(handles)
            for i, (process, reader, start) in list(running.items()):
                message = None
                if reader.poll():
                    try:
                        message = reader.recv()
                    except (EOFError, OSError):  # it died before (or while) sending
                        message = None
                    else:
                        process.join()
                if message is None and process.is_alive():
                    continue
                process.join()
                reader.close()
                del running[i]
                if message is None:
                    c, d, plugin = work[i]
                    entry = died_entry(c, d, plugin, process.exitcode, time.perf_counter() - start)
                elif message[0] == "raised":
                    raise message[1]
                else:
                    entry = message[1]
                results[i] = entry
                done += 1
                if progress is not None:
                    progress(done, total, _finished(entry))
    finally:
        _WORK, _SETTINGS = [], {}
        for process, _, _ in running.values():  # interrupted, or an error of ours
            process.terminate()
        for process, reader, _ in running.values():
            process.join(5)
            if process.is_alive():
                process.kill()
                process.join()
            reader.close()
    return results  # type: ignore[return-value]


def _finished(entry: Entry) -> str:
    status = "ok" if entry.get("status") == "ok" else "FAILED"
    return f"{entry['name']} {entry['dim']}D {status} in {entry.get('seconds', 0.0):.2f} s"


def measure_entries(
    work: Sequence[tuple["Constraint", int, str | None]],
    *,
    samples: int,
    seed: int,
    jobs: int = 1,
    timeout: float | None = None,
    progress: Progress | None = None,
    backend: str = "numpy",
    device: str | None = None,
) -> list[Entry]:
    """The entries of ``work`` ((constraint, dim, plugin source) each), in its order.

    ``progress(done, total, label)`` is called before an entry starts (``label`` the entry,
    ``done`` the entries finished so far) and when one finishes (``done`` one more, ``label``
    the entry with its outcome and time); ``jobs`` > 1 measures each entry in a process of
    its own, that many at a time (an entry whose process dies is a failed entry, see the
    module docstring).  ``backend``/``device`` run the coupled-system solver (``cl.Solver``'s).
    """
    total = len(work)
    settings: dict[str, Any] = {
        "samples": samples,
        "seed": seed,
        "timeout": timeout,
        "backend": backend,
        "device": device,
    }
    isolated = int(jobs) > 1 and total > 0
    if isolated and "fork" not in multiprocessing.get_all_start_methods():
        isolated = False  # no fork (Windows): a fresh interpreter could not rebuild the plugins
    if isolated and device is not None and str(device).startswith("cuda"):
        isolated = False  # a CUDA context does not survive fork: one process drives the GPU
    if isolated:
        return _in_processes(work, settings, min(int(jobs), total), progress)
    results: list[Entry] = []
    for i, (c, d, plugin) in enumerate(work):
        if progress is not None:
            progress(i, total, f"{c.name} {d}D")
        results.append(measure_one(c, d, plugin, **settings))
        if progress is not None:
            progress(i + 1, total, _finished(results[i]))
    return results


def default_jobs() -> int:
    """``--jobs 0``: one process per available core."""
    return usable_cpus()


__all__ = [
    "EntryTimeout",
    "default_jobs",
    "died_entry",
    "measure_entries",
    "measure_one",
    "timeout_entry",
    "worker_died",
]
