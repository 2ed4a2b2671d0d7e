"""The CPU team (``solver.cpu_team``): threads that run one program together, and how many.

The hand-off of :class:`~constraint_lab.solver.cpu_team.Team` (a failing thread releases the
others, Ctrl-C stops them and still waits for them, a forked child gets threads of its own),
the thread-count rule and its environment variable, the C library's yield the barrier calls.
The Warp backend's use of the team -- the same bits on any number of threads -- is
``tests/solver/warp/test_team.py``.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import threading
import types

import pytest
from interrupts import ctrl_c_once

from constraint_lab.solver import cpu_team
from constraint_lab.solver.cpu_team import MIN_SHARE, MIN_SHARE_WHOLE_CALL, THREADS_ENV, Team, thread_count


def test_a_forked_child_starts_threads_of_its_own():
    """``report --jobs`` forks; the child's team must not wait for the parent's threads."""
    team = Team()
    seen: list[int] = []
    team.run(3, seen.append, lambda: None)
    assert sorted(seen) == [0, 1, 2]
    context = multiprocessing.get_context("fork")
    queue = context.SimpleQueue()
    child = context.Process(target=_child_main, args=(team, queue))
    child.start()
    child.join(60)
    if child.is_alive():
        child.kill()
        pytest.fail("the forked child's team waited for threads it does not have")
    assert child.exitcode == 0 and queue.get() == [0, 1]


def _child_main(team, queue):
    seen: list[int] = []
    team.run(2, seen.append, lambda: None)
    queue.put(sorted(seen))


def test_the_first_error_is_the_callers():
    """Even when the workers failed first."""
    import time

    team = Team()
    failed = []

    def program(me):
        if me == 0:
            deadline = time.monotonic() + 30
            while len(failed) < 2 and time.monotonic() < deadline:
                time.sleep(0.001)
            time.sleep(0.05)  # their errors recorded
        else:
            failed.append(me)
        raise ValueError(f"thread {me}")

    released = []
    with pytest.raises(ValueError, match="thread 0"):
        team.run(3, program, lambda: released.append(1))
    assert len(released) == 3  # every failing thread releases the others


def test_thread_count_follows_the_blocks_and_the_cpus(monkeypatch):
    monkeypatch.delenv(THREADS_ENV, raising=False)
    monkeypatch.setattr(cpu_team, "usable_cpus", lambda: 8)
    assert thread_count(0) == 1
    assert thread_count(2 * MIN_SHARE - 1) == 1
    assert thread_count(2 * MIN_SHARE) == 2
    assert thread_count(5 * MIN_SHARE + 7) == 5
    assert thread_count(10**6) == 8
    # a whole call in one launch per thread: only the in-kernel barriers to pay for
    assert thread_count(2 * MIN_SHARE_WHOLE_CALL - 1, whole_calls=True) == 1
    assert thread_count(2 * MIN_SHARE_WHOLE_CALL, whole_calls=True) == 2
    assert thread_count(2 * MIN_SHARE_WHOLE_CALL) == 1
    monkeypatch.setenv(THREADS_ENV, " 12 ")
    assert thread_count(0) == 12  # asked for: every scene, whatever its size
    assert MIN_SHARE == 1152  # the figure docs/backends.md gives (192 distance constraints in 3D)
    assert MIN_SHARE_WHOLE_CALL == 576  # and for one constraint type (96)


def test_usable_cpus_is_the_affinity_mask_else_the_cpu_count(monkeypatch):

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3}, raising=False)
    assert cpu_team.usable_cpus() == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 5}, raising=False)
    assert cpu_team.usable_cpus() == 3

    def refused(pid):
        raise OSError("no affinity here")

    monkeypatch.setattr(os, "sched_getaffinity", refused, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 5)
    assert cpu_team.usable_cpus() == 5
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)  # macOS, Windows
    monkeypatch.setattr(os, "cpu_count", lambda: 6)
    assert cpu_team.usable_cpus() == 6
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # unknown
    assert cpu_team.usable_cpus() == 1


def test_the_largest_thread_count_is_accepted(monkeypatch):
    monkeypatch.setenv(THREADS_ENV, "1024")
    assert thread_count(0) == 1024


def test_the_yield_function_is_the_c_librarys():
    import os

    from constraint_lab.solver.cpu_team import yield_address

    address = yield_address()
    if os.name == "nt":
        expected = ctypes.windll.kernel32.SwitchToThread  # type: ignore[attr-defined]
    else:
        expected = ctypes.CDLL(None).sched_yield
    assert address and address == ctypes.cast(expected, ctypes.c_void_p).value
    assert ctypes.CFUNCTYPE(ctypes.c_int)(address)() == 0  # callable: it yields and returns 0


def test_the_team_starts_one_named_worker_per_extra_thread():
    team = Team()
    before = set(threading.enumerate())  # other teams' workers carry the same names
    team.run(3, lambda me: None, lambda: None)
    team.run(2, lambda me: None, lambda: None)  # reuses them
    started = [t for t in threading.enumerate() if t not in before]
    assert sorted(t.name for t in started) == ["constraint_lab-warp-cpu-1", "constraint_lab-warp-cpu-2"]
    assert all(t.daemon for t in started)  # never keeps the CLI alive


@pytest.mark.skipif(not hasattr(signal, "pthread_kill"), reason="POSIX signals")
def test_ctrl_c_while_the_caller_waits_stops_the_others_and_still_waits_for_them():
    """Ctrl-C reaches the calling thread while it waits for a worker still in its kernels:
    it releases the barriers (abort), waits for the worker to come out, then raises."""
    team = Team()
    released = threading.Event()  # by the third abort: the Ctrl-C's (the others are the failures')
    finished, aborts = [], []

    def program(me):
        if me == 1:
            assert released.wait(30), "never released"
            finished.append(me)
        elif me > 1:  # two workers that failed before the Ctrl-C: the Ctrl-C still wins
            raise RuntimeError(f"a launch failed on thread {me}")

    with ctrl_c_once(lambda: len(aborts) == 2), pytest.raises(KeyboardInterrupt):  # after the failures
        team.run(4, program, lambda: aborts.append(1) or (len(aborts) == 3 and released.set()))
    assert released.is_set() and finished == [1] and len(aborts) == 3


def test_ctrl_c_landing_just_as_the_wait_returns_loses_no_worker(monkeypatch):
    """A Ctrl-C may arrive at any bytecode of the caller, also right after its wait for the
    workers returned and before it noted that: the run must still see that every worker is
    out (it counted messages once, lost one there and waited for ever)."""
    from constraint_lab.solver import cpu_team

    class LateInterrupt(threading.Event):
        raised = False

        def wait(self, timeout=None):
            got = super().wait(timeout)
            if not LateInterrupt.raised:
                LateInterrupt.raised = True
                raise KeyboardInterrupt  # the signal handler ran just as the wait returned
            return got

    # the team's module alone sees the late interrupt (Thread.start waits on an Event too)
    own = types.SimpleNamespace(**{name: getattr(threading, name) for name in dir(threading)})
    own.Event = LateInterrupt
    monkeypatch.setattr(cpu_team, "threading", own)
    team, result = Team(), []
    runner = threading.Thread(target=lambda: result.append(_run_catching(team)), daemon=True)
    runner.start()
    runner.join(30)
    assert not runner.is_alive(), "the run never returned"
    assert LateInterrupt.raised and result == ["KeyboardInterrupt"]


def _run_catching(team) -> str:
    try:
        team.run(3, lambda me: None, lambda: None)
    except KeyboardInterrupt:
        return "KeyboardInterrupt"
    return "returned"


@pytest.mark.parametrize("failure", [OSError("no C library"), AttributeError("no sched_yield")])
def test_without_the_c_librarys_yield_the_address_is_zero(monkeypatch, failure):

    def missing(*args, **kwargs):
        raise failure

    cpu_team.yield_address.cache_clear()
    try:
        monkeypatch.setattr(ctypes, "CDLL", missing)
        monkeypatch.setattr(cpu_team.os, "name", "posix")
        assert cpu_team.yield_address() == 0
    finally:
        cpu_team.yield_address.cache_clear()  # the next caller finds the real one again


def test_the_gauge_alternates_first_then_keeps_the_faster_and_probes_again():
    """The first call runs on the team (it is left out: it warms the caches), then calls
    alternate until each count has ``WINDOW`` timings, the faster per coordinate-sweep wins,
    and every ``PROBE_EVERY`` calls one call goes the other way."""
    gauge = cpu_team.Gauge(2)
    seconds = {2: 3.0, 1: 1.0}  # a busy machine: the team three times one thread's time
    picks = []
    for _ in range(2 * cpu_team.Gauge.PROBE_EVERY):
        n = gauge.next()
        picks.append(n)
        gauge.record(n, seconds[n] * 100, 100)
    assert picks[0] == 2 and picks[1 : 1 + 2 * cpu_team.Gauge.WINDOW].count(1) >= cpu_team.Gauge.WINDOW - 1
    assert gauge.choice == 1
    settled = picks[1 + 2 * cpu_team.Gauge.WINDOW :]
    assert settled.count(2) >= 1 and settled.count(1) > 3 * settled.count(2)  # probes only
    seconds[2] = 0.4  # the machine is idle again: the probes find it
    for _ in range(4 * cpu_team.Gauge.PROBE_EVERY):
        n = gauge.next()
        gauge.record(n, seconds[n] * 100, 100)
    assert gauge.choice == 2


def test_the_gauge_says_once_and_quietly_when_asked(monkeypatch, capsys):
    monkeypatch.setattr(cpu_team.Gauge, "said", False)
    monkeypatch.delenv(cpu_team.QUIET_ENV, raising=False)
    for _ in range(2):
        gauge = cpu_team.Gauge(2)
        for _ in range(10):
            n = gauge.next()
            gauge.record(n, {2: 5.0, 1: 1.0}[n], 1.0)
    err = capsys.readouterr().err
    assert err.count("constraint_lab: the Warp backend's 2 CPU threads took 5.0x the time of one") == 1
    assert "CONSTRAINT_LAB_WARP_THREADS=N fixes the count" in err
    monkeypatch.setattr(cpu_team.Gauge, "said", False)
    monkeypatch.setenv(cpu_team.QUIET_ENV, "1")
    gauge = cpu_team.Gauge(2)
    for _ in range(10):
        n = gauge.next()
        gauge.record(n, {2: 5.0, 1: 1.0}[n], 1.0)
    assert gauge.choice == 1 and capsys.readouterr().err == ""


def test_one_thread_has_nothing_to_gauge():
    gauge = cpu_team.Gauge(1)
    assert [gauge.next() for _ in range(5)] == [1] * 5


def _cgroup(tmp_path, membership: str, files: dict[str, str]) -> tuple[str, str]:
    root = tmp_path / "cgroup"
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    proc = tmp_path / "cgroup-membership"
    proc.write_text(membership)
    return str(root), str(proc)


@pytest.mark.parametrize(
    "membership, files, expected",
    [
        ("0::/job\n", {"job/cpu.max": "150000 100000\n", "cpu.max": "max 100000\n"}, 1.5),  # v2, own quota
        ("0::/a/b\n", {"a/b/cpu.max": "max 100000\n", "a/cpu.max": "100000 100000\n"}, 1.0),  # a parent's
        ("0::/\n", {"cpu.max": "max 100000\n"}, None),  # v2, no quota
        (
            "4:cpu,cpuacct:/docker/x\n",
            {"cpu,cpuacct/docker/x/cpu.cfs_quota_us": "300000\n", "cpu,cpuacct/docker/x/cpu.cfs_period_us": "100000\n"},
            3.0,
        ),  # v1
        (
            "4:cpu,cpuacct:/\n",
            {"cpu,cpuacct/cpu.cfs_quota_us": "-1\n", "cpu,cpuacct/cpu.cfs_period_us": "100000\n"},
            None,
        ),
        ("garbage\n", {}, None),
    ],
)
def test_a_cgroup_quota_is_read_from_the_process_and_its_parents(tmp_path, membership, files, expected):
    root, proc = _cgroup(tmp_path, membership, files)
    assert cpu_team.cgroup_quota(root, proc) == expected


def test_the_usable_cpus_are_no_more_than_the_quota(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3}, raising=False)
    monkeypatch.setattr(cpu_team, "cgroup_quota", lambda: 1.5)
    assert cpu_team.usable_cpus() == 1
    monkeypatch.setattr(cpu_team, "cgroup_quota", lambda: None)
    assert cpu_team.usable_cpus() == 4


def test_the_barrier_sleeps_through_the_c_librarys_syscall_on_linux():
    address, number = cpu_team.sleep_call()
    if not (os.uname().sysname == "Linux" and cpu_team.platform.machine().lower() in cpu_team.FUTEX_NUMBERS):
        assert (address, number) == (0, 0)
        return
    assert address == ctypes.cast(ctypes.CDLL(None).syscall, ctypes.c_void_p).value
    assert number == cpu_team.FUTEX_NUMBERS[cpu_team.platform.machine().lower()]
