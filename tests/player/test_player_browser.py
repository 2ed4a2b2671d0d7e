"""The player in a real browser: headless Chromium, networking off, one browser for all.

Each test writes a page, opens it, and judges from screenshots and the page's own state what
a user would see.  Skipped, with the reason, where there is no Chromium (see conftest.py).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from trajectories import run_scene

from constraint_lab.cli.main import main
from constraint_lab.reports import player

P = "document.querySelector('.clp').clPlayer"
BACKGROUND = np.array([0x15, 0x17, 0x1C])


def _canvas(page, img, frame_selector: str = "") -> np.ndarray:
    """The pixels of the player's canvas (inside the iframe ``frame_selector`` if given)."""
    if frame_selector:
        js = (
            f"(() => {{ const f = document.querySelector({frame_selector!r}); const o = f.getBoundingClientRect();"
            f" const r = f.contentDocument.querySelector('canvas').getBoundingClientRect();"
            f" return [o.left + r.left, o.top + r.top, r.width, r.height]; }})()"
        )
    else:
        js = (
            "(() => { const r = document.querySelector('canvas').getBoundingClientRect(); "
            "return [r.left, r.top, r.width, r.height]; })()"
        )
    x, y, w, h = (int(round(v)) for v in page.evaluate(js))
    return np.asarray(img)[y : y + h, x : x + w].astype(int)


def _drawn(pixels: np.ndarray) -> float:
    """Fraction of the canvas that is not background."""
    return float((np.abs(pixels - BACKGROUND).sum(axis=-1) > 40).mean())


def _screenshot_at(page, frame: str):
    """A screenshot of the paused player showing ``frame``, a JS expression over the player
    ``p`` (``"0"``, ``"p.m - 1"``), taken after the page has painted it."""
    page.evaluate(f"(p => {{ p.pause(); p.seek({frame}); p.draw(); }})({P})")
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    return page.screenshot()


def _open(browser, path):
    page = browser.open(path)
    page.wait_for(f"document.querySelector('.clp') && {P} && {P}.drawCount > 0")
    return page


@pytest.mark.parametrize(
    "scene, fixture, param", [("cloth", "small_cloth", "size=8"), ("softbody", "small_softbody", "cells=2")]
)
def test_loads_offline_draws_and_plays(browser, tmp_path, scene, fixture, param, request):
    """``constraint-lab simulate SCENE --out run.html``, opened with networking off."""
    path = tmp_path / f"{scene}.html"
    assert (
        main(
            [
                "--no-entry-points",
                "--plugins-dir",
                str(tmp_path),
                "simulate",
                scene,
                "-p",
                param,
                "--frames",
                "30",
                "--out",
                str(path),
            ]
        )
        == 0
    )
    traj = request.getfixturevalue(fixture)  # the same run, from Python
    page = _open(browser, path)
    try:
        # it plays: the frame advances by itself ...
        first_frame = page.evaluate(f"{P}.frame")
        page.wait_for(f"{P}.frame !== {first_frame} && {P}.playing")
        # ... and two moments look different.  The moments are chosen (paused, drawn) rather
        # than caught in flight: on a loaded machine two screenshots of a playing page can
        # show one and the same composited frame.
        a = _canvas(page, _screenshot_at(page, "0"))
        b = _canvas(page, _screenshot_at(page, "p.m - 1"))
        assert _drawn(a) > 0.01 and _drawn(b) > 0.01, "the canvas is blank"
        assert len(np.unique(a.reshape(-1, 3), axis=0)) > 50, "a scene has edges, markers, a colour map"
        changed = float((np.abs(a - b).sum(axis=-1) > 40).mean())
        assert changed > 0.002, "two moments of the animation look the same"

        # what the page decoded is what Python encoded
        doc = player.encode(traj)
        got = player.decode(doc)
        frame = page.evaluate(f"{P}.pause(); {P}.seek(7); {P}.draw(); {P}.frame")
        js_x = np.array(
            page.evaluate(
                f"Array.from({P}.positions.subarray({7 * traj.positions[0].size}, {8 * traj.positions[0].size}))"
            )
        )
        np.testing.assert_array_equal(js_x, got.positions[frame].reshape(-1))
        js_now = page.evaluate(f"{P}.groups.map(g => g.now)")
        np.testing.assert_allclose(js_now, [float(np.nanmax(v[frame])) for v in got.violation], rtol=1e-12)

        # the legend: one entry per group, groups of one constraint numbered in scene order
        names = [g.name for g in traj.groups]
        expected = [f"{n} #{names[: i + 1].count(n)}" if names.count(n) > 1 else n for i, n in enumerate(names)]
        shown = page.evaluate(
            "Array.from(document.querySelectorAll('.clp-side label'))"
            ".filter(l => l.querySelector('.clp-group-max'))"
            ".map(l => l.querySelector('span').firstChild.textContent.trim())"
        )
        assert shown == expected and len(set(shown)) == len(shown)

        assert page.requests() == [path.resolve().as_uri()], "the page requested something besides itself"
        assert page.console_errors() == []
    finally:
        page.close()


