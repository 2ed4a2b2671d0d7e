"""Simulation as a library feature: ``cl.simulate(scene or name)`` -> :class:`Trajectory`.

>>> import numpy as np
>>> import constraint_lab as cl
>>> traj = cl.simulate("pendulum", frames=3, registry=cl.load(plugins_dir=False, entry_points=False))
>>> traj.positions.shape, traj.dim, [g.name for g in traj.groups]
((3, 2, 2), 2, ['distance'])

A scene name is looked up in the registry's scenes (the ``constraint_lab_scenes`` hook) and
built with ``params``; a :class:`~constraint_lab.Scene` is run as it is (a copy: the caller's
scene is left at its pose).  Solver settings are layered: :class:`~constraint_lab.Solver`'s
defaults, then what the builder returns, then the keyword arguments of :func:`simulate`.
Frame 0 is the initial pose; frame ``i`` is the pose after ``i`` steps of ``dt``.

Scene builders may return :class:`DrawingHints` as a third item, ``(scene, settings, hints)``:
what pictures and players draw (a floor plane, the particle pairs drawn as lines), so nothing
downstream guesses from constraint names.  See ``docs/scenes.md``.
"""

from __future__ import annotations

import inspect
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import PASS_THROUGH, BackendError, ConstraintLabError, SceneError
from .io import atomic_path, dumps_json
from .solver import Scene, Solver
from .validation import integer, number
from .version import __version__

if TYPE_CHECKING:
    from .registry import Registry

__all__ = ["DrawingHints", "TrackedGroup", "Trajectory", "WRITERS", "build_scene", "scene_parameters", "simulate"]

Progress = Callable[[int, int, str], None]


# --------------------------------------------------------------------------- drawing hints


@dataclass(frozen=True, eq=False)
class DrawingHints:
    """What a picture of a scene draws, given by the scene's builder.

    ``planes``: ``(point, normal)`` pairs of length-``d`` vectors, drawn as a floor (a line in
    2D); the normal need not be unit length but must not be zero.  ``edges``: the particle
    pairs ``(m, 2)`` drawn as lines; ``None`` means every two-point constraint instance and,
    when there is none, the edges of the three- and four-point ones (triangles, tetrahedra).
    Pinned particles (``inv_mass == 0``) are always marked.

    >>> DrawingHints(planes=[((0, 0, 0), (0, 2, 0))]).planes[0][1]
    array([0., 1., 0.])
    """

    planes: Sequence[tuple[Any, Any]] = ()
    edges: Any = None

    def __post_init__(self) -> None:
        planes = []
        try:
            items = list(self.planes)
        except TypeError:
            raise SceneError(
                f"DrawingHints planes must be a list of (point, normal) pairs, got {type(self.planes).__name__}"
            ) from None
        for i, item in enumerate(items):
            try:
                point, normal = (np.array(v, dtype=float) for v in item)
            except (TypeError, ValueError):
                raise SceneError(
                    f"DrawingHints plane {i} must be a (point, normal) pair of vectors, got {item!r}"
                ) from None
            if point.ndim != 1 or point.shape != normal.shape or len(point) not in (2, 3):
                raise SceneError(
                    f"DrawingHints plane {i}: point and normal must be vectors of one length "
                    f"2 or 3, got shapes {point.shape} and {normal.shape}"
                )
            length = float(np.linalg.norm(normal))
            if not (np.all(np.isfinite(point)) and math.isfinite(length)) or length == 0:
                raise SceneError(f"DrawingHints plane {i}: point and normal must be finite and the normal non-zero")
            planes.append((point, normal / length))
        object.__setattr__(self, "planes", planes)
        if self.edges is not None:
            edges = np.asarray(self.edges)
            if edges.size == 0:
                edges = np.zeros((0, 2), dtype=np.intp)
            if edges.ndim != 2 or edges.shape[1] != 2 or not np.issubdtype(edges.dtype, np.integer):
                raise SceneError(
                    f"DrawingHints edges must be integer particle pairs shaped (m, 2), got {edges.dtype} {edges.shape}"
                )
            object.__setattr__(self, "edges", edges.astype(np.intp))

    def resolved(self, scene: Scene) -> DrawingHints:
        """These hints checked against ``scene`` (dimension, particle indices), with ``edges``
        filled in from its constraints when they were left ``None``."""
        for i, (point, _) in enumerate(self.planes):
            if len(point) != scene.dim:
                raise SceneError(f"drawing hints: plane {i} is {len(point)}D in a {scene.dim}D scene")
        edges = drawing_edges(scene) if self.edges is None else self.edges
        if len(edges) and (edges.min() < 0 or edges.max() >= scene.n):
            raise SceneError(f"drawing hints: edges name particles outside 0..{scene.n - 1}")
        return DrawingHints(planes=list(self.planes), edges=edges)


