"""The interactive trajectory player: one self-contained HTML page (or notebook cell).

:func:`render` turns a trajectory (what :func:`constraint_lab.simulate` returns; any object
with the same attributes works) into an HTML document that plays it in 3D in any browser,
with no network: the player's JavaScript (``player_assets/player.js``, plain Canvas 2D, no
third-party code) and the data are inlined.  :func:`notebook_html` wraps the same document in
an ``<iframe srcdoc>`` so several players can live in one notebook without sharing ids,
styles or globals.  Files are written atomically with :func:`write`.

The data travel as JSON with base64 typed arrays (little-endian):

* positions ``(frames, n, d)`` as float32 (exactly ``np.float32`` of the input);
* each group's particle indices as uint32 and its per-instance violation ``|C|`` as uint16
  codes on a logarithmic scale (see :func:`encode_violation`): colours need a few hundred
  levels, the legend three digits, and 16 bits keep the relative error below 3e-4 over twelve
  decades while halving the size of float32;
* when the whole run would make the file larger than ``max_bytes`` (3 MB by default), evenly
  spaced frames (the first and the last among them) are kept and the page says so; the page
  is measured, so the bound holds -- unless even the first and the last frame exceed it (a
  scene of hundreds of thousands of particles, whose constraint indices alone are megabytes):
  then the page and an :class:`~constraint_lab.errors.OutputSizeWarning` state its real size.

The data are JSON inside ``<script type="application/json">``, with ``<``, ``>`` and ``&``
written as ``\\u003c``-style escapes (:func:`constraint_lab.text.script_json`): a scene
param or a label holding ``</script>`` or ``<!--`` cannot end or corrupt the element, and the
JSON stays valid.

>>> import numpy as np
>>> codes, lo, hi = encode_violation(np.array([0.0, 1e-3, 1.0, np.nan]))
>>> codes.tolist()[0], codes.tolist()[-1]
(0, 65535)
>>> decode_violation(codes, lo, hi)[:3].round(6).tolist()
[0.0, 0.001, 1.0]
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
import uuid
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any, Protocol

import numpy as np

from ..errors import OutputSizeWarning
from ..io import write_text
from ..text import html_text, script_json

MAX_BYTES = 3_000_000  # default bound on the whole file
DECADES = 12  # violations below max * 1e-12 are stored as that floor
_LEVELS = 65533  # uint16 codes 1..65534 carry log10 |C|; 0 is zero, 65535 NaN
_NAN_CODE = 65535
_COLORMAP_STOPS = 64
_ASSETS = "player_assets"
FORMAT_VERSION = 1


class _Group(Protocol):  # read-only members: a frozen dataclass satisfies them
    @property
    def name(self) -> str: ...
    @property
    def kind(self) -> str: ...
    @property
    def arity(self) -> int: ...
    @property
    def indices(self) -> np.ndarray: ...  # (k, arity)
    @property
    def violation(self) -> np.ndarray: ...  # (F, k)


class _Trajectory(Protocol):
    @property
    def name(self) -> str: ...
    @property
    def dim(self) -> int: ...
    @property
    def times(self) -> np.ndarray: ...  # (F,)
    @property
    def positions(self) -> np.ndarray: ...  # (F, n, d)
    @property
    def inv_mass(self) -> np.ndarray: ...  # (n,)
    @property
    def residual(self) -> np.ndarray: ...  # (F,)
    @property
    def groups(self) -> Sequence[_Group]: ...
    @property
    def hints(self) -> Any: ...  # .planes: [(point (d,), normal (d,)), ...]
    @property
    def settings(self) -> Mapping[str, Any]: ...


# --------------------------------------------------------------------------- encoding


def _b64(array: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode("ascii")


def _unb64(text: str, dtype: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype=dtype)


def encode_violation(values: np.ndarray, hi: float | None = None) -> tuple[np.ndarray, float, float]:
    """uint16 codes of ``|values|`` and the ``(log10 lo, log10 hi)`` they span.

    0 is exactly zero, 65535 is NaN (a degenerate instance, drawn grey), 1..65534 are
    ``log10 |v|`` spaced evenly from ``log10(hi) - 12`` to ``log10(hi)``; ``hi`` defaults to the
    largest finite value (values below the floor get code 1, values above ``hi`` -- an
    infinite violation, a C that overflowed, among them -- the top code, ``hi``'s).
    """
    v = np.abs(np.asarray(values, dtype=np.float64))
    finite = np.isfinite(v)
    if hi is None:
        hi = float(v[finite].max()) if finite.any() else 0.0
    if not (hi > 0.0 and math.isfinite(hi)):  # all zero (or none finite): nothing to scale
        codes = np.where(np.isnan(v), _NAN_CODE, np.where(v > 0, _LEVELS, 0)).astype(np.uint16)
        return codes, 0.0, 0.0
    b = math.log10(hi)
    a = b - DECADES
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (np.log10(np.where(v > 0, v, 1.0)) - a) / (b - a)
    codes = 1 + np.rint(np.clip(t, 0.0, 1.0) * (_LEVELS - 1))  # inf: t = inf, the top code
    codes = np.where(v > 0, codes, 0)
    codes = np.where(np.isnan(v), _NAN_CODE, codes)
    return codes.astype(np.uint16), a, b


def decode_violation(codes: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The values :func:`encode_violation` coded (the player's JavaScript does the same)."""
    c = np.asarray(codes, dtype=np.float64)
    out = 10.0 ** (lo + (c - 1.0) * (hi - lo) / (_LEVELS - 1))
    out = np.where(c == 0, 0.0, out)
    return np.where(c == _NAN_CODE, np.nan, out)


def _check(traj: _Trajectory) -> tuple[np.ndarray, list[tuple[Any, np.ndarray, np.ndarray]]]:
    """Positions ``(F, n, d)`` and each group with its indices and violations, validated:
    a malformed trajectory is one ``ValueError`` sentence naming it, never a broken page."""
    name = getattr(traj, "name", "?")
    x = np.asarray(traj.positions, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] not in (2, 3) or x.shape[0] < 1:
        raise ValueError(f"trajectory '{name}': positions must be (frames, n, 2 or 3), got {x.shape}")
    frames, n, _ = x.shape
    bad = ~np.isfinite(x).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"trajectory '{name}': positions are not finite at frame {int(np.argmax(bad))}")
    if np.shape(traj.times) != (frames,) or np.shape(traj.residual) != (frames,):
        raise ValueError(f"trajectory '{name}': times and residual must have one value per frame ({frames})")
    if np.shape(traj.inv_mass) != (n,):
        raise ValueError(f"trajectory '{name}': inv_mass must have one value per particle ({n})")
    groups = []
    for g in traj.groups:
        idx = np.asarray(g.indices)
        viol = np.asarray(g.violation, dtype=np.float64)
        k = idx.shape[0] if idx.ndim == 2 else -1
        if idx.ndim != 2 or idx.shape[1] != g.arity or viol.shape != (frames, k):
            raise ValueError(
                f"trajectory '{name}', group '{g.name}': indices must be (k, {g.arity}) "
                f"and violation (frames, k), got {idx.shape} and {viol.shape}"
            )
        if k and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"trajectory '{name}', group '{g.name}': indices out of range 0..{n - 1}")
        groups.append((g, idx, viol))
    return x, groups