def test_the_camera_orbits_and_zooms(browser, tmp_path, small_softbody):
    path = tmp_path / "softbody.html"
    player.write(small_softbody, path)
    page = _open(browser, path)
    try:
        page.evaluate(f"{P}.pause(); {P}.seek(0); 1")
        time.sleep(0.1)
        before = _canvas(page, page.screenshot())
        x, y = 300, 300
        page.send(
            "Input.dispatchMouseEvent", {"type": "mousePressed", "x": x, "y": y, "button": "left", "clickCount": 1}
        )
        for step in range(1, 6):
            page.send(
                "Input.dispatchMouseEvent",
                {"type": "mouseMoved", "x": x + 30 * step, "y": y, "button": "left", "buttons": 1},
            )
        page.send(
            "Input.dispatchMouseEvent",
            {"type": "mouseReleased", "x": x + 150, "y": y, "button": "left", "clickCount": 1},
        )
        dist = page.evaluate(f"{P}.cam.dist")
        page.send("Input.dispatchMouseEvent", {"type": "mouseWheel", "x": x, "y": y, "deltaX": 0, "deltaY": 300})
        page.wait_for(f"{P}.cam.dist > {dist} * 1.2")
        time.sleep(0.1)
        after = _canvas(page, page.screenshot())
        assert page.evaluate(f"{P}.cam.yaw") == pytest.approx(np.radians(30) - 150 * 0.008)
        assert page.evaluate(f"{P}.frame") == 0, "paused: only the camera moved"
        assert float((np.abs(before - after).sum(axis=-1) > 40).mean()) > 0.01
        assert page.console_errors() == []
    finally:
        page.close()


def _heat(pixels: np.ndarray, colormap: np.ndarray) -> tuple[float, int]:
    """Mean colour-map position (0 blue, 1 red) of the pixels drawn in a colour-map colour."""
    flat = pixels.reshape(-1, 3)
    flat = flat[np.abs(flat - BACKGROUND).sum(axis=-1) > 40]
    dist = np.abs(flat[:, None, :] - colormap[None, :, :]).sum(axis=-1)
    nearest, close = dist.argmin(axis=1), dist.min(axis=1) < 12
    return float(nearest[close].mean() / (len(colormap) - 1)), int(close.sum())


def test_violation_colours_follow_the_stiffness(browser, tmp_path):
    """The same cloth, soft and stiff, on one colour scale: the soft one looks hotter."""
    pages, heat = [], {}
    for label, compliance in (("stiff", 0.0), ("soft", 1e-2)):
        traj = run_scene("cloth", frames=25, size=8, compliance=compliance, bending_compliance=None)
        path = tmp_path / f"{label}.html"
        player.write(traj, path, color_range=(1e-6, 1e-1))
        page = _open(browser, path)
        pages.append(page)
        page.evaluate(f"{P}.pause(); {P}.seek(24); {P}.draw(); 1")
        time.sleep(0.1)
        colormap = np.array(player.encode(traj)["color"]["map"])
        heat[label], count = _heat(_canvas(page, page.screenshot()), colormap)
        assert count > 300, f"{label}: too few pixels in colour-map colours to judge"
        worst = max(float(np.nanmax(g.violation[24])) for g in traj.groups)
        assert page.evaluate(f"Math.max(...{P}.groups.map(g => g.now))") == pytest.approx(worst, rel=3e-4)
    try:
        assert heat["soft"] > heat["stiff"] + 0.15, heat
        for page in pages:
            assert page.console_errors() == []
    finally:
        for page in pages:
            page.close()


def test_several_notebook_players_share_a_page(browser, tmp_path, chain2d, small_cloth):
    cells = "".join(
        f"<div style='height:420px'>{player.notebook_html(t, height=400)}</div>" for t in (chain2d, small_cloth)
    )
    path = tmp_path / "notebook.html"
    path.write_text(
        f"<!DOCTYPE html><html><body style='margin:0;background:#fff'>{cells}</body></html>", encoding="utf-8"
    )
    page = browser.open(path, height=860)
    try:
        for i in range(2):
            page.wait_for(
                f"document.querySelectorAll('iframe')[{i}].contentDocument.querySelector('.clp').clPlayer.drawCount > 0"
            )
        time.sleep(0.2)
        img = page.screenshot()
        names = page.evaluate(
            "[...document.querySelectorAll('iframe')].map("
            "f => f.contentDocument.querySelector('.clp').clPlayer.data.name)"
        )
        assert names == ["chain", "cloth"]
        for i in range(2):
            assert _drawn(_canvas(page, img, f"div:nth-child({i + 1}) iframe")) > 0.003, f"player {i + 1} is blank"
        assert page.requests() == [path.resolve().as_uri()]
        assert page.console_errors() == []
    finally:
        page.close()