def drawing_edges(scene: Scene) -> np.ndarray:
    """The particle pairs a picture draws by default: every two-point constraint; failing
    those, the edges of the three- and four-point ones (triangles, tetrahedra)."""
    pairs = [g.indices for g in scene.groups if g.constraint.arity == 2]
    if not pairs:
        for g in scene.groups:
            k = g.constraint.arity
            if k in (3, 4):
                pairs += [g.indices[:, [i, j]] for i in range(k) for j in range(i + 1, k)]
    if not pairs:
        return np.zeros((0, 2), dtype=np.intp)
    return np.unique(np.sort(np.concatenate(pairs), axis=1), axis=0).astype(np.intp)


# --------------------------------------------------------------------------- trajectory


@dataclass(frozen=True, eq=False)
class TrackedGroup:
    """One constraint group of a simulated scene and its violation in every frame.

    ``violation[f, i]`` is instance ``i``'s violation at frame ``f`` by the solver's rule:
    ``max |C|`` over the rows for an equality, ``max(0, -C)`` for an inequality; NaN where
    ``C`` cannot be evaluated (a degenerate instance the solver skips).
    """

    name: str  # the constraint's name
    kind: str  # "equality" | "inequality"
    arity: int
    indices: np.ndarray  # (k, arity) particle indices
    violation: np.ndarray  # (F, k)

    def __repr__(self) -> str:
        return f"<TrackedGroup {self.name!r} x{len(self.indices)}>"


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A recorded simulation: positions and per-instance violations in every frame.

    ``times`` ``(F,)`` in seconds, frame 0 the initial pose; ``positions`` ``(F, n, d)``;
    ``inv_mass`` ``(n,)`` (0: pinned); ``residual`` ``(F,)`` the scene residual (largest
    violation) per frame, ``inf`` where an instance's C overflowed, its NaN instances left out
    (:attr:`nonfinite` counts them); ``groups`` one :class:`TrackedGroup` per constraint group;
    ``hints`` the :class:`DrawingHints` (``edges`` always filled in); ``settings`` a JSON-able
    record: scene, params, frames, dt, the solver settings used, backend, device, version.
    """

    name: str
    dim: int
    times: np.ndarray
    positions: np.ndarray
    inv_mass: np.ndarray
    residual: np.ndarray
    groups: list[TrackedGroup]
    hints: DrawingHints
    settings: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        groups = ", ".join(f"{g.name} x{len(g.indices)}" for g in self.groups) or "no constraints"
        frames, n = self.positions.shape[:2]
        return f"<Trajectory {self.name!r}: {frames} frames, {n} particles in {self.dim}D ({groups})>"

    @property
    def nonfinite(self) -> np.ndarray:
        """``(F,)``: how many instances have a NaN C in each frame (degenerate: the solver skips
        them and :attr:`residual` leaves them out)."""
        counts = np.zeros(len(self.times), dtype=np.int64)
        for g in self.groups:
            counts += np.count_nonzero(np.isnan(g.violation), axis=1)
        return counts

    def overflowed(self, frame: int = -1) -> dict[str, int]:
        """``{constraint name: instances}`` whose violation is infinite at ``frame`` (C
        overflowed there, e.g. ``exp`` of a large stretch: the solver cannot project them)."""
        out: dict[str, int] = {}
        for g in self.groups:
            k = int(np.count_nonzero(np.isinf(g.violation[frame])))
            if k:
                out[g.name] = out.get(g.name, 0) + k
        return out

    # ----------------------------------------------------------------- files

    def npz_arrays(self) -> dict[str, np.ndarray]:
        """The arrays :meth:`to_npz` stores (see there)."""
        arrays = {
            "positions": self.positions,
            "time": self.times,
            "residual": self.residual,
            "nonfinite": self.nonfinite,
            "inv_mass": self.inv_mass,
            "edges": self.hints.edges,
            "settings": np.array(dumps_json(self.settings)),
            "groups": np.array(dumps_json([{"name": g.name, "kind": g.kind, "arity": g.arity} for g in self.groups])),
        }
        for i, g in enumerate(self.groups):
            arrays[f"indices_{i}"] = g.indices
            arrays[f"violation_{i}"] = g.violation
        return arrays

    def to_npz(self, path: str | Path) -> None:
        """Write a compressed ``.npz``, atomically: ``positions`` ``(F, n, d)``, ``time``,
        ``residual`` ``(F,)`` (``inf`` where a C overflowed), ``nonfinite`` ``(F,)`` (NaN
        instances), ``inv_mass`` ``(n,)``, ``edges`` ``(m, 2)``, ``settings`` (a
        JSON string), ``groups`` (a JSON list of ``{name, kind, arity}``) and, for group
        ``i``, ``indices_i`` ``(k, arity)`` and ``violation_i`` ``(F, k)``."""
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:  # a file object: numpy would append .npz to a name
                arrays: dict[str, Any] = self.npz_arrays()  # (numpy's stub reads ** as allow_pickle too)
                np.savez_compressed(f, **arrays)

    def to_gif(self, path: str | Path, progress: Progress | None = None) -> None:
        """Write a looping GIF animation (one frame per trajectory frame), atomically.
        ``progress(done, total, label)`` is called after each drawn frame."""
        from .reports.animation import write_gif

        with atomic_path(path) as tmp:
            write_gif(self, tmp, progress)

    def to_png(self, path: str | Path) -> None:
        """Write a PNG filmstrip of six frames evenly spaced from the first to the last,
        atomically."""
        from .reports.animation import write_png

        with atomic_path(path) as tmp:
            write_png(self, tmp)

    def to_html(
        self,
        path: str | Path,
        *,
        color_range: tuple[float, float] | None = None,
        scale: str = "log",
        max_bytes: int | None = None,
    ) -> None:
        """Write the interactive player, one self-contained HTML page, atomically: 3D
        playback (orbit, zoom, pan, time slider, speed), every constraint instance coloured by
        its violation, a legend with toggles (see ``docs/scenes.md``).  ``color_range=(lo,
        hi)`` fixes the colour bar (the same range for two runs compares them); ``scale`` is
        the initial one, ``"log"`` or ``"linear"``; a run larger than ``max_bytes`` (3 MB)
        keeps evenly spaced frames and says so on the page."""
        from .reports import player

        player.write(self, path, **_player_options(color_range, scale, max_bytes))

    def _repr_html_(self) -> str:
        """The same player inline in a notebook (an ``<iframe srcdoc>``, so several players
        keep their own ids, styles and scripts)."""
        from .reports import player

        return player.notebook_html(self)

    def save(self, path: str | Path, progress: Progress | None = None) -> None:
        """Write ``path`` in the format its extension names (:data:`WRITERS`)."""
        suffix = Path(path).suffix.lower()
        if suffix not in WRITERS:
            raise SceneError(f"{path}: the extension must be one of {', '.join(WRITERS)}")
        method = getattr(self, WRITERS[suffix])
        if "progress" in inspect.signature(method).parameters:
            method(path, progress=progress)
        else:
            method(path)


WRITERS: dict[str, str] = {".npz": "to_npz", ".gif": "to_gif", ".png": "to_png", ".html": "to_html"}
"""Output extension -> the :class:`Trajectory` method writing it (``simulate --out``)."""


def _player_options(color_range, scale, max_bytes) -> dict[str, Any]:
    options: dict[str, Any] = {"color_range": color_range, "scale": scale}
    if max_bytes is not None:
        options["max_bytes"] = max_bytes
    return options


# --------------------------------------------------------------------------- building


def scene_parameters(builder: Callable) -> list[str] | None:
    """The parameter names a scene builder accepts (``registry`` excepted); ``None`` when it
    takes ``**kwargs`` or its signature cannot be read."""
    try:
        sig = inspect.signature(builder)
    except (TypeError, ValueError):
        return None
    if any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values()):
        return None
    return [p for p in sig.parameters if p != "registry"]


def _wants_registry(builder: Callable) -> bool:
    try:
        return "registry" in inspect.signature(builder).parameters
    except (TypeError, ValueError):
        return False


def build_scene(
    name: str,
    registry: Registry | None = None,
    params: Mapping[str, Any] | None = None,
) -> tuple[Scene, dict[str, Any], DrawingHints | None]:
    """Call the builder of scene ``name`` with ``params``: ``(scene, solver settings,
    hints)``.  ``registry`` defaults to :func:`constraint_lab.load`'s.  Any failure is a
    :class:`~constraint_lab.SceneError` naming the scene and its plugin."""
    if registry is None:
        from .registry import load

        registry = load()
    if name not in registry.scenes:
        known = ", ".join(sorted(registry.scenes)) or "none"
        raise SceneError(f"unknown scene '{name}' (registered scenes: {known})")
    builder = registry.scenes[name]
    params = dict(params or {})
    accepted = scene_parameters(builder)
    for key in params:
        if accepted is not None and key not in accepted:
            raise SceneError(
                f"scene '{name}' has no parameter '{key}' (its parameters: {', '.join(accepted) or 'none'})"
            )
    where = f"scene '{name}' ({registry.scene_plugin_of(name).source})"
    kwargs = dict(params)
    if _wants_registry(builder):
        kwargs["registry"] = registry
    try:
        result = builder(**kwargs)
    except PASS_THROUGH:
        raise
    except BaseException as exc:  # a scene plugin's failure is bad input, not our crash
        raise SceneError(f"{where} could not be built: {type(exc).__name__}: {exc}") from exc
    settings: Any = {}
    hints: Any = None
    if isinstance(result, tuple) and len(result) in (2, 3):
        result, settings, *rest = result
        hints = rest[0] if rest else None
    if not isinstance(result, Scene) or not isinstance(settings, dict):
        raise SceneError(
            f"{where}: the builder must return a cl.Scene or a (Scene, solver settings dict) "
            f"pair, got {type(result).__name__} (a third item may be cl.DrawingHints)"
        )
    if hints is not None and not isinstance(hints, DrawingHints):
        raise SceneError(
            f"{where}: the builder's third item must be cl.DrawingHints or None, got {type(hints).__name__}"
        )
    if result.n == 0:
        raise SceneError(f"{where}: the builder returned a scene with no particles")
    return result, dict(settings), hints


def _copy(scene: Scene) -> Scene:
    """A scene with the same particles, velocities and constraint instances, so that
    simulating it leaves the caller's scene where it was."""
    out = Scene(scene.positions.copy(), scene.inv_mass.copy())
    out.velocities = scene.velocities
    for g in scene.groups:
        out.add(g.constraint, g.indices, compliance=g.compliance, **g.params)
    return out


