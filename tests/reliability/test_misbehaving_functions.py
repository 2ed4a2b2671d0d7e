"""Error functions that misbehave are caught, not measured; the solver never writes inf
(issue 14 sections 4 and 5)."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from reliability_helpers import assert_clean, write_plugin

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.harness import run_report

ROOT = Path(__file__).resolve().parents[2]


def _entry(c, dim=2, samples=8):
    return run_report([c], dims=[dim], samples=samples)["constraints"][0]


@pytest.mark.parametrize("mix", ["sum", "mean", "roll"])
def test_batch_mixing_functions_fail_their_entry(mix):
    def body(a, b):
        d = ops.norm(a - b) - 1.0
        if mix == "sum":
            return d + 1e-3 * a[..., 0].sum()
        if mix == "mean":
            return d - d.mean()
        return np.roll(d, 1, axis=0)

    c = cl.constraint(arity=2, name=f"mixing_{mix}", dims=(2,))(body)
    e = _entry(c)
    assert e["status"] == "failed"
    assert "mixes the configurations of its batch" in e["failure"] and f"mixing_{mix}" in e["failure"]


def test_the_standard_library_does_not_mix_batches():
    from constraint_lab.authoring.determinism import check_batch_independent
    from constraint_lab.harness import sampling

    reg = cl.load(plugins_dir=False, entry_points=False)
    for c in reg.values():
        for d in c.dims:
            s = sampling.draw_samples(c, d, 16, 0)
            check_batch_independent(c, s.X, s.params)


def test_in_place_param_edits_are_an_error_not_a_drift():
    @cl.constraint(arity=2)
    def drifting(a, b, rest):
        rest += 1e-3
        return ops.norm(a - b) - rest

    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    scene = cl.Scene(x)
    scene.add(drifting, [[0, 1]], rest=np.array([1.0]))
    solver = cl.Solver(scene, gravity=[0.0, -9.8])
    with pytest.raises(cl.ConstraintError, match="'drifting'.*modified its input points or params in place"):
        solver.step(0.01)
    assert scene.groups[0].params["rest"].tolist() == [1.0]  # nothing drifted
    assert np.array_equal(scene.positions, x)  # the step was undone
    given = np.array([1.0])
    with pytest.raises(cl.ConstraintError, match="in place"):
        drifting.error(x[None], rest=given)
    assert given.tolist() == [1.0]
    e = _entry(drifting)
    assert e["status"] == "failed" and "in place" in e["failure"]


def test_a_python_float_param_edited_in_place_has_no_effect():
    @cl.constraint(arity=2)
    def rebinding(a, b, rest):
        rest += 1e-3  # a float: rebinds the local name only
        return ops.norm(a - b) - rest

    assert rebinding.error(np.array([[[0.0, 0.0], [1.0, 0.0]]]), rest=1.0) == pytest.approx([-1e-3])


class Custom(BaseException):
    pass


def _failed_test():
    pytest.fail("from inside an error function")


@pytest.mark.parametrize(
    "raiser",
    [
        lambda: (_ for _ in ()).throw(asyncio.CancelledError("cancelled")),
        _failed_test,
        lambda: (_ for _ in ()).throw(Custom("custom")),
        lambda: sys.exit(3),
    ],
    ids=["CancelledError", "pytest.fail", "custom BaseException", "SystemExit"],
)
def test_base_exceptions_from_error_functions_fail_the_entry(raiser):
    @cl.constraint(arity=2, dims=(2,))
    def raising(a, b, rest):
        raiser()
        return ops.norm(a - b) - rest

    e = _entry(raising)
    assert e["status"] == "failed" and "'raising'" in e["failure"]
    with pytest.raises(cl.ConstraintError, match="the error function raised"):
        raising.error(np.zeros((1, 2, 2)), rest=1.0)


def test_keyboard_interrupt_still_stops():
    armed = []

    @cl.constraint(arity=2, dims=(2,))
    def interrupted(a, b, rest):
        if armed:  # not while @cl.constraint probes the function
            raise KeyboardInterrupt
        return ops.norm(a - b) - rest

    armed.append(True)
    with pytest.raises(KeyboardInterrupt):
        interrupted.error(np.zeros((1, 2, 2)), rest=1.0)


def test_base_exception_through_the_cli_is_one_line(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_plugin(
        tmp_path,
        "cancelling",
        """
        import asyncio
        import constraint_lab as cl
        from constraint_lab import ops

        @cl.constraint(arity=2, dims=(2,))
        def cancelling(a, b, rest):
            raise asyncio.CancelledError("cancelled by the plugin")

        @cl.hookimpl
        def constraint_lab_constraints():
            return [cancelling]
    """,
    )
    r = cli("--no-entry-points", "--plugin", "cancelling.py", "report", "cancelling", "--samples", "2")
    assert_clean(r, codes={1})
    assert "CancelledError" in r.out


THREADS = """
import threading, time
import constraint_lab as cl
from constraint_lab import ops

