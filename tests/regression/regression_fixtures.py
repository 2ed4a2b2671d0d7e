"""Fixtures of the regression and CLI tests (a pytest plugin module: tests/conftest.py loads it):
small hand-built reports and a throwaway plugin folder."""

from __future__ import annotations

import copy
import os
import textwrap
from pathlib import Path

import pytest

SPRING_PLUGIN = textwrap.dedent('''
    import constraint_lab as cl
    from constraint_lab import ops


    @cl.constraint(arity=2, dims=(2, 3))
    def spring(a, b, rest):
        """A spring of length rest."""
        return ops.norm(a - b) - rest


    @cl.constraint(arity=2, dims=(2,))
    def branchy(a, b, rest):
        """Untraceable: a Python branch on a value."""
        d = ops.norm(a - b)
        if bool((d + a[..., 0] > -1e9).all()):  # sympy cannot decide this for a traced pose
            return d - rest
        return rest - d


    @cl.hookimpl
    def constraint_lab_constraints():
        return [spring, branchy]
''')


def _make_entry(name="spring", dim=2, *, median=1e-11, iterations=3.0, status="ok", symbolic=True):
    """A report entry shaped like the harness's, with round numbers."""
    entry = {
        "name": name,
        "plugin": "plugins/spring.py",
        "arity": 2,
        "rows": 1,
        "kind": "equality",
        "dim": dim,
        "status": status,
        "failure": None if status == "ok" else "it raised",
        "symbolic": {"available": symbolic, "reason": None if symbolic else "branch"},
        "reference": "symbolic (mpmath 40 digits)",
        "gradient": {
            m: {
                "available": True,
                "step": 1e-6,
                "median_error": median * f,
                "max_error": 4 * median * f,
                "best_step": 1e-5,
                "best_error": median * f / 2,
                "order": order,
                "evaluations": 9,
                "seconds_per_gradient": 1.234e-6,
                "nonfinite": 0,
                "sweep": [{"step": 0.1, "median_error": 0.01}],
            }
            for m, f, order in (
                ("forward", 1e3, 1.0),
                ("central", 1.0, 2.0),
                ("complex", 1e-5, 2.0),
                ("richardson", 1e-2, 4.0),
            )
        },
        "convergence": {
            m: {
                "iterations": iterations + (1 if m == "forward" else 0),
                "converged": 1.0,
                "order": 2.0,
                "final_residual": 1e-17,
                "coupled_rate": 0.5,
            }
            for m in ("forward", "central", "complex", "richardson", "symbolic")
        },
        "warnings": [],
        "findings": {
            "reference": "symbolic" if symbolic else "extrapolated",
            "piecewise": [],
            "kinks": [],
            "branch_cuts": [],
            "nonanalytic": [],
            "extrapolation": [],
            "expected_singularities": ["coincident"],
            "singular_configurations": {},
            "conditioning_growth": None,
            "rank_deficient": None,
        },
    }
    if status != "ok":
        entry["gradient"], entry["convergence"] = {}, {}
    return entry


def _make_report(*entries, samples=8, seed=0, dims=None):
    return {
        "schema_version": 2,
        "settings": {"samples": samples, "seed": seed, "dims": dims},
        "constraints": [copy.deepcopy(e) for e in entries] or [_make_entry()],
    }


@pytest.fixture
def spring_source() -> str:
    """Source of a plugin file defining spring (2D, 3D) and the untraceable branchy (2D)."""
    return SPRING_PLUGIN


@pytest.fixture
def make_entry():
    """``make_entry(name, dim, median=, iterations=, status=, symbolic=)``: a report entry."""
    return _make_entry


@pytest.fixture
def make_report():
    """``make_report(*entries, samples=, seed=, dims=)``: a report document."""
    return _make_report


@pytest.fixture
def project(tmp_path, monkeypatch) -> Path:
    """An empty folder with a plugins/ folder holding spring and branchy; the cwd."""
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "spring.py").write_text(SPRING_PLUGIN)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)
    return tmp_path


@pytest.fixture(scope="session")
def spring_baseline(tmp_path_factory) -> bytes:
    """The bytes of ``constraint-lab baseline b.json spring branchy --samples 8``, run once
    in a project like :func:`project`'s."""
    from constraint_lab.cli.main import main

    folder = tmp_path_factory.mktemp("measured")
    (folder / "plugins").mkdir()
    (folder / "plugins" / "spring.py").write_text(SPRING_PLUGIN)
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        code = main(["baseline", "b.json", "spring", "branchy", "--samples", "8", "--no-entry-points"])
    finally:
        os.chdir(cwd)
    assert code == 0
    return (folder / "b.json").read_bytes()
