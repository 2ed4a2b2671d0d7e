"""The report's coupled-system run on another solver backend (``report --backend warp``).

Only the coupled system runs on the chosen backend (the real solver); what that backend cannot
run -- complex step on Warp, an untraceable constraint -- runs on numpy and says so.  The
histories agree with numpy's to rounding.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab.harness import run_report

import harness_cases as cases

pytest.importorskip("warp")
from constraint_lab.solver.warp_backend import WarpBackend  # noqa: E402  (needs warp)


@pytest.fixture(scope="module")
def distance_on_both(stdlib):
    kw = {"registry": stdlib, "dims": [2], "samples": 6, "seed": 1}
    return (run_report([stdlib["distance"]], **kw),
            run_report([stdlib["distance"]], backend="warp", device="cpu", **kw))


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
    assert all(c["coupled_backend"] == "numpy" and c["coupled_rate"] is not None
               for c in entry["convergence"].values())
    [warning] = [w for w in entry["warnings"] if "coupled system" in w]
    assert "numpy backend" in warning and "warp backend cannot run it" in warning


def test_a_bad_device_is_refused_before_anything_is_measured(stdlib):
    with pytest.raises(cl.SceneError, match=r"solver device 'nowhere' is not a Warp device"):
        run_report([stdlib["distance"]], registry=stdlib, dims=[2], samples=4,
                   backend="warp", device="nowhere")
    with pytest.raises(cl.SceneError, match=r"numpy backend runs on the host"):
        run_report([stdlib["distance"]], registry=stdlib, dims=[2], samples=4, device="cpu")


def test_cli_report_on_warp(cli, tmp_path):
    out = tmp_path / "r.json"
    r = cli("--no-entry-points", "report", "distance", "--dim", "2", "--samples", "4", "-q",
            "--backend", "warp", "--device", "cpu", "--json", out)
    assert r.code == 0, r.err
    assert "coupled on warp (cpu)" in r.out.splitlines()[0]
    doc = json.loads(out.read_text())
    assert doc["settings"]["backend"] == "warp"
    assert doc["constraints"][0]["convergence"]["central"]["coupled_backend"] == "warp"


def test_cli_report_bad_device_is_one_sentence(cli):
    r = cli("--no-entry-points", "report", "distance", "--dim", "2", "--samples", "4", "-q",
            "--backend", "warp", "--device", "nowhere")
    assert r.code == 2
    assert "Traceback" not in r.err
    assert "solver device 'nowhere' is not a Warp device" in r.err


def test_notebook_report_takes_the_backend(stdlib):
    rep = cl.report("distance", dims=[2], samples=4, registry=stdlib, backend="warp", device="cpu")
    assert rep.json["settings"]["backend"] == "warp"
    assert "coupled on warp (cpu)" in rep.to_markdown()
