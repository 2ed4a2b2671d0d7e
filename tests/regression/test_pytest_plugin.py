"""The pytest plugin, in throwaway projects with a plugins/ folder (pytester)."""

from __future__ import annotations

import json
import textwrap

import pytest

pytest_plugins = ["pytester"]

ONLY_OURS = ["-k", "spring or branchy or wiggly", "-p", "no:cacheprovider"]

WIGGLY = textwrap.dedent('''
    import constraint_lab as cl
    from constraint_lab import ops


    @cl.constraint(arity=2, dims=(2,))
    def wiggly(a, b, rest):
        """Oscillates a thousand times over the configuration: FD steps are far too coarse."""
        return ops.sin(3000.0 * ops.norm(a - b)) - rest


    @cl.hookimpl
    def constraint_lab_constraints():
        return [wiggly]
''')


@pytest.fixture
def user_project(pytester, spring_source, monkeypatch):
    """A pytester project whose plugins/ holds spring and branchy (see regression_fixtures.py)."""
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)
    pytester.mkdir("plugins")
    (pytester.path / "plugins" / "spring.py").write_text(spring_source)
    pytester.makepyfile(test_user="def test_nothing():\n    assert True\n")
    return pytester


def test_inert_without_the_option(user_project):
    user_project.makepyfile(
        test_modules=textwrap.dedent("""
        import sys

        def test_nothing_was_loaded_or_measured():
            for name in ("constraint_lab.harness", "constraint_lab.regression"):
                assert name not in sys.modules, name
            assert not [m for m in sys.modules if m.startswith("constraint_lab_plugin_")]
    """)
    )
    result = user_project.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=2)
    assert "test_constraint" not in result.stdout.str()
    markers = user_project.runpytest_subprocess("--markers")
    markers.stdout.fnmatch_lines(["@pytest.mark.constraint_lab:*", "@pytest.mark.constraint_lab_settings(*"])


def test_one_test_per_constraint_and_dimension(user_project):
    result = user_project.runpytest("--constraint-lab", "--collect-only", "-q")
    ids = [line for line in result.outlines if "::test_constraint[" in line]
    import constraint_lab as cl

    stdlib = cl.load(plugins_dir=False, entry_points=False)
    expected = sum(len(c.dims) for c in stdlib.values()) + 3  # spring 2D, 3D; branchy 2D
    assert len(ids) == expected
    assert {
        "constraint_lab::test_constraint[spring-2]",
        "constraint_lab::test_constraint[spring-3]",
        "constraint_lab::test_constraint[branchy-2]",
        "constraint_lab::test_constraint[distance-3]",
    } <= set(ids)


def test_generated_tests_pass(user_project):
    result = user_project.runpytest("--constraint-lab", "--constraint-lab-samples", "8", "-v", *ONLY_OURS)
    result.assert_outcomes(passed=3)
    result.stdout.fnmatch_lines(["*test_constraint?spring-2? PASSED*", "*test_constraint?branchy-2? PASSED*"])
    # -m selects them too
    assert user_project.runpytest("--constraint-lab", "-m", "not constraint_lab").ret == 0


def test_theory_failure_reads_like_the_diff_table(user_project):
    (user_project.path / "plugins" / "wiggly.py").write_text(WIGGLY)
    result = user_project.runpytest("--constraint-lab", "--constraint-lab-samples", "8", *ONLY_OURS)
    assert result.ret == 1
    result.assert_outcomes(passed=3, failed=1)
    out = result.stdout.str()
    assert "constraint 'wiggly' (2D) is less accurate than theory allows:" in out
    result.stdout.fnmatch_lines(
        ["constraint*dim*metric*baseline*now*allowed", "wiggly*2*gradient.central.median_error*theory*<= 1e-08"]
    )
    assert "Traceback" not in out and "def runtest" not in out and "raise AccuracyFailure" not in out


