"""The value snapshot of a baseline entry: ``C`` (and the exact gradient) at a few fixed poses.

Accuracy metrics do not move when a formula changes and stays accurate -- a sign flipped, a
rest angle offset, ``|a - b|`` swapped for ``|a - b|^2`` -- so a baseline also keeps the
function's values at ``POSES`` of the harness's perturbed (not rest) poses, *the poses
themselves* and their params, so that a sampler edit does not read as a changed ``C``::

    "snapshot": {"poses": [[[x, y, z], ...], ...],        # (n, arity, d)
                 "params": {"rest": [0.83, ...], ...},     # (n, *shape) each
                 "values": [[c_0], ...],                   # (n, rows): C in float64
                 "gradient": [[[[...]]]] or null}          # (n, rows, arity, d): exact, 40 digits

``check`` evaluates the constraint at the stored poses with the stored params and fails when
``C`` moved by more than ``VALUE_RTOL`` relative plus an absolute floor of ``VALUE_RTOL``
times the pose's length scale times ``|grad C|`` (the change of ``C`` across the
configuration; ``|grad C| = 1`` without a stored gradient), or when the exact gradient moved
by more than ``VALUE_RTOL`` relative.  The snapshot is untrusted input like the rest of the
file: :func:`validate` bounds and checks it when the baseline is read, and a snapshot the
constraint cannot be evaluated at (another arity, other params) is a regression saying so.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..names import shown

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint
    from .finding import Finding

POSES = 4
"""Perturbed poses a new baseline keeps per entry."""

MAX_POSES = 16
"""Most poses a baseline's snapshot may hold (untrusted input: bounded)."""

MAX_POINTS = 64
"""Most points per pose (arity) and rows per value a snapshot may hold."""

MAX_PARAMS = 64
"""Most params a snapshot may hold, each of at most ``MAX_PARAM_SIZE`` numbers per pose."""
MAX_PARAM_SIZE = 64

VALUE_RTOL = 1e-12
"""How far ``C`` (and the exact gradient) may move at the snapshot's poses: rounding of the
same formula on another machine stays within a few ulps, a changed formula does not."""

SNAPSHOT_KEYS = ("poses", "params", "values", "gradient")


def take(c: "Constraint", d: int, samples: int, seed: int) -> dict[str, Any]:
    """The snapshot of ``c`` in ``d``: the first :data:`POSES` perturbed poses the harness
    draws with these settings (``harness.sampling.draw_samples``), their params, ``C`` there
    and the 40-digit exact gradient where the constraint is traceable."""
    from ..harness.reference import compute_reference
    from ..harness.sampling import draw_samples

    s = draw_samples(c, d, samples, seed)
    n = min(POSES, s.n)
    X = np.array(s.X[:n], dtype=float)
    params = {k: _per_pose(c, k, v, n, d) for k, v in s.take(slice(0, n)).items()}
    values = c.evaluate(X, params)
    ref = compute_reference(c, d, X, params)
    return {
        "poses": X.tolist(),
        "params": {k: v.tolist() for k, v in sorted(params.items())},
        "values": np.asarray(values, dtype=float).tolist(),
        "gradient": np.asarray(ref.grad, dtype=float).tolist() if ref.available else None,
    }


def for_report(constraints, report: Mapping[str, Any]) -> dict[tuple[str, int], dict[str, Any]]:
    """The snapshot of every entry of ``report`` that measured fine, at the report's own
    sampling settings, for :func:`.baseline.from_report` (``constraints``: the measured ones,
    by name or as a list).  An entry whose snapshot cannot be taken gets none (the report's
    failure says why)."""
    from ..errors import ConstraintLabError

    by_name = constraints if isinstance(constraints, Mapping) else {c.name: c for c in constraints}
    settings = report.get("settings") or {}
    out = {}
    for r in report.get("constraints", []):
        c = by_name.get(r["name"])
        if c is None or r.get("status", "ok") != "ok":
            continue
        try:
            out[(r["name"], int(r["dim"]))] = take(c, int(r["dim"]), int(settings["samples"]), int(settings["seed"]))
        except ConstraintLabError:
            continue
    return out


