"""Measure report entries one after the other, or in parallel processes (``--jobs N``).

Every entry draws from its own random stream (seeded by the seed, the constraint's name and
the dimension), so the order and the process an entry runs in change nothing: a parallel run
gives the same numbers as a serial one, timings aside.  Entries come back in the serial order.

Processes are started by ``fork``: each worker inherits the loaded plugins (a user's
constraint lives in a module loaded from a file by path, which a fresh interpreter could not
unpickle).  Where ``fork`` is not available the entries are measured serially.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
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


def _worker(index: int) -> tuple[int, Entry]:
    c, d, plugin = _WORK[index]
    return index, measure_one(c, d, plugin, **_SETTINGS)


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
    the entry with its outcome and time); ``jobs`` > 1 measures in that many processes.
    ``backend``/``device`` run the coupled-system solver (``cl.Solver``'s).
    """
    total = len(work)
    settings: dict[str, Any] = {
        "samples": samples,
        "seed": seed,
        "timeout": timeout,
        "backend": backend,
        "device": device,
    }
    jobs = max(1, min(int(jobs), total)) if total else 1
    if jobs > 1 and "fork" not in multiprocessing.get_all_start_methods():
        jobs = 1  # no fork (Windows): a fresh interpreter could not rebuild the plugins
    if jobs > 1 and device is not None and str(device).startswith("cuda"):
        jobs = 1  # a CUDA context does not survive fork: one process drives the GPU
    results: list[Entry | None] = [None] * total
    if jobs == 1:
        for i, (c, d, plugin) in enumerate(work):
            if progress is not None:
                progress(i, total, f"{c.name} {d}D")
            results[i] = entry = measure_one(c, d, plugin, **settings)
            if progress is not None:
                progress(i + 1, total, _finished(entry))
        return results  # type: ignore[return-value]

    global _WORK, _SETTINGS
    _WORK, _SETTINGS = list(work), settings
    done = 0
    try:
        context = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(
            max_workers=jobs, mp_context=context, initializer=_share_cores, initargs=(jobs,)
        ) as pool:
            pending = {pool.submit(_worker, i) for i in range(total)}
            if progress is not None:
                progress(0, total, f"{jobs} processes")
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    index, entry = future.result()
                    results[index] = entry
                    done += 1
                    if progress is not None:
                        progress(done, total, _finished(entry))
    finally:
        _WORK, _SETTINGS = [], {}
    return results  # type: ignore[return-value]


def default_jobs() -> int:
    """``--jobs 0``: one process per available core."""
    return usable_cpus()


__all__ = ["EntryTimeout", "default_jobs", "measure_entries", "measure_one", "timeout_entry"]