def _jsonable(value: Any) -> Any:
    """``value`` as plain JSON data (arrays as lists; anything else unknown as its repr)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


SOLVER_SETTINGS = tuple(p for p in inspect.signature(Solver).parameters if p != "scene")
"""The settings a scene builder or ``simulate``'s keywords may give the solver."""


def check_setting_names(settings: Mapping[Any, Any]) -> None:
    """:class:`~constraint_lab.SceneError` naming every key of ``settings`` that is not a
    keyword of :class:`~constraint_lab.Solver` (checked before the call, so that a
    ``TypeError`` from inside the solver is never read as a misspelt setting)."""
    unknown = [k for k in settings if k not in SOLVER_SETTINGS]
    if unknown:
        raise SceneError(
            f"the solver has no setting {', '.join(map(repr, unknown))} (its settings: {', '.join(SOLVER_SETTINGS)})"
        )


def machine_memory() -> int | None:
    """This machine's physical memory in bytes, or None where it cannot be read."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


FALLBACK_MEMORY_LIMIT = 4 * 1024**3
"""The memory limit where the machine's memory cannot be read (4 GiB)."""


def default_memory_limit() -> tuple[int, str]:
    """The memory a recording may take when none is given -- half of this machine's memory --
    and how to say where the figure comes from."""
    total = machine_memory()
    if total is None:
        return FALLBACK_MEMORY_LIMIT, "the default where the machine's memory cannot be read"
    return total // 2, f"half of this machine's {_size(total)}"


