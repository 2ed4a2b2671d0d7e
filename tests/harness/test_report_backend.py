"""The report's coupled-system run on another solver backend (``report --backend warp``).

Only the coupled system runs on the chosen backend (the real solver); what that backend cannot
run -- complex step on Warp, an untraceable constraint -- runs on numpy and says so.  The
histories agree with numpy's to rounding.
"""

from __future__ import annotations

import json

import harness_cases as cases
import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab.harness import run_report

pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")  # with -n --dist loadgroup one worker compiles
# the Warp modules (once each) instead of every worker compiling all of them at once
from constraint_lab.solver.warp import WarpBackend  # noqa: E402  (needs warp)


@pytest.fixture(scope="module")
def distance_on_both(stdlib):
    kw = {"registry": stdlib, "dims": [2], "samples": 6, "seed": 1}
    return (
        run_report([stdlib["distance"]], **kw),
        run_report([stdlib["distance"]], backend="warp", device="cpu", **kw),
    )


def test_settings_record_the_backend(distance_on_both):
    on_numpy, on_warp = distance_on_both
    assert on_numpy["settings"]["backend"] == "numpy" and on_numpy["settings"]["device"] is None
    assert on_warp["settings"]["backend"] == "warp" and on_warp["settings"]["device"] == "cpu"


def test_every_method_warp_has_runs_there_and_complex_on_numpy(distance_on_both):
    _, on_warp = distance_on_both
    convergence = on_warp["constraints"][0]["convergence"]
    for method, entry in convergence.items():
        expected = "warp" if method in WarpBackend.GRADIENTS else "numpy"
        assert entry["coupled_backend"] == expected, method
    assert convergence["complex"]["coupled_backend"] == "numpy"
    assert on_warp["constraints"][0]["warnings"] == []  # a method it lacks is data, not a warning


def test_coupled_histories_agree_with_numpy(distance_on_both):
    on_numpy, on_warp = distance_on_both
    a = on_numpy["constraints"][0]["convergence"]
    b = on_warp["constraints"][0]["convergence"]
    assert all(entry["coupled_backend"] == "numpy" for entry in a.values())
    for method in a:
        ha, hb = np.array(a[method]["coupled_history"]), np.array(b[method]["coupled_history"])
        assert len(ha) == len(hb) > 0
        # a violation is a difference of coordinates of order 1: rounding leaves ~1e-16 of it
        tol = 1e-6 if method != "forward" else 1e-3  # forward: O(sqrt(eps)) apart (docs/backends.md)
        np.testing.assert_allclose(hb, ha, rtol=tol, atol=1e-12, err_msg=method)


def test_an_untraceable_constraint_is_measured_on_numpy_with_a_warning():
    doc = run_report([cases.hyp], dims=[2], samples=4, seed=0, backend="warp", device="cpu")
    entry = doc["constraints"][0]
    assert entry["status"] == "ok"
    assert all(c["coupled_backend"] == "numpy" and c["coupled_rate"] is not None for c in entry["convergence"].values())
    [warning] = [w for w in entry["warnings"] if "coupled system" in w]
    assert "numpy backend" in warning and "warp backend cannot run it" in warning


def test_a_bad_device_is_refused_before_anything_is_measured(stdlib):
    with pytest.raises(cl.SceneError, match=r"solver device 'nowhere' is not a Warp device"):
        run_report([stdlib["distance"]], registry=stdlib, dims=[2], samples=4, backend="warp", device="nowhere")
    with pytest.raises(cl.SceneError, match=r"numpy backend runs on the host"):
        run_report([stdlib["distance"]], registry=stdlib, dims=[2], samples=4, device="cpu")


def test_cli_report_on_warp(cli, tmp_path):
    out = tmp_path / "r.json"
    r = cli(
        "--no-entry-points",
        "report",
        "distance",
        "--dim",
        "2",
        "--samples",
        "4",
        "-q",
        "--backend",
        "warp",
        "--device",
        "cpu",
        "--json",
        out,
    )
    assert r.code == 0, r.err
    assert "coupled on warp (cpu)" in r.out.splitlines()[0]
    doc = json.loads(out.read_text())
    assert doc["settings"]["backend"] == "warp"
    assert doc["constraints"][0]["convergence"]["central"]["coupled_backend"] == "warp"


