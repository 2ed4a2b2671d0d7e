"""harness/parallel.py against its docstrings: entries come back in the serial order whatever
the process they ran in, progress is reported before and after each, the settings reach every
entry, ``--timeout`` fails one entry with its sentence, and ``--jobs`` falls back to one
process where forked workers cannot work.  ``report_entry`` is replaced by a fast stand-in
(the forked workers inherit it), so this is the scheduling alone."""

from __future__ import annotations

import os
import time

import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.harness import parallel, run


def _constraint(name: str) -> cl.Constraint:
    def fn(a, b, rest):
        return ops.norm(a - b) - rest

    fn.__name__ = name
    return cl.constraint(arity=2)(fn)


WORK = [(_constraint(f"c{i}"), 2 + i % 2, f"plugin{i}.py") for i in range(5)]


@pytest.fixture
def fake_entries(monkeypatch):
    """report_entry replaced: a small dict naming who measured what, with which settings; the
    first entries take longest, so parallel workers finish out of order."""

    def fake(c, d, *, samples, seed, plugin=None, backend="numpy", device=None):
        i = int(c.name[1:])
        time.sleep(0.02 * (len(WORK) - i))
        status = "failed" if c.name == "c1" else "ok"
        return {
            "name": c.name,
            "dim": d,
            "plugin": plugin,
            "status": status,
            "seconds": 0.25 * i,
            "pid": os.getpid(),
            "settings": (samples, seed, backend, device),
            "threads": os.environ.get("CONSTRAINT_LAB_WARP_THREADS"),
        }

    monkeypatch.setattr(run, "report_entry", fake)


@pytest.mark.parametrize("jobs", [1, 3, 99])
def test_entries_come_back_in_the_serial_order_with_every_setting(fake_entries, jobs):
    out = parallel.measure_entries(WORK, samples=7, seed=11, jobs=jobs, backend="numpy")
    assert [(e["name"], e["dim"], e["plugin"]) for e in out] == [(c.name, d, p) for c, d, p in WORK]
    assert {e["settings"] for e in out} == {(7, 11, "numpy", None)}
    pids = {e["pid"] for e in out}
    if jobs == 1:
        assert pids == {os.getpid()}  # in this process
    else:
        assert os.getpid() not in pids  # in forked workers
    assert parallel._WORK == [] and parallel._SETTINGS == {}  # nothing kept after the run


def test_serial_progress_is_reported_before_and_after_each_entry(fake_entries):
    calls = []
    parallel.measure_entries(WORK[:3], samples=7, seed=11, jobs=1, progress=lambda *a: calls.append(a))
    assert calls == [
        (0, 3, "c0 2D"),
        (1, 3, "c0 2D ok in 0.00 s"),
        (1, 3, "c1 3D"),
        (2, 3, "c1 3D FAILED in 0.25 s"),
        (2, 3, "c2 2D"),
        (3, 3, "c2 2D ok in 0.50 s"),
    ]


def test_parallel_progress_counts_the_finished_entries(fake_entries):
    calls = []
    parallel.measure_entries(WORK, samples=7, seed=11, jobs=2, progress=lambda *a: calls.append(a))
    assert calls[0] == (0, 5, "2 processes")
    assert [c[0] for c in calls[1:]] == [1, 2, 3, 4, 5] and all(c[1] == 5 for c in calls)
    assert sorted(c[2] for c in calls[1:]) == sorted(
        [
            "c0 2D ok in 0.00 s",
            "c1 3D FAILED in 0.25 s",
            "c2 2D ok in 0.50 s",
            "c3 3D ok in 0.75 s",
            "c4 2D ok in 1.00 s",
        ]
    )


def test_a_cuda_device_is_driven_by_one_process(fake_entries):
    # a CUDA context does not survive fork
    out = parallel.measure_entries(WORK[:2], samples=7, seed=11, jobs=2, backend="warp", device="cuda:0")
    assert {e["pid"] for e in out} == {os.getpid()}
    assert {e["settings"] for e in out} == {(7, 11, "warp", "cuda:0")}
    out = parallel.measure_entries(WORK[:2], samples=7, seed=11, jobs=2, backend="warp", device="cpu")
    assert os.getpid() not in {e["pid"] for e in out}


