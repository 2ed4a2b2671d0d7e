"""``constraint-lab simulate SCENE``: run a registered scene; save the trajectory or a picture.

The scene comes from a ``constraint_lab_scenes`` builder.  Solver settings are layered: the
:class:`~constraint_lab.Solver` defaults, then what the builder returns, then ``--substeps``,
``--iterations``, ``--gradient`` and ``--scheme``.  ``--param NAME=VALUE`` passes builder
parameters (``--param size=8``).  Frame 0 is the initial pose; frame ``i`` is the pose after
``i`` steps of ``--dt``.

Outputs, chosen by the extension of ``--out`` and written atomically:

* ``.npz``: ``positions`` ``(frames, n, d)``, ``time`` and ``residual`` ``(frames,)``,
  ``inv_mass`` ``(n,)``, ``edges`` ``(m, 2)`` (what the pictures draw) and ``settings`` (a
  JSON string: scene, params, dt, solver settings);
* ``.gif``: an animation (matplotlib draws, Pillow writes);
* ``.png``: a filmstrip of up to six frames.

An unknown scene, a builder that fails or returns something that is not a scene, and bad
arguments are usage errors (exit 2).
"""

from __future__ import annotations

import ast
import inspect
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ... import __version__
from ...errors import ConstraintLabError
from ...gradients import METHODS
from ...io import dumps_json
from ...reports.terminal import ProgressBar
from ...solver import SCHEMES, Scene, Solver
from ..exitcodes import CLIError, ExitCode

HELP = "run a scene; save its trajectory (.npz), an animation (.gif) or a filmstrip (.png)"

FORMATS = (".npz", ".gif", ".png")
FILMSTRIP_PANELS = 6
VIEW_AZIMUTH, VIEW_ELEVATION = math.radians(30.0), math.radians(20.0)  # how 3D scenes are seen
GIF_MIN_DELAY_MS = 20  # browsers play shorter GIF frame delays at 100 ms


def _count(minimum: int):
    def parse(text: str) -> int:
        value = int(text)  # argparse turns the ValueError into "invalid <name> value"
        if value < minimum:
            raise ValueError
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def _positive_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise ValueError
    return value


_positive_float.__name__ = "positive number"


def add_arguments(parser) -> None:
    parser.add_argument("scene", help="scene name (see 'constraint-lab list')")
    parser.add_argument("--frames", type=_count(1), default=60, metavar="N",
                        help="frames to record, the initial pose included (default 60)")
    parser.add_argument("--dt", type=_positive_float, default=1.0 / 60.0, metavar="SECONDS",
                        help="time step per frame (default 1/60)")
    parser.add_argument("--substeps", type=_count(1), metavar="N", help="substeps per step (default: the scene's)")
    parser.add_argument("--iterations", type=_count(1), metavar="N",
                        help="solver iterations per substep (default: the scene's)")
    parser.add_argument("--gradient", choices=METHODS, help="gradient method (default: central)")
    parser.add_argument("--scheme", choices=SCHEMES, help="iteration scheme (default: colored)")
    parser.add_argument("--param", "-p", action="append", default=[], metavar="NAME=VALUE",
                        help="a scene parameter, e.g. size=8 or stretch=strain (repeatable)")
    parser.add_argument("--out", metavar="PATH", help="write PATH.npz, PATH.gif or PATH.png")


# --------------------------------------------------------------------------- building


def _scene_params(name: str, builder, items: list[str]) -> dict[str, Any]:
    """``--param`` values (Python literals, else strings), checked against the builder."""
    try:
        sig = inspect.signature(builder)
    except (TypeError, ValueError):
        sig = None
    accepted = None
    if sig is not None and not any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values()):
        accepted = [p for p in sig.parameters if p != "registry"]
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise CLIError(ExitCode.USAGE, f"--param needs NAME=VALUE, got {item!r}")
        if accepted is not None and key not in accepted:
            raise CLIError(ExitCode.USAGE, f"scene '{name}' has no parameter '{key}' "
                                           f"(its parameters: {', '.join(accepted) or 'none'})")
        try:
            out[key] = ast.literal_eval(raw.strip())
        except (ValueError, SyntaxError):
            out[key] = raw.strip()
    return out


def _wants_registry(builder) -> bool:
    try:
        return "registry" in inspect.signature(builder).parameters
    except (TypeError, ValueError):
        return False


