"""Vectorized finite-difference gradients.

All instances of a constraint and all ``arity * d`` perturbations go through the error
function in **one** stacked call per method: the perturbed copies are stacked on a new
leading axis, which broadcasts against the params exactly as the batch axes do.  There is
never a Python loop over instances (the loops below run over the ``arity * d`` coordinates,
at most 12 of them).

Two details keep the quotients accurate far from the origin:

* the step is relative to the configuration's length scale (:mod:`.steps`);
* the divisor is the step *actually taken*, ``(x + h) - x``, which is exact in floating
  point, so the representation error of ``x + h`` does not become a gradient error.
"""

from __future__ import annotations

import math
import threading
import warnings
import weakref
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np

from .. import ops
from ..errors import ComplexStepWarning, user_stacklevel
from .methods import DEFAULT_METHOD, METHODS, Method
from .steps import length_scale_of_points, relative_step

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

CHUNK_BYTES = 1 << 21
"""Perturbed coordinates per point handed to one call of the error function (about the L2
cache).  A batch larger than this is split into equal blocks of instances (thousands each)
so the error function's temporaries stay in cache; smaller blocks slow the cheapest
constraints down (figures: ``docs/performance.md``).  A batch that fits is exactly one call."""


def _to_gradient(D: np.ndarray, batch: tuple, rows: int, arity: int, d: int) -> np.ndarray:
    """``(k, *batch, rows)`` difference quotients -> ``(*batch, rows, arity, d)``."""
    return D.transpose(tuple(range(1, D.ndim)) + (0,)).reshape(batch + (rows, arity, d))


class _Workspace(threading.local):
    """Reused buffers for the perturbed stacks (all points in one), one per dtype, grown on
    demand.

    Fresh multi-megabyte arrays cost page faults on every call (about as much as evaluating
    a cheap constraint, ``docs/performance.md``); the solver calls this every sweep.  The
    error function gets views of these buffers, valid until the next gradient call.
    """

    def __init__(self) -> None:
        self.buffers: dict[str, np.ndarray] = {}

    def get(self, shape: tuple, dtype) -> np.ndarray:
        n = math.prod(shape)
        key = np.dtype(dtype).str
        buf = self.buffers.get(key)
        if buf is None or buf.size < n:
            buf = self.buffers[key] = np.empty(max(n, 1), dtype=dtype)
        return buf[:n].reshape(shape)


_workspace = _Workspace()


def _stacked_points(
    coords: np.ndarray,
    arity: int,
    batch: tuple,
    nb: int,
    offsets: tuple,
    h: np.ndarray,
    dtype,
    taken: np.ndarray | None = None,
) -> list[np.ndarray]:
    """One ``(nb + m*k, *batch, d)`` array per point: ``nb`` unperturbed copies, then for each
    stencil offset ``o`` and coordinate ``j`` the configuration with ``x_j += o*h``.

    ``coords`` is coordinate-major, ``(k, n)``.  The stacks live component-major in one
    workspace buffer, ``(arity, d, rows, n)``, and the error function gets them as views with
    ``d`` last: ``p[..., 0]`` -- how every error function reads a point -- is then a dense
    array, and so is every temporary numpy makes from it (elementwise arithmetic is much
    faster than on interleaved ``(..., d)`` storage, ``docs/performance.md``).  The perturbed entries -- row
    ``nb + s*k + i*d + c``, component ``c`` of point ``i`` -- form one strided
    ``(arity, m, d, n)`` view: all shifts are a single add, and ``taken`` (when given,
    ``(m, k, n)``) receives the steps actually taken, ``(x + o*h) - x``, exact in floating
    point, in one subtraction.  Three ops whatever the arity.
    """
    k, n = coords.shape
    d = k // arity
    m = len(offsets)
    rows = nb + m * k
    W = _workspace.get((arity, d, rows, n), dtype)
    np.copyto(W, coords.reshape(arity, d, 1, n))
    item = W.itemsize
    diag = np.ndarray(
        (arity, m, d, n),
        dtype=W.dtype,
        buffer=W,
        offset=nb * n * item,
        strides=((d * rows + d) * n * item, k * n * item, (rows + 1) * n * item, item),
    )
    diag += np.multiply.outer(np.asarray(offsets), np.reshape(h, -1))[None, :, None, :]
    if taken is not None:
        out = taken.reshape(m, arity, d, n).transpose(1, 0, 2, 3)
        np.subtract(diag, coords.reshape(arity, 1, d, n), out=out)
    last = tuple(range(1, len(batch) + 2)) + (0,)  # d last (np.moveaxis, without its per-call checks)
    return [W[i].reshape((d, rows) + batch).transpose(last) for i in range(arity)]


