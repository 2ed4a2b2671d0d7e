"""run_report: the JSON document, failures isolated, untraceable constraints labeled,
determinism, settings."""

import json

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab.gradients import METHODS
from constraint_lab.harness import SCHEMA_VERSION, report_entry, run_report
from constraint_lab.io import dumps_json
from constraint_lab.reports.json_report import check_document


@pytest.fixture(scope="module")
def doc(stdlib, cases):
    return run_report(
        [stdlib["distance"], cases.raiser, cases.nanny, cases.badshape, cases.npnorm],
        registry=stdlib,
        dims=[2],
        samples=12,
        seed=0,
    )


def _strip_timings(obj):
    if isinstance(obj, dict):
        return {k: _strip_timings(v) for k, v in obj.items() if "seconds" not in k}
    if isinstance(obj, list):
        return [_strip_timings(v) for v in obj]
    return obj


def test_document_has_every_contract_key_and_is_json(doc):
    assert check_document(doc) == []
    assert doc["schema_version"] == SCHEMA_VERSION == 2
    assert doc["constraint_lab"] == cl.__version__
    assert doc["settings"] == {"samples": 12, "seed": 0, "dims": [2], "backend": "numpy", "device": None}
    again = json.loads(dumps_json(doc))
    assert again["constraints"][0]["name"] == "distance"


def test_broken_constraints_fail_with_the_reason_and_the_others_are_reported(doc):
    by_name = {e["name"]: e for e in doc["constraints"]}
    assert by_name["distance"]["status"] == "ok"
    assert (
        by_name["distance"]["plugin"] == "constraint_lab.library.distance"
        or "distance" in by_name["distance"]["plugin"]
    )
    for name, words in (("raiser", "raised RuntimeError: boom"), ("nanny", "NaN or inf"), ("badshape", "shape")):
        e = by_name[name]
        assert e["status"] == "failed"
        assert words in e["failure"] and name in e["failure"]
        assert e["warnings"] == [e["failure"]]
        # same shape as a measured entry, every metric null
        assert set(e["gradient"]) == set(METHODS.fd)
        assert e["gradient"]["central"]["median_error"] is None
        assert e["convergence"]["central"]["iterations"] is None


def test_untraceable_constraint_is_labeled_and_has_fd_results(doc, cases):
    e = next(e for e in doc["constraints"] if e["name"] == "npnorm")
    assert e["status"] == "ok"
    assert e["symbolic"]["available"] is False
    assert "rejects symbols" in e["symbolic"]["reason"]
    assert e["reference"] == "extrapolated (FD, labeled: not traceable)"
    assert "symbolic" not in e["convergence"]
    assert 1e-14 < e["gradient"]["central"]["median_error"] < 1e-8
    assert any(w.startswith("not traceable") for w in e["warnings"])
    # complex step is the reference when it is valid
    hyp = report_entry(cases.hyp, 2, samples=8, seed=0)
    assert hyp["reference"] == "complex step (FD, labeled: not traceable)"
    assert hyp["gradient"]["complex"]["median_error"] == 0.0


def test_symbolic_entry_reports_float64_exact_gradient_accuracy(doc):
    sym = doc["constraints"][0]["symbolic"]
    assert sym["available"] is True and sym["reason"] is None
    assert sym["float64_median_error"] < 1e-14
    assert sym["seconds_per_gradient"] > 0


def test_same_seed_same_numbers_and_one_constraint_alone_matches_the_full_report(stdlib):
    full = run_report([stdlib["angle"], stdlib["distance"]], registry=stdlib, samples=8, seed=5)
    alone = run_report([stdlib["distance"]], registry=stdlib, samples=8, seed=5)
    assert _strip_timings(full["constraints"][2:]) == _strip_timings(alone["constraints"])
    other = run_report([stdlib["distance"]], registry=stdlib, samples=8, seed=6)
    assert (
        other["constraints"][0]["gradient"]["central"]["median_error"]
        != alone["constraints"][0]["gradient"]["central"]["median_error"]
    )


def test_dims_filter_and_declared_dims(stdlib):
    doc = run_report([stdlib["volume"], stdlib["distance"]], samples=4, dims=[2])
    assert [(e["name"], e["dim"]) for e in doc["constraints"]] == [("distance", 2)]
    doc = run_report(stdlib, samples=4, dims=[3])  # a registry works too
    assert {e["dim"] for e in doc["constraints"]} == {3}
    assert all(e["plugin"] for e in doc["constraints"])


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"samples": 0}, "samples"),
        ({"samples": 2.5}, "samples"),
        ({"seed": -1}, "seed"),
        ({"dims": [4]}, "dims"),
        ({"dims": []}, "dims"),
    ],
)
def test_bad_settings_are_one_sentence_value_errors(stdlib, kwargs, words):
    with pytest.raises(ValueError, match=words):
        run_report([stdlib["distance"]], **kwargs)


