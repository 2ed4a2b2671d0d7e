"""The player's page without a browser: its data round-trip, its size, what it may contain."""

from __future__ import annotations

import html
import json
import re

import numpy as np
import pytest
from trajectories import STDLIB, replace

import constraint_lab as cl
from constraint_lab.reports import player


def _data(page: str) -> dict:
    """The JSON document inlined in a player page."""
    m = re.search(r'<script type="application/json" id="[^"]+">(.*?)</script>', page, re.S)
    assert m, "no data element"
    return json.loads(m.group(1))


def test_positions_and_indices_round_trip_as_float32(small_cloth):
    doc = player.encode(small_cloth)
    got = player.decode(doc)
    assert got.positions.dtype == np.float32
    np.testing.assert_array_equal(got.positions, small_cloth.positions.astype(np.float32))
    for g, idx in zip(small_cloth.groups, got.indices):
        np.testing.assert_array_equal(idx, g.indices)
    assert [g["name"] for g in doc["groups"]] == ["distance", "distance", "dihedral"]
    assert doc["pinned"] == [0, 7]


def test_violations_round_trip_within_the_code_resolution(small_cloth):
    doc = player.encode(small_cloth)
    got = player.decode(doc)
    vmax = max(np.nanmax(g.violation) for g in small_cloth.groups)
    floor = vmax * 10.0**-player.DECADES
    for g, v in zip(small_cloth.groups, got.violation):
        truth = np.abs(g.violation)
        above = truth > floor
        # 65533 levels over 12 decades: a relative step of 4.2e-4, half of it at most
        np.testing.assert_allclose(v[above], truth[above], rtol=2.2e-4)
        assert np.all(v[(truth > 0) & ~above] == pytest.approx(floor, rel=1e-9))
        assert np.all(v[truth == 0] == 0)


def test_violation_codes_keep_zero_nan_and_order():
    values = np.array([0.0, np.nan, 1e-20, 1e-9, 2e-9, 0.5, 1.0])
    codes, lo, hi = player.encode_violation(values)
    assert codes[0] == 0 and codes[1] == 65535 and codes[2] == 1  # zero, NaN, below the floor
    assert hi == pytest.approx(0.0) and lo == pytest.approx(-12.0)
    assert list(codes[2:]) == sorted(codes[2:])
    back = player.decode_violation(codes, lo, hi)
    assert back[0] == 0 and np.isnan(back[1])
    np.testing.assert_allclose(back[3:], values[3:], rtol=2.2e-4)
    # all zero: nothing to scale, still decodable
    codes, lo, hi = player.encode_violation(np.zeros(3))
    assert codes.tolist() == [0, 0, 0] and player.decode_violation(codes, lo, hi).tolist() == [0, 0, 0]


def _synthetic_cloth(size: int, frames: int) -> cl.Trajectory:
    """The standard cloth's particles and constraints with made-up motion and violations: the
    file's size depends on the shapes only, and simulating 32 x 32 takes 20 s."""
    traj = cl.simulate("cloth", frames=1, registry=STDLIB, params={"size": size})
    rng = np.random.default_rng(0)
    x = traj.positions + rng.normal(0, 0.01, (frames,) + traj.positions.shape[1:])
    groups = [replace(g, violation=10.0 ** rng.uniform(-9, -1, (frames, len(g.indices)))) for g in traj.groups]
    return replace(traj, times=np.arange(frames) / 60, positions=x, residual=rng.uniform(0, 1, frames), groups=groups)


def test_a_60_frame_32x32_cloth_fits_in_3_mb_whole():
    traj = _synthetic_cloth(32, 60)
    page = player.render(traj)
    doc = _data(page)
    assert len(page.encode()) < 3_000_000
    assert doc["frames"] == list(range(60)) and doc["note"] is None


def test_long_runs_keep_evenly_spaced_frames_and_say_so():
    traj = _synthetic_cloth(12, 400)
    page = player.render(traj, max_bytes=1_000_000)
    doc = _data(page)
    kept = doc["frames"]
    assert len(page.encode()) <= 1_000_000
    assert 2 < len(kept) < 400 and kept[0] == 0 and kept[-1] == 399
    gaps = np.diff(kept)
    assert gaps.max() - gaps.min() <= 1
    assert f"Showing {len(kept)} of 400 frames" in doc["note"]
    np.testing.assert_array_equal(player.decode(doc).positions, traj.positions[kept].astype(np.float32))
    assert doc["times"] == pytest.approx(traj.times[kept].tolist())


def test_the_page_is_self_contained(small_softbody):
    page = player.render(small_softbody)
    assert not re.search(r"https?://|//cdn|<link|<img|<iframe|\bsrc=", page), "the page must load nothing"
    assert "default-src 'none'" in page  # and the browser is told so: CSP forbids any fetch
    assert not re.search(r"\{\{[A-Z]+\}\}", page)  # every placeholder filled
    doc = _data(page)
    assert doc["planes"] == [{"point": [0.0, 0.0, 0.0], "normal": [0.0, 1.0, 0.0]}]
    assert doc["dim"] == 3 and doc["n"] == 27


