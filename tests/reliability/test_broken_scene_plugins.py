"""Broken scene builders under ``simulate``: exit 2 with one sentence naming the scene (and its
plugin), never a traceback, never a half-written output."""

from __future__ import annotations

import numpy as np
import pytest
from reliability_helpers import assert_clean, write_plugin

import constraint_lab as cl

SCENES = """
import sys
import numpy as np
import constraint_lab as cl

def line(n=3):
    return cl.Scene(np.c_[np.arange(float(n)), np.zeros(n)])

def raises(n=3):
    raise RuntimeError("scene not finished")

def not_a_scene(n=3):
    return 42

def nan_positions(n=3):
    s = line(n)
    s.positions[0, 0] = np.nan
    return s

def unknown_scheme(n=3):
    return line(n), {"scheme": "nope"}

def unknown_setting(n=3):
    return line(n), {"bogus_kw": 1}

def settings_not_a_dict(n=3):
    return line(n), 5

def exits(n=3):
    sys.exit(2)

def empty(n=3):
    return cl.Scene(np.zeros((0, 2)))

def no_parameters():
    return line(3)

@cl.hookimpl
def constraint_lab_scenes():
    return [raises, not_a_scene, nan_positions, unknown_scheme, unknown_setting,
            settings_not_a_dict, exits, empty, no_parameters]
"""

CASES = [
    ("raises", "scene 'raises' (", "could not be built: RuntimeError: scene not finished"),
    ("not_a_scene", "scene 'not_a_scene' (", "must return a cl.Scene or a (Scene, solver settings dict) pair, got int"),
    ("nan_positions", "scene 'nan_positions'", "positions contain NaN or inf"),
    ("unknown_scheme", "scene 'unknown_scheme'", "unknown scheme 'nope'"),
    ("unknown_setting", "scene 'unknown_setting'", "bogus_kw"),
    ("settings_not_a_dict", "scene 'settings_not_a_dict'", "must return a cl.Scene or a (Scene"),
    ("exits", "scene 'exits'", "SystemExit"),
    ("empty", "scene 'empty'", "a scene with no particles"),
]


@pytest.fixture
def scenes_plugin(tmp_path):
    return write_plugin(tmp_path, "bad_scenes", SCENES)


@pytest.mark.parametrize("scene, where, fragment", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("out", ["film.gif", "traj.npz"])
def test_broken_builders(cli, tmp_path, monkeypatch, scenes_plugin, scene, where, fragment, out):
    monkeypatch.chdir(tmp_path)
    result = cli("--no-entry-points", "--plugin", scenes_plugin, "simulate", scene, "--frames", "3", "--out", out)
    assert_clean(result, codes={2})
    assert where in result.err and fragment in result.err, result.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad_scenes.py"]


def test_param_for_a_builder_without_parameters(cli, scenes_plugin):
    result = cli("--no-entry-points", "--plugin", scenes_plugin, "simulate", "no_parameters", "--param", "n=4")
    assert_clean(result, codes={2})
    assert "scene 'no_parameters' has no parameter 'n' (its parameters: none)" in result.err


def test_shipped_scenes_reject_bad_parameters(cli):
    for line in (["cloth", "--param", "size=1"], ["chain", "--param", "n=-1"], ["chain", "--param", "n=abc"]):
        result = cli("--no-entry-points", "simulate", *line, "--frames", "2")
        assert_clean(result, codes={2})
        assert f"scene '{line[0]}'" in result.err


def test_empty_scene_through_the_api():
    scene = cl.Scene(np.zeros((0, 3)))
    solver = cl.Solver(scene, gravity=[0.0, -9.81, 0.0])
    solver.step(0.01)
    assert solver.project(2) == [0.0, 0.0] and scene.positions.shape == (0, 3)