def _size(n: int) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n} bytes"


def recording_bytes(frames: int, scene: Scene) -> int:
    """What recording ``frames`` frames of ``scene`` allocates: positions ``(F, n, d)``, one
    violation per instance and frame, the residual and the time of each frame (float64)."""
    instances = sum(len(g) for g in scene.groups)
    return 8 * int(frames) * (scene.n * scene.dim + instances + 2)


def _check_memory(label: str, frames: int, scene: Scene, memory_limit: Any) -> None:
    """A :class:`SceneError` stating the size when the recording would not fit the limit --
    raised before anything is allocated (numpy would raise MemoryError, or refuse a
    30-digit frame count with "maximum allowed dimension exceeded")."""
    if memory_limit is None:
        limit, why = default_memory_limit()
    else:
        limit, why = integer("simulate: memory_limit", memory_limit, 1), "the limit given"
    need = recording_bytes(frames, scene)
    if need > limit:
        instances = sum(len(g) for g in scene.groups)
        raise SceneError(
            f"{label}: recording {frames} frames of {scene.n} particles in {scene.dim}D and {instances} "
            f"constraint instances needs {_size(need)}, more than the memory limit of {_size(limit)} "
            f"({why}); record fewer frames, or raise the limit (--memory-limit, memory_limit=)"
        )


