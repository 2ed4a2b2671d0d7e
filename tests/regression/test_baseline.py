"""Baseline files: what they keep, that they round-trip exactly, and how bad ones are refused."""

from __future__ import annotations

import json
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from constraint_lab.regression import baseline as bl


def test_keeps_deterministic_metrics_under_the_reports_names(make_entry, make_report):
    b = bl.from_report(make_report(make_entry("spring", 2), make_entry("spring", 3)))
    e = b.entry("spring", 2)
    assert e["status"] == "ok" and e["symbolic"] is True
    central = e["gradient"]["central"]
    assert central == {
        "median_error": 1e-11,
        "max_error": 4e-11,
        "best_error": 5e-12,
        "order": 2.0,
        "evaluations": 9,
        "nonfinite": 0,
    }
    assert e["convergence"]["forward"] == {
        "iterations": 4.0,
        "converged": 1.0,
        "order": 2.0,
        "final_residual": 1e-17,
        "coupled_rate": 0.5,
    }
    text = b.dumps()
    for machine_dependent in ("seconds_per_gradient", "sweep", "best_step", '"step"'):
        assert machine_dependent not in text
    assert [(n, d) for n, d, _ in b.entries()] == [("spring", 2), ("spring", 3)]


def test_metadata_and_settings(make_report):
    b = bl.from_report(make_report(samples=12, seed=7, dims=[3]))
    assert b.settings == {"samples": 12, "seed": 7, "dims": [3]}
    for key in ("constraint_lab", "numpy", "sympy", "python", "platform"):
        assert b.metadata[key]
    assert b.metadata["report_schema_version"] == 2


def test_file_is_sorted_and_identical_when_regenerated(tmp_path, make_report):
    p = tmp_path / "b.json"
    bl.write(p, bl.from_report(make_report()))
    first = p.read_bytes()
    bl.write(p, bl.from_report(make_report()))
    assert p.read_bytes() == first
    data = json.loads(first)

    def sorted_everywhere(obj):
        if isinstance(obj, dict):
            assert list(obj) == sorted(obj)
            for v in obj.values():
                sorted_everywhere(v)

    sorted_everywhere(data)
    assert data["schema"] == bl.SCHEMA and data["schema_version"] == bl.SCHEMA_VERSION


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(deadline=None, max_examples=100)
@given(values=st.lists(finite, min_size=3, max_size=3))
def test_floats_round_trip_bit_for_bit(values):
    report = {
        "settings": {"samples": 4, "seed": 0, "dims": None},
        "constraints": [
            {
                "name": "c",
                "dim": 2,
                "status": "ok",
                "symbolic": {"available": True},
                "gradient": {"central": dict(zip(("median_error", "max_error", "best_error"), values))},
                "convergence": {"central": {"iterations": 3.0}},
            }
        ],
    }
    b = bl.from_report(report)
    back = bl.loads(b.dumps(), "mem").entry("c", 2)["gradient"]["central"]
    assert [back[k] for k in ("median_error", "max_error", "best_error")] == values
    assert all(isinstance(back[k], float) for k in back)


def test_nonfinite_metrics_become_null(make_entry, make_report):
    e = make_entry()
    e["gradient"]["central"]["max_error"] = float("nan")
    e["gradient"]["central"]["median_error"] = float("inf")
    b = bl.loads(bl.from_report(make_report(e)).dumps())
    assert b.entry("spring", 2)["gradient"]["central"]["max_error"] is None
    assert b.entry("spring", 2)["gradient"]["central"]["median_error"] is None


def test_failed_entries_keep_the_reason(make_entry, make_report):
    b = bl.from_report(make_report(make_entry(status="failed")))
    assert b.entry("spring", 2) == {
        "status": "failed",
        "failure": "it raised",
        "symbolic": True,
        "reference": "symbolic (mpmath 40 digits)",
    }


def test_previous_tolerances_and_unselected_entries_carry_over(make_entry, make_report):
    old = bl.from_report(make_report(make_entry("spring"), make_entry("rod")))
    old.tolerances["max_error"] = {"factor": 50.0, "floor": 1e-14}
    old.constraints["rod"]["tolerances"] = {"iterations": {"slack": 3}}
    new = bl.from_report(make_report(make_entry("spring", median=2e-11)), previous=old, keep_unselected=True)
    assert new.tolerances["max_error"]["factor"] == 50.0
    assert new.constraints["rod"]["tolerances"] == {"iterations": {"slack": 3}}
    assert new.entry("spring", 2)["gradient"]["central"]["median_error"] == 2e-11
    assert new.entry("rod", 2) == old.entry("rod", 2)
    fresh = bl.from_report(make_report(make_entry("spring")), previous=old)
    assert "rod" not in fresh.constraints and fresh.tolerances["max_error"]["factor"] == 50.0


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path, monkeypatch, make_report):
    p = tmp_path / "b.json"
    p.write_text("old")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        bl.write(p, bl.from_report(make_report()))
    assert p.read_text() == "old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["b.json"]