def test_progress_is_called_per_entry_and_at_the_end(stdlib):
    calls = []
    run_report([stdlib["distance"]], samples=4, progress=lambda *a: calls.append(a))
    # before each entry, after each (with its outcome), and once at the end
    labels = [(done, total, label.split(" in ")[0]) for done, total, label in calls]
    assert labels == [
        (0, 2, "distance 2D"),
        (1, 2, "distance 2D ok"),
        (1, 2, "distance 3D"),
        (2, 2, "distance 3D ok"),
        (2, 2, ""),
    ]


def test_vector_valued_and_sampler_constraints(stdlib, cases):
    att = report_entry(stdlib["attachment"], 3, samples=8, seed=0)
    assert att["status"] == "ok" and att["rows"] == 3
    assert att["convergence"]["symbolic"]["iterations"] == 1.0
    circ = report_entry(cases.circle, 3, samples=8, seed=0)
    assert circ["status"] == "ok"
    assert 1e-14 < circ["gradient"]["central"]["median_error"] < 1e-8


def test_degenerate_probes_are_reported_separately(stdlib):
    e = report_entry(stdlib["angle"], 2, samples=16, seed=0)
    probes = e["degenerate"]
    assert set(probes) == {"coincident", "near-collinear"}
    for p in probes.values():
        assert p["samples"] == 8 and p["reference_nonfinite"] == 0
        # FD at the default step cannot resolve a feature 1e-7 of the size: errors are large
        assert p["gradient"]["central"]["median_error"] > 1e-3
    # ... and they do not leak into the main statistics
    assert e["gradient"]["central"]["max_error"] < 1e-8
    # acos at collinear points and normalize at coincident ones: the formula is singular there,
    # so the large errors are expected singularities, not warnings
    assert all(p["formula_singular"] for p in probes.values())
    assert e["singularities"] == ["coincident", "near-collinear"]
    assert not any("probes" in w for w in e["warnings"])


def test_measurement_errors_we_did_not_foresee_fail_the_entry(stdlib, monkeypatch):
    from constraint_lab.harness import run as run_mod

    def explode(*a, **k):
        raise ZeroDivisionError("surprise")

    monkeypatch.setattr(run_mod, "_degenerate", explode)
    e = report_entry(stdlib["distance"], 2, samples=4, seed=0)
    assert e["status"] == "failed" and "ZeroDivisionError: surprise" in e["failure"]
    assert np.isfinite(e["seconds"])


def test_every_entry_has_exactly_the_schema_keys(doc):
    """Producer and schema cannot drift apart: ok, failed and untraceable entries alike."""
    from constraint_lab.harness import schema

    assert set(doc) == set(schema.keys(schema.Document))
    assert {e["status"] for e in doc["constraints"]} == {"ok", "failed"}
    for e in doc["constraints"]:
        assert set(e) == set(schema.keys(schema.Entry)), e["name"]
        assert schema.required_keys(schema.SymbolicInfo) <= set(e["symbolic"]) <= set(schema.keys(schema.SymbolicInfo))
        for g in e["gradient"].values():
            assert set(g) == set(schema.keys(schema.GradientEntry)), e["name"]
        for c in e["convergence"].values():
            assert set(c) == set(schema.keys(schema.ConvergenceEntry)), e["name"]
        for p in e["degenerate"].values():
            assert set(p) == set(schema.keys(schema.Probe)), e["name"]


def test_reference_method_names_the_reference(doc):
    """``reference_method`` is the method's name (what renderers read), the label is prose."""
    by_name = {e["name"]: e for e in doc["constraints"]}
    assert by_name["distance"]["reference_method"] == "symbolic"
    npnorm = by_name["npnorm"]  # np.linalg.norm: not traceable, FD reference
    assert not npnorm["symbolic"]["available"]
    assert npnorm["reference_method"] in cl.gradients.REFERENCE_CANDIDATES
    assert npnorm["reference"].startswith(cl.gradients.METHODS[npnorm["reference_method"]].label)
    assert by_name["raiser"]["reference_method"] is None