def _check_run(frames: Any, dt: Any) -> tuple[int, float]:
    frames = integer("simulate: frames", frames, 1)
    try:
        return frames, number("simulate: dt", dt, low=0.0, low_open=True)
    except SceneError:  # one sentence for every way of missing (a string, NaN, 0, complex)
        raise SceneError(f"simulate: dt must be a positive number of seconds, got {dt!r}") from None


# --------------------------------------------------------------------------- running


def simulate(
    scene: str | Scene,
    frames: int = 60,
    dt: float = 1.0 / 60.0,
    *,
    backend: str = "numpy",
    device: str | None = None,
    registry: Registry | None = None,
    params: Mapping[str, Any] | None = None,
    hints: DrawingHints | None = None,
    progress: Progress | None = None,
    memory_limit: int | None = None,
    **solver_settings: Any,
) -> Trajectory:
    """Run a scene for ``frames`` frames of ``dt`` seconds and record it.

    ``scene``: a registered scene name (built with ``params`` from ``registry``'s scenes;
    ``registry`` defaults to :func:`constraint_lab.load`'s) or a :class:`~constraint_lab.Scene`
    (a copy is run).  ``solver_settings`` (``substeps``, ``iterations``, ``gradient``,
    ``scheme``, ``gravity``, ...) override the builder's; ``backend``/``device`` go to
    :class:`~constraint_lab.Solver`.  ``hints`` replaces the builder's drawing hints.
    ``progress(done, total, label)`` is called after every frame (and, on a device backend,
    once before its solver is built: that compiles the kernels the first time on a machine).
    ``memory_limit`` bounds what the recording may allocate, in bytes (default: half of this
    machine's memory, :func:`default_memory_limit`); a run that needs more is refused before
    anything is allocated or stepped.

    Bad input -- an unknown scene or parameter, a failing builder, bad solver settings, a
    recording larger than the memory limit, a solver that refuses to step (a dt out of range,
    a scene gone NaN) -- raises
    :class:`~constraint_lab.SceneError` naming the scene.
    """
    frames, dt = _check_run(frames, dt)
    if isinstance(scene, str):
        name = scene
        built, settings, built_hints = build_scene(name, registry, params)
        used_params = dict(params or {})
    elif isinstance(scene, Scene):
        if params:
            raise SceneError("simulate: params are for scene builders; a cl.Scene is run as it is")
        name, settings, built_hints, used_params = "scene", {}, None, {}
        try:
            built = _copy(scene)
        except (TypeError, ValueError) as exc:
            raise SceneError(f"scene: {exc}") from None
    else:
        raise SceneError(f"simulate needs a cl.Scene or a scene name, got {type(scene).__name__}")
    if hints is not None and not isinstance(hints, DrawingHints):
        raise SceneError(f"simulate: hints must be cl.DrawingHints, got {type(hints).__name__}")
    chosen = hints if hints is not None else built_hints
    try:
        resolved = (chosen or DrawingHints()).resolved(built)
    except SceneError as exc:
        raise SceneError(f"scene '{name}': {exc}") from None
    settings.update(solver_settings)
    settings.update(backend=backend, device=device)
    label = "scene" if name == "scene" else f"scene '{name}'"
    _check_memory(label, frames, built, memory_limit)
    if progress is not None and backend != "numpy":
        # building a device backend's solver compiles its kernels (seconds per constraint, the
        # first time on a machine): say so rather than sit silent before the first frame
        progress(
            0, max(frames - 1, 1), f"building the {backend} solver (its kernels compile the first time on a machine)"
        )
    try:
        check_setting_names(settings)
        solver = Solver(built, **settings)
    except ConstraintLabError as exc:
        if progress is not None:
            progress(1, 1, "")  # the line is done
        if isinstance(exc, BackendError):  # the machine's, not the settings' (a kernel cache it cannot write)
            raise SceneError(f"{label}: {exc}") from None
        raise SceneError(f"{label}: bad solver settings: {exc}") from None

    try:
        positions = np.empty((frames,) + built.positions.shape)
        residual = np.empty(frames)
        violations = [np.empty((frames, len(g))) for g in built.groups]
    except MemoryError:  # within the limit, but not free now
        raise SceneError(
            f"{label}: recording {frames} frames needs {_size(recording_bytes(frames, built))}, which this "
            "machine cannot allocate now; record fewer frames"
        ) from None

    def record(i: int) -> None:
        positions[i], residual[i] = built.positions, built.residual()
        for v, g in zip(violations, built.groups):
            v[i] = g.violation(built.positions)

    record(0)
    try:
        for i in range(1, frames):
            solver.step(dt)
            record(i)
            if progress is not None:
                progress(i, frames - 1, "frames")
    except ValueError as exc:  # the solver refused: a dt out of range, a scene gone NaN
        raise SceneError(f"{label}: {exc}") from None
    if progress is not None:
        progress(frames, frames, "")

    scheme = getattr(solver.scheme, "name", solver.scheme)
    used = {
        "gradient": solver.gradient,
        "scheme": scheme,
        "iterations": solver.iterations,
        "substeps": solver.substeps,
        "gravity": solver.gravity.tolist(),
        "damping": solver.damping,
    }
    record_settings = {
        "scene": name,
        "params": _jsonable(used_params),
        "frames": frames,
        "dt": dt,
        "solver": used,
        "backend": backend,
        "device": device,
        "threads": int(getattr(solver.backend, "parties", 1)),  # the Warp CPU team's
        "constraint_lab": __version__,
    }
    groups = [
        TrackedGroup(
            name=g.constraint.name,
            kind=g.constraint.kind,
            arity=g.constraint.arity,
            indices=g.indices.copy(),
            violation=v,
        )
        for g, v in zip(built.groups, violations)
    ]
    return Trajectory(
        name=name,
        dim=built.dim,
        times=dt * np.arange(frames),
        positions=positions,
        inv_mass=built.inv_mass.copy(),
        residual=residual,
        groups=groups,
        hints=resolved,
        settings=record_settings,
    )
