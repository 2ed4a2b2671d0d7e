"""Harness cost and sweep bookkeeping: seconds per gradient against a measured wall time, the
step sweep's documented 25 points, and a sweep with no finite error at all."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest

from constraint_lab.gradients import METHODS
from constraint_lab.harness import gradient_error as ge

REPORT_DOC = Path(__file__).resolve().parents[2] / "docs" / "report.md"


def test_seconds_per_gradient_is_the_best_wall_time_divided_by_the_batch():
    # a call that takes at least 4 ms, "computing" 200 gradients: 2e-5 s each.  Sleeping
    # only ever overshoots, so the bound below is firm; the upper one is generous (a loaded
    # machine), and far below the 4 ms x 200 = 0.8 s a product instead of a quotient gives.
    calls = []

    def fn():
        calls.append(time.perf_counter())
        time.sleep(0.004)

    t0 = time.perf_counter()
    per = ge.seconds_per_gradient(fn, 200)
    wall = time.perf_counter() - t0
    assert 0.004 / 200 <= per <= 0.1 / 200
    assert per <= wall / len(calls) / 200 * 1.0001  # the best call, not the total or the mean
    assert len(calls) >= 3 and wall >= ge.TIMING_SECONDS


def test_the_best_repeat_is_kept():
    durations = iter([0.05] + [0.002] * 100)

    def fn():
        time.sleep(next(durations))

    per = ge.seconds_per_gradient(fn, 10)
    assert 0.002 / 10 <= per < 0.05 / 10


def test_timing_repeats_are_bounded_and_a_zero_batch_is_one_gradient():
    calls = []
    ge.seconds_per_gradient(lambda: calls.append(1), 5)
    assert len(calls) == 50  # an instant function: the loop stops at 50 repeats, not 0.02 s
    calls.clear()

    def slow():
        calls.append(1)
        time.sleep(0.011)

    per = ge.seconds_per_gradient(slow, 0)  # no gradients: divided by 1, not by zero
    assert len(calls) == 3  # three repeats already exceed TIMING_SECONDS
    assert 0.011 <= per < 1.0


def test_timing_stops_once_both_minimums_are_met():
    # 1 ms calls: three repeats are far from TIMING_SECONDS, so the loop goes on until the total
    # reaches it and then stops -- well before the 50-repeat cap
    calls = []

    def fn():
        calls.append(1)
        time.sleep(0.001)

    ge.seconds_per_gradient(fn, 1)
    assert 3 <= len(calls) < 50
    calls.clear()

    def slow():
        calls.append(1)
        time.sleep(0.011)

    ge.seconds_per_gradient(slow, 1, repeats=5)  # more repeats asked for than the time needs
    assert len(calls) == 5


def test_a_total_exactly_at_timing_seconds_is_enough(monkeypatch):
    # a fake clock: three calls of 0, 0 and exactly TIMING_SECONDS -- "at least" is met, so
    # no fourth call (the clock is the real one again after the three)
    ticks = iter([5.0, 5.0, 7.0, 7.0, 0.0, ge.TIMING_SECONDS])
    real = time.perf_counter
    monkeypatch.setattr(ge.time, "perf_counter", lambda: next(ticks, real()))
    calls = []
    per = ge.seconds_per_gradient(lambda: calls.append(1), 4)
    assert len(calls) == 3 and per == 0.0


def test_the_sweep_has_the_documented_25_steps():
    text = REPORT_DOC.read_text()
    n = int(re.search(r"at the (\d+) relative steps `10\^\(−k/2\)`, `k = 2 … 26`", text).group(1))
    assert n == 25 == len(ge.SWEEP_STEPS)
    assert list(ge.SWEEP_STEPS) == pytest.approx([10.0 ** (-k / 2) for k in range(2, 27)], rel=1e-15)
    assert ge.SWEEP_STEPS[0] == pytest.approx(1e-1) and ge.SWEEP_STEPS[-1] == pytest.approx(1e-13)


def test_an_entry_sweeps_every_step(cases):
    X = np.random.default_rng(0).normal(size=(8, 2, 2))
    g_ref = cases.wavy.gradient(X, "symbolic", rest=0.0)[:, None]
    entry, g = ge.method_error(cases.wavy, X, {"rest": 0.0}, g_ref, "central")
    assert [p["step"] for p in entry["sweep"]] == list(ge.SWEEP_STEPS)
    assert all(p["median_error"] is not None for p in entry["sweep"])
    medians = [p["median_error"] for p in entry["sweep"]] + [entry["median_error"]]
    assert entry["best_error"] == min(medians)
    assert entry["best_step"] in list(ge.SWEEP_STEPS) + [METHODS["central"].default_step]
    assert entry["evaluations"] == METHODS["central"].evaluations(2, 2)
    assert entry["nonfinite"] == 0 and g.shape == g_ref.shape


@pytest.mark.parametrize("method", METHODS.fd)
def test_an_all_nan_sweep_is_reported_not_raised(cases, method):
    # a reference that is NaN everywhere: no configuration has a finite error at any step
    X = np.random.default_rng(1).normal(size=(6, 2, 2))
    g_ref = np.full((6, 1, 2, 2), np.nan)
    entry, g = ge.method_error(cases.wavy, X, {"rest": 0.0}, g_ref, method)
    assert entry["available"] is True
    assert entry["median_error"] is None and entry["max_error"] is None
    assert entry["best_step"] is None and entry["best_error"] is None and entry["order"] is None
    assert len(entry["sweep"]) == 25 and all(p["median_error"] is None for p in entry["sweep"])
    assert entry["nonfinite"] == 0  # the method's own gradient is fine
    assert np.isfinite(g).all()
