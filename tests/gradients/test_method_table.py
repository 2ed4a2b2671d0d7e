"""The gradient-method table: its facts are consistent, and a method registered in it alone
(no other file touched) flows through gradient(), the solver, the report, the renderers, the
plots, the theory checks and the tolerance paths."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import distance_gradient, relative_error

import constraint_lab as cl
from constraint_lab.gradients import METHODS, Method, quotients
from constraint_lab.gradients.steps import EPS


@pytest.mark.parametrize("name", METHODS.fd)
def test_weights_describe_what_combine_computes(name):
    """``weights``/``base_weight`` on ``offsets`` are the quotient ``combine`` evaluates."""
    m = METHODS[name]
    x, h = 0.3, 1e-3
    f = np.exp  # every derivative is exp: truncation terms are all present
    offsets = np.array(m.offsets)
    fv = f(x + offsets * h).reshape(len(offsets), 1, 1, 1).astype(m.dtype)
    f0 = np.full((1, 1), f(x)) if m.base else None
    taken = None if m.dtype is complex else (offsets * h).reshape(len(offsets), 1, 1)
    _, D = m.combine(f0, fv, taken, np.array([h]))
    formula = (np.dot(m.weights, f(x + offsets * h)) + m.base_weight * f(x)).real / h
    assert D.shape == (1, 1, 1)
    assert abs(D.item() - formula) <= 1e-9 * abs(formula), name
    # and the order in the table is the order the quotient has: error ~ h^order (down to the
    # rounding of the values, ~eps/h, which a high-order method reaches at this step)
    assert abs(D.item() - f(x)) < max(10 * h**m.order, 100 * EPS / h), name


def test_a_method_without_its_facts_is_refused():
    with pytest.raises(ValueError, match="error_limit"):
        Method(
            "half",
            "half",
            color="k",
            marker="o",
            offsets=(1.0,),
            weights=(1.0,),
            base=True,
            base_weight=-1.0,
            default_step=1e-8,
            order=1,
            combine=quotients.forward,
        )
    with pytest.raises(ValueError, match="already registered"):
        METHODS.register(METHODS["central"])


def _backward(f0, fv, taken, h):
    """``(f(x) - f(x - h)) / h``: the throw-away method of these tests."""
    return f0, quotients.quotient(f0, fv[0], -taken[0])


@pytest.fixture
def backward():
    m = METHODS.register(
        Method(
            "backward",
            "backward differences",
            color="#8c564b",
            marker="v",
            base=True,
            offsets=(-1.0,),
            weights=(-1.0,),
            base_weight=1.0,
            default_step=EPS**0.5,
            order=1,
            error_limit=1e-5,
            combine=_backward,
        )
    )
    try:
        yield m
    finally:
        METHODS.unregister(m.name)
    assert "backward" not in METHODS and "backward" not in METHODS.fd


def test_registered_method_flows_through_gradient_and_solver(backward, rng):
    c = cl.load(plugins_dir=False, entry_points=False)["distance"]
    X = rng.normal(size=(50, 2, 3))
    g = c.gradient(X, method="backward", rest=1.0)
    assert np.median(relative_error(g, distance_gradient(X), 2, 3)) < 1e-6
    scene = cl.Scene(np.array([[0.0, 0.0], [1.5, 0.0]]))
    scene.add(c, [[0, 1]], rest=1.0)
    cl.Solver(scene, gradient="backward").project(iterations=5)
    assert abs(np.linalg.norm(scene.positions[0] - scene.positions[1]) - 1.0) < 1e-6


def test_registered_method_flows_through_report_renderers_plots_and_theory(backward):
    from constraint_lab.harness import run_report
    from constraint_lab.regression.theory import theory_findings
    from constraint_lab.regression.tolerances import known_paths
    from constraint_lab.reports import html, json_report, junit, markdown, plots, terminal

    reg = cl.load(plugins_dir=False, entry_points=False)
    doc = run_report([reg["distance"]], registry=reg, dims=[2], samples=8)
    e = doc["constraints"][0]
    assert e["status"] == "ok"
    b = e["gradient"]["backward"]
    assert b["expected_order"] == 1 and b["evaluations"] == 2 * 2 + 1
    assert b["median_error"] < 1e-6 and abs(b["order"] - 1) < 0.5
    assert "backward" in e["convergence"] and doc["harness"]["default_steps"]["backward"] == EPS**0.5
    assert json_report.check_document(doc) == []
    assert "backward" in terminal.render(doc).splitlines()[2]  # the table's header row
    assert "backward" in markdown.render(doc) and "backward" in junit.render(doc)
    assert "<td>backward</td>" in html.render(doc)
    assert plots.entry_figure(e).startswith(b"\x89PNG")
    findings = {f.metric: f for f in theory_findings(e)}
    assert not findings["gradient.backward.median_error"].regressed
    assert "convergence.backward.iterations" in findings
    assert "gradient.backward.median_error" in known_paths()


def test_plots_draw_a_method_this_version_does_not_know():
    """A report written by another version (a method the table lacks) still draws."""
    from constraint_lab.reports import plots

    e = {
        "name": "x",
        "dim": 2,
        "reference": "symbolic",
        "reference_method": "symbolic",
        "symbolic": {"available": True},
        "gradient": {"newer": {"sweep": [{"step": 1e-3, "median_error": 1e-6}], "median_error": 1e-7, "step": 1e-4}},
        "convergence": {"newer": {"history": [1.0, 1e-3], "coupled_history": [1.0, 0.5]}},
    }
    assert plots.entry_figure(e).startswith(b"\x89PNG")