def _per_pose(c: "Constraint", name: str, value: Any, n: int, d: int) -> np.ndarray:
    """A param broadcast to one value per pose, ``(n, *shape)``."""
    spec = c.param_specs.get(name)
    shape = spec.resolved_shape(d) if spec is not None else ()
    return np.array(np.broadcast_to(np.asarray(value, dtype=float), (n, *shape)))


# ----------------------------------------------------------------------------- reading


def validate(snap: Any, dim: int, where: str) -> None:
    """Check a snapshot as read from a baseline (``ValueError``, one sentence naming
    ``where`` and the key): the keys, the nesting and sizes, finite numbers only, ``d`` the
    entry's dimension, one params row and one value row per pose."""
    if not isinstance(snap, dict):
        raise ValueError(f"{where}: 'snapshot' must be an object")
    extra = [k for k in snap if k not in SNAPSHOT_KEYS]
    if extra:
        raise ValueError(f"{where}: 'snapshot' has unknown key {shown(extra[0])} (known: {', '.join(SNAPSHOT_KEYS)})")
    for key in ("poses", "params", "values"):
        if key not in snap:
            raise ValueError(f"{where}: 'snapshot' has no {key!r}")
    poses = _array(snap["poses"], f"{where}: snapshot.poses", 3)
    n, arity, d = poses.shape
    if not 1 <= n <= MAX_POSES or not 1 <= arity <= MAX_POINTS or d != dim:
        raise ValueError(
            f"{where}: snapshot.poses must be 1 to {MAX_POSES} poses of 1 to {MAX_POINTS} points in "
            f"{dim}D, got shape {poses.shape}"
        )
    params = snap["params"]
    if not isinstance(params, dict) or len(params) > MAX_PARAMS:
        raise ValueError(f"{where}: snapshot.params must be an object of at most {MAX_PARAMS} params")
    for name, value in params.items():
        a = _array(value, f"{where}: snapshot.params.{shown(name)}", None)
        if a.ndim < 1 or a.shape[0] != n or a[0].size > MAX_PARAM_SIZE or a.ndim > 3:
            raise ValueError(
                f"{where}: snapshot.params.{shown(name)} must hold one value per pose ({n}), "
                f"each of at most {MAX_PARAM_SIZE} numbers, got shape {a.shape}"
            )
    values = _array(snap["values"], f"{where}: snapshot.values", 2)
    if values.shape[0] != n or not 1 <= values.shape[1] <= MAX_POINTS:
        raise ValueError(f"{where}: snapshot.values must be one row per pose ({n}), got shape {values.shape}")
    if snap.get("gradient") is not None:
        grad = _array(snap["gradient"], f"{where}: snapshot.gradient", 4)
        if grad.shape != (n, values.shape[1], arity, d):
            raise ValueError(
                f"{where}: snapshot.gradient must be shaped {(n, values.shape[1], arity, d)} (poses, rows, "
                f"points, dim), got {grad.shape}"
            )


def _array(value: Any, where: str, ndim: int | None) -> np.ndarray:
    """Nested lists of finite numbers (no booleans) as a float array of ``ndim`` axes."""
    stack, count = [value], 0
    while stack:  # iterative: bounded by the file's size, no recursion limit
        item = stack.pop()
        if isinstance(item, list):
            stack.extend(item)
        elif isinstance(item, bool) or not isinstance(item, (int, float)):
            raise ValueError(f"{where} must hold only numbers (nested lists), got {shown(item)}")
        else:
            count += 1
    try:
        a = np.array(value, dtype=float)
    except ValueError:
        raise ValueError(f"{where} is ragged (nested lists of unequal lengths)") from None
    if (ndim is not None and a.ndim != ndim) or a.size != count:
        raise ValueError(f"{where} must be nested lists {ndim} deep, got {a.ndim}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where} must hold finite numbers")
    return a