def test_baseline_pass_and_tampered_failure(user_project, spring_baseline):
    (user_project.path / "b.json").write_bytes(spring_baseline)
    ok = user_project.runpytest("--constraint-lab-baseline", "b.json", *ONLY_OURS)
    ok.assert_outcomes(passed=3)
    data = json.loads(spring_baseline)
    data["constraints"]["spring"]["dims"]["3"]["gradient"]["central"]["median_error"] *= 1e-6
    (user_project.path / "t.json").write_text(json.dumps(data))
    bad = user_project.runpytest("--constraint-lab", "--constraint-lab-baseline", "t.json", *ONLY_OURS)
    assert bad.ret == 1
    bad.assert_outcomes(passed=2, failed=1)
    bad.stdout.fnmatch_lines(
        [
            "constraint 'spring' (3D) regressed against the baseline t.json:",
            "spring*3*gradient.central.median_error*<= 1e-13",
        ]
    )
    assert "Traceback" not in bad.stdout.str()
    assert (user_project.path / "t.json").read_text() == json.dumps(data)


def test_generated_tests_fail_on_a_new_finding_and_on_changed_values(user_project, spring_baseline):
    """The same comparison as check: the kink edit (a new piecewise op) and a formula that
    stays accurate (its values at the baseline's poses) fail the generated tests."""
    (user_project.path / "b.json").write_bytes(spring_baseline)
    spring = user_project.path / "plugins" / "spring.py"
    spring.write_text(
        spring.read_text().replace("return ops.norm(a - b) - rest", "return ops.abs(ops.norm(a - b) - rest)")
    )
    kink = user_project.runpytest("--constraint-lab-baseline", "b.json", "-k", "spring", "-p", "no:cacheprovider")
    kink.assert_outcomes(failed=2)
    kink.stdout.fnmatch_lines(
        ["*spring*2*findings.piecewise*none*Abs*no new*", "*new: Abs -- gradients are undefined*"]
    )
    spring.write_text(spring.read_text().replace("ops.abs(ops.norm(a - b) - rest)", "2.0 * (ops.norm(a - b) - rest)"))
    values = user_project.runpytest("--constraint-lab-baseline", "b.json", "-k", "spring", "-p", "no:cacheprovider")
    values.assert_outcomes(failed=2)
    values.stdout.fnmatch_lines(
        ["*spring*3*values.C*4 of 4 poses*", "*the error function's values changed at baseline poses*"]
    )


def test_an_entry_without_a_constraint_says_where_discovery_looked(pytester, spring_baseline, monkeypatch):
    """No plugins/ anywhere the plugin looks: the gone entries' failures say where it looked
    and what the baseline was made with."""
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)
    (pytester.path / "b.json").write_bytes(spring_baseline)
    (pytester.path / "pyproject.toml").write_text("")
    result = pytester.runpytest("--constraint-lab-baseline", "b.json", "-p", "no:cacheprovider", "-x")
    assert result.ret == 1
    text = result.stdout.str()
    assert "no plugins folder was found (searched " in text
    assert "the baseline was made with the plugins folder plugins (holding branchy, spring)" in text


def test_update_rewrites_the_entries_that_ran_and_says_what_changed(user_project, spring_baseline):
    """``--constraint-lab-update``: the changed formula's tests pass and their entries are
    rewritten (a check against the file then passes), a subset keeps the other entries."""
    b = user_project.path / "b.json"
    b.write_bytes(spring_baseline)
    spring = user_project.path / "plugins" / "spring.py"
    spring.write_text(
        spring.read_text().replace("return ops.norm(a - b) - rest", "return 2.0 * (ops.norm(a - b) - rest)")
    )
    before = json.loads(spring_baseline)
    result = user_project.runpytest(
        "--constraint-lab-baseline", "b.json", "--constraint-lab-update", "-k", "spring-2", "-p", "no:cacheprovider"
    )
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(
        [
            "*constraint_lab baseline update*",
            "updated b.json: 3 entries -- 1 changed (spring (dim 2)); 2 unchanged (-k selected a subset: the entries "
            "it did not measure are kept)",
        ]
    )
    after = json.loads(b.read_text())
    assert after["constraints"]["spring"]["dims"]["3"] == before["constraints"]["spring"]["dims"]["3"]  # not measured
    assert after["constraints"]["branchy"] == before["constraints"]["branchy"]
    assert after["constraints"]["spring"]["dims"]["2"] != before["constraints"]["spring"]["dims"]["2"]
    assert after["settings"] == before["settings"]  # the file's own sampling
    check = user_project.runpytest("--constraint-lab-baseline", "b.json", "-k", "spring-2", "-p", "no:cacheprovider")
    check.assert_outcomes(passed=1)