_NONANALYTIC: "weakref.WeakKeyDictionary[Constraint, frozenset[str]]" = weakref.WeakKeyDictionary()
_NONANALYTIC_LOCK = threading.Lock()


def nonanalytic_ops(c: "Constraint") -> frozenset[str]:
    """The piecewise-analytic ops (``abs``, ``minimum``, ...) ``c`` has been seen to call
    under complex step.  Kept here, by the layer that observes them, not on the constraint
    (``Constraint.nonanalytic`` reads it)."""
    return _NONANALYTIC.get(c, frozenset())


def _note_nonanalytic(c: "Constraint", used: set[str]) -> None:
    """Record ``used`` for ``c``; warn (once per new op) so the user knows the derivative is
    undefined on the kink."""
    with _NONANALYTIC_LOCK:
        seen = _NONANALYTIC.get(c, frozenset())
        new = used - seen
        if not new:
            return
        _NONANALYTIC[c] = seen | used
    warnings.warn(
        ComplexStepWarning(
            f"constraint '{c.name}' uses {', '.join(sorted(used))} under complex step: "
            "the derivative is exact away from the kink, undefined on it"
        ),
        stacklevel=user_stacklevel(),
    )


def _evaluate_stencil(c: "Constraint", coords, arity, batch, params, m: Method, h, with_value):
    """``(f0, fv, taken)`` of one block, as ``m.combine`` takes them (one stacked call)."""
    k = coords.shape[0]
    d = k // arity
    complex_step = m.dtype is complex
    offsets = m.offsets
    n_off = len(offsets)
    rows = c.rows_for(d)
    # the unperturbed configuration: when the quotient needs it, or the value is asked for
    nb = 1 if (m.base or with_value) else 0
    if complex_step:
        # C from the real evaluation, not from Re f(x + ih) = f(x) - h^2 f''(x)/2 + ...: at a
        # satisfied energy-type constraint (C = 0 and grad C = 0 at rest) that residue, 1e-40,
        # and the gradient's of the same order made a full-size correction
        f0 = None
        if nb:
            real = _stacked_points(coords, arity, batch, 1, (), h, float)
            f0 = c.evaluate_points(real, params, check=False)[0]
        points = _stacked_points(coords, arity, batch, 0, offsets, h, m.dtype)
        with ops.nonanalytic_ops() as used:
            vals = c.evaluate_points(points, params, check=False)
        if used:
            _note_nonanalytic(c, used)
        return f0, vals.reshape((n_off, k) + batch + (rows,)), None
    taken = np.empty((n_off, k) + batch)
    points = _stacked_points(coords, arity, batch, nb, offsets, h, m.dtype, taken)
    vals = c.evaluate_points(points, params, check=False)
    f0 = vals[0] if nb else None
    fv = vals[nb:].reshape((n_off, k) + batch + (rows,))
    return f0, fv, taken


def _differences(c: "Constraint", coords, arity, batch, params, m: Method, h, with_value):
    """``(C or None, dC/dX)`` of one block by the stencil of ``m`` (one stacked call)."""
    f0, fv, taken = _evaluate_stencil(c, coords, arity, batch, params, m, h, with_value)
    combine = m.combine
    if combine is None:  # only the exact method has none, and it never comes here
        raise ValueError(f"gradient method '{m.name}' has no difference quotient")
    value, D = combine(f0, fv, taken, h)
    d = coords.shape[0] // arity
    return value, _to_gradient(D, batch, c.rows_for(d), arity, d)


def stencil(c: "Constraint", X: np.ndarray, params: Mapping[str, Any], method: str, step: float | None = None):
    """``(f0, fv, taken, h)``: the evaluations of ``method``'s stencil at ``X`` as its combine
    function receives them (:mod:`.quotients`), in one call -- for diagnostics that look
    inside a method, such as where the extrapolated method fell back
    (:func:`.quotients.extrapolation_fallbacks`).  ``fv`` is ``(offsets, k, *batch, rows)``
    with ``k = arity * d`` the coordinates."""
    m = METHODS.get(method)
    if m is None or m.exact:
        raise ValueError(METHODS.unknown(method) if m is None else f"{method} has no stencil")
    X = np.asarray(X, dtype=float)
    batch = X.shape[:-2]
    arity, d = X.shape[-2:]
    coords = np.ascontiguousarray(X.reshape((math.prod(batch), arity * d)).T)
    with np.errstate(all="ignore"):
        h = _step(m, relative_step(m.default_step, step), coords, arity, d, batch)
        f0, fv, taken = _evaluate_stencil(c, coords, arity, batch, params, m, h, with_value=False)
    return f0, np.array(fv), taken, h


