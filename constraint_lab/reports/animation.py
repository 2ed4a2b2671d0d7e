"""Pictures of a simulation: the GIF animation and the PNG filmstrip of a
:class:`~constraint_lab.Trajectory` (matplotlib's object API and Agg: no pyplot
state, no global backend switch, safe from any program).

``simulation`` sits above ``reports`` and calls these writers; what they read of a trajectory
is the :class:`Film` protocol, so this module needs nothing from the layer above.

What is drawn comes from the trajectory, never from constraint names: its
:class:`~constraint_lab.simulation.DrawingHints` give the particle pairs drawn as lines
(``edges``) and the planes drawn as a grey floor (``planes``); pinned particles
(``inv_mass == 0``) are red squares.  3D scenes are seen through a fixed camera,
:func:`view`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..text import PLAIN_TEXT, printable

Progress = Callable[[int, int, str], None]


class Film(Protocol):
    """What the pictures read of a trajectory (a :class:`~constraint_lab.Trajectory` is one).

    Read-only members, so a frozen dataclass satisfies it: ``times`` ``(F,)``, ``positions``
    ``(F, n, d)``, ``inv_mass`` ``(n,)``, ``hints`` the resolved drawing hints (``.edges``
    ``(m, 2)``, ``.planes`` ``[(point, normal), ...]``), ``settings`` the solver's substeps
    and iterations for the title and ``dt`` for the frame delay.
    """

    @property
    def name(self) -> str: ...
    @property
    def times(self) -> np.ndarray: ...
    @property
    def positions(self) -> np.ndarray: ...
    @property
    def inv_mass(self) -> np.ndarray: ...
    @property
    def hints(self) -> Any: ...
    @property
    def settings(self) -> Mapping[str, Any]: ...


FILMSTRIP_PANELS = 6
VIEW_AZIMUTH, VIEW_ELEVATION = math.radians(30.0), math.radians(20.0)  # how 3D scenes are seen
GIF_MIN_DELAY_MS = 20  # browsers play shorter GIF frame delays at 100 ms
GIF_COLORS = 64


def view(points: np.ndarray) -> np.ndarray:
    """Screen coordinates ``(..., 2)`` of ``points`` ``(..., d)``: 2D as it is; 3D seen from
    30 degrees round the y axis and 20 degrees above (y stays up)."""
    if points.shape[-1] == 2:
        return points
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    ca, sa = math.cos(VIEW_AZIMUTH), math.sin(VIEW_AZIMUTH)
    ce, se = math.cos(VIEW_ELEVATION), math.sin(VIEW_ELEVATION)
    u = ca * x + sa * z
    toward = -sa * x + ca * z  # depth, towards the viewer
    return np.stack([u, ce * y - se * toward], axis=-1)


def plane_outline(point: np.ndarray, normal: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A square of the plane through ``point`` with ``normal`` around the box ``lo``-``hi``
    (the trajectory's bounds): ``(4, 3)`` corners in 3D, ``(2, 2)`` line ends in 2D."""
    normal = normal / np.linalg.norm(normal)
    offset = float(point @ normal)
    centre = 0.5 * (lo + hi)
    centre = centre - (centre @ normal - offset) * normal
    half = 0.75 * float(np.max(hi - lo)) + 1e-9
    if len(normal) == 2:
        t = np.array([-normal[1], normal[0]])
        return np.array([centre - half * t, centre + half * t])
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    t1 = np.cross(normal, helper)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(normal, t1)
    return np.array([centre + half * (s1 * t1 + s2 * t2) for s1, s2 in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


class Painter:
    """Draws frames of a trajectory on one matplotlib figure of ``panels`` side-by-side axes."""

    def __init__(self, traj: Film, panels: int = 1):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Polygon

        positions = traj.positions
        self.screen = view(positions)
        self.edges = traj.hints.edges
        flat_world = positions.reshape(-1, positions.shape[-1])
        lo, hi = flat_world.min(axis=0), flat_world.max(axis=0)
        outlines = [view(plane_outline(p, n, lo, hi)) for p, n in traj.hints.planes]
        flat = self.screen.reshape(-1, 2)
        slo, shi = flat.min(axis=0), flat.max(axis=0)
        span = float(np.max(shi - slo)) or 1.0
        centre = 0.5 * (slo + shi)
        lim = np.array([centre - 0.55 * span, centre + 0.55 * span])
        if outlines:  # keep the floor in view, just below the body
            lim[0, 1] = min(lim[0, 1], max(float(np.min([o[:, 1].min() for o in outlines])), slo[1] - 0.1 * span))
        self.fig = Figure(figsize=(3.2 * panels, 3.4), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        self.fig.suptitle(printable(title(traj)), fontsize=9, **PLAIN_TEXT)  # a name is never math markup
        self.fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.9, wspace=0.06)
        self.axes, self.lines, self.dots, self.labels = [], [], [], []
        pinned = traj.inv_mass == 0
        for p in range(panels):
            ax = self.fig.add_subplot(1, panels, p + 1)
            ax.set_xlim(float(lim[0, 0]), float(lim[1, 0]))
            ax.set_ylim(float(lim[0, 1]), float(lim[1, 1]))
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            for outline in outlines:
                if len(outline) == 2:
                    ax.plot(outline[:, 0], outline[:, 1], color="0.55", lw=1.5)
                else:
                    ax.add_patch(Polygon(outline, closed=True, color="0.88", zorder=0))
            lines = LineCollection([], colors="tab:blue", linewidths=0.8)
            ax.add_collection(lines)
            dots = ax.scatter([], [], s=6, c="tab:blue", zorder=3)
            if pinned.any():
                pins = self.screen[0, pinned]
                ax.scatter(pins[:, 0], pins[:, 1], s=24, c="tab:red", marker="s", zorder=4)
            self.axes.append(ax)
            self.lines.append(lines)
            self.dots.append(dots)
            self.labels.append(ax.text(0.03, 0.95, "", transform=ax.transAxes, fontsize=8, va="top"))

    def draw(self, frame: int, panel: int, label: str) -> None:
        s = self.screen[frame]
        self.lines[panel].set_segments(s[self.edges] if len(self.edges) else [])
        self.dots[panel].set_offsets(s)
        self.labels[panel].set_text(label)

    def rgb(self):
        """The current canvas as a Pillow image."""
        from PIL import Image

        self.canvas.draw()
        return Image.fromarray(np.asarray(self.canvas.buffer_rgba())[..., :3])


def title(traj: Film) -> str:
    """``NAME  (S substeps x I it.)`` from the trajectory's solver settings."""
    solver = traj.settings.get("solver", {})
    return f"{traj.name}  ({solver.get('substeps', '?')} substeps x {solver.get('iterations', '?')} it.)"


def gif_delay_ms(dt: float) -> int:
    """A GIF frame delay for steps of ``dt`` seconds: GIF counts in 10 ms units, and browsers
    play delays below 20 ms at 100 ms."""
    return max(GIF_MIN_DELAY_MS, int(round(1000.0 * dt / 10.0)) * 10)


def write_gif(traj: Film, path: str | Path, progress: Progress | None = None) -> None:
    """Write the looping animation, one GIF frame per trajectory frame, to ``path`` (not
    atomic by itself: :meth:`Trajectory.to_gif` passes a temporary path)."""
    painter = Painter(traj)
    images = []
    n = len(traj.times)
    for i in range(n):
        painter.draw(i, 0, f"t = {traj.times[i]:.2f} s")
        images.append(painter.rgb().quantize(colors=GIF_COLORS))
        if progress is not None:
            progress(i + 1, n, "drawing")
    dt = float(traj.settings.get("dt", traj.times[1] - traj.times[0] if n > 1 else 0.0))
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=gif_delay_ms(dt), loop=0)


def write_png(traj: Film, path: str | Path, panels: int = FILMSTRIP_PANELS) -> None:
    """Write a filmstrip of up to ``panels`` frames, evenly spaced from the first to the last,
    to ``path`` (not atomic by itself: :meth:`Trajectory.to_png` passes a temporary path)."""
    panels = min(panels, len(traj.times))
    painter = Painter(traj, panels)
    for p, i in enumerate(np.linspace(0, len(traj.times) - 1, panels).round().astype(int)):
        painter.draw(int(i), p, f"t = {traj.times[i]:.2f} s")
    painter.fig.savefig(path, format="png")
