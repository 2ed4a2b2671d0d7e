"""Params: the values a user gives converted and checked one way, and the ones left out solved
so that ``C = 0`` at the current pose.

**Given params** go through :func:`convert_params` wherever they enter -- ``c.error``,
``c.gradient``, ``c.solve_params``, ``Scene.add`` (and ``c.symbolic(d).error``): real numbers
only (validation's one rule: no strings, bools or complex), finite, and shaped for the
declared shape ``S`` of the param: a scalar (broadcast over ``S``, so a scalar fills a vector
param), ``S`` itself (shared by every configuration) or ``batch + S`` (one per configuration),
anything in between that broadcasts to ``batch + S``.  Anything else is one sentence naming
the constraint, the param and the shapes it accepts -- never a crash inside the user's
function (``normal[..., 0]`` of a list) or a silent broadcast of the wrong axis.

**Missing params** are solved (:func:`solve_params`): rest lengths, angles, areas and
volumes come free this way.  The unknowns (all missing params, flattened) must number
exactly ``rows``.  The first Newton step uses a unit secant, which is the exact slope when
``C`` is affine in the params (``rest - |a - b|``), so those are solved exactly in one step;
later steps use central differences for the nonlinear case.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConstraintError, SceneError
from ..scale import length_scale
from ..validation import real_array

if TYPE_CHECKING:
    from .constraint import Constraint


def read_only(p: Any) -> Any:
    """A read-only view of an array (anything else as it is): an error function that writes
    into its points (``a -= b``) or params (``rest += 1e-3``) would corrupt the caller's
    positions, the reused finite-difference buffers or the scene's params."""
    if isinstance(p, np.ndarray) and p.flags.writeable:
        p = p.view()
        p.flags.writeable = False
    return p


def convert_params(
    c: "Constraint",
    params: Mapping[str, Any],
    *,
    d: int | None,
    batch: tuple | None,
    partial: bool = False,
    error: type[Exception] = ConstraintError,
) -> dict[str, Any]:
    """Every param of ``c``: the given ones converted (see the module docstring), defaults
    filled; unknown names are an error and so are missing required ones unless ``partial``.

    ``d``: the point dimension (resolves ``"d"`` in a declared shape; None: no shape check,
    values only); ``batch``: the configurations' leading shape the params must broadcast to
    (None: any leading shape).  Values are read-only float arrays (the caller's own array is
    never written, and an error function that edits one in place fails clearly); sympy or
    mpmath values pass as they are (tracing).  ``error`` is the exception raised (``Scene.add``:
    :class:`~constraint_lab.SceneError`), one sentence naming the constraint and the param.
    """
    unknown = sorted(set(params) - set(c.param_specs))
    if unknown:
        known = ", ".join(c.params) or "none"
        raise error(f"constraint '{c.name}' has no param {', '.join(map(repr, unknown))} (its params: {known})")
    out = {}
    for name, spec in c.param_specs.items():
        if name in params:
            shape = None if d is None else spec.resolved_shape(d)
            out[name] = read_only(_converted(c, name, params[name], shape, batch, error))
        elif not spec.required:
            out[name] = spec.default
        elif not partial:
            raise error(f"constraint '{c.name}' needs param '{name}'")
    return out


def _converted(c: "Constraint", name: str, value: Any, shape: tuple | None, batch: tuple | None, error) -> Any:
    what = f"constraint '{c.name}': param '{name}'"
    if _traced(value):
        return value
    try:
        arr = real_array(what, value, error=SceneError)
    except SceneError as exc:  # validation's one rule, said with the value (shortened)
        complex_ = "complex" in str(exc)
        raise error(str(exc) if complex_ else f"{what} must be numeric, got {_brief(value)}") from None
    if not np.all(np.isfinite(arr)):
        raise error(f"{what} is NaN or inf")
    if arr.ndim == 0:  # a number: a float for a scalar param, filling a declared shape
        return arr[()] if not shape else np.broadcast_to(arr, shape)
    if shape is None:
        return arr
    full = (() if batch is None else tuple(batch)) + shape
    fits = arr.ndim >= len(shape) and arr.shape[arr.ndim - len(shape) :] == shape
    if fits and batch is not None:
        try:
            fits = np.broadcast_shapes(arr.shape, full) == full
        except ValueError:
            fits = False
    if not fits:
        raise error(f"{what} must be {_accepted(shape, batch)}, got shape {arr.shape}")
    return arr


def _accepted(shape: tuple, batch: tuple | None) -> str:
    """``a scalar or shaped (3,) or (5, 3)``: what a param of declared ``shape`` may be."""
    if batch is None:
        per = f"(..., {', '.join(map(str, shape))})" if shape else None
    else:
        per = str(tuple(batch) + shape) if batch else None
    forms = [str(shape)] if shape else []
    if per is not None:
        forms.append(per)
    return "a scalar" + (" or shaped " + " or ".join(forms) if forms else "")