def build(name: str, items: list[str], ctx) -> tuple[Scene, dict[str, Any], dict[str, Any]]:
    """Call the builder of scene ``name`` with the ``--param`` ``items``; the scene, its solver
    settings and the params used.  Any failure is one exit-2 sentence naming it."""
    reg = ctx.registry()
    if name not in reg.scenes:
        known = ", ".join(sorted(reg.scenes)) or "none"
        raise CLIError(ExitCode.USAGE, f"unknown scene '{name}' (registered scenes: {known})")
    builder = reg.scenes[name]
    params = _scene_params(name, builder, items)
    where = f"scene '{name}' ({reg.scene_plugin_of(name).source})"
    kwargs = dict(params)
    if _wants_registry(builder):
        kwargs["registry"] = reg
    try:
        result = builder(**kwargs)
    except (Exception, SystemExit) as exc:  # a scene plugin's failure is bad input, not our crash
        raise CLIError(ExitCode.USAGE, f"{where} could not be built: {type(exc).__name__}: {exc}") from None
    settings: Any = {}
    if isinstance(result, tuple) and len(result) == 2:
        result, settings = result
    if not isinstance(result, Scene) or not isinstance(settings, dict):
        raise CLIError(ExitCode.USAGE, f"{where}: the builder must return a cl.Scene or a (Scene, "
                                       f"solver settings dict) pair, got {type(result).__name__}")
    if result.n == 0:
        raise CLIError(ExitCode.USAGE, f"{where}: the builder returned a scene with no particles")
    return result, dict(settings), params


def make_solver(name: str, scene: Scene, settings: dict[str, Any], args) -> tuple[Solver, dict[str, Any]]:
    """The solver: builder settings overridden by the command-line flags."""
    for key in ("substeps", "iterations", "gradient", "scheme"):
        value = getattr(args, key)
        if value is not None:
            settings[key] = value
    try:
        solver = Solver(scene, **settings)
    except (TypeError, ValueError, ConstraintLabError) as exc:
        raise CLIError(ExitCode.USAGE, f"scene '{name}': bad solver settings: {exc}") from None
    used = {"gradient": solver.gradient, "scheme": solver.scheme, "iterations": solver.iterations,
            "substeps": solver.substeps, "gravity": solver.gravity.tolist(), "damping": solver.damping}
    return solver, used


# --------------------------------------------------------------------------- simulating


def simulate(solver: Solver, frames: int, dt: float, progress) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(frames, n, d)`` (frame 0 the initial pose) and the residual per frame."""
    scene = solver.scene
    traj = np.empty((frames,) + scene.positions.shape)
    residual = np.empty(frames)
    traj[0], residual[0] = scene.positions, scene.residual()
    for i in range(1, frames):
        solver.step(dt)
        traj[i], residual[i] = scene.positions, scene.residual()
        progress(i, frames - 1, "frames")
    progress(frames, frames, "")
    return traj, residual


def drawing_edges(scene: Scene) -> np.ndarray:
    """The particle pairs a picture draws: every two-point constraint; failing those, the edges
    of the three- and four-point ones (triangles, tetrahedra)."""
    pairs = [g.indices for g in scene.groups if g.constraint.arity == 2]
    if not pairs:
        for g in scene.groups:
            k = g.constraint.arity
            if k in (3, 4):
                pairs += [g.indices[:, [i, j]] for i in range(k) for j in range(i + 1, k)]
    if not pairs:
        return np.zeros((0, 2), dtype=np.intp)
    return np.unique(np.sort(np.concatenate(pairs), axis=1), axis=0)


def planes(scene: Scene) -> list[tuple[np.ndarray, float]]:
    """Distinct ``(unit normal, offset)`` of the scene's ``plane`` constraints (at most 4)."""
    found: list[tuple[np.ndarray, float]] = []
    for g in scene.groups:
        if g.constraint.name != "plane" or not {"normal", "offset"} <= set(g.params):
            continue
        n = np.asarray(g.params["normal"], dtype=float).reshape(len(g), -1)
        o = np.asarray(g.params["offset"], dtype=float).reshape(len(g))
        for row in np.unique(np.c_[n, o], axis=0)[:4]:
            length = np.linalg.norm(row[:-1])
            if length > 0:
                found.append((row[:-1] / length, float(row[-1])))
    return found[:4]


# --------------------------------------------------------------------------- pictures


def project(points: np.ndarray) -> np.ndarray:
    """Screen coordinates ``(..., 2)``: 2D as it is; 3D seen from 30 degrees round the y axis
    and 20 degrees above (y stays up)."""
    if points.shape[-1] == 2:
        return points
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    ca, sa = math.cos(VIEW_AZIMUTH), math.sin(VIEW_AZIMUTH)
    ce, se = math.cos(VIEW_ELEVATION), math.sin(VIEW_ELEVATION)
    u = ca * x + sa * z
    toward = -sa * x + ca * z  # depth, towards the viewer
    return np.stack([u, ce * y - se * toward], axis=-1)


