"""Issue 13, messages that mislead: each trap as a new user walks into it, in a fresh project."""

from __future__ import annotations

import numpy as np
import pytest
from trap_sources import SPRING

import constraint_lab as cl
from constraint_lab import ops

BENDING = '''
import numpy as np
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=3)
def bending(a, b, c, rest):
    """Cotangent-weighted bending: a per-configuration scalar times a vector."""
    u, v = a - b, c - b
    k = ops.dot(u, v) / (1.0 + ops.dot(u, u))
    w = u * k[..., None] + v[..., np.newaxis, :][..., 0, :]
    return ops.norm(w) - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [bending]
'''

BRANCHY = """
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2, kind="inequality")
def inside(p, center, radius):
    d = ops.norm(p - center)
    if d < radius:
        return radius - d
    return d - radius


@cl.hookimpl
def constraint_lab_constraints():
    return [inside]
"""


def test_batch_indexing_idioms_trace_exactly(project):
    project.write("plugins/bending.py", BENDING)
    r = project.cli("report", "bending", "--samples", "4", "--dim", "3", "--json", "-")
    assert r.code == 0, r.err
    import json

    entry = json.loads(r.out)["constraints"][0]
    assert entry["symbolic"]["available"], entry["symbolic"]["reason"]
    assert entry["gradient"]["central"]["median_error"] < 1e-7


def test_the_same_idiom_runs_on_mpmath():
    import mpmath

    @cl.constraint(arity=2)
    def scaled(a, b, rest):
        k = ops.dot(a, b)
        return ops.norm(a * k[..., None] - b) - rest

    X = np.random.default_rng(1).normal(size=(3, 2, 3))
    exact = scaled.error(X, rest=0.5)
    with mpmath.workdps(30):
        Xm = np.vectorize(mpmath.mpf, otypes=[object])(X)
        out = scaled.fn(Xm[:, 0], Xm[:, 1], rest=mpmath.mpf(0.5))
    np.testing.assert_allclose(np.asarray(out, dtype=float), exact, rtol=1e-14)


def test_not_traceable_names_the_offending_line():
    @cl.constraint(arity=2)
    def numpy_norm(a, b, rest):
        return np.linalg.norm(a - b, axis=-1) - rest

    with pytest.raises(cl.NotTraceable) as info:
        numpy_norm.symbolic(2)
    assert "`return np.linalg.norm(a - b, axis=-1) - rest`" in str(info.value)
    assert "test_messages.py:" in str(info.value)


def test_a_python_if_says_use_ops_where_in_report_and_pytest(project, stdlib_ids):
    project.write("plugins/inside.py", BRANCHY)
    r = project.cli("report", "inside", "--samples", "4", "--dim", "2")
    assert r.code == 1
    text = r.out + r.err
    assert "branches with a Python if/and/or/not on an array at plugins/inside.py:9 `if d < radius:`" in text
    assert "ops.where(cond, a, b)" in text
    # the error function evaluated directly says it too
    from constraint_lab.errors import ConstraintError

    p = project.pytest("--constraint-lab", "--constraint-lab-samples", "4", *stdlib_ids)
    assert p.code == 1
    assert "constraint 'inside' (2D) could not be measured: the error function branches" in p.out
    assert "ops.where(cond, a, b)" in p.out
    with pytest.raises(ConstraintError, match=r"ops\.where\(cond, a, b\)"):
        mod = {}
        exec(compile(BRANCHY, "inside.py", "exec"), mod)
        mod["inside"].error(np.zeros((4, 2, 2)) + np.arange(4)[:, None, None], radius=1.0)


def test_wrong_arity_is_caught_at_decoration_naming_arity_and_argument(project):
    project.write("plugins/spring.py", SPRING.replace("arity=2", "arity=3"))
    r = project.cli("plugins")
    assert (
        "constraint 'spring': arity=3 makes 'rest' a point (an array shaped (..., d)), but the "
        "function uses it as a param (it works with arity=2); write @cl.constraint(arity=2)"
    ) in r.out
    project.write("plugins/spring.py", SPRING.replace("arity=2", "arity=1"))
    r = project.cli("report", "spring", "--strict-plugins")
    assert r.code == 3
    assert "arity=1 makes 'b' a param, but the function fails when 'b' has one value per configuration" in r.err


def test_bare_decorator_shows_the_call_form(project):
    project.write("plugins/spring.py", SPRING.replace("@cl.constraint(arity=2)", "@cl.constraint"))
    r = project.cli("list", "--strict-plugins")
    assert r.code == 3
    assert (
        "@cl.constraint needs its arity: write @cl.constraint(arity=2) (its 2 point(s): a, b) "
        "above def spring(a, b, rest)"
    ) in r.err


def test_forgotten_hook_is_warned_and_named_when_nothing_matches(project):
    project.write("plugins/corner.py", SPRING.split("@cl.hookimpl")[0].replace("spring", "corner"))
    r = project.cli("report", "corner")
    assert r.code == 5
    assert ("plugin plugins/corner.py defines constraint(s) corner but has no constraint_lab_constraints hook") in r.err
    assert "no constraint matches 'corner'" in r.err
    assert "plugins/corner.py defines corner but has no constraint_lab_constraints hook" in r.err
    r = project.cli("plugins")
    assert "WARNING" in r.out


def test_from_a_subfolder_the_projects_plugins_are_found_and_named(project):
    project.write("plugins/corner.py", SPRING.replace("spring", "corner"))
    (project.root / "tests").mkdir()
    (project.root / "pyproject.toml").write_text("")
    r = project.cli("list", cwd="tests")
    assert r.code == 0 and "corner" in r.out
    assert "using the plugins folder ../plugins (the nearest one above the current folder)" in r.err
    # nothing found: the message says where it looked
    (project.root / "plugins" / "corner.py").unlink()
    r = project.cli("report", "corner", cwd="tests")
    assert r.code == 5
    assert (
        f"no plugins folder found: searched {project.root / 'tests'} and the folders above it up "
        f"to {project.root} for plugins/*.py (give --plugins-dir DIR)"
    ) in r.err


def test_list_shows_each_constraints_plugin(project):
    project.write("plugins/spring.py", SPRING)
    r = project.cli("list")
    header, _, *rows = r.out.splitlines()
    assert "plugin" in header.split()
    spring = next(row for row in rows if row.startswith("spring "))
    assert "plugins/spring.py" in spring
    assert "built-in distance.py" in next(row for row in rows if row.startswith("distance "))


def test_codegen_header_tells_a_point_named_p_from_the_params_array(project):
    project.write(
        "plugins/pin.py",
        SPRING.replace("spring", "pin").replace("(a, b, rest)", "(p, q, rest)").replace("a - b", "p - q"),
    )
    r = project.cli("codegen", "pin", "--dim", "2")
    assert r.code == 0, r.err
    assert "point p = x[0..1], point q = x[2..3]" in r.out
    assert "param rest = p[0]" in r.out