def test_update_merges_into_the_file_as_another_run_left_it(user_project, spring_baseline):
    """Another run tuned branchy's tolerance while these tests measured spring (a conftest
    rewrites the file just before the update): the update re-reads the file under its lock
    and keeps that change -- reading it at the start and writing at the end would drop it."""
    b = user_project.path / "b.json"
    b.write_bytes(spring_baseline)
    theirs = json.loads(spring_baseline)
    theirs["constraints"]["branchy"]["tolerances"] = {"max_error": {"factor": 30.0}}
    (user_project.path / "theirs.json").write_text(json.dumps(theirs))
    user_project.makeconftest(
        """
import pathlib
import pytest

@pytest.hookimpl(tryfirst=True)
def pytest_sessionfinish(session):
    root = pathlib.Path(str(session.config.rootpath))
    (root / "b.json").write_text((root / "theirs.json").read_text())
"""
    )
    result = user_project.runpytest(
        "--constraint-lab-baseline", "b.json", "--constraint-lab-update", "-k", "spring-2", "-p", "no:cacheprovider"
    )
    result.assert_outcomes(passed=1)
    after = json.loads(b.read_text())
    assert after["constraints"]["branchy"] == theirs["constraints"]["branchy"]
    assert not list(user_project.path.glob(".*.lock"))


def test_a_full_update_drops_the_entries_whose_constraint_is_gone(user_project, spring_baseline):
    data = json.loads(spring_baseline)
    data["constraints"]["ghost"] = data["constraints"]["branchy"]
    (user_project.path / "b.json").write_text(json.dumps(data))
    result = user_project.runpytest(
        "--constraint-lab-baseline", "b.json", "--constraint-lab-update", "-p", "no:cacheprovider"
    )
    assert result.ret == 0
    result.stdout.fnmatch_lines(["updated b.json: * 1 dropped (ghost (dim 2))*"])
    assert "ghost" not in json.loads((user_project.path / "b.json").read_text())["constraints"]


def test_update_under_xdist_writes_the_file_once_merged_from_every_worker(user_project, spring_baseline):
    """A real ``pytest -n 2``: the workers measure, the controller merges and writes once --
    the same bytes as a serial update (a new file, so every entry comes from the workers)."""
    serial = user_project.runpytest_subprocess(
        "--constraint-lab-baseline",
        "serial.json",
        "--constraint-lab-update",
        "-k",
        "spring or branchy",
        "-p",
        "no:cacheprovider",
    )
    assert serial.ret == 0
    parallel = user_project.runpytest_subprocess(
        "-n",
        "2",
        "--constraint-lab-baseline",
        "parallel.json",
        "--constraint-lab-update",
        "-k",
        "spring or branchy",
        "-p",
        "no:cacheprovider",
    )
    assert parallel.ret == 0
    parallel.stdout.fnmatch_lines(
        ["updated parallel.json: 3 entries -- 3 added (branchy (dim 2), spring (dim 2), spring (dim 3))*"]
    )
    assert parallel.stdout.str().count("updated parallel.json") == 1
    serial_data = json.loads((user_project.path / "serial.json").read_text())
    parallel_data = json.loads((user_project.path / "parallel.json").read_text())
    assert parallel_data["constraints"] == serial_data["constraints"]
    assert sorted(parallel_data["constraints"]) == ["branchy", "spring"]
    assert not list(user_project.path.glob("*.tmp*"))