def _plane_outline(normal: np.ndarray, offset: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A square of the plane around the trajectory's bounding box, ``(4 or 2, d)``."""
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
    """Draws frames of a trajectory on one matplotlib figure (Agg, no pyplot state)."""

    def __init__(self, traj: np.ndarray, edges: np.ndarray, inv_mass: np.ndarray,
                 floor: list[tuple[np.ndarray, float]], title: str, panels: int = 1):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Polygon

        self.screen = project(traj)
        self.edges = edges
        lo, hi = traj.reshape(-1, traj.shape[-1]).min(axis=0), traj.reshape(-1, traj.shape[-1]).max(axis=0)
        outlines = [project(_plane_outline(n, o, lo, hi)) for n, o in floor]
        flat = self.screen.reshape(-1, 2)
        slo, shi = flat.min(axis=0), flat.max(axis=0)
        span = float(np.max(shi - slo)) or 1.0
        centre = 0.5 * (slo + shi)
        lim = np.array([centre - 0.55 * span, centre + 0.55 * span])
        if outlines:  # keep the floor in view, just below the body
            lim[0, 1] = min(lim[0, 1], max(float(np.min([o[:, 1].min() for o in outlines])), slo[1] - 0.1 * span))
        self.fig = Figure(figsize=(3.2 * panels, 3.4), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        self.fig.suptitle(title, fontsize=9)
        self.fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.9, wspace=0.06)
        self.axes, self.lines, self.dots, self.labels = [], [], [], []
        pinned = inv_mass == 0
        for p in range(panels):
            ax = self.fig.add_subplot(1, panels, p + 1)
            ax.set_xlim(lim[:, 0])
            ax.set_ylim(lim[:, 1])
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
                ax.scatter(*self.screen[0, pinned].T, s=24, c="tab:red", marker="s", zorder=4)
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


def write_gif(path: Path, painter: Painter, times: np.ndarray, dt: float, progress) -> None:
    images = []
    n = len(times)
    for i in range(n):
        painter.draw(i, 0, f"t = {times[i]:.2f} s")
        images.append(painter.rgb().quantize(colors=64))
        progress(i + 1, n, "drawing")
    delay = max(GIF_MIN_DELAY_MS, int(round(1000.0 * dt / 10.0)) * 10)
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=delay, loop=0)


def write_png(path: Path, painter: Painter, times: np.ndarray) -> None:
    panels = len(painter.axes)
    for p, i in enumerate(np.linspace(0, len(times) - 1, panels).round().astype(int)):
        painter.draw(int(i), p, f"t = {times[i]:.2f} s")
    painter.fig.savefig(path, format="png")


# --------------------------------------------------------------------------- command


def run(args, ctx) -> int:
    out = Path(args.out) if args.out else None
    if out is not None:
        if out.suffix.lower() not in FORMATS:
            raise CLIError(ExitCode.USAGE, f"--out {args.out}: the extension must be one of {', '.join(FORMATS)}")
        ctx.check_destination(args.out)  # before simulating, which takes a while
    scene, settings, params = build(args.scene, args.param, ctx)
    solver, used = make_solver(args.scene, scene, settings, args)
    progress = ProgressBar(ctx.stderr)
    started = time.perf_counter()
    try:
        traj, residual = simulate(solver, args.frames, args.dt, progress)
    except ValueError as exc:  # the solver refused: a dt out of range, a scene gone NaN
        raise CLIError(ExitCode.USAGE, f"scene '{args.scene}': {exc}") from None
    seconds = time.perf_counter() - started
    times = args.dt * np.arange(args.frames)
    edges = drawing_edges(scene)
    record = {"scene": args.scene, "params": params, "frames": args.frames, "dt": args.dt,
              "solver": used, "constraint_lab": __version__}
    if out is not None:
        with ctx.output_path(out) as tmp:
            _write(out.suffix.lower(), tmp, traj, residual, times, edges, scene, record, progress)
    groups = ", ".join(f"{g.constraint.name} x{len(g)}" for g in scene.groups) or "no constraints"
    ctx.stdout.write(
        f"{args.scene}: {scene.n} particles in {scene.dim}D ({groups}); {args.frames} frames of "
        f"{args.dt:.4g} s, {used['substeps']} substeps x {used['iterations']} iterations, "
        f"{used['gradient']} gradient, {used['scheme']}; final residual {residual[-1]:.3g}; "
        f"{seconds:.2f} s" + (f"; wrote {out}" if out is not None else "") + "\n")
    return ExitCode.OK


def _write(kind, tmp, traj, residual, times, edges, scene, record, progress) -> None:
    if kind == ".npz":
        np.savez_compressed(tmp, positions=traj, time=times, residual=residual, inv_mass=scene.inv_mass,
                            edges=edges, settings=np.array(dumps_json(record)))
        return
    title = f"{record['scene']}  ({record['solver']['substeps']} substeps x {record['solver']['iterations']} it.)"
    panels = 1 if kind == ".gif" else min(FILMSTRIP_PANELS, len(times))
    painter = Painter(traj, edges, scene.inv_mass, planes(scene), title, panels)
    if kind == ".gif":
        write_gif(tmp, painter, times, record["dt"], progress)
    else:
        write_png(tmp, painter, times)