def test_without_fork_the_entries_are_measured_serially(fake_entries, monkeypatch):
    monkeypatch.setattr(parallel.multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    out = parallel.measure_entries(WORK[:3], samples=7, seed=11, jobs=3)
    assert {e["pid"] for e in out} == {os.getpid()}


def test_no_work_is_no_entries():
    assert parallel.measure_entries([], samples=7, seed=11, jobs=4) == []


def test_a_timeout_fails_that_entry_alone_with_its_sentence(monkeypatch):
    def slow(c, d, **kw):
        if c.name == "c1":
            time.sleep(5)
        return {"name": c.name, "dim": d, "status": "ok", "seconds": 0.0}

    monkeypatch.setattr(run, "report_entry", slow)
    start = time.perf_counter()
    out = parallel.measure_entries(WORK[:3], samples=7, seed=11, jobs=1, timeout=0.2)
    assert time.perf_counter() - start < 4
    assert [e["status"] for e in out] == ["ok", "failed", "ok"]
    failed = out[1]
    assert failed["failure"] == (
        "constraint 'c1' (3D): measuring took longer than the --timeout of 0.2 s and "
        "was stopped (a slow error function? a Python loop over the batch? raise "
        "--timeout if it is just big)"
    )
    assert failed["seconds"] == 0.2 and failed["plugin"] == "plugin1.py" and failed["warnings"] == [failed["failure"]]


def test_default_jobs_is_one_per_available_core():
    assert parallel.default_jobs() == len(os.sched_getaffinity(0)) >= 1


@pytest.mark.parametrize("jobs", [None, 0, -3])
def test_one_process_by_default_and_for_jobs_below_one(fake_entries, jobs):
    # ``jobs > 1`` measures in processes; the default and anything below are this process
    # (the CLI turns ``--jobs 0`` into default_jobs() before it gets here)
    kw = {} if jobs is None else {"jobs": jobs}
    out = parallel.measure_entries(WORK[:3], samples=7, seed=11, **kw)
    assert [e["name"] for e in out] == ["c0", "c1", "c2"] and {e["pid"] for e in out} == {os.getpid()}


def test_without_fork_two_jobs_are_one_process_too(fake_entries, monkeypatch):
    monkeypatch.setattr(parallel.multiprocessing, "get_all_start_methods", lambda: ["spawn", "forkserver"])
    out = parallel.measure_entries(WORK[:2], samples=7, seed=11, jobs=2)
    assert {e["pid"] for e in out} == {os.getpid()}


def test_the_settings_are_keyword_only():
    with pytest.raises(TypeError):
        parallel.measure_entries(WORK[:1], 7, 11)
    with pytest.raises(TypeError):
        parallel.measure_one(*WORK[0], 7, 11, None)


def test_default_jobs_counts_the_cores_this_process_may_use(monkeypatch):
    asked = []

    def affinity(pid):
        asked.append(pid)
        return {3} if pid == 0 else {0, 1, 2, 3, 4, 5}

    monkeypatch.setattr(parallel.os, "sched_getaffinity", affinity)
    assert parallel.default_jobs() == 1 and asked == [0]  # this process: pid 0
    monkeypatch.setattr(parallel.os, "sched_getaffinity", lambda pid: set())
    assert parallel.default_jobs() == 1  # never below one


@pytest.mark.parametrize("count, jobs", [(3, 3), (1, 1), (None, 1)])
def test_default_jobs_without_affinity_uses_the_cpu_count(monkeypatch, count, jobs):
    monkeypatch.delattr(parallel.os, "sched_getaffinity")  # not Linux
    monkeypatch.setattr(parallel.os, "cpu_count", lambda: count)
    assert parallel.default_jobs() == jobs


@pytest.mark.parametrize("chosen, jobs, expected", [(None, 2, "4"), (None, 3, "2"), (None, 16, "1"), ("7", 2, "7")])
def test_forked_workers_share_the_cores_among_their_warp_threads(fake_entries, monkeypatch, chosen, jobs, expected):
    """``--jobs N``: each worker's Warp CPU team gets its share of the cores (8 here), unless the
    user set ``CONSTRAINT_LAB_WARP_THREADS``; this process's setting is left as it was."""
    monkeypatch.setattr(parallel, "usable_cpus", lambda: 8)
    if chosen is None:
        monkeypatch.delenv("CONSTRAINT_LAB_WARP_THREADS", raising=False)
    else:
        monkeypatch.setenv("CONSTRAINT_LAB_WARP_THREADS", chosen)
    out = parallel.measure_entries(WORK, samples=7, seed=11, jobs=jobs)
    assert {e["threads"] for e in out} == {expected}
    assert os.environ.get("CONSTRAINT_LAB_WARP_THREADS") == chosen
    serial = parallel.measure_entries(WORK[:1], samples=7, seed=11, jobs=1)
    assert serial[0]["threads"] == chosen  # one process: the backend's own choice


def _dies(how):
    """report_entry that ends its process ``how`` for c1 (a fork of this test's process)."""
    import faulthandler
    import signal

    def measure(c, d, *, samples, seed, plugin=None, backend="numpy", device=None):
        if c.name == "c1":
            if how == "exit":
                os._exit(0)
            faulthandler.disable()  # pytest's, inherited: no stack dump in the test's output
            os.kill(os.getpid(), how)
        return {"name": c.name, "dim": d, "plugin": plugin, "status": "ok", "seconds": 0.0, "pid": os.getpid()}

    return measure, {"exit": None, signal.SIGSEGV: "SIGSEGV", signal.SIGKILL: "SIGKILL", signal.SIGABRT: "SIGABRT"}[how]


@pytest.mark.parametrize("how", ["exit", 11, 9, 6], ids=["os._exit", "SIGSEGV", "SIGKILL", "SIGABRT"])
@pytest.mark.parametrize("jobs", [2, 4])
def test_a_worker_that_dies_is_a_failed_entry_and_the_others_are_measured(monkeypatch, how, jobs):
    measure, signal_name = _dies(how)
    monkeypatch.setattr(run, "report_entry", measure)
    calls = []
    out = parallel.measure_entries(WORK, samples=7, seed=11, jobs=jobs, progress=lambda *a: calls.append(a))
    assert [e["name"] for e in out] == [c.name for c, _, _ in WORK]
    assert [e["status"] for e in out] == ["ok", "failed", "ok", "ok", "ok"]
    died = out[1]
    expected = "the process measuring 'c1' (3D) died: " + (
        signal_name or "it exited with status 0 before sending its result (os._exit? sys.exit in a thread?)"
    )
    assert died["failure"] == expected and died["warnings"] == [expected] and died["plugin"] == "plugin1.py"
    assert parallel.worker_died(died) and not any(parallel.worker_died(e) for e in out if e is not died)
    assert set(died["gradient"]) == set(cl.gradients.METHODS.fd) and died["seconds"] >= 0
    assert [c[0] for c in calls[1:]] == [1, 2, 3, 4, 5] and "c1 3D FAILED in" in " ".join(c[2] for c in calls)


def test_one_entry_with_jobs_is_isolated_too(monkeypatch):
    """``--jobs 2`` asks for isolation even when only one entry is measured."""
    measure, _ = _dies("exit")
    monkeypatch.setattr(run, "report_entry", measure)
    [entry] = parallel.measure_entries(WORK[1:2], samples=7, seed=11, jobs=2)
    assert parallel.worker_died(entry)


def test_an_error_of_ours_in_a_worker_is_raised_here(monkeypatch):
    """Not a dead process: an exception the harness did not turn into a failed entry (our
    bug) is raised in the parent, like a serial run's, after the other workers are stopped."""

    def buggy(c, d, **kw):
        if c.name == "c2":
            raise ZeroDivisionError("bug of ours")
        time.sleep(0.05)
        return {"name": c.name, "dim": d, "status": "ok", "seconds": 0.0}

    monkeypatch.setattr(run, "report_entry", buggy)
    with pytest.raises(ZeroDivisionError, match="bug of ours"):
        parallel.measure_entries(WORK, samples=7, seed=11, jobs=2)
    assert parallel._WORK == []


def test_a_worker_s_descriptor_1_is_its_stderr(monkeypatch, capfd):
    def writes(c, d, **kw):
        os.write(1, b"to descriptor 1\n")
        print("to print")
        return {"name": c.name, "dim": d, "status": "ok", "seconds": 0.0}

    monkeypatch.setattr(run, "report_entry", writes)
    parallel.measure_entries(WORK[:2], samples=7, seed=11, jobs=2)
    out, err = capfd.readouterr()
    assert out == "" and err.count("to descriptor 1") == 2 and err.count("to print") == 2