def _planes(traj: _Trajectory, d: int) -> list[dict[str, list[float]]]:
    out = []
    for point, normal in getattr(getattr(traj, "hints", None), "planes", None) or ():
        p, nrm = np.asarray(point, dtype=float).reshape(-1), np.asarray(normal, dtype=float).reshape(-1)
        length = float(np.linalg.norm(nrm))
        if p.shape == (d,) and nrm.shape == (d,) and length > 0 and np.isfinite(p).all():
            out.append({"point": p.tolist(), "normal": (nrm / length).tolist()})
    return out


def _colormap() -> list[list[int]]:
    """turbo (perceptually ordered, blue = small, red = large) without its near-black ends,
    which vanish on the player's dark background."""
    from matplotlib import colormaps

    rgba = colormaps["turbo"](np.linspace(0.1, 0.95, _COLORMAP_STOPS))
    return np.rint(rgba[:, :3] * 255).astype(int).tolist()


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _nonfinite(traj: _Trajectory, groups) -> np.ndarray:
    """Per frame, the instances whose violation is NaN (degenerate, left out of the residual)."""
    counts = np.zeros(np.shape(traj.times)[0], dtype=np.int64)
    for _, _, viol in groups:
        counts += np.count_nonzero(np.isnan(viol), axis=1)
    return counts