def test_update_merges_into_the_file_as_it_is_and_leaves_no_lock(tmp_path, make_entry, make_report):
    p = tmp_path / "b.json"
    assert bl.update(p, lambda current: bl.from_report(make_report(make_entry("rod")))).entry("rod", 2)
    seen = []

    def merge(current):
        seen.append(current)
        return bl.from_report(make_report(make_entry("spring")), previous=current, keep_unselected=True)

    result = bl.update(p, merge)
    assert seen[0].entry("rod", 2) is not None and seen[0].path == str(p)
    assert sorted(bl.read(p).constraints) == sorted(result.constraints) == ["rod", "spring"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["b.json"]


def test_update_writes_nothing_when_merge_raises(tmp_path, make_report):
    p = tmp_path / "b.json"
    bl.write(p, bl.from_report(make_report()))
    before = p.read_bytes()

    def refuse(current):
        raise RuntimeError("settings changed")

    with pytest.raises(RuntimeError):
        bl.update(p, refuse)
    assert p.read_bytes() == before and sorted(x.name for x in tmp_path.iterdir()) == ["b.json"]


def test_update_of_an_invalid_file_raises_or_replaces_it_when_told(tmp_path, make_report):
    p = tmp_path / "b.json"
    p.write_text("garbage")
    with pytest.raises(bl.BaselineError, match="not valid JSON"):
        bl.update(p, lambda current: pytest.fail("merged into a corrupt file"))
    assert p.read_text() == "garbage"
    told = []
    bl.update(p, lambda current: told.append(current) or bl.from_report(make_report()), on_invalid=told.append)
    assert isinstance(told[0], bl.BaselineError) and told[1] is None
    assert bl.read(p).settings["samples"] == make_report()["settings"]["samples"]


# ----------------------------------------------------------------------------- bad files


def _valid(make_report) -> dict:
    return json.loads(bl.from_report(make_report()).dumps())


def test_missing_directory_and_binary_files(tmp_path):
    for target, words in ((tmp_path / "nope.json", "does not exist"), (tmp_path, "is a directory")):
        with pytest.raises(bl.BaselineError, match=words) as info:
            bl.read(target)
        assert str(target) in str(info.value)
    raw = tmp_path / "raw.json"
    raw.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(bl.BaselineError, match="not a text file"):
        bl.read(raw)


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda d: "{not json", "not valid JSON: .* line 1"),
        (lambda d: "[1, 2]", "top level is a list"),
        (lambda d: {**d, "schema": "something else"}, "'schema' is 'something else'"),
        (lambda d: {**d, "schema_version": 99}, "schema_version 99 is not supported"),
        (lambda d: {k: v for k, v in d.items() if k != "settings"}, "'settings' is missing"),
        (lambda d: {**d, "settings": {**d["settings"], "samples": 0}}, "samples must be a positive integer"),
        (lambda d: {**d, "settings": {**d["settings"], "seed": "x"}}, "seed must be"),
        (lambda d: {**d, "settings": {**d["settings"], "dims": [0]}}, "dims must be null or a list"),
        (lambda d: {**d, "constraints": []}, "'constraints' is missing or not an object"),
        (lambda d: {**d, "constraints": {"spring": {"dims": {"two": {}}}}}, "dimension key 'two'"),
        (
            lambda d: {
                **d,
                "constraints": {"spring": {"dims": {"2": {"gradient": {"central": {"max_error": "1e-3"}}}}}},
            },
            "gradient.central.max_error must be a number or null, got a string",
        ),
        (lambda d: {**d, "constraints": {"spring": {"dims": {"2": {"status": "meh"}}}}}, "status must be"),
        (lambda d: {**d, "tolerances": {"wall_time": {"factor": 2}}}, "names no baselined metric"),
        (
            lambda d: {**d, "constraints": {"spring": {"dims": {}, "tolerances": {"iterations": {"slack": -1}}}}},
            "constraint 'spring' tolerances: 'iterations'.slack must be at least 0",
        ),
        (lambda d: "[" * 100000, "nested too deeply|not valid JSON"),
    ],
)
def test_corrupt_baselines_are_one_sentence_naming_the_file(tmp_path, make_report, edit, words):
    data = edit(_valid(make_report))
    p = tmp_path / "corrupt.json"
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    with pytest.raises(bl.BaselineError, match=words) as info:
        bl.read(p)
    message = str(info.value)
    assert str(p) in message and "\n" not in message and info.value.path == str(p)