def test_cli_report_bad_device_is_one_sentence(cli):
    r = cli(
        "--no-entry-points",
        "report",
        "distance",
        "--dim",
        "2",
        "--samples",
        "4",
        "-q",
        "--backend",
        "warp",
        "--device",
        "nowhere",
    )
    assert r.code == 2
    assert "Traceback" not in r.err
    assert "solver device 'nowhere' is not a Warp device" in r.err


def test_notebook_report_takes_the_backend(stdlib):
    rep = cl.report("distance", dims=[2], samples=4, registry=stdlib, backend="warp", device="cpu")
    assert rep.json["settings"]["backend"] == "warp"
    assert "coupled on warp (cpu)" in rep.to_markdown()


# ----------------------------------------------------------------- solver cost at compiled speed


def test_solver_cost_is_measured_on_warp_only(distance_on_both):
    on_numpy, on_warp = distance_on_both
    for method, entry in on_numpy["constraints"][0]["convergence"].items():
        assert entry["solver_seconds_per_constraint_iteration"] is None, method
    for method, entry in on_warp["constraints"][0]["convergence"].items():
        cost = entry["solver_seconds_per_constraint_iteration"]
        if method in WarpBackend.GRADIENTS:
            assert 0 < cost < 1e-3, method  # nanoseconds to microseconds, never a whole sweep
        else:
            assert cost is None, method  # complex step: numpy ran its coupled system, no cost


def test_solver_cost_divides_by_instances_and_sweeps(stdlib, monkeypatch):
    from constraint_lab.harness import sampling
    from constraint_lab.harness import solver_cost as sc

    calls = []

    def fake_timer(fn, n, repeats):  # runs the projection once and reports the divisor it was given
        fn()
        calls.append(n)
        return float(n)

    monkeypatch.setattr(sc, "seconds_per_gradient", fake_timer)
    c = stdlib["distance"]
    s = sampling.draw_samples(c, 2, 8, 0)
    cost = sc.solver_cost(c, s, ["central", "complex", "symbolic"], 0, backend="warp", device="cpu")
    _, indices, _ = sc.tiled_layout(c, s, 0)
    assert set(cost) == {"central", "symbolic"}  # complex: not on warp
    assert calls == [len(indices) * sc.COST_SWEEPS] * 2
    assert cost["central"] == len(indices) * sc.COST_SWEEPS


def test_tiled_layout_is_disjoint_copies_of_the_coupled_system(stdlib):
    from constraint_lab.harness import sampling
    from constraint_lab.harness.convergence import coupled_layout
    from constraint_lab.harness.solver_cost import tiled_layout

    c = stdlib["angle"]
    s = sampling.draw_samples(c, 3, 8, 0)
    rest, indices, given = coupled_layout(c, s, 0)
    big_rest, big_indices, big_given = tiled_layout(c, s, 0, instances=100)
    copies = len(big_indices) // len(indices)
    assert copies * len(indices) == len(big_indices) >= 100 > (copies - 1) * len(indices)
    for k in range(copies):
        block = big_indices[k * len(indices) : (k + 1) * len(indices)]
        np.testing.assert_array_equal(block, indices + k * len(rest))  # its own particles
        np.testing.assert_array_equal(big_rest[k * len(rest) : (k + 1) * len(rest)], rest)
    for name, v in given.items():
        if np.ndim(v):
            np.testing.assert_array_equal(big_given[name], np.concatenate([v] * copies))


def test_terminal_and_markdown_show_the_cost_only_on_warp(distance_on_both):
    from constraint_lab.reports import markdown, terminal

    on_numpy, on_warp = distance_on_both
    heading = "solver cost on warp (cpu), ns per constraint-iteration"
    assert heading in terminal.render(on_warp) and heading in markdown.render(on_warp)
    assert "solver cost" not in terminal.render(on_numpy) + markdown.render(on_numpy)
    line = [ln for ln in terminal.render(on_warp).splitlines() if ln.strip().startswith("distance 2D: ")]
    assert line and "central" in line[0] and "symbolic" in line[0] and "complex" not in line[0]