def _step(m: Method, rel: float, coords: np.ndarray, arity: int, d: int, batch: tuple) -> np.ndarray:
    """The absolute step per configuration: ``rel`` times the length scale (a power of two
    for a ``binary_step`` method)."""
    h = rel * length_scale_of_points(coords.reshape(arity, d, -1).transpose(0, 2, 1))
    h = h.reshape(batch)
    if m.binary_step:
        h = np.exp2(np.round(np.log2(h)))
    return h


@overload
def value_and_gradient(
    c: "Constraint",
    X: np.ndarray,
    params: Mapping[str, Any],
    method: str = ...,
    step: float | None = ...,
    with_value: Literal[True] = ...,
) -> tuple[np.ndarray, np.ndarray]: ...
@overload
def value_and_gradient(
    c: "Constraint",
    X: np.ndarray,
    params: Mapping[str, Any],
    method: str = ...,
    step: float | None = ...,
    *,
    with_value: bool,
) -> tuple[np.ndarray | None, np.ndarray]: ...
def value_and_gradient(
    c: "Constraint",
    X: np.ndarray,
    params: Mapping[str, Any],
    method: str = DEFAULT_METHOD,
    step: float | None = None,
    with_value: bool = True,
) -> tuple[np.ndarray | None, np.ndarray]:
    """``(C, dC/dX)`` shaped ``(..., rows)`` and ``(..., rows, arity, d)``, unvalidated.

    Non-finite entries are returned as they are; callers decide (the public
    ``Constraint.gradient`` raises, the solver skips the instance).  ``with_value=False``
    saves central/Richardson the evaluation of the unperturbed configuration and returns
    ``None`` for ``C``.
    """
    m = METHODS.get(method)
    if m is None:
        raise ValueError(METHODS.unknown(method))
    if m.exact:
        return c.symbolic(X.shape[-1]).value_and_gradient(X, params)
    if np.iscomplexobj(X):
        raise ValueError("finite differences need real positions")
    rel = relative_step(m.default_step, step)
    X = np.asarray(X, dtype=float)
    batch = X.shape[:-2]
    arity, d = X.shape[-2:]
    n = math.prod(batch)
    stacked = len(m.offsets) * arity * d + 1
    block = max(1, CHUNK_BYTES // (stacked * d * np.dtype(m.dtype).itemsize))
    if n > block:
        block = -(-n // -(-n // block))  # equal blocks: no small, overhead-bound remainder
        flat = _flat_params(c, params, batch, d)
        if flat is not None:
            Xf = X.reshape((n, arity, d))
            shared, per_instance = flat
            parts = [
                _block(
                    c,
                    Xf[s : s + block],
                    {**shared, **{k: v[s : s + block] for k, v in per_instance.items()}},
                    m,
                    rel,
                    with_value,
                )
                for s in range(0, n, block)
            ]
            rows = c.rows_for(d)
            f0 = None if parts[0][0] is None else np.concatenate([p[0] for p in parts]).reshape(batch + (rows,))
            grad = np.concatenate([p[1] for p in parts]).reshape(batch + (rows, arity, d))
            return f0, grad
    return _block(c, X, params, m, rel, with_value)


def _flat_params(c: "Constraint", params: Mapping[str, Any], batch: tuple, d: int) -> tuple[dict, dict] | None:
    """``(shared, per_instance)``: the params the same for every instance (a scalar, or a
    ``(d,)`` vector of a vector param: never sliced into blocks), and the others broadcast to
    the batch and flattened like it; None when they don't broadcast (then the batch is
    evaluated in one call and the error function decides)."""
    n = math.prod(batch)
    shared, out = {}, {}
    for name, value in params.items():
        spec = c.param_specs.get(name)
        trailing = spec.resolved_shape(d) if spec is not None else ()
        arr = np.asarray(value)
        if arr.dtype.kind not in "fciub":
            return None
        if arr.ndim <= len(trailing):
            shared[name] = value  # the same for every instance
            continue
        try:
            out[name] = np.broadcast_to(arr, batch + trailing).reshape((n,) + trailing)
        except ValueError:
            return None
    return shared, out


def _block(c: "Constraint", X: np.ndarray, params, m: Method, rel: float, with_value: bool):
    batch = X.shape[:-2]
    arity, d = X.shape[-2:]
    # coordinate-major (k, n) in one copy: for the solver's coordinate-major blocks, no copy
    coords = np.ascontiguousarray(X.reshape((math.prod(batch), arity * d)).T)
    with np.errstate(all="ignore"):
        h = _step(m, rel, coords, arity, d, batch)
        return _differences(c, coords, arity, batch, params, m, h, with_value)