@dataclass(frozen=True)
class _Prepared:
    """A trajectory checked and scaled once, so documents of any frame selection can be made
    from it cheaply (:func:`_fitted` tries a few)."""

    traj: Any
    x: np.ndarray
    groups: list
    lo: float
    hi: float
    code_hi: float
    scale: str


def _prepare(traj: _Trajectory, color_range, scale: str) -> _Prepared:
    if scale not in ("log", "linear"):
        raise ValueError(f"scale must be 'log' or 'linear', got {scale!r}")
    x, groups = _check(traj)
    all_v = [v[np.isfinite(v)] for _, _, v in groups]
    finite = np.concatenate(all_v) if all_v else np.zeros(0)
    vmax = float(np.abs(finite).max()) if finite.size else 0.0
    if color_range is None:
        positive = np.abs(finite[finite != 0])
        hi = vmax if vmax > 0 else 1.0
        lo = max(hi * 1e-6, float(positive.min())) if positive.size else hi * 1e-6
        lo = min(lo, hi * 0.1)
    else:
        lo, hi = (float(c) for c in color_range)
        if not (0 <= lo < hi and math.isfinite(hi)):
            raise ValueError(f"color_range must be (lo, hi) with 0 <= lo < hi, got {color_range!r}")
    # one code scale for every group, so one colour bar reads them all
    return _Prepared(traj, x, groups, lo, hi, max(vmax, hi), scale)


def _document(p: _Prepared, keep: np.ndarray, note: str | None) -> dict[str, Any]:
    """The data document of the frames ``keep``."""
    traj, x, groups = p.traj, p.x, p.groups
    frames, n, d = x.shape
    _, a, b = encode_violation(np.array([p.code_hi]))
    residual = np.asarray(traj.residual, dtype=float)[keep]
    bounds_lo, bounds_hi = x.reshape(-1, d).min(axis=0), x.reshape(-1, d).max(axis=0)
    doc_groups = []
    for g, idx, viol in groups:
        codes, _, _ = encode_violation(viol[keep], hi=p.code_hi)
        gmax = viol[np.isfinite(viol)]
        doc_groups.append(
            {
                "name": str(g.name),
                "kind": str(g.kind),
                "arity": int(g.arity),
                "count": int(idx.shape[0]),
                "indices": _b64(idx.reshape(-1), "<u4"),
                "violation": _b64(codes.reshape(-1), "<u2"),
                "max": float(np.abs(gmax).max()) if gmax.size else None,
            }
        )
    return {
        "format": FORMAT_VERSION,
        "name": str(traj.name),
        "dim": int(d),
        "n": int(n),
        "frames_total": int(frames),
        "frames": keep.tolist(),
        "times": [float(t) for t in np.asarray(traj.times, dtype=float)[keep]],
        "residual": [_finite_or_none(r) for r in residual],  # JSON has no inf: null and a flag
        "residual_infinite": [bool(r == math.inf) for r in residual],
        "nonfinite": [int(k) for k in _nonfinite(traj, groups)[keep]],
        "positions": _b64(x[keep].reshape(-1), "<f4"),
        "pinned": np.flatnonzero(np.asarray(traj.inv_mass) == 0).tolist(),
        "groups": doc_groups,
        "violation_code": {"log10_lo": a, "log10_hi": b, "levels": _LEVELS, "nan": _NAN_CODE},
        "color": {"scale": p.scale, "range": [p.lo, p.hi], "map": _colormap()},
        "planes": _planes(traj, d),
        "bounds": {"lo": bounds_lo.tolist(), "hi": bounds_hi.tolist()},
        "note": note,
        "settings": _jsonable(getattr(traj, "settings", {}) or {}),
    }


