"""``constraint-lab simulate``: trajectories, animations, filmstrips and its failures."""

from __future__ import annotations

import io
import json
import sys
import textwrap

import numpy as np
import pytest
from PIL import Image

import constraint_lab as cl
from constraint_lab.cli.main import main


@pytest.fixture
def cli(tmp_path, monkeypatch, capsys):
    """Run the CLI in an empty folder (no ./plugins) -> (exit code, stdout, stderr)."""
    monkeypatch.chdir(tmp_path)

    def run(*argv):
        code = main(["--no-entry-points", *argv])
        out, err = capsys.readouterr()
        return code, out, err

    return run


def _no_traceback(err):
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_npz_holds_the_trajectory_and_settings(cli, tmp_path, stdlib):
    code, out, err = cli("simulate", "chain", "--frames", "5", "--out", "chain.npz")
    assert code == 0, err
    assert "chain: 20 particles in 2D" in out and "wrote chain.npz" in out
    with np.load(tmp_path / "chain.npz") as f:
        positions, times, residual, edges = f["positions"], f["time"], f["residual"], f["edges"]
        settings = json.loads(str(f["settings"]))
        inv_mass = f["inv_mass"]
    assert positions.shape == (5, 20, 2) and np.all(np.isfinite(positions))
    initial, _ = stdlib.scenes["chain"](registry=stdlib)
    np.testing.assert_array_equal(positions[0], initial.positions)  # frame 0: the initial pose
    assert np.all(positions[-1, 1:, 1] < 0)  # then it falls
    np.testing.assert_allclose(times, np.arange(5) / 60)
    assert residual.shape == (5,) and edges.shape == (19, 2) and inv_mass[0] == 0
    assert settings["scene"] == "chain" and settings["frames"] == 5
    assert settings["dt"] == pytest.approx(1 / 60)
    assert settings["solver"] == {
        "gradient": "central",
        "scheme": "colored",
        "iterations": 1,
        "substeps": 10,
        "gravity": [0.0, -9.81],
        "damping": 0.0,
    }
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chain.npz"]  # no temp file left


def test_flags_and_params_override_the_scene(cli, tmp_path):
    code, _, err = cli(
        "simulate",
        "cloth",
        "-p",
        "size=4",
        "--param",
        "stretch='strain'",
        "--frames",
        "3",
        "--dt",
        "0.01",
        "--substeps",
        "2",
        "--iterations",
        "3",
        "--gradient",
        "symbolic",
        "--scheme",
        "jacobi",
        "--out",
        "c.npz",
    )
    assert code == 0, err
    with np.load(tmp_path / "c.npz") as f:
        settings = json.loads(str(f["settings"]))
        assert f["positions"].shape == (3, 16, 3)
    assert settings["params"] == {"size": 4, "stretch": "strain"}
    assert settings["solver"]["substeps"] == 2 and settings["solver"]["iterations"] == 3
    assert settings["solver"]["gradient"] == "symbolic" and settings["solver"]["scheme"] == "jacobi"
    assert settings["dt"] == 0.01


def test_gif_is_a_real_animation(cli, tmp_path):
    code, _, err = cli("simulate", "cloth", "-p", "size=4", "--frames", "4", "--out", "cloth.gif")
    assert code == 0, err
    with Image.open(tmp_path / "cloth.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames == 4
        assert gif.info.get("duration", 0) >= 20 and gif.info.get("loop") == 0
        first = np.asarray(gif.convert("RGB"))
        gif.seek(3)
        last = np.asarray(gif.convert("RGB"))
    assert not np.array_equal(first, last)  # the cloth moved


def test_png_is_a_filmstrip(cli, tmp_path):
    code, _, err = cli("simulate", "softbody", "-p", "cells=1", "--frames", "8", "--out", "soft.png")
    assert code == 0, err
    with Image.open(tmp_path / "soft.png") as png:
        assert png.format == "PNG" and png.width > 4 * png.height  # six panels side by side


def test_without_out_it_only_reports(cli, tmp_path):
    code, out, _ = cli("simulate", "pendulum", "--frames", "3")
    assert code == 0 and "pendulum: 2 particles" in out and "wrote" not in out
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv,message",
    [
        (["simulate", "rope"], "unknown scene 'rope' (registered scenes: chain, cloth, pendulum, softbody)"),
        (["simulate", "chain", "-p", "colour=red"], "scene 'chain' has no parameter 'colour'"),
        (["simulate", "chain", "-p", "n"], "--param needs NAME=VALUE"),
        (["simulate", "chain", "-p", "n=1"], "could not be built: ValueError: n must be an integer >= 2"),
        (["simulate", "chain", "--out", "x.mp4"], "the extension must be one of .npz, .gif, .png, .html"),
        (["simulate", "chain", "--out", "missing/x.npz"], "the folder missing does not exist"),
        (["simulate", "chain", "--frames", "0"], "--frames"),
        (["simulate", "chain", "--dt", "-1"], "--dt"),
        (["simulate", "chain", "--gradient", "magic"], "--gradient"),
        (["simulate", "chain", "--scheme", "sor"], "--scheme"),
    ],
)
def test_bad_input_is_one_sentence_and_exit_2(cli, tmp_path, argv, message):
    code, out, err = cli(*argv)
    assert code == 2
    assert message in err
    _no_traceback(err)
    assert list(tmp_path.iterdir()) == []


