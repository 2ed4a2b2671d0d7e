"""``constraint-lab baseline`` and ``check`` end to end, on a throwaway plugin folder."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET

import pytest

from constraint_lab.cli.main import main


def run(capsys, *argv):
    code = main([*argv, "--no-entry-points"])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def tamper(path, factor=1e-6):
    """Make every gradient error metric ``factor`` times smaller (claims better accuracy)."""
    data = json.loads(path.read_text())
    for spec in data["constraints"].values():
        for entry in spec["dims"].values():
            for metrics in entry["gradient"].values():
                for k in ("median_error", "max_error", "best_error"):
                    if metrics.get(k):
                        metrics[k] *= factor
    path.write_text(json.dumps(data))


def test_baseline_is_deterministic(project, capsys, spring_baseline):
    code, out, _ = run(capsys, "baseline", "b.json", "spring", "branchy", "--samples", "8")
    assert code == 0 and out == "wrote b.json: 3 entries for 2 constraints (samples=8, seed=0, dims=declared)\n"
    assert (project / "b.json").read_bytes() == spring_baseline  # same seed, same bytes
    data = json.loads(spring_baseline)
    assert set(data["constraints"]) == {"spring", "branchy"}
    assert data["constraints"]["branchy"]["dims"]["2"]["symbolic"] is False


def test_check_passes_twice_and_never_writes(project, capsys, spring_baseline):
    b = project / "b.json"
    b.write_bytes(spring_baseline)
    os.utime(b, ns=(1_000_000_000, 1_000_000_000))
    outputs = []
    for _ in range(2):
        code, out, err = run(capsys, "check", "--baseline", "b.json")
        assert code == 0, out + err
        outputs.append(out)
    assert outputs[0] == outputs[1]
    assert outputs[0].splitlines()[-1].startswith("no regressions in 2 constraints")
    assert b.read_bytes() == spring_baseline and b.stat().st_mtime_ns == 1_000_000_000
    assert sorted(p.name for p in project.iterdir()) == ["b.json", "plugins"]


def test_tampered_baseline_fails_naming_constraint_and_metric(project, capsys, spring_baseline):
    b = project / "b.json"
    b.write_bytes(spring_baseline)
    tamper(b)
    before = b.read_bytes()
    code, out, err = run(capsys, "check", "--baseline", "b.json", "spring")
    assert code == 1
    header, rule, *rows = out.splitlines()
    assert header.split() == ["constraint", "dim", "metric", "baseline", "now", "allowed"]
    assert any(r.split()[:3] == ["spring", "2", "gradient.central.median_error"] for r in rows)
    assert any(r.split()[:3] == ["spring", "3", "gradient.forward.max_error"] for r in rows)
    assert "regressions in 1 constraint" in out.splitlines()[-1]
    assert b.read_bytes() == before


def test_bad_baselines_exit_2_with_one_sentence(project, capsys, spring_baseline):
    (project / "corrupt.json").write_text('{"schema": "constraint_lab.baseline", ')
    wrong = json.loads(spring_baseline)
    wrong["schema_version"] = 7
    (project / "wrong.json").write_text(json.dumps(wrong))
    for name, words in (
        ("corrupt.json", "not valid JSON"),
        ("missing.json", "does not exist"),
        ("wrong.json", "schema_version 7"),
        ("plugins", "is a directory"),
    ):
        code, out, err = run(capsys, "check", "--baseline", name)
        assert code == 2 and out == ""
        assert err.count("\n") == 1 and name in err and words in err, err


def test_step_summary_markdown_and_junit(project, capsys, spring_baseline, monkeypatch):
    (project / "b.json").write_bytes(spring_baseline)
    tamper(project / "b.json")
    summary = project / "summary.md"
    summary.write_text("# earlier step\n")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    code, _, _ = run(capsys, "check", "--baseline", "b.json", "--junit", "j.xml", "--markdown", "m.md")
    assert code == 1
    text = summary.read_text()
    assert text.startswith("# earlier step\n## constraint_lab check against `b.json`")
    assert "| spring | 2 | `gradient.central.median_error` |" in text
    assert (project / "m.md").read_text() in text
    suite = ET.parse(project / "j.xml").getroot().find("testsuite")
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert cases["test_constraint[spring-2]"].find("failure") is not None
    assert cases["test_constraint[branchy-2]"].find("failure") is not None
    # the standard library has no entries in this baseline: skipped, not failed
    assert cases["test_constraint[distance-2]"].find("skipped") is not None


def test_missing_unused_and_strict(project, capsys, spring_baseline):
    data = json.loads(spring_baseline)
    data["constraints"]["ghost"] = {"dims": {"2": data["constraints"]["branchy"]["dims"]["2"]}}
    del data["constraints"]["branchy"]
    (project / "b.json").write_text(json.dumps(data))
    code, out, _ = run(capsys, "check", "--baseline", "b.json", "spring", "branchy", "ghost*")
    assert code == 5  # ghost is not registered: NAMES must match constraints
    code, out, _ = run(capsys, "check", "--baseline", "b.json", "spring", "branchy")
    assert code == 0
    assert "missing from the baseline: branchy (dim 2)" in out
    assert "baseline entries with no constraint" not in out  # ghost is outside the NAMES
    code, out, _ = run(capsys, "check", "--baseline", "b.json", "--strict", "spring", "branchy")
    assert code == 1
    code, out, _ = run(capsys, "check", "--baseline", "b.json", "branchy")
    assert code == 1 and "branchy (dim 2)" in out  # nothing compared is not a pass


def test_unused_entries_fail_without_names(project, capsys, spring_baseline, monkeypatch):
    data = json.loads(spring_baseline)
    data["constraints"]["ghost"] = data["constraints"].pop("branchy")
    lost = dict(data["constraints"]["spring"]["dims"]["3"])
    del lost["snapshot"]  # a 3D snapshot under dim 4 is a corrupt file, not a lost dimension
    data["constraints"]["spring"]["dims"]["4"] = lost
    (project / "b.json").write_text(json.dumps(data))
    # the standard library has no entries: keep this fast by checking the plugins folder only
    import constraint_lab.registry.loader as loader

    monkeypatch.setattr(loader, "builtin_library_dir", lambda: None)
    code, out, _ = run(capsys, "check", "--baseline", "b.json")
    assert code == 1  # a baselined constraint that is gone is what CI must catch
    assert "baseline entries with no constraint: ghost (dim 2), spring (dim 4)" in out
    assert "missing from the baseline: branchy (dim 2)" in out


def test_rebaseline_some_names_keeps_the_rest(project, capsys, spring_baseline):
    b = project / "b.json"
    data = json.loads(spring_baseline)
    data["constraints"]["spring"]["tolerances"] = {"max_error": {"factor": 30.0}}
    data["constraints"]["branchy"]["dims"]["2"]["gradient"]["central"]["median_error"] = 1.0
    b.write_text(json.dumps(data))
    code, out, _ = run(capsys, "baseline", "b.json", "branchy")
    assert code == 0 and "3 entries for 2 constraints (samples=8" in out
    new = json.loads(b.read_text())
    assert new["constraints"]["spring"] == data["constraints"]["spring"]
    assert new["constraints"]["branchy"] == json.loads(spring_baseline)["constraints"]["branchy"]
    code, _, err = run(capsys, "baseline", "b.json", "branchy", "--samples", "9")
    assert code == 2 and "b.json was measured with samples=8" in err


def test_baseline_replaces_a_corrupt_file_with_a_warning(project, capsys):
    (project / "b.json").write_text("garbage")
    code, out, err = run(capsys, "baseline", "b.json", "--samples", "2", "--seed", "3", "--dim", "2")
    assert code == 0 and "not valid JSON" in err and "writing a new one" in err
    assert json.loads((project / "b.json").read_text())["settings"] == {"samples": 2, "seed": 3, "dims": [2]}


def test_a_partial_baseline_refuses_a_corrupt_file(project, capsys):
    """With NAMES the other entries were to be kept, and a corrupt file has none to keep:
    replacing it would leave ``check`` guarding only NAMES."""
    (project / "b.json").write_text("garbage")
    code, out, err = run(capsys, "baseline", "b.json", "branchy", "--samples", "4")
    assert code == 2 and "not valid JSON" in err and "re-baselining only branchy would lose its other entries" in err
    assert (project / "b.json").read_text() == "garbage"


def test_unwritable_destinations_fail_before_measuring(project, capsys, spring_baseline, monkeypatch):
    import constraint_lab.harness as harness

    monkeypatch.setattr(harness, "run_report", lambda *a, **k: pytest.fail("measured anyway"))
    code, _, err = run(capsys, "baseline", "no/such/dir/b.json", "branchy", "--samples", "4")
    assert code == 2 and "no/such/dir/b.json" in err and "does not exist" in err
    code, _, err = run(capsys, "baseline", "plugins", "branchy")
    assert code == 2 and "it is a folder" in err
    (project / "b.json").write_bytes(spring_baseline)
    code, _, err = run(capsys, "check", "--baseline", "b.json", "--junit", "nowhere/j.xml")
    assert code == 2 and "--junit nowhere/j.xml" in err


def test_baseline_bad_names(project, capsys):
    code, _, err = run(capsys, "baseline", "b.json", "nothing-like-this")
    assert code == 5
    assert not (project / "b.json").exists()


def test_baseline_of_no_declared_dim_exits_5_like_report(project, capsys):
    """branchy is 2D only: a 3D baseline of it would hold nothing, so none is written."""
    code, _, err = run(capsys, "baseline", "b.json", "branchy", "--dim", "3", "--samples", "2")
    assert code == 5 and "declared for dim 3" in err
    assert not (project / "b.json").exists()


# -- what the report warns about, CI guards (diagnostic findings, value snapshots) ------------


def _edit_spring(project, new_return: str) -> None:
    p = project / "plugins" / "spring.py"
    text = p.read_text()
    old = "return ops.norm(a - b) - rest"
    assert old in text
    p.write_text(text.replace(old, f"return {new_return}"))


@pytest.mark.parametrize(
    "edit, metrics, words",
    [
        # a kink: the report warns "the exact expression is piecewise (Abs)"
        ("ops.abs(ops.norm(a - b) - rest)", {"findings.piecewise", "findings.nonanalytic"}, "new: Abs"),
        # the expanded form loses 7 digits 1e4 length scales out: the conditioning probe
        (
            "ops.sqrt(ops.dot(b, b) - 2.0 * ops.dot(a, b) + ops.dot(a, a)) - rest",
            {"findings.conditioning_growth"},
            "write C in coordinate differences",
        ),
        # a changed formula that stays accurate: only its values say so
        ("2.0 * (ops.norm(a - b) - rest)", {"values.C", "values.gradient"}, "values changed at baseline poses"),
    ],
    ids=["kink", "conditioning", "formula"],
)
def test_check_fails_on_what_the_report_warns_about_and_on_changed_values(
    project, capsys, spring_baseline, edit, metrics, words
):
    (project / "b.json").write_bytes(spring_baseline)
    _edit_spring(project, edit)
    code, out, _ = run(capsys, "check", "--baseline", "b.json", "spring")
    assert code == 1, out
    regressed = {line.split()[2] for line in out.splitlines() if line.startswith("spring ")}
    assert metrics <= regressed, out
    assert words in out


def test_a_check_that_found_no_plugins_folder_says_where_it_looked(project, capsys, spring_baseline, tmp_path):
    (project / "b.json").write_bytes(spring_baseline)
    elsewhere = tmp_path.parent / f"{tmp_path.name}-elsewhere"
    elsewhere.mkdir()
    (elsewhere / "pyproject.toml").write_text("")  # a project root: the search stops here
    os.chdir(elsewhere)
    code, out, _ = run(capsys, "check", "--baseline", str(project / "b.json"))
    assert code == 1
    assert "baseline entries with no constraint: branchy (dim 2), spring (dim 2), spring (dim 3)" in out
    assert (
        f"no plugins folder was found (searched {elsewhere} for plugins/*.py); the baseline was made "
        "with the plugins folder plugins (holding branchy, spring), relative to where it was written: run "
        "check from the project's folder, or give --plugins-dir" in out
    )


def test_a_version_1_baseline_still_checks_with_a_note(project, capsys, spring_baseline):
    data = json.loads(spring_baseline)
    data["schema_version"] = 1
    data.pop("plugins")
    for spec in data["constraints"].values():
        for entry in spec["dims"].values():
            entry.pop("findings", None)
            entry.pop("snapshot", None)
    (project / "b.json").write_text(json.dumps(data))
    _edit_spring(project, "2.0 * (ops.norm(a - b) - rest)")  # what version 1 cannot see
    code, out, _ = run(capsys, "check", "--baseline", "b.json")
    assert code == 0
    assert (
        "b.json is a version 1 baseline: it has no diagnostic findings, value snapshots or plugin record, so "
        "it guards accuracy only until it is re-baselined ('constraint-lab baseline b.json')" in out
    )


def _meanwhile(monkeypatch, edit):
    """``run_report`` that measures, then lets ``edit()`` change the baseline file the way
    another run finishing in the meantime would."""
    import constraint_lab.harness as harness

    measure = harness.run_report

    def measured_while_another_run_wrote(*args, **kwargs):
        report = measure(*args, **kwargs)
        monkeypatch.setattr(harness, "run_report", measure)  # once: edit() may measure too
        edit()
        return report

    monkeypatch.setattr(harness, "run_report", measured_while_another_run_wrote)


def test_names_merge_into_the_file_as_it_is_after_measuring(project, capsys, spring_baseline, monkeypatch):
    """Another run re-baselined spring (and tuned a tolerance) while this one measured
    branchy: the file keeps that run's spring, tolerance and all, and gets this run's branchy."""
    b = project / "b.json"
    b.write_bytes(spring_baseline)
    theirs = json.loads(spring_baseline)
    theirs["constraints"]["spring"]["tolerances"] = {"max_error": {"factor": 30.0}}
    theirs["constraints"]["spring"]["dims"]["2"]["gradient"]["central"]["median_error"] = 0.5
    _meanwhile(monkeypatch, lambda: b.write_text(json.dumps(theirs)))
    code, out, err = run(capsys, "baseline", "b.json", "branchy")
    assert code == 0, err
    new = json.loads(b.read_text())
    assert new["constraints"]["spring"] == theirs["constraints"]["spring"]
    assert new["constraints"]["branchy"] == json.loads(spring_baseline)["constraints"]["branchy"]


def test_names_measured_with_other_settings_than_the_file_has_now_write_nothing(project, capsys, monkeypatch):
    """This run created the file's settings (none existed) while another one wrote it with
    other samples: mixing both would make one file of two samplings, so nothing is written."""
    b = project / "b.json"
    _meanwhile(
        monkeypatch,
        lambda: main(["baseline", "b.json", "spring", "--samples", "3", "--dim", "2", "--no-entry-points"]),
    )
    code, _, err = run(capsys, "baseline", "b.json", "branchy", "--samples", "2")
    assert code == 2
    assert "b.json was written with samples=3, seed=0, dims=2 by another run while branchy were measured with " in err
    assert "samples=2, seed=0, dims=declared; nothing was written: run this command again" in err
    assert list(json.loads(b.read_text())["constraints"]) == ["spring"]


def test_a_file_damaged_while_measuring_names_is_refused_and_left_alone(project, capsys, spring_baseline, monkeypatch):
    b = project / "b.json"
    b.write_bytes(spring_baseline)
    _meanwhile(monkeypatch, lambda: b.write_text("<<<<<<< HEAD"))
    code, _, err = run(capsys, "baseline", "b.json", "branchy")
    assert code == 2 and "not valid JSON" in err and "re-baselining only branchy would lose its other entries" in err
    assert b.read_text() == "<<<<<<< HEAD"
    assert sorted(p.name for p in project.iterdir()) == ["b.json", "plugins"]