MIN_FRAMES = 2
"""A page always keeps the first and the last frame."""


def _evenly(frames: int, count: int) -> np.ndarray:
    """``count`` evenly spaced frame indices, the first and the last among them."""
    if count >= frames:
        return np.arange(frames)
    return np.unique(np.rint(np.linspace(0, frames - 1, max(int(count), MIN_FRAMES))).astype(np.intp))


def _mb(size: int) -> str:
    return f"{size / 1e6:.1f} MB"


def _fitted(p: _Prepared, max_bytes: int, title: str | None) -> tuple[dict[str, Any], str]:
    """The document and page of the most evenly spaced frames that fit ``max_bytes``.

    The first guess comes from the arrays' sizes; the page is then measured, and while it is
    too large the frame count is cut by what one frame really costs (two pages of different
    counts tell).  Where even the first and the last frame do not fit -- the fixed part of
    the page, every particle once and every constraint index, is larger than the bound --
    the page and an :class:`~constraint_lab.errors.OutputSizeWarning` state its real size."""
    frames, n, d = p.x.shape
    per_frame = 4 * (n * d * 4 + sum(idx.shape[0] * 2 for _, idx, _ in p.groups)) // 3 + 96
    fixed = 4 * sum(idx.size * 4 for _, idx, _ in p.groups) // 3 + 4 * n // 3 + len(_asset("player.js")) + 20_000
    count = frames if per_frame <= 0 else max((max_bytes - fixed) // per_frame, MIN_FRAMES)

    def build(count: int, oversize: int | None = None) -> tuple[dict[str, Any], str, int]:
        keep = _evenly(frames, count)
        note = None
        if oversize is not None:
            note = (
                f"This file is {_mb(oversize)}, over the {_mb(max_bytes)} it was to stay under: even "
                f"{len(keep)} of {frames} frames take that much ({n} particles and every constraint "
                "index are stored once); the full trajectory is in to_npz / --out run.npz."
            )
        elif len(keep) < frames:
            note = (
                f"Showing {len(keep)} of {frames} frames, evenly spaced, to keep this file under "
                f"{_mb(max_bytes)}; the full trajectory is in to_npz / --out run.npz."
            )
        doc = _document(p, keep, note)
        page = _page(doc, p.traj, title)
        return doc, page, len(page.encode("utf-8"))

    doc, page, size = build(count)
    if (size > max_bytes or len(doc["frames"]) < frames) and len(doc["frames"]) != MIN_FRAMES:
        # measured: what the page costs with the fewest frames, and per frame beyond those
        _, _, smallest = build(MIN_FRAMES)
        cost = max((size - smallest) / (len(doc["frames"]) - MIN_FRAMES), 1.0)
        count = MIN_FRAMES + int(max(max_bytes - smallest, 0) // cost)
        doc, page, size = build(count)
        while size > max_bytes and len(doc["frames"]) > MIN_FRAMES:
            count = max(MIN_FRAMES, len(doc["frames"]) - 1 - int((size - max_bytes) // cost))
            doc, page, size = build(count)
    if size > max_bytes:
        doc, page, size = build(len(doc["frames"]), oversize=size)
        doc, page, size = build(len(doc["frames"]), oversize=size)  # the note's own bytes counted
        warnings.warn(
            OutputSizeWarning(
                f"trajectory '{p.traj.name}': the player page is {_mb(size)}, over its {_mb(max_bytes)} bound "
                f"(max_bytes): even {len(doc['frames'])} of {frames} frames take that much ({n} particles and "
                "every constraint index are stored once); the page says so; --out run.npz keeps the whole run"
            ),
            stacklevel=3,
        )
    return doc, page


def encode(
    traj: _Trajectory, *, max_bytes: int = MAX_BYTES, color_range: tuple[float, float] | None = None, scale: str = "log"
) -> dict[str, Any]:
    """The player's data document (JSON-ready) for ``traj``: the page of :func:`render` holds
    exactly this.

    ``color_range=(lo, hi)`` fixes the colour bar (pass the same range to compare two runs);
    by default it spans the run's largest violation and, in log scale, six decades below it.
    ``scale`` is the initial colour scale, ``"log"`` or ``"linear"`` (the page can toggle).
    """
    return _fitted(_prepare(traj, color_range, scale), max_bytes, None)[0]


def _jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON values: numpy arrays and scalars as Python, non-finite floats as
    None, anything else unknown as its ``str``."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy arrays and scalars
        return _jsonable(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    return str(obj)


@dataclass(frozen=True)
class Decoded:
    """:func:`decode`'s view of a data document, what the page sees (for tests and tools)."""

    frames: np.ndarray  # original frame indices kept
    positions: np.ndarray  # (kept, n, d) float32
    indices: list[np.ndarray]  # per group (k, arity)
    violation: list[np.ndarray]  # per group (kept, k) float64 (NaN for degenerate)


def decode(doc: dict[str, Any]) -> Decoded:
    """Read the arrays of an :func:`encode` document back, as the player's JavaScript does."""
    m, n, d = len(doc["frames"]), doc["n"], doc["dim"]
    code = doc["violation_code"]
    return Decoded(
        frames=np.array(doc["frames"]),
        positions=_unb64(doc["positions"], "<f4").reshape(m, n, d),
        indices=[_unb64(g["indices"], "<u4").reshape(g["count"], g["arity"]) for g in doc["groups"]],
        violation=[
            decode_violation(_unb64(g["violation"], "<u2").reshape(m, g["count"]), code["log10_lo"], code["log10_hi"])
            for g in doc["groups"]
        ],
    )


# --------------------------------------------------------------------------- HTML


def _asset(name: str) -> str:
    return resources.files(__package__).joinpath(_ASSETS, name).read_text(encoding="utf-8")


def render(
    traj: _Trajectory,
    *,
    title: str | None = None,
    max_bytes: int = MAX_BYTES,
    color_range: tuple[float, float] | None = None,
    scale: str = "log",
) -> str:
    """The self-contained HTML document of the player for ``traj`` (see :func:`encode`),
    at most ``max_bytes`` long (UTF-8) unless even two frames are larger: then the page and
    an :class:`~constraint_lab.errors.OutputSizeWarning` say how large it is."""
    return _fitted(_prepare(traj, color_range, scale), max_bytes, title)[1]


def _page(doc: dict[str, Any], traj: _Trajectory, title: str | None) -> str:
    uid = "clp-" + uuid.uuid4().hex[:12]
    data = script_json(json.dumps(doc, separators=(",", ":"), allow_nan=False))
    page = _asset("template.html")
    replacements = {
        "TITLE": html_text(title or f"{traj.name} — constraint_lab player"),
        "CSS": _asset("player.css"),
        "ID": uid,
        "DATA": data,
        "JS": _asset("player.js"),  # written without "</" (a test checks): inlined as it is
    }
    # one pass: text substituted in (a scene's settings, say) is never substituted again
    return re.sub(r"\{\{([A-Z]+)\}\}", lambda m: replacements[m.group(1)], page)


def notebook_html(traj: _Trajectory, *, height: int = 600, **options: Any) -> str:
    """The player for a notebook cell: the same document in an ``<iframe srcdoc>``, so that
    several players in one notebook keep their own ids, styles and scripts."""
    page = render(traj, **options)
    return (
        f'<iframe class="constraint-lab-player" title="{html_text(traj.name)} player" '
        f'style="width:100%;height:{int(height)}px;border:0" srcdoc="{html.escape(page, quote=True)}">'
        f"</iframe>"
    )


def write(traj: _Trajectory, path: str | os.PathLike, **options: Any) -> None:
    """Write the player page for ``traj`` to ``path`` atomically (see :func:`render`)."""
    write_text(path, render(traj, **options))
