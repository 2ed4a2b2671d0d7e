"""``@cl.constraint``: an error function becomes a :class:`Constraint`.

The user writes only ``C(points..., **params)``; the constraint object validates calls,
differentiates (finite differences or sympy) and solves missing params from a pose.

Shapes, everywhere:

* ``X`` is ``(..., arity, d)``: a batch of configurations, point after point;
* ``error`` is ``(...)`` for ``rows == 1`` and ``(..., rows)`` otherwise;
* ``gradient`` is ``(..., arity, d)`` or ``(..., rows, arity, d)``.

Internally every value keeps a rows axis, ``(..., rows)``, so the gradient and solver code
has one shape to handle; the public methods drop it when ``rows == 1``.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import io
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import PASS_THROUGH, ConstraintError
from ..names import check_name
from ..validation import is_integer
from .delegates import CODEGEN, GRADIENT, NONANALYTIC, SYMBOLIC
from .params import convert_params, read_only

KINDS = ("equality", "inequality")

Vector = ("d",)
"""Annotation for a param that is a vector of the point dimension: ``normal: cl.Vector``."""

Matrix = ("d", "d")
"""Annotation for a ``d x d`` matrix param."""

Scalar = ()
"""Annotation for a scalar param (the default)."""

_MISSING = inspect.Parameter.empty


@dataclass(frozen=True)
class ParamSpec:
    """A keyword param of an error function: its name, per-instance shape and default.

    ``shape`` entries are ints or ``"d"`` (the point dimension), e.g. ``("d",)`` for a normal.
    """

    name: str
    shape: tuple = ()
    default: Any = _MISSING

    @property
    def required(self) -> bool:
        return self.default is _MISSING

    def resolved_shape(self, d: int) -> tuple[int, ...]:
        return tuple(d if s == "d" else int(s) for s in self.shape)


def _annotation_shape(fn_name: str, pname: str, ann: Any) -> tuple:
    if ann is _MISSING or ann is None:
        return ()
    if isinstance(ann, str):  # `from __future__ import annotations` left it unevaluated
        tail = ann.rsplit(".", 1)[-1].strip()
        return {"Vector": Vector, "Matrix": Matrix, "Scalar": Scalar}.get(tail, ())
    if isinstance(ann, tuple) and all(s == "d" or isinstance(s, int) for s in ann):
        return ann
    if ann in (float, int):
        return ()
    raise TypeError(
        f"constraint '{fn_name}': param '{pname}' has annotation {ann!r}; use cl.Scalar, "
        "cl.Vector, cl.Matrix or a tuple of ints and 'd'"
    )


class Constraint:
    """A constraint defined by its error function.

    Made by :func:`constraint`; attributes ``name, arity, rows, kind, params, dims``.

    >>> import numpy as np
    >>> import constraint_lab as cl
    >>> @cl.constraint(arity=2)
    ... def distance(a, b, rest):
    ...     return cl.ops.norm(a - b) - rest
    >>> X = np.array([[[0.0, 0.0], [3.0, 4.0]]])
    >>> distance.error(X, rest=1.0)
    array([4.])
    >>> np.round(distance.gradient(X, rest=1.0), 6)
    array([[[-0.6, -0.8],
            [ 0.6,  0.8]]])
    """

    def __init__(
        self,
        fn: Callable,
        *,
        arity: int,
        name: str | None = None,
        kind: str = "equality",
        rows: int | str = 1,
        dims: Iterable[int] = (2, 3),
        sampler: Callable | None = None,
    ):
        self.fn = fn
        default = getattr(fn, "__name__", None)
        name = name or ("lambda" if default == "<lambda>" else default)  # a quick lambda is fine
        why = check_name(name)
        if why is not None:  # names reach generated code, file names, tables and logs
            raise TypeError(f"constraint name {why}")
        self.name: str = str(name)  # check_name accepts only strings
        if not callable(fn):
            raise TypeError(f"constraint '{self.name}': the error function {fn!r} is not callable")
        if not is_integer(arity) or arity < 1:
            raise TypeError(f"constraint '{self.name}': arity must be a positive int, got {arity!r}")
        if kind not in KINDS:
            raise TypeError(f"constraint '{self.name}': kind must be one of {KINDS}, got {kind!r}")
        if rows != "d" and (not is_integer(rows) or int(rows) < 1):
            raise TypeError(
                f"constraint '{self.name}': rows must be a positive int or 'd' (one row per coordinate), got {rows!r}"
            )
        dims = tuple(int(x) for x in dims)
        if not dims or any(x not in (2, 3) for x in dims):
            raise TypeError(f"constraint '{self.name}': dims must be drawn from (2, 3), got {dims!r}")
        self.arity = int(arity)
        self.kind = kind
        self.rows: int | str = rows if rows == "d" else int(rows)
        self.dims = dims
        self.sampler = sampler
        self.param_specs: dict[str, ParamSpec] = self._inspect_signature(fn)
        self.params: tuple[str, ...] = tuple(self.param_specs)
        mismatch = _arity_mismatch(fn, self.name, arity, rows, dims)
        if mismatch:
            raise TypeError(mismatch)
        self.doc = inspect.getdoc(fn) or ""
        functools.update_wrapper(self, fn)

    # ----------------------------------------------------------------- construction

    def _inspect_signature(self, fn: Callable) -> dict[str, ParamSpec]:
        try:
            sig = inspect.signature(fn)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"constraint '{self.name}': cannot read the signature: {exc}") from None
        try:
            annotations = inspect.get_annotations(fn, eval_str=True)
        except Exception:  # unresolvable string annotations: fall back to the raw strings
            annotations = getattr(fn, "__annotations__", {}) or {}
        positional: list[str] = []
        specs: dict[str, ParamSpec] = {}
        for p in sig.parameters.values():
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                raise TypeError(
                    f"constraint '{self.name}': *args/**kwargs are not supported; name every point and param"
                )
            if len(positional) < self.arity and p.kind != p.KEYWORD_ONLY and p.default is _MISSING:
                positional.append(p.name)
                continue
            shape = _annotation_shape(self.name, p.name, annotations.get(p.name, _MISSING))
            specs[p.name] = ParamSpec(p.name, shape, p.default)
        if len(positional) != self.arity:
            raise TypeError(
                f"constraint '{self.name}': arity={self.arity} but the function takes "
                f"{len(positional)} point argument(s) ({', '.join(positional) or 'none'})"
            )
        self.point_names: tuple[str, ...] = tuple(positional)
        return specs

    # ----------------------------------------------------------------- describing

    @property
    def summary(self) -> str:
        """First line of the docstring."""
        return self.doc.strip().splitlines()[0] if self.doc.strip() else ""

    def rows_for(self, d: int) -> int:
        """The number of rows in dimension ``d``: ``rows``, or ``d`` for ``rows="d"`` (a
        vector-valued constraint with one row per coordinate, such as an attachment)."""
        return d if self.rows == "d" else int(self.rows)

    def describe(self) -> dict[str, Any]:
        """Plain-data description (used by ``list --json``)."""
        return {
            "name": self.name,
            "arity": self.arity,
            "rows": self.rows,
            "kind": self.kind,
            "params": list(self.params),
            "dims": list(self.dims),
            "doc": self.summary,
        }

    def __repr__(self) -> str:
        return (
            f"<Constraint {self.name!r} arity={self.arity} rows={self.rows} kind={self.kind} "
            f"params={list(self.params)} dims={list(self.dims)}>"
        )

    def __call__(self, *points, **params):
        """Call the raw error function (no validation)."""
        return self.fn(*points, **params)

    # ----------------------------------------------------------------- validation

    def check_points(self, X: Any) -> np.ndarray:
        """``X`` as an array ``(..., arity, d)``, or :class:`ConstraintError` saying why not."""
        X = np.asarray(X)
        if X.dtype.kind not in "fciubO":
            raise ConstraintError(
                f"constraint '{self.name}': positions must be numeric, got dtype {X.dtype}",
                constraint=self.name,
            )
        if X.ndim < 2 or X.shape[-2] != self.arity:
            raise ConstraintError(
                f"constraint '{self.name}' takes {self.arity} point(s): X must be shaped "
                f"(..., {self.arity}, d), got {X.shape}",
                constraint=self.name,
            )
        if X.shape[-1] not in self.dims:
            raise ConstraintError(
                f"constraint '{self.name}' is declared for dims {self.dims}, got d={X.shape[-1]}",
                constraint=self.name,
            )
        if X.dtype.kind in "iub":
            X = X.astype(float)
        return X  # object arrays (sympy, mpmath) pass as they are

    def resolve_params(
        self,
        params: Mapping[str, Any],
        *,
        partial: bool = False,
        X: np.ndarray | None = None,
        error: type[Exception] = ConstraintError,
    ) -> dict:
        """Every param: the given ones converted and checked for the points ``X`` (their
        dimension and batch; None: values only), defaults filled; ``partial`` allows missing
        required params.  The one conversion of ``error``, ``gradient``, ``solve_params`` and
        ``Scene.add`` (:func:`constraint_lab.authoring.params.convert_params`)."""
        d, batch = (None, None) if X is None else (X.shape[-1], X.shape[:-2])
        return convert_params(self, params, d=d, batch=batch, partial=partial, error=error)

    def evaluate(self, X: np.ndarray, params: Mapping[str, Any], *, check: bool = True) -> np.ndarray:
        """The error as ``(..., rows)`` for checked points ``X`` and complete ``params``.

        With ``check`` a NaN/inf output is a :class:`ConstraintError`; without it non-finite
        values are returned for the caller (the solver) to mask.
        """
        points = [X[..., i, :] for i in range(self.arity)]
        return self.evaluate_points(points, params, check=check)

    def evaluate_points(self, points: list[np.ndarray], params: Mapping[str, Any], *, check: bool = True) -> np.ndarray:
        """:meth:`evaluate` on one array ``(..., d)`` per point: the one place the user's
        function is called.  Finite differences pass contiguous per-point stacks here, which
        numpy evaluates markedly faster than strided views of an ``(..., arity, d)`` array."""
        points = [read_only(p) for p in points]
        try:
            with np.errstate(all="ignore"):
                out = self.fn(*points, **params)
        except ConstraintError:
            raise
        except ValueError as exc:
            if "read-only" not in str(exc):
                raise self._raised(exc) from exc
            raise ConstraintError(
                f"constraint '{self.name}': the error function modified its input points or "
                "params in place (a -= b, a[..., 0] = ..., rest += 1); write a = a - b instead",
                constraint=self.name,
            ) from exc
        except PASS_THROUGH:
            raise
        except BaseException as exc:  # sys.exit(), asyncio.CancelledError, pytest.fail too
            raise self._raised(exc) from exc
        return self._shape_output(out, points[0], check)

    def _raised(self, exc: BaseException) -> ConstraintError:
        """The error function raised: say so with the user's line, and for a Python ``if`` on
        a coordinate (numpy's "truth value ... is ambiguous") what to write instead."""
        from .blame import blame

        where = blame(exc, self.fn)
        at = f" {where}" if where else ""
        if "truth value of an array" in str(exc):
            return ConstraintError(
                f"constraint '{self.name}': the error function branches with a Python "
                f"if/and/or/not on an array{at}; it runs on whole batches of configurations, so "
                f"write the branch with ops.where(cond, a, b) (or ops.minimum, ops.maximum) "
                f"({type(exc).__name__}: {exc})",
                constraint=self.name,
            )
        return ConstraintError(
            f"constraint '{self.name}': the error function raised {type(exc).__name__}: {exc}{at}",
            constraint=self.name,
        )

    def _shape_output(self, out: Any, point: np.ndarray, check: bool) -> np.ndarray:
        out = np.asarray(out)
        batch = point.shape[:-1]
        rows = self.rows_for(point.shape[-1])
        expected = batch + (rows,)
        if out.dtype.kind == "O":
            raise ConstraintError(
                f"constraint '{self.name}' returned Python objects, not numbers (a math.* or "
                "sympy call instead of constraint_lab.ops?)",
                constraint=self.name,
            )
        if out.dtype.kind not in "fciub":
            raise ConstraintError(
                f"constraint '{self.name}' returned dtype {out.dtype}, not numbers",
                constraint=self.name,
            )
        if out.dtype.kind == "b":
            raise ConstraintError(
                f"constraint '{self.name}' returned booleans, not numbers (a comparison? an "
                "inequality returns C, satisfied when C >= 0)",
                constraint=self.name,
            )
        if point.dtype.kind != "c" and out.dtype.kind == "c":
            out = self._real_part(out, check)
        if point.dtype.kind == "c" and out.dtype.kind != "c":
            raise ConstraintError(
                f"constraint '{self.name}' dropped the imaginary part under complex step (a "
                "non-analytic call such as np.abs, np.real or float(), or C does not depend on "
                "its points at all); use constraint_lab.ops",
                constraint=self.name,
            )
        try:
            if rows == 1 and out.shape != expected:
                # one value per configuration, broadcasting like the params do: `rest - 1.0`
                # with a per-instance rest is (k,) against a stacked batch (m, k)
                out = np.broadcast_to(out, batch)[..., None]
            if out.shape != expected:
                out = np.broadcast_to(out, expected)
        except ValueError:
            want = batch if rows == 1 else expected
            raise ConstraintError(
                f"constraint '{self.name}' returned shape {out.shape} for a batch of shape {batch}; expected {want}",
                constraint=self.name,
            ) from None
        if out.dtype.kind in "iub":
            out = out.astype(float)
        if check and not np.all(np.isfinite(out)):
            bad = ~np.isfinite(out).reshape(-1, rows).all(axis=-1)
            raise ConstraintError(
                f"constraint '{self.name}' returned NaN or inf for {int(bad.sum())} of {bad.size} configuration(s)",
                constraint=self.name,
            )
        return out

    def _real_part(self, out: np.ndarray, check: bool) -> np.ndarray:
        """Complex values for real points (np.emath.sqrt of a negative, complex arithmetic):
        a zero imaginary part is dropped; a nonzero one is an error, or NaN unchecked."""
        real = out.imag == 0
        if np.all(real):
            return out.real
        if check:
            raise ConstraintError(
                f"constraint '{self.name}' returned complex values for real points in "
                f"{int(np.sum(~real))} place(s) (the square root or log of a negative number?)",
                constraint=self.name,
            )
        return np.where(real, out.real, np.nan)

    # ----------------------------------------------------------------- public API

    def error(self, X: Any, **params) -> np.ndarray:
        """``C(X)``: ``(...)`` for ``rows == 1``, ``(..., rows)`` otherwise."""
        X = self.check_points(X)
        out = self.evaluate(X, self.resolve_params(params, X=X))
        return out[..., 0] if self.rows_for(X.shape[-1]) == 1 else np.array(out)

    def gradient(self, X: Any, method: str | None = "central", step: float | None = None, **params) -> np.ndarray:
        """``dC/dX``: ``(..., arity, d)`` (or ``(..., rows, arity, d)``).

        ``method`` is a name of ``constraint_lab.gradients.METHODS`` (``forward | central |
        complex | richardson | extrapolated | symbolic``; ``None`` is the default, central,
        :data:`constraint_lab.gradients.DEFAULT_METHOD`); ``step`` overrides the default
        *relative* step (multiplied by the configuration's length scale, see
        ``docs/gradients.md``).
        """
        X = self.check_points(X)
        params = self.resolve_params(params, X=X)
        # C itself first: where it is NaN, inf or complex the gradient means nothing, though
        # complex step would still return finite numbers there.
        self.evaluate(X, params)
        method, grad = GRADIENT(self, X, params, method, step)
        if not np.all(np.isfinite(grad)):
            bad = ~np.isfinite(grad).reshape(grad.shape[: X.ndim - 2] + (-1,)).all(axis=-1)
            raise ConstraintError(
                f"constraint '{self.name}': the {method} gradient is NaN or inf for "
                f"{int(np.sum(bad))} of {max(bad.size, 1)} configuration(s) (a singular pose?)",
                constraint=self.name,
            )
        return grad[..., 0, :, :] if self.rows_for(X.shape[-1]) == 1 else grad

    def symbolic(self, d: int):
        """The exact expression and lambdified gradient for dimension ``d`` (cached).

        Raises :class:`constraint_lab.NotTraceable` with the reason when the function cannot
        be traced with sympy.
        """
        return SYMBOLIC(self, d)

    @property
    def nonanalytic(self) -> frozenset[str]:
        """Piecewise-analytic ops (``abs``, ``minimum``, ...) seen under complex step (the
        finite differences record them; see ``docs/gradients.md``)."""
        return NONANALYTIC(self)

    def codegen(self, lang: str = "c", dim: int | None = None, *, function: str | None = None) -> str:
        """Source of the exact ``C`` and ``dC/dx``: ``lang`` ``"c"`` (C99), ``"python"``
        (numpy) or ``"warp"`` (NVIDIA Warp), the choices of
        :data:`constraint_lab.codegen.LANGUAGES`.

        ``dim`` defaults to the last declared dim; ``function`` names the generated function
        (default: the constraint's name made an identifier).  Raises
        :class:`constraint_lab.NotTraceable` when the function cannot be traced.  The same as
        :func:`constraint_lab.codegen.generate`.
        """
        return CODEGEN(self, lang, dim, function=function)

    def solve_params(self, X: Any, **given) -> dict[str, np.ndarray]:
        """All params, with the missing ones solved so that ``C = 0`` at pose ``X``."""
        from .params import solve_params

        return solve_params(self, self.check_points(X), given)


PROBE_SAMPLES = 5
"""Configurations of the decoration-time arity probe: not 1, 2 or 3, so a point given where
a param is expected (or the reverse) cannot broadcast by accident against ``d``."""


def _split(fn: Callable, arity: int) -> tuple[list[str], dict[str, tuple]] | None:
    """The point names and the params (name -> annotated shape) ``fn`` has with ``arity``
    points, as :meth:`Constraint._inspect_signature` assigns them; None if impossible."""
    try:
        sig = inspect.signature(fn)
        annotations = inspect.get_annotations(fn, eval_str=True)
    except Exception:
        return None
    points: list[str] = []
    params: dict[str, tuple] = {}
    for p in sig.parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            return None
        if len(points) < arity and p.kind != p.KEYWORD_ONLY and p.default is _MISSING:
            points.append(p.name)
        elif p.default is _MISSING:
            try:
                params[p.name] = _annotation_shape("", p.name, annotations.get(p.name, _MISSING))
            except TypeError:
                return None
    return (points, params) if len(points) == arity else None


def _probe(fn: Callable, arity: int, rows: int | str, dims: Iterable[int], *, per_configuration: bool = False) -> bool:
    """Does ``fn`` evaluate with ``arity`` points on a small float batch, to the right shape?

    Points are ``(5, d)``; required params are scalars (their annotated shape), or with
    ``per_configuration`` one value per configuration, ``(5, *shape)``, as params solved from
    a pose are.  Defaults are left to the function.  Any exception is a "no": the probe only
    ever *adds* a diagnosis, never a failure of its own.
    """
    split = _split(fn, arity)
    if split is None:
        return False
    points, params = split
    d = tuple(dims)[0]
    rng = np.random.default_rng(0)
    n = PROBE_SAMPLES
    lead = (n,) if per_configuration else ()
    args = [rng.normal(size=(n, d)) for _ in points]
    kwargs = {
        name: 0.5 + 0.1 * rng.random(lead + tuple(d if s == "d" else int(s) for s in shape))
        for name, shape in params.items()
    }
    expected = (n,) if rows == 1 else (n, d if rows == "d" else int(rows))
    try:
        with np.errstate(all="ignore"), contextlib.redirect_stdout(io.StringIO()):
            out = np.asarray(fn(*args, **kwargs))
        return out.dtype.kind in "fciub" and np.broadcast_shapes(out.shape, expected) == expected
    except BaseException as exc:  # noqa: BLE001 - a probe; KeyboardInterrupt still stops
        if isinstance(exc, KeyboardInterrupt):
            raise
        return False


def _arity_mismatch(fn: Callable, name: str, arity: int, rows, dims) -> str | None:
    """The sentence for an arity that makes a param a point (or a point a param), found by
    evaluating once on 5 configurations: the declared arity fails there while one point more
    or fewer works.  None when the declared arity works, or no neighbour does either (then the
    function has another problem, which the harness reports with its own message)."""

    def works(k: int, per: bool) -> bool:
        return k >= 1 and _probe(fn, k, rows, dims, per_configuration=per)

    if works(arity, False):
        if works(arity, True) or not works(arity + 1, True):
            return None
        # fine with a scalar param, broken with one value per configuration, fine as a point
        split = _split(fn, arity + 1)
        if split is None:
            return None
        moved = split[0][-1]
        return (
            f"constraint '{name}': arity={arity} makes '{moved}' a param, but the function fails "
            f"when '{moved}' has one value per configuration (as params solved from a pose do) "
            f"and works with '{moved}' as a point (arity={arity + 1}); write "
            f"@cl.constraint(arity={arity + 1}), or broadcast the param ({moved}[..., None])"
        )
    for k in (arity - 1, arity + 1):
        if works(k, False):
            declared, working = _split(fn, arity), _split(fn, k)
            if declared is None or working is None:
                return None
            if k < arity:
                moved = declared[0][-1]
                role = "a point (an array shaped (..., d))", "a param"
            else:
                moved = working[0][-1]
                role = "a param", "a point"
            return (
                f"constraint '{name}': arity={arity} makes '{moved}' {role[0]}, but the function "
                f"uses it as {role[1]} (it works with arity={k}); write @cl.constraint(arity={k})"
            )
    return None


def constraint(
    arity: int,
    name: str | None = None,
    kind: str = "equality",
    rows: int | str = 1,
    dims: Iterable[int] = (2, 3),
    sampler: Callable | None = None,
) -> Callable[[Callable], Constraint]:
    """Decorator: turn an error function into a :class:`Constraint`.

    ``sampler(rng, n, d)`` may return ``X`` shaped ``(n, arity, d)`` or ``(X, params)``;
    the comparison harness uses it instead of random poses.

    >>> import constraint_lab as cl
    >>> @cl.constraint(arity=2, kind="inequality")
    ... def tether(a, b, max_length):
    ...     '''Points stay within max_length of each other.'''
    ...     return max_length - cl.ops.norm(a - b)
    >>> tether.name, tether.arity, tether.kind, tether.params
    ('tether', 2, 'inequality', ('max_length',))

    The arity is required: a bare ``@cl.constraint`` raises ``TypeError`` with the call to
    write (the arity that evaluates is suggested); it is not guessed silently, since a required
    param such as ``rest`` looks exactly like one more point.
    """
    if callable(arity) and not isinstance(arity, int):
        raise TypeError(_bare_decorator_message(arity))

    def wrap(fn: Callable) -> Constraint:
        return Constraint(fn, arity=arity, name=name, kind=kind, rows=rows, dims=dims, sampler=sampler)

    return wrap


def _bare_decorator_message(fn: Callable) -> str:
    """``@cl.constraint`` without parentheses: the call form, with the arity that works."""
    fname = getattr(fn, "__name__", "the function")
    try:
        sig = f"def {fname}{inspect.signature(fn)}"
        npos = sum(
            1
            for p in inspect.signature(fn).parameters.values()
            if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is _MISSING
        )
    except (TypeError, ValueError):
        sig, npos = f"def {fname}(...)", 0
    working = [k for k in range(1, npos + 1) if _probe(fn, k, 1, (2, 3), per_configuration=True)]
    if len(working) == 1:
        k = working[0]
        points = ", ".join(_split(fn, k)[0])  # type: ignore[index]
        hint = f"@cl.constraint(arity={k}) (its {k} point(s): {points})"
    else:
        hint = "@cl.constraint(arity=N), N the number of points"
    return (
        f"@cl.constraint needs its arity: write {hint} above {sig} "
        "-- the decorator is called with arguments, not used bare"
    )