def worker():
    time.sleep(120)

def crash():
    raise RuntimeError("thread exploded")

threading.Thread(target=worker, name="plugin-worker").start()  # non-daemon
crashing = threading.Thread(target=crash, name="plugin-crash")
crashing.start()
crashing.join()  # the crash happens while the CLI runs (under load it could come after it exits)

@cl.constraint(arity=2, dims=(2,))
def threaded(a, b, rest):
    return ops.norm(a - b) - rest

@cl.hookimpl
def constraint_lab_constraints():
    return [threaded]
"""


def test_plugin_threads_do_not_keep_the_cli_alive(tmp_path):
    (tmp_path / "threads.py").write_text(THREADS)
    started = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "constraint_lab", "--no-entry-points", "--plugin", "threads.py", "list"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=100,
    )
    assert time.monotonic() - started < 60
    assert proc.returncode == 0, proc.stderr
    assert "threaded" in proc.stdout
    assert "Traceback" not in proc.stderr
    assert "thread plugin-crash raised RuntimeError: thread exploded" in proc.stderr
    assert "plugin-worker" in proc.stderr and "exiting without waiting" in proc.stderr


def test_the_solver_never_writes_inf():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    scene = cl.Scene(x)
    scene.add(cl.load(plugins_dir=False, entry_points=False)["distance"], [[0, 1]])
    solver = cl.Solver(scene, gravity=[0.0, -1e300, 0.0])
    with pytest.raises(ValueError, match="solver step overflowed.*restored"):
        solver.step(1e5)
    assert np.array_equal(scene.positions, x) and np.all(scene.velocities == 0)
    solver.gravity = np.array([0.0, -9.8, 0.0])
    solver.step(0.01)  # the scene is still usable
    assert np.all(np.isfinite(scene.positions))


def test_overflow_is_called_overflow():
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    scene = cl.Scene(np.array([[0.0, 0.0], [1e155, 1e155]]))
    with pytest.raises(cl.ConstraintError, match="overflowed") as info:
        scene.add(distance, [[0, 1]])
    assert "does not depend" not in str(info.value)


def test_fortran_ordered_positions_are_copied_on_the_way_in():
    """arch-solver's validation (issue 14 section 5, bullet 2), checked here too."""
    x = np.vstack([np.linspace(0.0, 3.0, 4), np.zeros(4)]).T
    assert not x.flags.c_contiguous
    scene = cl.Scene(x)
    scene.add(cl.load(plugins_dir=False, entry_points=False)["distance"], [[0, 1], [1, 2], [2, 3]])
    cl.Solver(scene, gravity=[0.0, -9.8]).step(0.01)
    cl.Solver(scene).project(iterations=2)
    assert scene.positions.flags.c_contiguous


@pytest.mark.parametrize("kwargs", [{"dt": "0.01"}, {"dt": True}])
def test_strings_and_bools_are_not_numbers_for_the_solver(kwargs):
    """arch-solver's one number rule (section 5, bullet 3), checked here too."""
    scene = cl.Scene(np.array([[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError):
        cl.Solver(scene).step(kwargs["dt"])


@pytest.mark.parametrize("bad", [{"inv_mass": "1"}, {"positions": np.array([[0, 0], [1j, 0]])}])
def test_strings_bools_and_complex_rejected_by_scene(bad):
    positions = bad.get("positions", np.array([[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError):
        cl.Scene(positions, inv_mass=bad.get("inv_mass"))


def test_compliance_as_string_is_rejected():
    scene = cl.Scene(np.array([[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError):
        scene.add(cl.load(plugins_dir=False, entry_points=False)["distance"], [[0, 1]], compliance="0")
