"""``regression/check.py``: which constraints and dimensions a check measures, with which
settings, and what it reports as missing — the harness run replaced by a recorder, so each
call's arguments are seen (the CLI's check tests run it for real)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

import constraint_lab.harness as harness
from constraint_lab.regression.baseline import from_report
from constraint_lab.regression.check import run_check


@pytest.fixture
def harness_calls(monkeypatch, make_entry):
    """Replace ``harness.run_report`` by a recorder returning one ok entry per constraint
    and dimension measured; the list of the keyword arguments of each call."""
    calls = []

    def fake(constraints, **kw):
        calls.append(dict(kw, names=[c.name for c in constraints]))
        return {
            "constraints": [
                make_entry(c.name, d)
                for c in constraints
                for d in (c.dims if kw["dims"] is None else [d for d in kw["dims"] if d in c.dims])
            ]
        }

    monkeypatch.setattr(harness, "run_report", fake)
    return calls


def constraint(name, dims=(2, 3)):
    return SimpleNamespace(name=name, dims=tuple(dims))


def baseline(make_entry, make_report, names, dims=None, samples=5, seed=7):
    entries = [make_entry(n, d) for n in names for d in (dims or (2, 3))]
    return from_report(make_report(*entries, samples=samples, seed=seed, dims=dims))


def test_only_baselined_constraints_are_measured_at_the_baselines_settings(harness_calls, make_entry, make_report):
    base = baseline(make_entry, make_report, ["spring"], samples=5, seed=7)
    progress, registry = (lambda i, n, name: None), object()
    result = run_check(
        base, [constraint("fresh"), constraint("spring")], registry=registry, progress=progress, jobs=3, timeout=9.0
    )
    [call] = harness_calls
    assert call == {
        "names": ["spring"],
        "registry": registry,
        "dims": None,
        "samples": 5,
        "seed": 7,
        "progress": progress,
        "jobs": 3,
        "timeout": 9.0,
    }
    assert result.compared == [("spring", 2), ("spring", 3)]
    # a constraint with no baseline entry is not measured: missing in each of its dims
    assert result.missing == [("fresh", 2), ("fresh", 3)]
    assert result.ok() and not result.subset


def test_by_default_one_job_and_no_timeout(harness_calls, make_entry, make_report):
    run_check(baseline(make_entry, make_report, ["spring"]), [constraint("spring")])
    [call] = harness_calls
    assert (call["jobs"], call["timeout"], call["progress"], call["registry"]) == (1, None, None, None)


def test_only_dims_bounds_the_baselines_dims(harness_calls, make_entry, make_report):
    # a baseline of the declared dims (null): the dims asked for, sorted, once each
    declared = baseline(make_entry, make_report, ["spring"])
    result = run_check(declared, [constraint("spring"), constraint("fresh")], only_dims=[3, 2, 3])
    assert harness_calls[-1]["dims"] == [2, 3]
    result = run_check(declared, [constraint("spring"), constraint("fresh")], only_dims=[3])
    assert harness_calls[-1]["dims"] == [3]
    assert result.compared == [("spring", 3)] and result.missing == [("fresh", 3)]
    assert result.subset and result.unused == []  # spring (dim 2) lies outside the selection
    # a baseline of given dims: only those of them asked for
    given = baseline(make_entry, make_report, ["spring"], dims=[2])
    result = run_check(given, [constraint("spring"), constraint("fresh")], only_dims=[2, 3])
    assert harness_calls[-1]["dims"] == [2]
    assert result.compared == [("spring", 2)] and result.missing == [("fresh", 2)]
    # no --dim: the baseline's own
    run_check(given, [constraint("spring")])
    assert harness_calls[-1]["dims"] == [2]


def test_nothing_baselined_measures_nothing(harness_calls, make_entry, make_report):
    result = run_check(baseline(make_entry, make_report, ["spring"]), [constraint("fresh", (2,))], patterns=["fresh"])
    assert harness_calls == []
    assert result.compared == [] and result.missing == [("fresh", 2)] and result.unused == []


def test_the_options_are_keyword_only(harness_calls, make_entry, make_report):
    base = baseline(make_entry, make_report, ["spring"])
    with pytest.raises(TypeError):
        run_check(base, [constraint("spring")], None)  # registry