# ----------------------------------------------------------------------------- comparing


def compare(c: "Constraint", d: int, snap: Mapping[str, Any]) -> list["Finding"]:
    """Regressions of ``c`` at a validated snapshot's poses: ``values.C`` when ``C`` moved
    beyond the tolerance (or cannot be evaluated there at all), ``values.gradient`` when the
    exact gradient did; empty when both hold."""
    from ..errors import ConstraintLabError
    from ..gradients.steps import length_scale
    from ..harness.metrics import relative_errors
    from ..harness.reference import compute_reference
    from .finding import Finding

    X = np.array(snap["poses"], dtype=float)
    n = len(X)
    base = np.array(snap["values"], dtype=float)
    wanted = sorted(p for p, spec in c.param_specs.items() if spec.required)
    given = sorted(snap["params"])

    def failed(why: str) -> list[Finding]:
        return [Finding(c.name, d, "values.C", "—", "—", "equal", True, note=why)]

    if X.shape[1] != c.arity:
        return failed(f"the baseline's poses have {X.shape[1]} points, the constraint now takes {c.arity}")
    if not set(wanted) <= set(given) or not set(given) <= set(c.params):
        return failed(
            f"the baseline's poses come with params {', '.join(given) or 'none'}, the constraint now "
            f"takes {', '.join(c.params) or 'none'}"
        )
    params = {k: np.array(v, dtype=float) for k, v in snap["params"].items()}
    try:
        now = np.asarray(c.evaluate(X, params), dtype=float)
    except ConstraintLabError as exc:
        return failed(f"it cannot be evaluated at the baseline's poses any more: {exc}")
    if now.shape != base.shape:
        return failed(f"it now returns {now.shape[-1]} row(s), the baseline holds {base.shape[-1]}")
    grad = None if snap.get("gradient") is None else np.array(snap["gradient"], dtype=float)
    scale = np.ones(n) if grad is None else np.linalg.norm(grad.reshape(n, -1), axis=1)
    allowed = VALUE_RTOL * np.abs(base) + (VALUE_RTOL * length_scale(X) * scale)[:, None]
    moved = np.abs(now - base)
    out = []
    bad = np.any(moved > allowed, axis=1)
    if np.any(bad):
        with np.errstate(all="ignore"):
            relative = float(np.max(moved / np.maximum(np.abs(base), allowed / VALUE_RTOL)))
        out.append(
            Finding(
                c.name,
                d,
                "values.C",
                f"{int(bad.sum())} of {n} poses",
                f"moved up to {relative:.3g} of its scale",
                f"<= {VALUE_RTOL:g} relative",
                True,
                note=(
                    f"the error function's values changed at baseline poses: C moved at {int(bad.sum())} of "
                    f"{n} poses, by up to {relative:.3g} of its scale |C| + L |grad C| (a changed formula, even one that stays "
                    "accurate); if that is meant, re-baseline"
                ),
            )
        )
    if grad is not None:
        try:
            ref = compute_reference(c, d, X, params)
        except ConstraintLabError:
            ref = None
        if ref is not None and ref.available:
            err = relative_errors(np.asarray(ref.grad, dtype=float).reshape(grad.shape), grad)
            worse = ~(err <= VALUE_RTOL)
            if np.any(worse):
                out.append(
                    Finding(
                        c.name,
                        d,
                        "values.gradient",
                        f"{int(worse.sum())} of {n} poses",
                        f"moved up to {float(np.nanmax(np.where(np.isfinite(err), err, np.inf))):.3g} relative",
                        f"<= {VALUE_RTOL:g} relative",
                        True,
                        note=(
                            f"the exact gradient changed at baseline poses ({int(worse.sum())} of {n}); "
                            "if the formula change is meant, re-baseline"
                        ),
                    )
                )
    return out
