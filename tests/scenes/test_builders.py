"""The standard scenes: their structure, their physics in a few steps, and bad parameters."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl

SCENES = ["chain", "pendulum", "cloth", "softbody"]
SMALL = {"chain": {}, "pendulum": {"links": 2}, "cloth": {"size": 5}, "softbody": {"cells": 1}}


def test_registered_by_the_standard_library(stdlib):
    assert set(SCENES) <= set(stdlib.scenes)
    for name in SCENES:
        assert stdlib.scene_plugin_of(name).kind == "builtin"
        assert stdlib.scenes[name].__doc__.strip()


@pytest.mark.parametrize("name", SCENES)
def test_builds_and_steps_finitely(stdlib, name):
    scene, settings, *hints = stdlib.scenes[name](registry=stdlib, **SMALL[name])
    assert all(isinstance(h, cl.DrawingHints) for h in hints)
    assert isinstance(scene, cl.Scene) and set(settings) >= {"gravity", "substeps", "iterations"}
    assert scene.residual() < 1e-9  # built at rest: params solved from (or given for) the pose
    solver = cl.Solver(scene, **settings)
    for _ in range(5):
        solver.step(1 / 60)
    assert np.all(np.isfinite(scene.positions))


def test_builders_work_without_a_registry(stdlib):
    """Called directly (no registry), a builder loads the standard library itself."""
    scene, _ = stdlib.scenes["chain"](n=5)
    assert scene.groups[0].constraint.name == "distance"


def test_chain_is_20_particles_pinned_at_the_top(stdlib):
    scene, settings = stdlib.scenes["chain"](registry=stdlib)
    assert scene.n == 20 and scene.inv_mass[0] == 0 and np.all(scene.inv_mass[1:] == 1)
    np.testing.assert_allclose(scene.groups[0].params["rest"], 1.0 / 19)
    assert settings["gravity"][1] == pytest.approx(-9.81)


def test_cloth_topology(stdlib):
    n = 6
    scene, _ = stdlib.scenes["cloth"](size=n, registry=stdlib)
    assert scene.n == n * n and np.flatnonzero(scene.inv_mass == 0).tolist() == [0, n - 1]
    grid, shear, bend = scene.groups
    assert len(grid) == 2 * n * (n - 1) and len(shear) == 2 * (n - 1) ** 2
    # every interior edge of the triangulation is a hinge: all edges minus the boundary
    assert len(bend) == 2 * n * (n - 1) + (n - 1) ** 2 - 4 * (n - 1)
    hinge = bend.indices
    assert len(np.unique(np.sort(hinge[:, :2], axis=1), axis=0)) == len(hinge)
    # the wings are on opposite faces: flat rest gives 0, not pi, for every hinge
    np.testing.assert_allclose(bend.constraint.error(scene.positions[hinge], rest=0.0), 0.0, atol=1e-12)


def test_cloth_with_strain_triangles(stdlib):
    scene, settings = stdlib.scenes["cloth"](size=4, stretch="strain", hanging=True, registry=stdlib)
    strain = scene.groups[0]
    assert strain.constraint.name == "strain_triangle" and len(strain) == 2 * 3 * 3
    np.testing.assert_allclose(scene.residual(), 0.0, atol=1e-12)
    solver = cl.Solver(scene, **settings)
    for _ in range(20):
        solver.step(1 / 60)
    assert np.all(np.isfinite(scene.positions)) and scene.residual() < 0.05


def test_softbody_lands_on_the_floor_and_keeps_its_volume(stdlib):
    scene, settings, hints = stdlib.scenes["softbody"](cells=2, registry=stdlib)
    edges, volumes, floor = scene.groups
    ((point, normal),) = hints.planes  # the floor drawn is the floor the plane constraints hold
    np.testing.assert_array_equal(normal, floor.params["normal"][0])
    assert point @ normal == floor.params["offset"][0] == 0.0
    assert len(volumes) == 6 * 2**3 and np.all(volumes.params["rest"] > 0)  # positively oriented
    assert len(floor) == scene.n and floor.constraint.kind == "inequality"
    solver = cl.Solver(scene, **settings)
    total = volumes.params["rest"].sum()
    lowest = []
    for _ in range(45):  # 0.75 s: it falls 0.6 m in 0.35 s, lands and bounces
        solver.step(1 / 60)
        lowest.append(scene.positions[:, 1].min())
    x = scene.positions
    assert min(lowest) > -1e-3 and min(lowest[20:25]) < 1e-3  # on the floor, never through it
    now = volumes.constraint.error(x[volumes.indices], rest=0.0).sum()
    assert now == pytest.approx(total, rel=0.05)


@pytest.mark.parametrize(
    "name,kwargs,match",
    [
        ("chain", {"n": 1}, "n must be an integer >= 2"),
        ("chain", {"length": -1.0}, "length must be a positive number"),
        ("chain", {"dim": 4}, "dim must be 2 or 3"),
        ("cloth", {"stretch": "rubber"}, "stretch must be 'distance' or 'strain'"),
        ("softbody", {"substeps": 0}, "substeps must be an integer >= 1"),
    ],
)
def test_bad_parameters_say_what_is_wrong(stdlib, name, kwargs, match):
    with pytest.raises(ValueError, match=match):
        stdlib.scenes[name](registry=stdlib, **kwargs)


def test_a_registry_without_the_constraints_is_named(stdlib):
    with pytest.raises(ValueError, match="needs the constraint.*dihedral"):
        stdlib.scenes["cloth"](registry={"distance": stdlib["distance"]})