def _brief(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _traced(value: Any) -> bool:
    """A sympy expression or mpmath number (or an array of them): the tracer's params."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind == "O" and value.size > 0 and _traced(value.reshape(-1)[0])
    return type(value).__module__.split(".")[0] in ("sympy", "mpmath")


MAX_NEWTON_STEPS = 12
SOLVE_TOLERANCE = 1e-8
"""|C| left at the solved params, relative to the size of the params and of C."""


def solve_params(c: "Constraint", X: np.ndarray, given: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """All params of ``c`` for the batch ``X``: the given ones (converted), defaults, and
    solved ones."""
    params = convert_params(c, given, d=X.shape[-1], batch=X.shape[:-2], partial=True)
    missing = [name for name in c.params if name not in params]
    if not missing:
        return params
    d = X.shape[-1]
    batch = X.shape[:-2]
    shapes = [c.param_specs[name].resolved_shape(d) for name in missing]
    sizes = [int(np.prod(s, dtype=int)) for s in shapes]
    n = sum(sizes)
    rows = c.rows_for(d)
    if n != rows:
        raise ConstraintError(
            f"constraint '{c.name}': cannot solve {', '.join(map(repr, missing))} from the pose "
            f"({n} unknown(s) for {rows} equation(s)); give them explicitly",
            constraint=c.name,
        )

    def unpack(p: np.ndarray) -> dict[str, np.ndarray]:
        out, at = dict(params), 0
        for name, shape, size in zip(missing, shapes, sizes):
            out[name] = p[..., at : at + size].reshape(p.shape[:-1] + shape)
            at += size
        return out

    def residual(p: np.ndarray) -> np.ndarray:
        # p is (m, *batch, n): m trial points stacked, evaluated in one call
        return c.evaluate(np.broadcast_to(X, p.shape[:1] + X.shape), unpack(p), check=False)

    # Start at 0 (exact for affine params); where C is not finite there (log(rest), 1/rest),
    # start at the pose's own length scale, then at 1.
    starts = np.stack(
        [np.zeros(batch + (n,)), np.broadcast_to(length_scale(X)[..., None], batch + (n,)), np.ones(batch + (n,))]
    )
    finite = np.all(np.isfinite(residual(starts)), axis=-1)  # (3, *batch)
    first = np.argmax(finite, axis=0)
    p = np.take_along_axis(starts, first[None, ..., None], axis=0)[0]
    for it in range(MAX_NEWTON_STEPS):
        secant = it == 0  # a wide secant: the exact slope of an affine C
        if secant:
            # at least as wide as the residual: a unit step beside C = 1e140 (a scene far out,
            # or in small units) is rounded away, and the slope would read 0
            with np.errstate(all="ignore"):
                size = np.abs(residual(p[None])[0]).max(axis=-1, keepdims=True)
            delta = np.maximum(1.0, np.maximum(np.abs(p), np.where(np.isfinite(size), size, 0.0)))
        else:
            delta = np.maximum(1.0, np.abs(p)) * 1e-6
        probes = [p]
        for j in range(n):
            for sign in (1.0,) if secant else (1.0, -1.0):
                q = p.copy()
                q[..., j] += sign * delta[..., j]
                probes.append(q)
        vals = residual(np.stack(probes))
        r = vals[0]
        if secant:
            cols = [(vals[1 + j] - r) / delta[..., j, None] for j in range(n)]
        else:
            cols = [(vals[1 + 2 * j] - vals[2 + 2 * j]) / (2 * delta[..., j, None]) for j in range(n)]
            if np.all(np.abs(r) <= 1e-14 * (1.0 + np.abs(p).max(axis=-1, keepdims=True))):
                break
        J = np.stack(cols, axis=-1)  # (*batch, rows, n)
        with np.errstate(all="ignore"):
            step = -r / J[..., 0] if n == 1 else -(np.linalg.pinv(J) @ r[..., None])[..., 0]
        ok = np.all(np.isfinite(step), axis=-1, keepdims=True)
        p = p + np.where(ok, step, 0.0)
    final = residual(p[None])[0]

    def stalled_at(p: np.ndarray, final: np.ndarray) -> np.ndarray:
        scale = 1.0 + np.abs(p).max(axis=-1) + np.abs(residual(np.zeros((1,) + p.shape))[0]).max(axis=-1)
        with np.errstate(invalid="ignore"):
            return np.abs(final).max(axis=-1) > SOLVE_TOLERANCE * np.where(np.isfinite(scale), scale, 1.0)

    bad = ~np.all(np.isfinite(final), axis=-1) | ~np.all(np.isfinite(p), axis=-1)
    if (np.any(bad) or np.any(stalled_at(p, final))) and _overflows(c, X, unpack(p)):
        raise ConstraintError(
            f"constraint '{c.name}': solving {', '.join(map(repr, missing))} from the pose "
            f"overflowed: the error function leaves floating-point range at coordinates up to "
            f"{float(np.max(np.abs(X))):.3g} (products of coordinates beyond 1.8e308); scale the "
            "scene down, or give the params explicitly",
            constraint=c.name,
        )
    if np.any(bad):
        raise ConstraintError(
            f"constraint '{c.name}': solving {', '.join(map(repr, missing))} from the pose gave "
            f"NaN or inf for {int(np.sum(bad))} instance(s) (a degenerate pose?)",
            constraint=c.name,
        )
    # Newton can also stall with finite numbers (C does not depend on the param, or has no
    # root): a param that leaves C != 0 must not pass for a solved one.
    stalled = stalled_at(p, final)
    if np.any(stalled):
        raise ConstraintError(
            f"constraint '{c.name}': no value of {', '.join(map(repr, missing))} makes C = 0 at "
            f"the pose for {int(np.sum(stalled))} instance(s) (C does not depend on it?); give "
            "it explicitly",
            constraint=c.name,
        )
    return unpack(p)


def _overflows(c: "Constraint", X: np.ndarray, params: Mapping[str, Any]) -> bool:
    """Does the error function overflow at ``X`` (a product of coordinates beyond 1.8e308)?
    Asked only when solving failed, so that the message says overflow when it is one rather
    than blaming the param ("C does not depend on it?") or the pose ("degenerate?")."""
    points = [X[..., i, :] for i in range(c.arity)]
    try:
        with np.errstate(over="raise", invalid="ignore", divide="ignore", under="ignore"):
            c.fn(*points, **params)
    except FloatingPointError:
        return True
    except Exception:  # noqa: BLE001 - any other failure is not an overflow
        return False
    return False