def test_hand_edited_baseline_without_tolerances_uses_defaults(make_report):
    data = _valid(make_report)
    del data["tolerances"]
    b = bl.loads(json.dumps(data))
    assert b.tolerance("spring", "gradient.central.max_error").factor == 10.0


# -- version 2: findings, snapshots, the plugin record; version 1 still read --------------------


def _version_1(baseline: bl.Baseline) -> str:
    """The text of ``baseline`` as constraint_lab wrote it before findings and snapshots."""
    data = baseline.to_dict()
    data["schema_version"] = 1
    data.pop("plugins", None)
    for spec in data["constraints"].values():
        for entry in spec["dims"].values():
            entry.pop("findings", None)
            entry.pop("snapshot", None)
    for key in ("singular_configurations", "conditioning_growth", "rank_deficient"):
        data["tolerances"].pop(key)
    return json.dumps(data)


def test_a_version_1_baseline_loads_with_a_note_that_it_guards_less(make_entry, make_report):
    old = bl.loads(_version_1(bl.from_report(make_report())), where="old.json")
    assert old.version == 1 and old.plugins is None
    assert old.notes == [
        "old.json is a version 1 baseline: it has no diagnostic findings, value snapshots or plugin "
        "record, so it guards accuracy only until it is re-baselined ('constraint-lab baseline old.json')"
    ]
    assert old.finding_tolerance("spring", "conditioning_growth").factor == 10.0  # defaults still apply
    # written again it is version 2, its table gains the findings' defaults
    again = json.loads(bl.from_report(make_report(), previous=old).dumps())
    assert again["schema_version"] == 2 and again["tolerances"]["conditioning_growth"] == {"factor": 10.0}
    assert bl.from_report(make_report()).notes == []


def test_entries_keep_the_reports_findings_and_the_snapshot_given(make_entry, make_report):
    from constraint_lab.harness.diagnostics import no_findings

    entry = make_entry()
    entry["findings"] = {**no_findings(), "reference": "symbolic", "kinks": ["rest poses"]}
    snap = {"poses": [[[0.0, 0.0], [1.0, 0.0]]], "params": {"rest": [1.0]}, "values": [[0.0]], "gradient": None}
    b = bl.from_report(make_report(entry), snapshots={("spring", 2): snap})
    e = b.entry("spring", 2)
    assert e["findings"]["kinks"] == ["rest poses"] and e["snapshot"] == snap
    assert bl.loads(b.dumps()).entry("spring", 2) == e  # and it reads back as written
    # an entry written without findings (an entry kept from an older file) is noted
    del b.constraints["spring"]["dims"]["2"]["findings"]
    assert (
        "has entries without diagnostic findings or a value snapshot (spring (dim 2))" in bl.loads(b.dumps()).notes[0]
    )


def test_a_coupled_rate_at_the_noise_floor_is_no_metric(make_entry, make_report):
    entry = make_entry()
    entry["convergence"]["central"].update(coupled_rate=1.02, coupled_at_noise_floor=True)
    assert bl.from_report(make_report(entry)).entry("spring", 2)["convergence"]["central"]["coupled_rate"] is None


def test_the_plugin_record_is_relative_to_where_the_baseline_is_written(tmp_path, spring_source):
    import constraint_lab as cl

    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "spring.py").write_text(spring_source)
    reg = cl.load(plugins_dir=tmp_path / "plugins", entry_points=False)
    record = bl.plugins_record(reg, relative_to=tmp_path)
    assert record == {
        "folder": "plugins",
        "loaded": [
            {"name": "spring", "kind": "directory", "source": "plugins/spring.py", "constraints": ["branchy", "spring"]}
        ],
    }
    elsewhere = bl.plugins_record(reg, relative_to=tmp_path / "sub")
    assert elsewhere["folder"] == str(tmp_path / "plugins")  # outside: as it was given
