"""Exact gradients: trace the same error function with sympy.

The user's function is called once with points that are object arrays of real sympy symbols
(and params that are symbols); whatever it returns is the exact expression of ``C``.  Its
Jacobian is lambdified with common-subexpression elimination into a batched numpy function,
and -- for references -- into an mpmath function evaluated at extended precision.

**Far from the origin.**  The first point ``a`` is traced as its coordinates, every other
point ``b`` as ``a + db`` with ``db`` a symbol of its own (the coordinate difference
``b - a``).  A function written in differences then traces to an expression in the ``db``
alone -- ``(b - a)`` is ``db`` the moment sympy adds ``a + db - a`` -- and no later rewrite
can expand it into ``b/6 - a/6`` or ``b_x*c_y - a_x*c_y ...``, which cancel catastrophically
a million units from the origin.  The evaluators compute ``db = b - a`` first (exact in
float64 when the points are close, Sterbenz) and everything else from the differences, so the
gradient keeps its full precision wherever the configuration sits.  ``expr``/``jacobian``
show the same expression with ``db`` written back as ``b - a``.

**Constants.**  A float constant that is the double nearest a small fraction (the ``1/6``
that ``/ 6.0`` becomes) is made that exact rational; others stay the exact double.  All are
printed at full precision (sympy's own numpy printer writes 15 digits).

A function that cannot be traced raises :class:`constraint_lab.NotTraceable` saying why.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy
from sympy.core.function import AppliedUndef
from sympy.printing.numpy import NumPyPrinter

from ..authoring.blame import blame
from ..errors import NotTraceable
from ..ops import TraceArray, register_sympy_pi

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

AXES = "xyz"
"""Coordinate names of the traced symbols (``a_x``, ``rest_y``): the generated code's too."""

SMALL_DENOMINATOR = 10**6
"""A float constant becomes ``p/q`` (``q`` at most this) when ``p/q`` rounds to it."""


class _FullPrecisionNumPyPrinter(NumPyPrinter):
    """lambdify's numpy printer with floats at full precision (the stock one prints 15
    significant digits: ``0.166666666666667`` is 2e-15 off the double it stands for)."""

    def _print_Float(self, expr):
        return repr(float(expr))


# what lambdify gives its own printer
_LAMBDIFY_SETTINGS = {
    "fully_qualified_modules": False,
    "inline": True,
    "allow_unknown_functions": True,
    "user_functions": {},
}


def exact_constants(expr: sympy.Basic) -> sympy.Basic:
    """``expr`` with each 53-bit float that is the double nearest a small fraction replaced
    by that fraction (``0.16666666666666666`` -> ``1/6``, ``2.0`` -> ``2``).

    The user wrote ``/ 6.0``; sympy kept ``Float(1/6.0)`` times the rest, which a printer
    then rounds a second time.  The fraction is what was meant, within half an ulp of the
    double, and sympy keeps fractions exact when it combines terms.
    """
    from fractions import Fraction

    swap = {}
    for f in expr.atoms(sympy.Float):
        value = float(f)
        if not np.isfinite(value) or sympy.Float(value) != f:
            continue  # not a double (more precise, or inf/nan): keep it as it is
        q = Fraction(value).limit_denominator(SMALL_DENOMINATOR)
        if float(q) == value:
            swap[f] = sympy.Rational(q.numerator, q.denominator)
    return expr.xreplace(swap) if swap else expr


def _why(exc: Exception, fn=None) -> str:
    """Why tracing failed, naming the offending operation: the line of the user's function
    that raised (``at plugins/bend.py:12 `k = np.linalg.norm(a)```) and sympy's or numpy's
    own words."""
    text = f"{type(exc).__name__}: {exc}"
    low = text.lower()
    where = blame(exc, fn)
    at = f" {where}" if where else ""
    if "truth value" in low or "relational" in low:
        return (
            f"a Python branch (if/and/or/min/max/bool) on a traced value{at}; use ops.where, "
            f"ops.minimum or ops.maximum ({text})"
        )
    # sympy's "Cannot convert expression to float", Python's "float() argument must be ...",
    # and numpy's refusal to turn an array of symbols into one number (float(a[..., 0]),
    # math.sqrt(a[..., 0]): the traced points are arrays)
    if ("float" in low and ("convert" in low or "argument" in low)) or "converted to python scalars" in low:
        return f"a conversion of a traced value to a number (float(), math.*){at} ({text})"
    if isinstance(exc, (AttributeError, TypeError)):
        return f"a numpy or math call that rejects symbols{at}; use constraint_lab.ops ({text})"
    return f"the error function raised {text}{at}"


