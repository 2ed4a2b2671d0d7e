"""The solver's extension points: a scheme is one class registered in SCHEMES, a backend one
class (or a lazily imported "module:Class" path) registered in BACKENDS."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from solver_cases import distance

import constraint_lab as cl
from constraint_lab.solver import BACKENDS, SCHEMES, NumpyBackend, Scheme
from constraint_lab.solver.backends import backend_class
from constraint_lab.solver.schemes import Colored, Jacobi


class ReverseColored(Scheme):
    """A throw-away scheme: the colors of the colored scheme, swept last color first."""

    name = "reverse-colored"
    partitions = 0

    def partition(self, batch):
        type(self).partitions += 1
        return Colored().partition(batch)[::-1]


def test_a_scheme_is_one_registered_class(monkeypatch, chain):
    monkeypatch.setitem(SCHEMES, ReverseColored.name, ReverseColored)
    scene = chain(n=6)
    solver = cl.Solver(scene, scheme="reverse-colored")
    assert ReverseColored.partitions == 1  # one batch: the chain's links
    assert solver.plan.colors == {"distance": 2}
    history = solver.project(iterations=250)
    assert history[-1] < 1e-8
    links = np.linalg.norm(np.diff(scene.positions, axis=0), axis=1)
    np.testing.assert_allclose(links, 1.0, atol=1e-8)
    # the reverse order is really used: its first sweep differs from the colored one
    a, b = chain(n=6), chain(n=6)
    cl.Solver(a, scheme="reverse-colored").project(iterations=1)
    cl.Solver(b, scheme="colored").project(iterations=1)
    assert not np.allclose(a.positions, b.positions)


def test_relaxation_is_the_jacobi_schemes_and_checked_for_every_scheme(chain):
    solver = cl.Solver(chain(n=3), scheme="jacobi", relaxation=0.7)
    assert isinstance(solver.plan.scheme, Jacobi) and solver.plan.scheme.relaxation == 0.7
    assert not hasattr(solver, "relaxation")
    with pytest.raises(cl.SceneError, match="relaxation must be below 2"):
        cl.Solver(chain(n=3), scheme="colored", relaxation=3.0)
    with pytest.raises(cl.SceneError, match="relaxation must be a number"):
        Jacobi("1.5")


def test_the_numpy_backend_is_the_default_and_runs_on_the_host(chain):
    solver = cl.Solver(chain(n=3))
    assert isinstance(solver.backend, NumpyBackend) and solver.backend_name == "numpy"
    assert cl.Solver(chain(n=3), backend="numpy", device=None).device is None
    with pytest.raises(cl.SceneError, match="numpy backend runs on the host: solver device must be None"):
        cl.Solver(chain(n=3), device="cuda")
    with pytest.raises(ValueError, match="unknown solver backend 'cupy'; choose from numpy"):
        cl.Solver(chain(n=3), backend="cupy")


FAKE_BACKEND = """
from constraint_lab.solver import NumpyBackend

log = []


class Backend(NumpyBackend):
    # records which seam methods the solver calls
    name = "logging"

    def refresh(self, inv_mass, inv_dt2):
        log.append("refresh")
        super().refresh(inv_mass, inv_dt2)

    def step(self, x, v, inv_mass, **settings):
        log.append(("step", sorted(settings)))
        super().step(x, v, inv_mass, **settings)
"""


def test_a_backend_is_loaded_by_dotted_path_only_when_asked(monkeypatch, tmp_path, chain):
    (tmp_path / "fake_backend_module.py").write_text(FAKE_BACKEND)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(BACKENDS, "logging", "fake_backend_module:Backend")
    monkeypatch.delitem(sys.modules, "fake_backend_module", raising=False)
    cl.Solver(chain(n=3))
    assert "fake_backend_module" not in sys.modules  # the default never imports it
    scene, reference = chain(n=3), chain(n=3)
    solver = cl.Solver(scene, backend="logging", gravity=[0.0, -9.8], substeps=2)
    fake = sys.modules["fake_backend_module"]
    assert isinstance(solver.backend, fake.Backend) and BACKENDS["logging"] is fake.Backend
    solver.step(0.01)
    # the whole substep loop is the backend's: one call per step with every setting
    assert fake.log == [("step", ["damping", "gravity", "h", "iterations", "substeps"]), "refresh"]
    cl.Solver(reference, gravity=[0.0, -9.8], substeps=2).step(0.01)
    np.testing.assert_array_equal(scene.positions, reference.positions)


def test_a_backend_whose_dependency_is_missing_is_a_clear_error(monkeypatch, chain):
    monkeypatch.setitem(BACKENDS, "nothing", "no_such_module_for_constraint_lab:Backend")
    with pytest.raises(
        cl.SceneError,
        match=r"solver backend 'nothing' could not be loaded .*"
        r"pip install 'constraint-lab\[nothing\]'",
    ):
        backend_class("nothing")


def test_the_default_loops_and_the_seam_agree(chain):
    """project/step through the seam methods give what the solver gives."""
    scene, reference = chain(n=5), chain(n=5)
    backend = cl.Solver(scene, scheme="jacobi").backend
    backend.refresh(scene.inv_mass, 1.0)
    for _ in range(4):
        backend.sweep(scene.positions)
    history = cl.Solver(reference, scheme="jacobi").project(iterations=4)
    np.testing.assert_array_equal(scene.positions, reference.positions)
    assert backend.residual(scene.positions) == history[-1] == reference.residual()
    assert [lam.shape for lam in backend.lambdas()] == [(5,)]


def test_a_scene_error_is_a_value_error_and_a_constraint_lab_error():
    assert issubclass(cl.SceneError, ValueError) and issubclass(cl.SceneError, cl.ConstraintLabError)
    with pytest.raises(cl.SceneError, match="positions must be numeric"):
        cl.Scene("abc")
    scene = cl.Scene([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(cl.SceneError, match="unknown scheme 'sor'"):
        cl.Solver(scene, scheme="sor")
    with pytest.raises(cl.SceneError, match="must be shaped"):
        scene.add(distance, [[0, 1, 1]])
