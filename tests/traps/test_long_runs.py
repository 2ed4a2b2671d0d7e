"""Issue 13, long runs and notebooks: progress on stderr, --timeout, --jobs, pytest-xdist, cl.report."""

from __future__ import annotations

import io
import json

import pytest
from trap_sources import SPRING

SLOW = """
import time
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2, dims=(2,))
def slow(a, b, rest):
    time.sleep(1.0)
    return ops.norm(a - b) - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [slow]
"""


def _without_timings(obj):
    if isinstance(obj, dict):
        return {
            k: _without_timings(v) for k, v in obj.items() if not k.startswith("seconds") and k != "history_seconds"
        }
    if isinstance(obj, list):
        return [_without_timings(v) for v in obj]
    return obj


def test_a_slow_error_function_fails_its_entry_at_the_timeout(project):
    project.write("plugins/spring.py", SPRING)
    project.write("plugins/slow.py", SLOW)
    r = project.cli("report", "slow", "spring", "--dim", "2", "--samples", "4", "--timeout", "4")
    assert r.code == 1
    assert "constraint 'slow' (2D): measuring took longer than the --timeout of 4 s and was stopped" in r.out
    assert "spring      2" in r.out or "spring  " in r.out  # the next entry was still measured
    # stderr is not a terminal here: one line per finished entry
    assert "constraint-lab: [1/2] slow 2D FAILED in" in r.err
    assert "constraint-lab: [2/2] spring 2D ok in" in r.err


def test_bad_timeout_is_a_usage_error(project):
    r = project.cli("report", "--timeout", "0")
    assert r.code == 2 and "--timeout must be a positive number of seconds, got 0" in r.err


def test_jobs_give_the_serial_numbers(project):
    project.write("plugins/spring.py", SPRING)
    args = ["report", "spring", "distance", "--dim", "2", "--samples", "4", "--json", "-", "--quiet"]
    serial = project.cli(*args)
    parallel = project.cli(*args, "--jobs", "2")
    assert serial.code == parallel.code == 0
    a, b = json.loads(serial.out), json.loads(parallel.out)
    assert [(e["name"], e["dim"]) for e in b["constraints"]] == [(e["name"], e["dim"]) for e in a["constraints"]]
    assert _without_timings(a) == _without_timings(b)
    assert parallel.err == ""  # --quiet


def test_progress_bar_on_a_terminal():
    from constraint_lab.cli.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    out = Terminal()
    bar = Progress(out)
    bar(0, 2, "spring 2D")
    bar(1, 2, "spring 2D ok in 0.10 s")
    bar(2, 2, "spring 3D ok in 0.10 s")
    bar(2, 2, "")
    text = out.getvalue()
    assert "constraint-lab" in text and "2/2" in text and "spring 3D ok" in text
    assert bar._bar is None  # closed: the table follows cleanly


@pytest.mark.skipif(not __import__("importlib").util.find_spec("xdist"), reason="pytest-xdist not installed")
def test_pytest_xdist_spreads_the_generated_tests(project, stdlib_ids):
    project.write("plugins/spring.py", SPRING)
    r = project.pytest("-n", "auto", "--constraint-lab", "--constraint-lab-samples", "4", *stdlib_ids)
    assert r.code == 0, r.out + r.err
    assert "2 passed" in r.out


def test_cl_report_in_a_notebook(project, monkeypatch):
    import constraint_lab as cl

    project.write("plugins/spring.py", SPRING)
    monkeypatch.chdir(project.root)
    r = cl.report("spring", dims=[2], samples=4)  # the project's plugins, found like the CLI
    assert r.ok and r.entry("spring", 2)["symbolic"]["available"]
    assert json.loads(r.dumps()) == json.loads(json.dumps(r.json))
    page = r._repr_html_()
    assert page.startswith('<div class="constraint-lab-report"><style>')
    assert "<table" in page and "data:image/png;base64," in page
    assert "<body" not in page and ".constraint-lab-report table" in page  # scoped CSS
    assert r.to_markdown().startswith("## constraint_lab report")
    assert "spring" in str(r)
    with pytest.raises(LookupError, match="no constraint matches 'sprung'"):
        cl.report("sprung")