class SymbolicConstraint:
    """The traced constraint for one dimension ``d``.

    Attributes: ``expr`` (``rows x 1`` sympy Matrix of C), ``jacobian`` (``rows x arity*d``),
    ``point_symbols`` (``(arity, d)`` object array), ``param_symbols`` (name -> symbol or
    object array).  Methods evaluate batched in float64 or, one configuration at a time, in
    mpmath at ``dps`` digits.
    """

    def __init__(
        self,
        constraint: "Constraint",
        d: int,
        expr_in_differences: sympy.Matrix,
        point_symbols: np.ndarray,
        param_symbols: dict[str, Any],
        differences: dict[sympy.Symbol, tuple[sympy.Symbol, sympy.Symbol]],
    ):
        self.constraint = constraint
        self.d = d
        self.point_symbols = point_symbols
        self.param_symbols = param_symbols
        self.coordinates = list(point_symbols.reshape(-1))
        self.param_args = [s for v in param_symbols.values() for s in np.asarray(v, dtype=object).reshape(-1)]
        self.args = self.coordinates + self.param_args
        #: ``db -> (b, a)``: the difference symbols and the coordinates they stand for
        self.differences = differences
        # The variables the expression is written in: the first point's coordinates, then the
        # differences of the others from it (in point order), then the params.
        first = list(point_symbols[0]) if len(point_symbols) else []
        self.variables = first + list(differences) + self.param_args
        self.expr_in_differences = expr_in_differences
        self.jacobian_in_differences = self._jacobian(expr_in_differences, first)
        back = {db: b - a for db, (b, a) in differences.items()}
        self.expr = expr_in_differences.xreplace(back)
        self.jacobian = self.jacobian_in_differences.xreplace(back)
        outputs = list(expr_in_differences) + list(self.jacobian_in_differences)
        # dummify: a param named like a module function (exp, numpy) must not shadow it
        self._numpy = sympy.lambdify(
            self.variables,
            outputs,
            modules="numpy",
            cse=True,
            dummify=True,
            printer=_FullPrecisionNumPyPrinter(_LAMBDIFY_SETTINGS),
        )
        self._mpmath: Callable[..., Any] | None = None
        self._outputs = outputs

    def _jacobian(self, E: sympy.Matrix, first: list) -> sympy.Matrix:
        """``dE/dx`` in the original coordinates, by the chain rule through ``b = a + db``:
        ``dE/db = dE/d(db)`` and ``dE/da = dE/da|_db - sum_b dE/d(db)``.  The first term is 0
        for a function written in differences (``a`` cancelled when it was traced)."""
        c, d = self.constraint, self.d
        by_point: list[list[Any]] = [[] for _ in range(c.arity)]
        deltas = list(self.differences)
        partial = {s: E.diff(s) for s in deltas}
        for i in range(1, c.arity):
            by_point[i] = [partial[s] for s in deltas[(i - 1) * d : i * d]]
        for j, a in enumerate(first):
            col = E.diff(a)
            for i in range(1, c.arity):
                col = col - by_point[i][j]
            by_point[0].append(col)
        cols = [col for point in by_point for col in point]
        return sympy.Matrix.hstack(*cols) if cols else sympy.zeros(E.shape[0], 0)

    # ----------------------------------------------------------------- describing

    @property
    def scalar_expr(self) -> sympy.Expr:
        """``C`` itself when ``rows == 1``."""
        return self.expr[0] if self.expr.shape[0] == 1 else self.expr

    def __repr__(self) -> str:
        return f"<SymbolicConstraint {self.constraint.name!r} d={self.d}: {self.scalar_expr}>"

    # ----------------------------------------------------------------- evaluation

    def _flat_args(self, X: np.ndarray, params: Mapping[str, Any]) -> list:
        """The lambdified functions' arguments: ``a``, then ``b - a`` (computed here, from the
        float64 coordinates), ..., then the params."""
        c = self.constraint
        args = [X[..., 0, j] for j in range(self.d)] if c.arity else []
        args += [X[..., i, j] - X[..., 0, j] for i in range(1, c.arity) for j in range(self.d)]
        for name, sym in self.param_symbols.items():
            shape = np.shape(sym)
            value = np.asarray(params[name], dtype=float)
            if shape:
                value = np.broadcast_to(value, value.shape[: value.ndim - len(shape)] + shape)
                args.extend(value[(..., *idx)] for idx in np.ndindex(*shape))
            else:
                args.append(value)
        return args

    def value_and_gradient(self, X: np.ndarray, params: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """``(C, dC/dX)`` shaped ``(..., rows)`` and ``(..., rows, arity, d)`` in float64."""
        c = self.constraint
        X = np.asarray(X, dtype=float)
        args = self._flat_args(X, params)
        with np.errstate(all="ignore"):
            out = self._numpy(*args)
        batch = np.broadcast_shapes(X.shape[:-2], *(np.shape(a) for a in args))
        stacked = np.empty(batch + (len(out),))
        for i, o in enumerate(out):  # assignment broadcasts a constant entry over the batch
            stacked[..., i] = o
        out = stacked
        rows = c.rows_for(self.d)
        return out[..., :rows], out[..., rows:].reshape(batch + (rows, c.arity, self.d))

    def error(self, X: np.ndarray, **params) -> np.ndarray:
        """Exact ``C`` shaped like :meth:`Constraint.error`."""
        vals = self.value_and_gradient(X, self.constraint.resolve_params(params, X=np.asarray(X)))[0]
        return vals[..., 0] if self.constraint.rows_for(self.d) == 1 else vals

    def gradient(self, X: np.ndarray, **params) -> np.ndarray:
        """Exact ``dC/dX`` shaped like :meth:`Constraint.gradient`."""
        grad = self.value_and_gradient(X, self.constraint.resolve_params(params, X=np.asarray(X)))[1]
        return grad[..., 0, :, :] if self.constraint.rows_for(self.d) == 1 else grad

    def value_and_gradient_mp(self, X: np.ndarray, params: Mapping[str, Any], dps: int = 40, as_float: bool = True):
        """``(C, dC/dX)`` evaluated in mpmath at ``dps`` digits, one configuration at a time.

        The float64 inputs are taken exactly; the result is rounded once to float64 (or kept
        as ``mpf`` object arrays with ``as_float=False``).
        """
        import mpmath

        if self._mpmath is None:
            self._mpmath = sympy.lambdify(self.variables, self._outputs, modules="mpmath", cse=True, dummify=True)
        c = self.constraint
        X = np.asarray(X, dtype=float)
        # the coordinates themselves (not their float64 differences) go in; the differences
        # are taken in mpmath, exactly
        args = [X[..., i, j] for i in range(c.arity) for j in range(self.d)] + self._flat_args(X, params)[
            c.arity * self.d :
        ]
        batch = np.broadcast_shapes(X.shape[:-2], *(np.shape(a) for a in args))
        flat_args = [np.broadcast_to(np.asarray(a, dtype=float), batch).reshape(-1) for a in args]
        n = int(np.prod(batch, dtype=int))
        out: np.ndarray = np.empty((n, len(self._outputs)), dtype=object)
        d, k = self.d, c.arity * self.d
        with mpmath.workdps(dps):
            for i in range(n):
                v = [mpmath.mpf(float(a[i])) for a in flat_args]
                v = v[:d] + [v[j] - v[j % d] for j in range(d, k)] + v[k:]
                vals = self._mpmath(*v)
                out[i] = [mpmath.mpf(v) if not isinstance(v, mpmath.mpc) else v.real for v in vals]
        if as_float:
            out = out.astype(float)
        out = out.reshape(batch + (len(self._outputs),))
        rows = c.rows_for(self.d)
        return out[..., :rows], out[..., rows:].reshape(batch + (rows, c.arity, self.d))


def _symbol(name: str, taken: set[str]) -> sympy.Symbol:
    """A real symbol named ``name``, or ``name`` with ``_`` appended until no symbol of the
    trace has it yet.  sympy takes two symbols of one name (and assumptions) for one: the
    element ``k[0]`` of a vector param ``k`` (``k_0``) and a scalar param ``k_0`` would be a
    single variable, and the trace, its gradient and every program printed from it wrong.
    Every symbol of a trace -- param elements, coordinates, coordinate differences -- is made
    here, from one ``taken`` set, so no two share a name whatever the user calls them."""
    while name in taken:
        name += "_"
    taken.add(name)
    return sympy.Symbol(name, real=True)


def _symbols(prefix: str, shape: tuple[int, ...], taken: set[str]):
    if not shape:
        return _symbol(prefix, taken)
    arr = np.empty(shape, dtype=object)
    for idx in np.ndindex(*shape):
        arr[idx] = _symbol(prefix + "_" + "_".join(map(str, idx)), taken)
    return arr.view(TraceArray)


_TRACES: "weakref.WeakKeyDictionary[Constraint, dict[int, SymbolicConstraint | Exception]]" = (
    weakref.WeakKeyDictionary()
)
_TRACES_LOCK = threading.Lock()


def traced(c: "Constraint", d: int) -> SymbolicConstraint:
    """:func:`trace`, cached per constraint and dimension (failures too: tracing is the slow
    part).  The cache lives here, in the layer that traces, not on the constraint; it goes
    with the constraint (weak keys)."""
    with _TRACES_LOCK:
        per_dim = _TRACES.setdefault(c, {})
    if d not in per_dim:
        try:
            per_dim[d] = trace(c, d)
        except Exception as exc:
            per_dim[d] = exc
    result = per_dim[d]
    if isinstance(result, Exception):
        raise result
    return result


def trace(c: "Constraint", d: int) -> SymbolicConstraint:
    """Trace ``c`` in dimension ``d`` (use :func:`traced` or :meth:`Constraint.symbolic`,
    which cache)."""
    if d not in c.dims:
        raise ValueError(f"constraint '{c.name}' is declared for dims {c.dims}, not {d}")
    register_sympy_pi()
    rows = c.rows_for(d)
    taken: set[str] = set()  # every symbol's name, params first: they keep the names they were given
    params = {name: _symbols(name, spec.resolved_shape(d), taken) for name, spec in c.param_specs.items()}
    points = np.empty((c.arity, d), dtype=object)
    for i, pname in enumerate(c.point_names):
        for j in range(d):
            points[i, j] = _symbol(f"{pname}_{AXES[j]}", taken)  # a param 'a_x' keeps its name
    # every point after the first is traced as a + db (see the module docstring)
    differences: dict = {}
    traced = points.copy()
    for i in range(1, c.arity):
        for j in range(d):
            db = _symbol("d" + points[i, j].name, taken)
            differences[db] = (points[i, j], points[0, j])
            traced[i, j] = points[0, j] + db
    points = points.view(TraceArray)
    # The function is traced on a batch of ONE configuration, shaped like every other call:
    # points (1, d), params (1, *shape).  Per-configuration values then stay arrays, so the
    # numpy idioms of a batch -- k[..., None], x[..., np.newaxis], p[..., 0] -- trace as they run.
    traced = traced.view(TraceArray)
    batch_points = [traced[i][None, :] for i in range(c.arity)]
    batch_params = {name: np.asarray(v, dtype=object)[None, ...].view(TraceArray) for name, v in params.items()}
    try:
        with np.errstate(all="ignore"):  # a NaN constant (asin(2)) is reported below, not warned
            out = c.fn(*batch_points, **batch_params)
        arr = np.asarray(out, dtype=object)
        # drop the batch axis of one; a scalar constraint may keep a trailing row axis,
        # (..., 1), as the float path allows
        if arr.ndim in ((1, 2) if rows == 1 else (2,)) and arr.shape[0] == 1:
            arr = np.asarray(arr).reshape(arr.shape[1:])
        if arr.shape not in ((), (rows,)) and not (rows == 1 and arr.shape == (1,)):
            raise NotTraceable(
                c.name,
                f"traced output has shape {arr.shape}, expected {'()' if rows == 1 else (rows,)} per configuration",
            )
        exprs = [exact_constants(sympy.sympify(e)) for e in arr.reshape(-1)]
    except NotTraceable:
        raise
    except Exception as exc:
        raise NotTraceable(c.name, _why(exc, c.fn)) from exc
    if rows > 1 and len(exprs) == 1:
        exprs = exprs * rows
    for e in exprs:
        if not isinstance(e, sympy.Expr):
            raise NotTraceable(c.name, f"the traced output {e!r} is not an expression")
        if e.has(sympy.I) or e.has(sympy.zoo, sympy.nan, sympy.oo):
            raise NotTraceable(c.name, f"the traced output is not a finite real expression: {e}")
    known = (
        set(points[:1].reshape(-1))
        | set(differences)
        | {s for v in params.values() for s in np.asarray(v, dtype=object).reshape(-1)}
    )
    stray = sorted({str(s) for e in exprs for s in e.free_symbols} - {str(s) for s in known})
    if stray:  # e.g. a returned string that sympify made a Symbol: its exact gradient would be 0
        raise NotTraceable(
            c.name, f"the traced output depends on {', '.join(stray)}, which are not its points or params"
        )
    undefined = sorted(
        {str(f.func) for e in exprs for f in e.atoms(AppliedUndef) if not hasattr(f.func, "_imp_")}
    )  # implemented_function has a value
    if undefined:  # sympy.Function("g")(x): neither its value nor its derivative is known
        raise NotTraceable(
            c.name,
            f"the traced output calls {', '.join(undefined)}, a sympy function "
            "without a definition (no value, no derivative); write it with "
            "constraint_lab.ops",
        )
    try:
        return SymbolicConstraint(c, d, sympy.Matrix(exprs), points, params, differences)
    except Exception as exc:  # differentiation or printing failed (e.g. floor, custom functions)
        raise NotTraceable(
            c.name, f"sympy could not differentiate or compile the traced expression ({type(exc).__name__}: {exc})"
        ) from exc
