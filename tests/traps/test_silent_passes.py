"""Issue 13, silent passes: a CI regression tool must never pass by accident."""

from __future__ import annotations

from trap_sources import CRASHES, SPRING

GONE = SPRING.replace("spring", "rod")


def test_baseline_outside_the_project_keeps_the_users_plugins_and_a_gone_constraint_fails(
    project, tmp_path, stdlib_ids
):
    """pytest --constraint-lab-baseline /elsewhere/b.json (a separate argument): the rootdir
    moves to a common ancestor, the user's plugins must still be tested, the header says
    which folder was used, and a baselined constraint whose plugin was deleted fails."""
    project.write("plugins/spring.py", SPRING)
    project.write("plugins/rod.py", GONE)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    made = project.cli("baseline", str(elsewhere / "b.json"), "spring", "rod", "--samples", "4", "--dim", "2")
    assert made.code == 0, made.err
    (project.root / "plugins" / "rod.py").unlink()

    r = project.pytest("--constraint-lab", "--constraint-lab-baseline", str(elsewhere / "b.json"), "-v", *stdlib_ids)
    assert f"plugins folder {project.root / 'plugins'}" in r.out
    assert "test_constraint[spring-2] PASSED" in r.out
    assert "test_baseline_entry[rod-2] FAILED" in r.out
    assert "has an entry for constraint 'rod' (2D), but no such constraint is registered" in r.out
    assert r.code == 1

    # -k selecting a subset: the gone entry is outside it, reported, and not failed
    r = project.pytest(
        "--constraint-lab", "--constraint-lab-baseline", str(elsewhere / "b.json"), "-k", "spring", "-rs"
    )
    assert "entries in" in r.out and "rod (dim 2)" in r.out and "-k selected a subset" in r.out
    assert r.code == 0, r.out


def test_check_fails_on_a_gone_constraint_unless_names_selected_a_subset(project):
    project.write("plugins/spring.py", SPRING)
    project.write("plugins/rod.py", GONE)
    assert project.cli("baseline", "b.json", "spring", "rod", "--samples", "4", "--dim", "2").code == 0
    (project.root / "plugins" / "rod.py").unlink()

    r = project.cli("check", "--baseline", "b.json")
    assert r.code == 1
    assert "baseline entries with no constraint: rod (dim 2)" in r.out
    verdict = r.out.strip().splitlines()[-1]
    assert verdict.startswith("no regressions in 1 constraint; ")
    assert verdict.endswith(
        "1 baseline entry with no constraint; check failed: 1 baseline entry with "
        "no constraint (re-baseline if it was removed on purpose)"
    )

    r = project.cli("check", "--baseline", "b.json", "spring")  # NAMES: a subset
    assert r.code == 0 and r.out.strip().endswith("no regressions in 1 constraint"), r.out
    r = project.cli("check", "--baseline", "b.json", "--dim", "2")  # --dim: a subset too
    assert r.code == 0


def test_strict_check_says_why_it_failed(project):
    project.write("plugins/spring.py", SPRING)
    project.write("plugins/rod.py", GONE)
    assert project.cli("baseline", "b.json", "spring", "--samples", "4", "--dim", "2").code == 0
    r = project.cli("check", "--baseline", "b.json", "--strict")
    assert r.code == 1
    verdict = r.out.strip().splitlines()[-1]
    assert verdict.startswith("no regressions in 1 constraint; ")
    assert "check failed: " in verdict and "missing from the baseline (--strict)" in verdict


def test_no_rebaseline_advice_when_the_exact_gradient_was_lost(project):
    project.write("plugins/spring.py", SPRING)
    assert project.cli("baseline", "b.json", "spring", "--samples", "4", "--dim", "2").code == 0
    # the user rewrites the norm with numpy: not traceable any more, Richardson is the reference
    project.write(
        "plugins/spring.py",
        SPRING.replace("ops.norm(a - b)", "np.linalg.norm(a - b, axis=-1)").replace(
            "import constraint_lab as cl", "import numpy as np\nimport constraint_lab as cl"
        ),
    )
    r = project.cli("check", "--baseline", "b.json")
    assert r.code == 1
    assert "the exact gradient is no longer available" in r.out
    assert "re-baseline to lock the gain in" not in r.out
    assert "is now measured against" in r.out


def test_pytest_says_a_crashed_constraint_crashed(project, stdlib_ids):
    project.write("plugins/crashy.py", CRASHES)
    r = project.pytest("--constraint-lab", "--constraint-lab-samples", "4", *stdlib_ids)
    assert r.code == 1
    assert ("constraint 'crashy' (2D) could not be measured: the error function raised RuntimeError: my bug") in r.out
    assert "less accurate than theory" not in r.out and "baseline" not in r.out.split("FAILURES")[-1]