def test_update_needs_a_baseline_path(user_project):
    result = user_project.runpytest("--constraint-lab-update")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    assert "--constraint-lab-update needs --constraint-lab-baseline PATH" in result.stderr.str()


def test_missing_and_unused_entries_are_summarised(user_project, spring_baseline):
    data = json.loads(spring_baseline)
    data["constraints"]["ghost"] = data["constraints"].pop("branchy")
    (user_project.path / "b.json").write_text(json.dumps(data))
    result = user_project.runpytest("--constraint-lab-baseline", "b.json", *ONLY_OURS)
    result.assert_outcomes(passed=3)
    result.stdout.fnmatch_lines(
        [
            "*constraint_lab baseline*",
            "no entry in b.json (not checked for regressions): branchy (dim 2)",
            "entries in b.json with no constraint: ghost (dim 2) (not failed: -k selected a subset)",
        ]
    )


def test_bad_baseline_is_a_usage_error_naming_the_file(user_project, spring_baseline):
    (user_project.path / "corrupt.json").write_text("{")
    for name, words in (("corrupt.json", "not valid JSON"), ("gone.json", "does not exist")):
        result = user_project.runpytest("--constraint-lab-baseline", name)
        assert result.ret == pytest.ExitCode.USAGE_ERROR
        assert name in result.stderr.str() and words in result.stderr.str()
        assert "Traceback" not in result.stderr.str() + result.stdout.str()
    (user_project.path / "b.json").write_bytes(spring_baseline)
    result = user_project.runpytest("--constraint-lab-baseline", "b.json", "--constraint-lab-samples", "5")
    assert result.ret == pytest.ExitCode.USAGE_ERROR and "samples=8" in result.stderr.str()


def test_broken_plugin_fails_its_own_test_only(user_project):
    (user_project.path / "plugins" / "broken.py").write_text("import constraint_lab as cl\n1 / 0\n")
    result = user_project.runpytest("--constraint-lab", "--constraint-lab-samples", "8", "-k", "spring-2 or broken")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*broken.py: ZeroDivisionError*"])


def test_extra_plugin_option(user_project):
    user_project.mkdir("elsewhere")
    (user_project.path / "elsewhere" / "wiggly.py").write_text(WIGGLY)
    result = user_project.runpytest(
        "--constraint-lab", "--constraint-lab-plugin", "elsewhere/wiggly.py", "--collect-only", "-q", "-k", "wiggly"
    )
    result.stdout.fnmatch_lines(["constraint_lab::test_constraint[[]wiggly-2[]]"])


def test_fixture_for_users_own_tests(user_project, spring_baseline):
    (user_project.path / "b.json").write_bytes(spring_baseline)
    user_project.makepyfile(
        test_mine=textwrap.dedent("""
        import pytest

        @pytest.mark.constraint_lab_settings(samples=6, seed=2)
        def test_spring_entry(constraint_lab):
            assert "spring" in constraint_lab.registry
            assert constraint_lab.samples == 6
            entry = constraint_lab.entry("spring", 3)
            assert entry["gradient"]["central"]["median_error"] < 1e-9
            report = constraint_lab.report(["spr*"], dims=[2])
            assert [(e["name"], e["dim"]) for e in report["constraints"]] == [("spring", 2)]
            assert report["settings"]["samples"] == 6

        def test_check(constraint_lab):
            result = constraint_lab.check("b.json", ["spring", "branchy"])
            assert result.ok(strict=True), constraint_lab.explain(result)
            assert result.compared == [("branchy", 2), ("spring", 2), ("spring", 3)]
    """)
    )
    result = user_project.runpytest("test_mine.py")
    result.assert_outcomes(passed=2)