def test_a_broken_scene_plugin_is_exit_2_naming_it(cli, tmp_path):
    plugin = tmp_path / "scenes_mine.py"
    plugin.write_text(
        textwrap.dedent("""
        import constraint_lab as cl

        def junk():
            '''Returns something that is not a scene.'''
            return 42

        def boom(size=3):
            '''Raises.'''
            raise RuntimeError("no luck")

        @cl.hookimpl
        def constraint_lab_scenes():
            return [junk, boom]
    """)
    )
    code, _, err = cli("--plugin", str(plugin), "simulate", "junk")
    assert code == 2 and "scene 'junk'" in err and "must return a cl.Scene" in err and "scenes_mine.py" in err
    _no_traceback(err)
    code, _, err = cli("--plugin", str(plugin), "simulate", "boom", "-p", "size=2")
    assert code == 2 and "scene 'boom'" in err and "RuntimeError: no luck" in err
    _no_traceback(err)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_only_on_a_terminal(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for stream, shown in ((io.StringIO(), False), (_Terminal(), True)):
        monkeypatch.setattr(sys, "stderr", stream)
        monkeypatch.setattr(sys, "stdout", io.StringIO())
        assert main(["--no-entry-points", "simulate", "chain", "--frames", "4"]) == 0
        assert ("frames" in stream.getvalue()) is shown


def test_list_shows_the_scenes(cli):
    code, out, _ = cli("list", "--json")
    scenes = {s["name"]: s for s in json.loads(out)["scenes"]}
    assert {"chain", "pendulum", "cloth", "softbody"} <= set(scenes)
    assert scenes["chain"]["doc"].startswith("A hanging chain")


MEMORY = "more than the memory limit of"


@pytest.mark.parametrize(
    "argv,message",
    [
        (
            ["--frames", "100000000000"],
            "recording 100000000000 frames of 20 particles in 2D and 19 constraint instances needs 48.8 TB, ",
        ),
        (["--frames", "9" * 30], f"recording {'9' * 30} frames of 20 particles"),
        (
            ["--frames", "1000", "--memory-limit", "64K"],
            "needs 488000 bytes, more than the memory limit of 65536 bytes (the limit given)",
        ),
        (
            ["--substeps", "100000000000000000000000"],
            "--substeps must be between 1 and 10000, got 100000000000000000000000",
        ),
        (["--substeps", "1e23"], "--substeps must be an integer, got '1e23'"),
        (["--substeps", "10001"], "--substeps must be between 1 and 10000"),
        (["--iterations", "10000001"], "--iterations must be between 1 and 10000000"),
        (["--memory-limit", "lots"], "--memory-limit must be a size such as 2G, 500M or 1000000 (bytes), got 'lots'"),
        (["--memory-limit", "0"], "--memory-limit must be a size"),
    ],
    ids=[
        "1e11-frames",
        "30-digit-frames",
        "memory-limit",
        "1e23-substeps",
        "float-substeps",
        "substeps",
        "iterations",
        "bad-size",
        "zero-size",
    ],
)
def test_runs_beyond_the_limits_are_refused_before_anything_runs(cli, tmp_path, argv, message):
    """``--frames 1e11`` was a MemoryError, a 30-digit count "maximum allowed dimension
    exceeded", both exit 4; ``--substeps 1e23`` ran forever.  Each is one sentence, exit 2,
    stating the size or the bound, and nothing is written."""
    code, out, err = cli("simulate", "chain", *argv, "--out", "x.npz")
    assert code == 2 and message in err, err
    _no_traceback(err)
    assert list(tmp_path.iterdir()) == []
    if "frames of" in message and "limit given" not in message:
        assert "(half of this machine's " in err and "raise the limit (--memory-limit, memory_limit=)" in err


def test_the_memory_limit_can_be_raised_and_sizes_read_as_binary_units(cli, tmp_path):
    from constraint_lab.cli.commands.simulate import byte_size

    assert [byte_size(t) for t in ("1000", "64K", "1.5G", "512MiB", "2gb", " 3 M ")] == [
        1000,
        65536,
        3 * 2**29,
        2**29,
        2 * 2**30,
        3 * 2**20,
    ]
    code, _, err = cli("simulate", "chain", "--frames", "1000", "--memory-limit", "1M", "--out", "x.npz")
    assert code == 0, err


def test_the_default_memory_limit_is_half_the_machine_s(monkeypatch):
    import constraint_lab.simulation as sim

    monkeypatch.setattr(sim, "machine_memory", lambda: 8 * 10**9)
    assert sim.default_memory_limit() == (4 * 10**9, "half of this machine's 8 GB")
    monkeypatch.setattr(sim, "machine_memory", lambda: None)
    assert sim.default_memory_limit()[0] == sim.FALLBACK_MEMORY_LIMIT == 4 * 1024**3
    scene = cl.Scene(np.zeros((10, 3)))
    assert sim.recording_bytes(7, scene) == 8 * 7 * (10 * 3 + 0 + 2)
    with pytest.raises(cl.SceneError, match=r"^scene: recording 7 frames of 10 particles in 3D and 0 constraint"):
        cl.simulate(scene, frames=7, memory_limit=100)
    assert cl.simulate(scene, frames=7, memory_limit=sim.recording_bytes(7, scene)).positions.shape == (7, 10, 3)


def test_solver_substeps_and_iterations_are_bounded_wherever_they_come_from():
    scene = cl.Scene(np.zeros((2, 2)))
    for kw, message in (
        ({"substeps": 10**23}, "solver substeps must be at most 10000, got 100000000000000000000000"),
        ({"iterations": 10_000_001}, "solver iterations must be at most 10000000, got 10000001"),
    ):
        with pytest.raises(cl.SceneError, match=message):
            cl.Solver(scene, **kw)
        with pytest.raises(cl.SceneError, match=f"scene: bad solver settings: {message}"):
            cl.simulate(scene, frames=2, **kw)
    with pytest.raises(cl.SceneError, match="solver iterations must be at most 10000000"):
        cl.Solver(scene).project(iterations=10**9)
    assert cl.Solver(scene, substeps=10_000, iterations=10_000_000).substeps == 10_000