def test_the_script_can_be_inlined_as_it_is():
    js = player._asset("player.js")
    assert "</" not in js and "<!--" not in js  # either would end or corrupt its <script> element


def test_settings_text_cannot_break_the_page(chain2d):
    traj = replace(
        chain2d,
        settings={"note": "</script><script>alert(1)</script> {{JS}}", "array": np.arange(3), "nan": float("nan")},
    )
    page = player.render(traj)
    assert page.count("</script>") == 2  # the data's and the player's, nothing from the settings
    doc = _data(page)
    assert doc["settings"] == {"note": "</script><script>alert(1)</script> {{JS}}", "array": [0, 1, 2], "nan": None}


def test_two_dimensional_scenes_keep_two_components(chain2d):
    doc = player.encode(chain2d)
    assert doc["dim"] == 2
    assert player.decode(doc).positions.shape == (20, 8, 2)


def test_color_range_and_scale_are_checked(chain2d):
    assert player.encode(chain2d, color_range=(1e-6, 1e-2), scale="linear")["color"] == {
        "scale": "linear",
        "range": [1e-6, 1e-2],
        "map": player._colormap(),
    }
    with pytest.raises(ValueError, match="scale must be 'log' or 'linear'"):
        player.encode(chain2d, scale="sqrt")
    with pytest.raises(ValueError, match="color_range"):
        player.encode(chain2d, color_range=(1.0, 0.5))


def test_bad_trajectories_are_one_sentence_and_write_nothing(chain2d, tmp_path):
    out = tmp_path / "run.html"
    out.write_text("old")
    x = chain2d.positions.copy()
    x[5, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"trajectory 'chain': positions are not finite at frame 5"):
        player.write(replace(chain2d, positions=x), out)
    bad = replace(chain2d.groups[0], indices=chain2d.groups[0].indices + 100)
    with pytest.raises(ValueError, match=r"group 'distance': indices out of range 0..7"):
        player.write(replace(chain2d, groups=[bad]), out)
    assert out.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["run.html"]


def test_write_is_atomic_and_complete(chain2d, tmp_path):
    out = tmp_path / "run.html"
    player.write(chain2d, out)
    page = out.read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.html"]


def test_notebook_html_is_the_same_player_in_an_iframe(chain2d):
    cell = player.notebook_html(chain2d)
    m = re.fullmatch(r'<iframe class="constraint-lab-player" [^>]*srcdoc="([^"]*)"></iframe>', cell)
    assert m
    inner = html.unescape(m.group(1))
    assert _data(inner) == _data(player.render(chain2d))
    # every cell its own document and id: several players live in one notebook
    ids = {
        re.search(r'class="clp" id="([^"]+)"', html.unescape(player.notebook_html(chain2d))).group(1) for _ in range(3)
    }
    assert len(ids) == 3


def test_the_assets_ship_as_package_data():
    """setup.py's package_data patterns cover every file the player reads (a wheel without
    them would render nothing)."""
    import ast
    import fnmatch
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    call = next(
        n
        for n in ast.walk(ast.parse((root / "setup.py").read_text()))
        if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup"
    )
    package_data = ast.literal_eval(next(k.value for k in call.keywords if k.arg == "package_data"))
    patterns = package_data["constraint_lab.reports"]
    assets = sorted(
        p.relative_to(root / "constraint_lab" / "reports").as_posix()
        for p in (root / "constraint_lab" / "reports" / "player_assets").iterdir()
    )
    assert {"player_assets/player.js", "player_assets/player.css", "player_assets/template.html"} <= set(assets)
    for asset in assets:
        assert any(fnmatch.fnmatch(asset, pat) for pat in patterns), f"{asset} would not ship in the wheel"


def test_trajectory_writes_and_shows_the_player(small_softbody, tmp_path):
    small_softbody.to_html(tmp_path / "s.html", color_range=(1e-8, 1e-2), scale="linear")
    doc = _data((tmp_path / "s.html").read_text(encoding="utf-8"))
    assert doc["color"]["range"] == [1e-8, 1e-2] and doc["color"]["scale"] == "linear"
    small_softbody.save(tmp_path / "t.HTML")  # by extension, as simulate --out does
    assert _data((tmp_path / "t.HTML").read_text(encoding="utf-8"))["name"] == "softbody"
    cell = small_softbody._repr_html_()
    assert cell.startswith('<iframe class="constraint-lab-player"')
    assert _data(html.unescape(cell)) == _data(player.render(small_softbody))


