"""Issue 13, reports: expected singularities apart from problems, rank-deficient blocks."""

from __future__ import annotations

import json

from trap_sources import CRASHES

POINT_ON_LINE = '''
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=3, rows="d", dims=(3,))
def point_on_line(p, a, b):
    """p on the line through a and b, one row per coordinate."""
    u = ops.normalize(b - a)
    v = p - a
    return v - u * ops.dot(v, u)[..., None]


@cl.hookimpl
def constraint_lab_constraints():
    return [point_on_line]
'''


def test_clean_standard_library_run_has_no_singularity_warnings(project):
    r = project.cli("report", "angle", "distance", "--samples", "8", "--dim", "2", "--quiet")
    assert r.code == 0
    assert "singular configurations" not in r.out
    assert r.out.strip().endswith("0 warnings")
    note = next(line for line in r.out.splitlines() if line.startswith("expected singularities"))
    assert "where two points coincide: angle 2D, distance 2D" in note and "as theory says" in note
    doc = json.loads(project.cli("report", "angle", "--samples", "8", "--dim", "2", "--json", "-").out)
    assert doc["constraints"][0]["singularities"] == ["coincident", "near-collinear"]


def test_a_problem_near_a_singular_pose_is_still_a_warning():
    from constraint_lab.harness.diagnostics import probe_warnings

    probe = {"samples": 8, "nonfinite": {}, "gradient": {"central": {"median_error": 0.5}}, "formula_singular": False}
    [warning] = probe_warnings({"coincident": probe})
    assert "although the exact gradient is defined at the singular pose itself" in warning
    assert probe_warnings({"coincident": dict(probe, formula_singular=True)}) == []


def test_rank_deficient_vector_constraint_is_warned(project):
    project.write("plugins/line.py", POINT_ON_LINE)
    r = project.cli("report", "point_on_line", "--samples", "8", "--quiet")
    assert r.code == 0
    assert (
        "constraint 'point_on_line' (3D) where it is satisfied: its 3 rows have rank 2 at 8 of 8 "
        "configurations (J W J^T is singular)"
    ) in r.out
    assert "fewer rows" in r.out and "scalar form" in r.out


def test_columns_are_explained_where_they_are_shown(project, tmp_path):
    project.write("plugins/crashy.py", CRASHES)
    html, md = tmp_path / "r.html", tmp_path / "r.md"
    r = project.cli(
        "report",
        "distance",
        "crashy",
        "--dim",
        "2",
        "--samples",
        "4",
        "--quiet",
        "--html",
        str(html),
        "--markdown",
        str(md),
    )
    assert r.code == 1
    # terminal: a legend under the table
    assert "  best step: the relative step (h / configuration size) with the smallest central error" in r.out
    assert "  iters FD/exact: iterations of an isolated projection" in r.out
    assert "(every metric is defined in docs/report.md)" in r.out
    # HTML: titles on the header cells, docs/report.md named (a link only to a declared
    # documentation URL: a path of this machine leads nowhere elsewhere), "—" for a missing reference
    page = html.read_text()
    assert '<th title="observed order of the error against the step' in page
    assert '<th title="linear convergence rate of a coupled random system' in page
    assert "<code>docs/report.md</code> (in the constraint_lab sources)" in page
    assert "<details><summary>What the columns mean" in page
    assert "reference: <b>—</b>" in page and "reference: <b>None</b>" not in page
    assert "What the columns mean" in md.read_text()


def test_the_solver_warns_once_per_block_about_a_singular_block_system():
    import sys
    import warnings

    import numpy as np

    import constraint_lab as cl
    from constraint_lab.errors import RankDeficientWarning

    namespace: dict = {}
    exec(compile(POINT_ON_LINE, "line.py", "exec"), namespace)
    scene = cl.Scene(np.array([[0.3, 0.5, 0.1], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), inv_mass=[1.0, 0.0, 0.0])
    scene.add(namespace["point_on_line"], [[0, 1, 2]])  # the line's ends pinned
    solver = cl.Solver(scene)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solver.project(iterations=3)
        solver.project(iterations=3)
    PROJECT_LINE = sys._getframe().f_lineno - 2  # the first project call
    ours = [w for w in caught if issubclass(w.category, RankDeficientWarning)]
    assert len(ours) == 1
    assert (
        "constraint 'point_on_line' (a block of 1 instance(s) in the solver): its 3 rows have rank 2 "
        "at 1 of 1 instances"
    ) in str(ours[0].message)
    np.testing.assert_array_equal(scene.positions[0], [0.3, 0.5, 0.1])  # what the warning is about
    # it points at the user's own line (the project call), not into the solver
    assert (ours[0].filename, ours[0].lineno) == (__file__, PROJECT_LINE)
