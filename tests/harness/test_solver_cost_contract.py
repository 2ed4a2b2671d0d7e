"""harness/solver_cost.py against its docstrings: the coupled system copied side by side to
about ``COST_INSTANCES`` instances (disjoint particles, per-instance params repeated with their
copy), perturbed as the coupled run is, projected by ``cl.Solver(..., scheme="colored")``
``COST_SWEEPS`` sweeps after one warm-up projection, the best of ``COST_REPEATS`` timed
projections divided by instances x sweeps; methods the backend lacks left out.

The solver and the timer are replaced by recorders here (the real run on Warp is
``test_report_backend.py``), so each test is milliseconds."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from harness_cases import circle

import constraint_lab as cl
from constraint_lab.errors import ComplexStepWarning
from constraint_lab.gradients.steps import length_scale
from constraint_lab.harness import sampling
from constraint_lab.harness import solver_cost as sc
from constraint_lab.harness.convergence import COUPLED_INSTANCES, coupled_layout


def test_documented_constants():
    assert sc.COST_INSTANCES == 4096 and sc.COST_SWEEPS == 10 and sc.COST_REPEATS == 5


@pytest.fixture(scope="module")
def distance(stdlib):
    return stdlib["distance"]


@pytest.fixture(scope="module")
def samples(distance):
    return sampling.draw_samples(distance, 2, 32, 0)


# ------------------------------------------------------------------------------ tiled_layout


def test_the_default_is_about_cost_instances(distance, samples):
    rest, indices, _ = coupled_layout(distance, samples, 0)
    big_rest, big_indices, _ = sc.tiled_layout(distance, samples, 0)
    copies = math.ceil(sc.COST_INSTANCES / len(indices))
    assert len(big_indices) == copies * len(indices) >= sc.COST_INSTANCES
    assert len(big_rest) == copies * len(rest)


@pytest.mark.parametrize("instances, copies", [(24, 1), (25, 2), (48, 2), (49, 3), (1, 1), (0, 1)])
def test_copies_are_the_fewest_that_reach_the_count(distance, samples, instances, copies):
    rest, indices, _ = coupled_layout(distance, samples, 0)
    assert len(indices) == COUPLED_INSTANCES == 24
    big_rest, big_indices, _ = sc.tiled_layout(distance, samples, 0, instances=instances)
    assert big_indices.shape == (copies * 24, 2) and big_rest.shape == (copies * len(rest), 2)
    for k in range(copies):
        np.testing.assert_array_equal(big_indices[24 * k : 24 * (k + 1)], indices + k * len(rest))
        np.testing.assert_array_equal(big_rest[k * len(rest) : (k + 1) * len(rest)], rest)


def test_one_instance_is_copied_once_per_instance_asked(distance):
    s = sampling.draw_samples(distance, 2, 1, 0)
    rest, indices, _ = coupled_layout(distance, s, 0)
    assert len(indices) == 1
    _, big_indices, _ = sc.tiled_layout(distance, s, 0, instances=7)
    np.testing.assert_array_equal(big_indices, np.arange(14).reshape(7, 2))


def test_per_instance_params_are_repeated_with_their_copy():
    s = sampling.draw_samples(circle, 2, 30, 3)
    _, indices, given = coupled_layout(circle, s, 3)
    assert set(given) == {"centre"} and np.shape(given["centre"]) == (24, 2)
    _, big_indices, big_given = sc.tiled_layout(circle, s, 3, instances=60)
    assert len(big_indices) == 72
    np.testing.assert_array_equal(big_given["centre"], np.concatenate([given["centre"]] * 3))


def test_shared_params_are_given_as_they_are(distance, samples, monkeypatch):
    rest, indices, _ = coupled_layout(distance, samples, 0)
    m = len(indices)
    scalar, vector, wide, long = 0.5, np.arange(3.0), np.ones((2, m)), np.arange(m + 1.0)
    per_instance = np.arange(float(m))
    monkeypatch.setattr(
        sc,
        "coupled_layout",
        lambda c, s, seed: (rest, indices, {"s": scalar, "v": vector, "w": wide, "l": long, "p": per_instance}),
    )
    _, big_indices, big_given = sc.tiled_layout(distance, samples, 0, instances=3 * m)
    assert len(big_indices) == 3 * m
    assert big_given["s"] is scalar and big_given["v"] is vector and big_given["w"] is wide
    assert big_given["l"] is long  # longer than the instances: not theirs either
    np.testing.assert_array_equal(big_given["p"], np.tile(per_instance, 3))


# ------------------------------------------------------------------------------ solver_cost


class RecordingSolver:
    """Stands in for cl.Solver: records how it was built and what each projection saw."""

    built: list = []

    def __init__(self, scene, **kw):
        self.scene, self.kw, self.projections = scene, kw, []
        self.initial = scene.positions.copy()
        RecordingSolver.built.append(self)

    def project(self, iterations=None, dt=1.0):
        self.projections.append((iterations, self.scene.positions.copy()))
        self.scene.positions[...] += 1.0  # a projection moves the particles
        warnings.warn("a complex-step warning the cost run must not show", ComplexStepWarning)
        return [0.0]


@pytest.fixture
def recorded(monkeypatch):
    RecordingSolver.built = []
    monkeypatch.setattr(sc, "Solver", RecordingSolver)
    timer = []

    def fake_timer(fn, n, repeats):
        fn()
        fn()  # the timing rule runs the projection again and again
        timer.append((n, repeats))
        return float(len(timer))

    monkeypatch.setattr(sc, "seconds_per_gradient", fake_timer)
    return RecordingSolver.built, timer


def test_each_method_is_timed_as_documented(distance, samples, recorded):
    built, timer = recorded
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no complex-step warning leaks out
        cost = sc.solver_cost(distance, samples, ["central", "symbolic", "forward"], 0, backend="numpy")
    assert list(cost) == ["central", "symbolic", "forward"]  # numpy has every method
    assert cost == {"central": 1.0, "symbolic": 2.0, "forward": 3.0}
    rest, indices, given = sc.tiled_layout(distance, samples, 0)
    assert timer == [(len(indices) * sc.COST_SWEEPS, sc.COST_REPEATS)] * 3
    L = float(length_scale(samples.rest[:COUPLED_INSTANCES]).mean())
    rng = sampling.rng_for(0, "distance", 2, stream=12)
    start = rest + sampling.PERTURBATION * L * rng.normal(size=rest.shape)
    assert [s.kw for s in built] == [
        {"gradient": m, "scheme": "colored", "backend": "numpy", "device": None}
        for m in ["central", "symbolic", "forward"]
    ]
    for solver in built:
        np.testing.assert_array_equal(solver.initial, rest)  # the scene is built at rest
        np.testing.assert_array_equal(solver.scene.inv_mass, np.ones(len(rest)))
        [group] = solver.scene.groups
        assert group.constraint is distance
        np.testing.assert_array_equal(group.indices, indices)
        # one warm-up projection, then the timed ones, each from the same perturbed start
        assert len(solver.projections) == 3
        for iterations, positions in solver.projections:
            assert iterations == sc.COST_SWEEPS
            np.testing.assert_array_equal(positions, start)


def test_the_length_scale_is_the_coupled_runs(distance, samples, recorded):
    built, _ = recorded
    sc.solver_cost(distance, samples, ["central"], 5, backend="numpy")
    rest, _, _ = sc.tiled_layout(distance, samples, 5)
    rng = sampling.rng_for(5, "distance", 2, stream=12)
    noise = rng.normal(size=rest.shape)
    moved = built[0].projections[0][1] - rest
    L = np.linalg.norm(moved) / np.linalg.norm(noise) / sampling.PERTURBATION
    assert L == pytest.approx(float(length_scale(samples.rest[:24]).mean()), rel=1e-12)
    for other in (23, 25, 32):
        assert L != pytest.approx(float(length_scale(samples.rest[:other]).mean()), rel=1e-9)


def test_per_instance_params_reach_the_scene(recorded):
    built, _ = recorded
    s = sampling.draw_samples(circle, 2, 30, 3)
    sc.solver_cost(circle, s, ["central"], 3, backend="numpy")
    _, indices, given = sc.tiled_layout(circle, s, 3)
    [group] = built[0].scene.groups
    np.testing.assert_array_equal(group.params["centre"], given["centre"])
    assert len(group.params["centre"]) == len(indices)


def test_other_warnings_are_not_hidden(distance, samples, recorded, monkeypatch):
    def loud(self, iterations=None, dt=1.0):
        warnings.warn("something else", UserWarning)
        return [0.0]

    monkeypatch.setattr(RecordingSolver, "project", loud)
    with pytest.warns(UserWarning, match="something else"):
        sc.solver_cost(distance, samples, ["central"], 0, backend="numpy")


def test_methods_the_backend_lacks_are_left_out(distance, samples, recorded, monkeypatch):
    built, timer = recorded

    class Partial:
        GRADIENTS = ("central", "symbolic")

    asked = []
    monkeypatch.setattr(sc, "backend_class", lambda name: asked.append(name) or Partial)
    cost = sc.solver_cost(
        distance, samples, ["complex", "central", "forward", "symbolic"], 0, backend="other", device="dev0"
    )
    assert asked == ["other"]
    assert list(cost) == ["central", "symbolic"]  # a missing one does not stop the others
    assert [s.kw["gradient"] for s in built] == ["central", "symbolic"]
    assert all(s.kw["backend"] == "other" and s.kw["device"] == "dev0" for s in built)


def test_no_methods_no_costs(distance, samples, recorded):
    assert sc.solver_cost(distance, samples, [], 0, backend="numpy") == {}


def test_the_real_solver_runs_the_timed_projection(distance, monkeypatch):
    """With the real solver on numpy (a small tiling): the projection reduces the residual
    from the perturbed start, every time it is run."""
    s = sampling.draw_samples(distance, 2, 24, 0)
    histories = []

    def timer(fn, n, repeats):
        fn()
        fn()
        return 0.5

    real_project = cl.Solver.project

    def project(self, iterations=None, dt=1.0):
        out = real_project(self, iterations=iterations, dt=dt)
        histories.append(out)
        return out

    monkeypatch.setattr(sc, "seconds_per_gradient", timer)
    monkeypatch.setattr(cl.Solver, "project", project)
    monkeypatch.setattr(sc, "tiled_layout", _small_tiling)  # two copies: fast
    assert sc.solver_cost(distance, s, ["central"], 0, backend="numpy") == {"central": 0.5}
    assert len(histories) == 3
    assert histories[0] == histories[1] == histories[2]  # the same start each time
    assert len(histories[0]) == sc.COST_SWEEPS and histories[0][-1] < histories[0][0]


def _small_tiling(c, samples, seed):
    from constraint_lab.harness.convergence import coupled_layout as layout

    rest, indices, given = layout(c, samples, seed)
    return np.concatenate([rest, rest]), np.concatenate([indices, indices + len(rest)]), given


def test_no_configurations_tile_to_an_empty_layout(distance):
    """``max(m, 1)``: no division by zero (the report itself asks for at least one sample)."""
    s = sampling.draw_samples(distance, 2, 0, 0)
    rest, indices, given = sc.tiled_layout(distance, s, 0)
    assert len(rest) == 0 and indices.shape == (0, 2) and given == {}


def test_backend_and_device_are_keyword_only(distance, samples, recorded):
    with pytest.raises(TypeError):
        sc.solver_cost(distance, samples, ["central"], 0, "numpy")
    with pytest.raises(TypeError):
        sc.solver_cost(distance, samples, ["central"], 0, "numpy", None)
