"""``cl.simulate`` and the :class:`cl.Trajectory` it returns: the library side of ``simulate``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

import constraint_lab as cl
from constraint_lab.cli.main import main

G = 9.81


def _falling(n=1, dim=2):
    return cl.Scene(np.zeros((n, dim)))


def test_free_fall_matches_symplectic_euler_in_closed_form():
    """One particle, no constraints: v_k = -g k h, x_k = -g h^2 k (k + 1) / 2 (semi-implicit Euler)."""
    h, frames = 0.01, 7
    traj = cl.simulate(_falling(), frames=frames, dt=h, gravity=[0.0, -G], substeps=1)
    k = np.arange(frames)
    np.testing.assert_allclose(traj.positions[:, 0, 1], -G * h * h * k * (k + 1) / 2, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(traj.positions[:, 0, 0], 0.0)
    np.testing.assert_allclose(traj.times, h * k)
    assert traj.name == "scene" and traj.dim == 2 and traj.groups == [] and np.all(traj.residual == 0)


def test_a_named_scene_equals_the_cli_npz(stdlib, tmp_path, monkeypatch):
    traj = cl.simulate("chain", frames=5, registry=stdlib)
    monkeypatch.chdir(tmp_path)
    assert main(["--no-entry-points", "simulate", "chain", "--frames", "5", "--out", "c.npz"]) == 0
    with np.load(tmp_path / "c.npz") as f:
        np.testing.assert_array_equal(f["positions"], traj.positions)
        np.testing.assert_array_equal(f["residual"], traj.residual)
        np.testing.assert_array_equal(f["edges"], traj.hints.edges)
        np.testing.assert_array_equal(f["violation_0"], traj.groups[0].violation)
        assert json.loads(str(f["groups"])) == [{"name": "distance", "kind": "equality", "arity": 2}]
        settings = json.loads(str(f["settings"]))
    assert settings["solver"] == traj.settings["solver"] and settings["backend"] == "numpy"
    initial, _ = stdlib.scenes["chain"](registry=stdlib)
    np.testing.assert_array_equal(traj.positions[0], initial.positions)
    assert traj.positions.dtype == np.float64 and traj.inv_mass.tolist() == initial.inv_mass.tolist()


def test_equality_violations_are_the_distance_errors_per_instance(stdlib):
    traj = cl.simulate("cloth", frames=4, registry=stdlib, params={"size": 4}, iterations=1)
    grid = traj.groups[0]
    assert (grid.name, grid.kind, grid.arity) == ("distance", "equality", 2)
    assert grid.violation.shape == (4, len(grid.indices))
    spacing = 1.0 / 3
    for f in range(4):  # grid links: rest length = the spacing; |C| = | |a - b| - rest |
        x = traj.positions[f]
        by_hand = np.abs(np.linalg.norm(x[grid.indices[:, 0]] - x[grid.indices[:, 1]], axis=1) - spacing)
        np.testing.assert_allclose(grid.violation[f], by_hand, atol=1e-12)
    # the residual is the largest violation of any instance, per frame
    worst = np.max([g.violation.max(axis=1) for g in traj.groups], axis=0)
    np.testing.assert_allclose(traj.residual, worst, rtol=1e-12, atol=1e-15)
    assert traj.residual[-1] > 1e-4  # it falls and stretches: the test can see a violation


def test_inequality_violation_is_the_depth_below_the_floor():
    """Below the floor y = 0 the violation is the depth; above it, zero."""
    reg = cl.load(plugins_dir=False, entry_points=False)
    scene = cl.Scene([[0.0, 0.5], [1.0, -0.25]], inv_mass=0.0)  # pinned: the poses stay put
    scene.add(reg["plane"], [[0], [1]], normal=[0.0, 1.0], offset=0.0)
    traj = cl.simulate(scene, frames=2, gravity=[0.0, -G])
    (floor,) = traj.groups
    assert floor.kind == "inequality"
    np.testing.assert_allclose(floor.violation, [[0.0, 0.25], [0.0, 0.25]])


def test_a_scene_object_is_simulated_on_a_copy():
    scene = _falling(3)
    before = scene.positions.copy()
    traj = cl.simulate(scene, frames=3, gravity=[0.0, -G])
    np.testing.assert_array_equal(scene.positions, before)  # the caller's scene is untouched
    assert traj.positions[-1, 0, 1] < 0


def test_solver_settings_override_the_builder(stdlib):
    traj = cl.simulate("chain", frames=2, registry=stdlib, substeps=3, scheme="jacobi", gradient="forward")
    assert traj.settings["solver"]["substeps"] == 3 and traj.settings["solver"]["scheme"] == "jacobi"
    assert traj.settings["solver"]["gradient"] == "forward" and traj.settings["scene"] == "chain"
    assert json.loads(json.dumps(traj.settings)) == traj.settings  # JSON-able as it is


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda reg: cl.simulate("rope", registry=reg), "unknown scene 'rope' (registered scenes: chain"),
        (
            lambda reg: cl.simulate("chain", registry=reg, params={"colour": 1}),
            "scene 'chain' has no parameter 'colour'",
        ),
        (lambda reg: cl.simulate("chain", registry=reg, params={"n": 1}), "could not be built: ValueError: n must be"),
        (
            lambda reg: cl.simulate("chain", registry=reg, scheme="sor"),
            "scene 'chain': bad solver settings: unknown scheme",
        ),
        (lambda reg: cl.simulate("chain", registry=reg, backend="abacus"), "scene 'chain': bad solver settings"),
        (lambda reg: cl.simulate("chain", frames=0, registry=reg), "frames must be an integer >= 1, got 0"),
        (lambda reg: cl.simulate("chain", frames=True, registry=reg), "frames must be an integer >= 1, got True"),
        (lambda reg: cl.simulate("chain", dt=float("nan"), registry=reg), "dt must be a positive number"),
        (lambda reg: cl.simulate("chain", dt=1j, registry=reg), "dt must be a positive number"),
        (lambda reg: cl.simulate("chain", dt="0.01", registry=reg), "dt must be a positive number"),
        (
            lambda reg: cl.simulate("chain", dt=1e-300, frames=2, registry=reg),
            "scene 'chain': solver dt must give substeps",
        ),
        (lambda reg: cl.simulate(42), "simulate needs a cl.Scene or a scene name, got int"),
        (lambda reg: cl.simulate(_falling(), params={"n": 2}), "params are for scene builders"),
        (lambda reg: cl.simulate(_falling(), hints={"planes": []}), "hints must be cl.DrawingHints, got dict"),
        (
            lambda reg: cl.simulate(_falling(), hints=cl.DrawingHints(planes=[((0, 0, 0), (0, 1, 0))])),
            "plane 0 is 3D in a 2D scene",
        ),
        (
            lambda reg: cl.simulate(_falling(), hints=cl.DrawingHints(edges=[[0, 1]])),
            "edges name particles outside 0..0",
        ),
    ],
)
def test_bad_input_is_a_scene_error(stdlib, call, message):
    with pytest.raises(cl.SceneError) as info:
        call(stdlib)
    assert message in str(info.value)
    assert isinstance(info.value, ValueError)  # still a ValueError for callers that catch that


def test_a_setting_the_solver_does_not_have_is_named(stdlib):
    with pytest.raises(cl.SceneError) as info:
        cl.simulate("chain", frames=2, registry=stdlib, iteration=3, colour="red")
    assert str(info.value).startswith(
        "scene 'chain': bad solver settings: the solver has no setting 'iteration', 'colour' "
        "(its settings: gradient, scheme, iterations, substeps,"
    )


def test_a_type_error_inside_the_solver_is_not_read_as_a_misspelt_setting(monkeypatch):
    """Only names are checked up front; a ``TypeError`` the solver raises is a bug of ours (or
    of a backend) and comes out as itself, not as "bad solver settings"."""
    from constraint_lab import simulation

    class Broken(cl.Solver):
        def __init__(self, scene, **settings):
            raise TypeError("a bug in the solver")

    monkeypatch.setattr(simulation, "Solver", Broken)
    with pytest.raises(TypeError, match="a bug in the solver"):
        cl.simulate(_falling(), frames=2, iterations=3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"planes": [((0, 0), (0, 0))]}, "normal non-zero"),
        ({"planes": [((0, 0), (0, 1, 0))]}, "vectors of one length 2 or 3"),
        ({"planes": [(0, 1, 2)]}, "must be a (point, normal) pair"),
        ({"planes": 5}, "must be a list of (point, normal) pairs"),
        ({"edges": [[0.5, 1.0]]}, "integer particle pairs shaped (m, 2)"),
        ({"edges": [0, 1, 2]}, "integer particle pairs shaped (m, 2)"),
    ],
)
def test_bad_drawing_hints_say_what_is_wrong(kwargs, message):
    with pytest.raises(cl.SceneError, match=None) as info:
        cl.DrawingHints(**kwargs)
    assert message in str(info.value)


HINTED = '''
import numpy as np
import constraint_lab as cl

def ledge(n=3):
    """Particles over a 2D floor y = -1, which only the hints say to draw."""
    return (cl.Scene(np.c_[np.arange(float(n)), np.zeros(n)]), {"gravity": [0.0, -9.81]},
            cl.DrawingHints(planes=[((0.0, -1.0), (0.0, 3.0))], edges=[[0, 1]]))

def wrong_hints(n=3):
    return cl.Scene(np.zeros((n, 2))), {}, "a floor"

@cl.hookimpl
def constraint_lab_scenes():
    return [ledge, wrong_hints]
'''


@pytest.fixture
def hinted(tmp_path):
    path = tmp_path / "hinted.py"
    path.write_text(HINTED)
    return cl.load(plugins=[str(path)], plugins_dir=False, entry_points=False)


def test_a_builder_returns_drawing_hints(hinted):
    traj = cl.simulate("ledge", frames=2, registry=hinted)
    ((point, normal),) = traj.hints.planes
    np.testing.assert_array_equal(point, [0.0, -1.0])
    np.testing.assert_array_equal(normal, [0.0, 1.0])  # unit length
    np.testing.assert_array_equal(traj.hints.edges, [[0, 1]])
    with pytest.raises(
        cl.SceneError,
        match=r"scene 'wrong_hints' \(.*hinted.py\): the builder's third item "
        "must be cl.DrawingHints or None, got str",
    ):
        cl.simulate("wrong_hints", registry=hinted)


def _grey(image: Image.Image, lo: int, hi: int) -> int:
    """Pixels of a neutral grey between ``lo`` and ``hi`` (the floor; lines and dots are blue,
    pins red, labels black)."""
    rgb = np.asarray(image.convert("RGB")).reshape(-1, 3).astype(int)
    neutral = (rgb[:, 0] == rgb[:, 1]) & (rgb[:, 1] == rgb[:, 2])
    return int(np.sum(neutral & (rgb[:, 0] >= lo) & (rgb[:, 0] <= hi)))


FLOOR_FILL, FLOOR_LINE = (200, 250), (120, 160)  # the light 3D floor, the darker 2D floor line


def test_pictures_draw_the_hints_not_the_constraint_names(stdlib, hinted, tmp_path):
    soft = cl.simulate("softbody", frames=40, registry=stdlib, params={"cells": 1})
    soft.to_png(tmp_path / "floor.png")
    bare = cl.simulate("softbody", frames=40, registry=stdlib, params={"cells": 1}, hints=cl.DrawingHints())
    bare.to_png(tmp_path / "bare.png")
    with Image.open(tmp_path / "floor.png") as floor, Image.open(tmp_path / "bare.png") as no_floor:
        assert _grey(floor, *FLOOR_FILL) > 5 * _grey(no_floor, *FLOOR_FILL)  # frames have a grey rim too
    cl.simulate("ledge", frames=2, registry=hinted).to_png(tmp_path / "ledge.png")
    cl.simulate("ledge", frames=2, registry=hinted, hints=cl.DrawingHints()).to_png(tmp_path / "bare.png")
    with Image.open(tmp_path / "ledge.png") as ledge, Image.open(tmp_path / "bare.png") as no_line:
        assert _grey(ledge, *FLOOR_LINE) > 5 * _grey(no_line, *FLOOR_LINE)  # text is grey-edged too


def test_writers_are_atomic_and_pick_the_format(stdlib, tmp_path):
    traj = cl.simulate("chain", frames=3, registry=stdlib)
    traj.save(tmp_path / "a.gif")
    traj.to_gif(tmp_path / "b.gif")
    traj.to_npz(tmp_path / "c.data")  # to_npz writes exactly the path given
    traj.save(tmp_path / "d.PNG")
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames == 3
    with Image.open(tmp_path / "d.PNG") as png:
        assert png.format == "PNG"
    with np.load(tmp_path / "c.data") as f:
        np.testing.assert_array_equal(f["positions"], traj.positions)
    assert (tmp_path / "a.gif").read_bytes() == (tmp_path / "b.gif").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "b.gif", "c.data", "d.PNG"]
    with pytest.raises(OSError):
        traj.to_png(tmp_path / "missing" / "x.png")
    with pytest.raises(cl.SceneError, match="the extension must be one of .npz, .gif, .png, .html"):
        traj.save(tmp_path / "x.mp4")
    assert not (tmp_path / "missing").exists() and len(list(tmp_path.iterdir())) == 4


def test_repr_is_short(stdlib):
    traj = cl.simulate("chain", frames=2, registry=stdlib)
    assert repr(traj) == "<Trajectory 'chain': 2 frames, 20 particles in 2D (distance x19)>"