def test_simulate_out_html(tmp_path, monkeypatch, capsys):
    from constraint_lab.cli.main import main

    monkeypatch.chdir(tmp_path)
    assert main(["--no-entry-points", "simulate", "chain", "-p", "n=6", "--frames", "4", "--out", "run.html"]) == 0
    assert "wrote run.html" in capsys.readouterr().out
    doc = _data((tmp_path / "run.html").read_text(encoding="utf-8"))
    assert doc["name"] == "chain" and doc["n"] == 6 and len(doc["frames"]) == 4
    assert doc["settings"]["solver"]["substeps"] == 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.html"]
    # a folder that does not exist: one sentence, exit 2, before simulating
    assert main(["--no-entry-points", "simulate", "chain", "--out", "nowhere/run.html"]) == 2
    err = capsys.readouterr().err
    assert "nowhere" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_bare_scene_of_one_frame_still_makes_a_page():
    """No constraints, no hints, nothing to play: the page has particles and no colour scale
    to divide by zero."""
    traj = cl.simulate(cl.Scene(np.random.default_rng(1).normal(size=(5, 3))), frames=1)
    doc = _data(player.render(traj))
    assert doc["groups"] == [] and doc["frames"] == [0] and doc["planes"] == []
    assert doc["color"]["range"][1] > doc["color"]["range"][0] > 0
    np.testing.assert_array_equal(player.decode(doc).positions, traj.positions.astype(np.float32))


@pytest.mark.parametrize(
    "text",
    ["<!--", "-->", "a <!-- b --> c", "</script>", "</SCRIPT >", "<script>alert(1)</script>", "&amp; <b>", "\u2028"],
)
def test_text_that_html_would_read_is_escaped_and_the_data_still_parse(chain2d, text):
    """Issue 30: a scene param holding ``<!--`` was escaped as ``<\\!--``, which is not JSON:
    the page showed only an error.  Now ``<``, ``>`` and ``&`` are JSON escapes inside the
    data: the page parses back to the same document and holds no tag or comment of its own."""
    traj = replace(chain2d, name=f"chain{text}", settings={"params": {"label": text, "list": [text, {text: 1}]}})
    page = player.render(traj)
    body = page[page.index("<body>") :]
    assert "<!--" not in body and "-->" not in body.replace("--&gt;", "")
    assert page.count("</script>") == 2 and body.count("<script") == 2
    doc = _data(page)  # json.loads: valid JSON
    assert doc["settings"] == {"params": {"label": text, "list": [text, {text: 1}]}} and doc["name"] == f"chain{text}"
    assert doc == player.encode(traj)


def test_the_size_bound_holds_for_every_bound_the_first_and_last_frame_fit(recwarn):
    """The page is measured: at every bound from the smallest page of two frames up, it is
    at most that large, and keeps nearly as many frames as fit (each costs the same)."""
    traj = _synthetic_cloth(16, 120)
    two = len(player.render(traj, max_bytes=1).encode())  # two frames, whatever the bound
    whole = len(player.render(traj).encode())
    cost = (whole - two) / 118
    for bound in np.linspace(two, whole, 9).astype(int)[1:-1]:
        page = player.render(traj, max_bytes=int(bound))
        kept = _data(page)["frames"]
        assert len(page.encode()) <= bound
        assert len(kept) >= 2 + (bound - two) / cost - 3  # a frame's cost varies by a few bytes
    assert not [
        w for w in recwarn if w.category is cl.errors.OutputSizeWarning and "bound (max_bytes)" in str(w.message)
    ][1:]


def test_a_page_whose_first_and_last_frame_exceed_the_bound_says_how_large_it_is():
    """The fixed part (every particle, every constraint index) is larger than the bound: the
    page keeps two frames, and it and the warning give its real size (the banner used to
    claim 'under 3.0 MB' for a 14.4 MB file)."""
    traj = _synthetic_cloth(16, 120)
    with pytest.warns(cl.errors.OutputSizeWarning) as seen:
        page = player.render(traj, max_bytes=50_000)
    size = len(page.encode())
    doc = _data(page)
    assert len(doc["frames"]) == 2 and size > 50_000
    assert doc["note"].startswith(f"This file is {size / 1e6:.1f} MB, over the 0.1 MB it was to stay under")
    assert "under 0.1 MB; the full" not in page
    [warning] = seen
    assert str(warning.message).startswith(
        f"trajectory 'cloth': the player page is {size / 1e6:.1f} MB, over its 0.1 MB bound (max_bytes): even 2 of 120"
    )


def test_an_infinite_violation_is_the_top_of_the_scale_and_the_residual_flags_it(chain2d):
    """JSON has no inf: the residual is null beside a flag, the instance drawn at the top of
    the colour scale (not grey, which is a NaN instance), and NaN instances are counted."""
    codes, lo, hi = player.encode_violation(np.array([1e-3, np.inf, np.nan, 1.0]))
    assert codes[1] == codes[3] == codes.max(where=codes != 65535, initial=0) and codes[2] == 65535
    violation = chain2d.groups[0].violation.copy()
    violation[-1, 0], violation[-1, 1] = np.inf, np.nan
    residual = chain2d.residual.copy()
    residual[-1] = np.inf
    traj = replace(chain2d, residual=residual, groups=[replace(chain2d.groups[0], violation=violation)])
    doc = _data(player.render(traj))
    assert doc["residual"][-1] is None and doc["residual_infinite"][-1] is True
    assert not any(doc["residual_infinite"][:-1]) and None not in doc["residual"][:-1]
    assert doc["nonfinite"][-1] == 1 and doc["nonfinite"][0] == 0
    assert player.decode(doc).violation[0][-1, 0] == pytest.approx(10 ** doc["violation_code"]["log10_hi"])
