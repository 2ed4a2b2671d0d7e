"""Gradient-error metrics on constraints with known answers."""

import analytic  # tests/analytic.py: hand-derived gradients
import numpy as np
import pytest

from constraint_lab.harness import report_entry
from constraint_lab.harness.gradient_error import SWEEP_STEPS


@pytest.fixture(scope="module")
def wavy_entry(cases):
    return report_entry(cases.wavy, 2, samples=32, seed=0)


@pytest.fixture(scope="module")
def affine_entry(cases):
    return report_entry(cases.affine, 3, samples=16, seed=0)


def test_sweep_covers_1e_1_to_1e_13_with_at_least_ten_points(wavy_entry):
    assert len(SWEEP_STEPS) >= 10
    assert SWEEP_STEPS[0] == pytest.approx(1e-1) and SWEEP_STEPS[-1] == pytest.approx(1e-13)
    for g in wavy_entry["gradient"].values():
        assert [p["step"] for p in g["sweep"]] == list(SWEEP_STEPS)


def test_smooth_constraint_orders_and_error_ranges(wavy_entry):
    g = wavy_entry["gradient"]
    assert g["forward"]["order"] == pytest.approx(1.0, abs=0.2)
    assert g["central"]["order"] == pytest.approx(2.0, abs=0.2)
    assert g["richardson"]["order"] == pytest.approx(4.0, abs=0.4)
    assert g["complex"]["order"] == pytest.approx(2.0, abs=0.3)
    assert 1e-12 < g["forward"]["median_error"] < 1e-5
    assert 1e-14 < g["central"]["median_error"] < 1e-8
    assert g["complex"]["best_error"] < 1e-12
    for m, e in g.items():
        assert e["max_error"] >= e["median_error"]
        assert e["best_error"] <= e["median_error"]
        assert e["evaluations"] > 0 and e["seconds_per_gradient"] > 0
    # the best step of each method sits where its theory puts it (within two decades)
    assert 1e-10 < g["forward"]["best_step"] < 1e-6
    assert 1e-7 < g["central"]["best_step"] < 1e-4


def test_linear_constraint_has_no_central_truncation_error(affine_entry):
    g = affine_entry["gradient"]["central"]
    # every step, even 0.1, gives a rounding-level error, and there is no order to fit
    assert max(p["median_error"] for p in g["sweep"] if p["step"] >= 1e-4) < 1e-12
    assert g["order"] is None
    assert affine_entry["gradient"]["forward"]["order"] is None


def test_reported_error_agrees_with_an_independent_measurement_at_the_reported_step(stdlib):
    c = stdlib["distance"]
    entry = report_entry(c, 3, samples=64, seed=0)
    rng = np.random.default_rng(2024)  # our own configurations, not the harness's
    X = rng.normal(size=(200, 2, 3))
    for method in ("forward", "central"):
        step = entry["gradient"][method]["step"]
        g = c.gradient(X, method, step=step, rest=1.0)
        err = analytic.relative_error(g, analytic.distance_gradient(X), 2, 3)
        ratio = entry["gradient"][method]["median_error"] / np.median(err)
        assert 1 / 30 < ratio < 30, (method, ratio)


def test_complex_step_is_unavailable_when_the_function_drops_the_imaginary_part(cases):
    entry = report_entry(cases.npnorm, 2, samples=8, seed=0)
    cpx = entry["gradient"]["complex"]
    assert cpx["available"] is False and "imaginary" in cpx["reason"]
    assert cpx["median_error"] is None and cpx["sweep"] == []
    assert entry["gradient"]["central"]["available"] is True
