"""harness/limits.py against its docstrings: the per-entry wall-clock limit of
``report --timeout`` -- stops Python code, is not swallowed by ``except Exception``, leaves
no timer or handler behind, refuses to run where it cannot be enforced."""

from __future__ import annotations

import signal
import threading
import time

import pytest

from constraint_lab.errors import StopMeasuring
from constraint_lab.harness.limits import EntryTimeout, can_limit_time, time_limit


def test_the_limit_stops_a_slow_python_loop_promptly():
    start = time.perf_counter()
    with pytest.raises(EntryTimeout):
        with time_limit(0.05):
            deadline = start + 5.0  # bounded, so a broken limit fails instead of hanging
            while time.perf_counter() < deadline:
                pass
    assert time.perf_counter() - start < 2.0


def test_an_error_functions_own_except_exception_does_not_swallow_it():
    assert issubclass(EntryTimeout, StopMeasuring) and not issubclass(EntryTimeout, Exception)
    swallowed = []
    with pytest.raises(EntryTimeout):
        with time_limit(0.05):
            try:
                time.sleep(2)
            except Exception as exc:  # what a careless error function does
                swallowed.append(exc)
    assert swallowed == []


def test_no_timer_or_handler_is_left_behind():
    def mine(signum, frame):  # a handler of the caller's own
        raise AssertionError("the caller's handler ran")

    previous = signal.signal(signal.SIGALRM, mine)
    try:
        with time_limit(5.0):
            assert signal.getitimer(signal.ITIMER_REAL)[0] > 0  # armed inside
        assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)  # cancelled on the way out
        assert signal.getsignal(signal.SIGALRM) is mine  # and the caller's handler is back
        with pytest.raises(EntryTimeout):
            with time_limit(0.02):
                time.sleep(1)
        assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
        assert signal.getsignal(signal.SIGALRM) is mine  # also after the limit struck
        with pytest.raises(KeyError):
            with time_limit(5.0):
                raise KeyError("an error inside the block")
        assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
        assert signal.getsignal(signal.SIGALRM) is mine
    finally:
        signal.signal(signal.SIGALRM, previous)


def test_the_timer_is_one_shot_for_the_given_seconds():
    with time_limit(3.5):
        remaining, interval = signal.getitimer(signal.ITIMER_REAL)
    assert 3.0 < remaining <= 3.5 and interval == 0.0


def test_no_limit_touches_nothing():
    before = signal.getsignal(signal.SIGALRM)
    with time_limit(None):
        assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
        assert signal.getsignal(signal.SIGALRM) is before
        time.sleep(0.01)


def test_outside_the_main_thread_it_refuses_before_anything_runs():
    assert can_limit_time()
    seen = {}

    def worker():
        seen["can"] = can_limit_time()
        ran = []
        try:
            with time_limit(1.0):
                ran.append(True)
        except ValueError as exc:
            seen["error"] = str(exc)
        seen["ran"] = ran
        with time_limit(None):  # no limit asked: fine anywhere
            seen["unlimited"] = True

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen["can"] is False and seen["ran"] == [] and seen["unlimited"] is True
    assert seen["error"] == "--timeout needs SIGALRM and the main thread (POSIX); run without it here"
