"""Warp code as SIMD-lane C++: the translation the CPU's lanes are made by (:mod:`.lanes`).

:class:`LaneTranslation` reads the Python source of ``@wp.func`` s -- the device math of
:mod:`.device` and the user's trace -- and writes the same computation for ``LANES``
instances at once, in clang vectors (``ext_vector_type``): a float becomes ``V`` (eight
doubles), an int ``VI``, a bool ``M`` (a lane mask); a Warp vector of floats a struct of
``V``; an array read at a per-instance index a gather, a store a scatter.  Values that are the
same in every lane stay scalars: constants, the indices of loops, the kernel's own scalar
arguments.  Every operation is the source's own, in its order, and every Warp function of the
source goes through Warp's own scalar function lane by lane (square roots through clang's
elementwise builtin, correctly rounded like ``wp::sqrt``), so each lane rounds exactly as the
scalar kernel does: the tests hold the two to the bit.

What it reads is the subset the device math is written in:

* statements: assignments (also to vector elements, to array elements, and of a tuple a
  function returns), augmented assignments, ``if`` (``wp.static`` conditions are decided here,
  conditions the same in every lane become C++ ``if``, per-lane conditions masked selects of
  every assignment under them), ``for`` over a ``range`` of constant bounds (unrolled here:
  ``wp.static`` expressions may read the loop's variable), and one ``return`` at the end;
* expressions: arithmetic and comparisons, ``and``/``or``/``not``, calls of ``@wp.func`` s (each
  a C++ lambda per argument types), Warp builtins, vector constructors and ``wp.static``;
  anything that names only Python objects (``kind.Vx``, ``F(0.5)``) is evaluated here.

Anything else (``while``, a return inside an ``if``, atomics, matrices) is a
:class:`~constraint_lab.codegen.program.CodegenError`: that constraint's walks then run the
scalar kernel alone, which is always correct.
"""

from __future__ import annotations

import ast
import inspect
import textwrap
from dataclasses import dataclass, field
from typing import Any

from ...codegen.program import CodegenError

FLOAT, INT, BOOL, VEC, ARRAY, PY, TUPLE, VOID = "float", "int", "bool", "vec", "array", "py", "tuple", "void"

_LANEWISE = {
    "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log",
    "floor", "ceil", "cbrt", "abs", "log2", "log10", "min", "max", "pow", "rint",
}  # fmt: skip
"""Warp builtins taken lane by lane through Warp's own scalar function (its rounding and NaN
rules; clang vectorises the simple ones)."""


@dataclass(frozen=True)
class LaneType:
    """The type of a translated value: ``kind`` (:data:`FLOAT`, ``INT``, ``BOOL``, ``VEC``,
    ``ARRAY``, ``TUPLE``, or ``PY`` for a Python object evaluated here), whether it differs per
    lane, a vector's length and element kind, an array's Warp dtype, a tuple's items."""

    kind: str
    varying: bool = False
    n: int = 0
    elem: str = ""
    dtype: Any = None
    items: tuple = ()

    @property
    def cpp(self) -> str:
        if self.kind == VEC:
            return f"LV{self.n}" if self.elem == FLOAT else f"LI{self.n}"
        if self.kind == TUPLE:
            return "T_" + "_".join(t.cpp for t in self.items)
        if self.kind == VOID:
            return "void"
        names = {FLOAT: ("double", "V"), INT: ("int", "VI"), BOOL: ("bool", "M")}
        return names[self.kind][self.varying]

    def widened(self, other: LaneType) -> LaneType:
        """The type a variable takes both values in (varying if either is)."""
        if self.kind != other.kind or self.n != other.n or self.elem != other.elem:
            raise _Refusal(f"a variable of two types ({self.cpp}, {other.cpp})")
        return self if self.varying or not other.varying else other


def scalar(kind: str, varying: bool) -> LaneType:
    return LaneType(kind, varying)


@dataclass
class Value:
    """A translated expression: its C++ text and type, and for a value known here (a constant,
    a loop index, a Warp type or function) the Python object."""

    code: str
    type: LaneType
    py: Any = None
    known: bool = False  # py holds the value (a constant or a Python object)


class _Refusal(Exception):
    """The source uses something the translation does not say (the message: what)."""


def _python(value: Any) -> Value:
    """A Python object as a translated value: numbers become C++ literals."""
    if isinstance(value, bool):
        return Value("true" if value else "false", scalar(BOOL, False), value, True)
    if isinstance(value, int):
        return Value(str(value), scalar(INT, False), value, True)
    if isinstance(value, float):
        return Value(_literal(value), scalar(FLOAT, False), value, True)
    return Value("", LaneType(PY), value, True)


def _literal(value: float) -> str:
    text = repr(float(value))
    return {"inf": "INFINITY", "-inf": "(-INFINITY)", "nan": "NAN"}.get(text, text)


def _warp():
    from .runtime import warp_module

    return warp_module()


def _is_function(obj) -> bool:
    wp = _warp()
    return isinstance(obj, wp.context.Function) if hasattr(wp, "context") else type(obj).__name__ == "Function"


def _is_float_type(obj) -> bool:
    wp = _warp()
    return obj in (wp.float64, wp.float32, float)


def _is_vector_type(obj) -> bool:
    try:
        return isinstance(obj, type) and _warp().types.type_is_vector(obj)
    except Exception:
        return False


def _element_kind(warp_scalar) -> str:
    return FLOAT if _is_float_type(warp_scalar) else INT


def _closure(fn) -> dict[str, Any]:
    """A Python function's names: its globals overlaid by its closure cells."""
    names = dict(fn.__globals__)
    if fn.__closure__:
        for name, cell in zip(fn.__code__.co_freevars, fn.__closure__):
            try:
                names[name] = cell.cell_contents
            except ValueError:  # an empty cell
                pass
    return names


def _source_tree(fn) -> ast.FunctionDef:
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    node = tree.body[0]
    if not isinstance(node, ast.FunctionDef):
        raise _Refusal(f"source of {fn.__name__} that is not a def")
    return node


@dataclass
class _Scope:
    """One lambda being translated: its names, the variables' types (joined over every
    assignment), the lines written, the lane mask in force."""

    names: dict[str, Any]
    params: dict[str, Value]
    types: dict[str, LaneType] = field(default_factory=dict)
    lines: list[str] = field(default_factory=list)
    mask: str | None = None
    constants: dict[str, Any] = field(default_factory=dict)  # unrolled loop variables
    returned: Value | None = None
    dry: bool = True
    changed: bool = False


class LaneTranslation:
    """Lambdas translated for one snippet: ``lambdas`` (C++ lines, in definition order),
    the vector struct lengths and lane-wise helpers they need."""

    def __init__(self, constraint: str):
        self.constraint = constraint
        self.lambdas: list[str] = []
        self.vectors: set[tuple[str, Any]] = set()  # (element kind, length) or (TUPLE, items)
        self.helpers: set[str] = set()
        self._done: dict[tuple, tuple[str, LaneType]] = {}

    def fail(self, what: str):
        raise CodegenError(self.constraint, "Warp lanes", f"the lane translation has no {what}")

    # ----------------------------------------------------------------- functions

    def call(self, fn, args: list[Value]) -> Value:
        """A call of the ``@wp.func`` ``fn`` on translated ``args``: its lambda (translated
        once per argument types) applied to them."""
        key = (id(fn), tuple(self._key_of(a) for a in args))
        if key not in self._done:
            self._done[key] = self._translate(fn, args)
        name, result = self._done[key]
        passed = [a.code for a in args if not _bound(a)]
        return Value(f"{name}({', '.join(passed)})", result)

    @staticmethod
    def _key_of(a: Value):
        if a.type.kind in (ARRAY, PY):
            return ("by name", a.code, id(a.py))
        if _baked(a):
            return ("baked", a.py)
        return a.type

    def _translate(self, fn, args: list[Value]) -> tuple[str, LaneType]:
        if getattr(fn, "native_snippet", None) is not None:
            self.fail(f"native function {fn.key}")
        py = fn.func
        try:
            node = _source_tree(py)
        except (OSError, TypeError) as exc:
            self.fail(f"source for {fn.key} ({exc})")
        names = _closure(py)
        params = [a.arg for a in node.args.args]
        if len(params) != len(args):
            self.fail(f"call of {fn.key} with {len(args)} arguments")
        bound: dict[str, Value] = {}
        for pname, a in zip(params, args):
            # arrays, structs and Python objects are named, not passed; a constant int or bool
            # (a loop index) is baked into its own lambda, so it can index vectors
            bound[pname] = a if _bound(a) else Value(f"a_{pname}", a.type)
        locals_ = set(py.__code__.co_varnames) - set(params)
        names = {k: v for k, v in names.items() if k not in locals_}
        types: dict[str, LaneType] = {}
        for _ in range(8):  # dry runs until the variables' types are settled, then the real one
            scope = _Scope(names, dict(bound), dict(types))
            try:
                self._block(node.body, scope)
            except _Refusal as exc:
                self.fail(f"{exc} (in {fn.key})")
            if not scope.changed:
                break
            types = scope.types
        scope = _Scope(names, dict(bound), dict(types), dry=False)
        try:
            self._block(node.body, scope)
        except _Refusal as exc:
            self.fail(f"{exc} (in {fn.key})")
        result = scope.returned
        ret_type = result.type if result is not None else LaneType(VOID)
        name = f"f{len(self.lambdas)}_{py.__name__}"
        signature = ", ".join(f"{a.type.cpp} a_{p}" for p, a in zip(params, args) if not _bound(a))
        head = f"auto {name} = [&]({signature}) -> {ret_type.cpp} {{"
        declarations = [f"    {t.cpp} v_{n}{self._zero(t)};" for n, t in scope.types.items()]
        body = ["    " + line for line in scope.lines]
        tail = [f"    return {result.code};"] if result is not None else []
        self.lambdas.append("\n".join([head, *declarations, *body, *tail, "};", f"(void){name};"]))
        return name, ret_type

    def _zero(self, t: LaneType) -> str:
        self._need(t)
        return "{}" if t.kind in (VEC, TUPLE) else f" = ({t.cpp})(0)"

    def _need(self, t: LaneType) -> None:
        if t.kind == VEC:
            self.vectors.add((t.elem, t.n))
        if t.kind == TUPLE:
            for item in t.items:
                self._need(item)
            self.vectors.add((TUPLE, t.items))

    # ----------------------------------------------------------------- statements

    def _block(self, statements: list[ast.stmt], scope: _Scope) -> None:
        for stmt in statements:
            if scope.returned is not None:
                raise _Refusal("statement after a return")
            self._statement(stmt, scope)

    def _statement(self, node: ast.stmt, scope: _Scope) -> None:
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            return  # a docstring
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
            scope.lines.append(f"{self._expr(node.value, scope).code};")  # a call for what it does
            return
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            self._assign(node.targets[0], self._expr(node.value, scope), scope)
        elif isinstance(node, ast.AugAssign):
            target = node.target
            current = self._expr(target, scope)
            op = ast.BinOp(left=ast.Constant(0), op=node.op, right=ast.Constant(0))
            self._assign(target, self._binop(op, current, self._expr(node.value, scope)), scope)
        elif isinstance(node, ast.If):
            self._if(node, scope)
        elif isinstance(node, ast.For):
            self._for(node, scope)
        elif isinstance(node, ast.Return):
            if scope.mask is not None or scope.constants.get("__nested__"):
                raise _Refusal("return inside a condition or a loop")
            scope.returned = self._expr(node.value, scope) if node.value is not None else None
        elif isinstance(node, ast.Pass):
            return
        else:
            raise _Refusal(f"statement {type(node).__name__}")

    def _assign(self, target: ast.expr, value: Value, scope: _Scope) -> None:
        if isinstance(target, ast.Tuple):
            if value.type.kind != TUPLE or len(value.type.items) != len(target.elts):
                raise _Refusal("unpacking of what is not a tuple of that length")
            temp = self._temp(value, scope)
            for k, (elt, t) in enumerate(zip(target.elts, value.type.items)):
                self._assign(elt, Value(f"{temp}.m{k}", t), scope)
            return
        if isinstance(target, ast.Name):
            self._set_variable(target.id, value, scope)
            return
        if isinstance(target, ast.Subscript):
            base = self._expr(target.value, scope)
            index = self._index(target.slice, scope)
            if base.type.kind == VEC:
                if not index.known:
                    raise _Refusal("vector index that is not a constant")
                element = Value(f"{base.code}.v[{index.py}]", scalar(base.type.elem, True))
                self._store(element.code, self._convert(value, element.type), scope)
                return
            if base.type.kind == ARRAY:
                self._scatter(base, index, value, scope)
                return
        raise _Refusal(f"assignment to {type(target).__name__}")

    def _set_variable(self, name: str, value: Value, scope: _Scope) -> None:
        if name in scope.params:
            raise _Refusal(f"assignment to the argument {name!r}")
        t = value.type
        if t.kind in (PY, ARRAY, TUPLE):
            raise _Refusal(f"a variable holding {t.kind}")
        if scope.mask is not None:
            t = LaneType(t.kind, True, t.n, t.elem)
        known = scope.types.get(name)
        joined = t if known is None else known.widened(t)
        if joined != known:
            scope.types[name] = joined
            scope.changed = True
        self._need(joined)
        self._store(f"v_{name}", self._convert(value, joined), scope)

    def _store(self, target: str, value: Value, scope: _Scope) -> None:
        """``target = value``, a masked select under a per-lane condition."""
        if scope.mask is None:
            scope.lines.append(f"{target} = {value.code};")
        elif value.type.kind == VEC:
            temp = self._temp(value, scope)
            scope.lines.append(
                f"for (int e = 0; e < {value.type.n}; ++e) {target}.v[e] = L_where({scope.mask}, {temp}.v[e], {target}.v[e]);"
            )
            self.helpers.add("where")
        else:
            scope.lines.append(f"{target} = L_where({scope.mask}, {value.code}, {target});")
            self.helpers.add("where")

    def _temp(self, value: Value, scope: _Scope) -> str:
        name = f"t{len(scope.lines)}"
        self._need(value.type)
        scope.lines.append(f"const {value.type.cpp} {name} = {value.code};")
        return name

    def _if(self, node: ast.If, scope: _Scope) -> None:
        cond = self._expr(node.test, scope)
        if cond.known:  # wp.static(...) or a constant: decided here
            self._block(node.body if cond.py else node.orelse, scope)
            return
        if cond.type.kind != BOOL:
            raise _Refusal("condition that is not a bool")
        if not cond.type.varying:
            scope.lines.append(f"if ({cond.code}) {{")
            self._block(node.body, scope)
            if node.orelse:
                scope.lines.append("} else {")
                self._block(node.orelse, scope)
            scope.lines.append("}")
            return
        outer = scope.mask
        c = self._temp(cond, scope)
        for body, lanes in ((node.body, c), (node.orelse, f"(~{c})")):
            if body:
                scope.mask = lanes if outer is None else f"({outer} & {lanes})"
                self._block(body, scope)
        scope.mask = outer

    def _for(self, node: ast.For, scope: _Scope) -> None:
        if node.orelse or not isinstance(node.target, ast.Name):
            raise _Refusal("for loop of this form")
        it = node.iter
        if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "range"):
            raise _Refusal("loop over something other than a range")
        bounds = [self._expr(a, scope) for a in it.args]
        if not all(b.known and isinstance(b.py, int) for b in bounds):
            raise _Refusal("loop whose bounds are not constants")
        name = node.target.id
        saved = scope.constants.get(name, _MISSING)
        nested = scope.constants.get("__nested__")
        scope.constants["__nested__"] = True
        for value in range(*[b.py for b in bounds]):  # unrolled
            scope.constants[name] = value
            self._block(node.body, scope)
        scope.constants["__nested__"] = nested
        if saved is _MISSING:
            del scope.constants[name]
        else:
            scope.constants[name] = saved

    # ----------------------------------------------------------------- expressions

    def _expr(self, node: ast.expr, scope: _Scope) -> Value:
        method = getattr(self, f"_expr_{type(node).__name__}", None)
        if method is None:
            raise _Refusal(f"expression {type(node).__name__}")
        return method(node, scope)

    def _expr_Constant(self, node: ast.Constant, scope: _Scope) -> Value:
        if isinstance(node.value, (bool, int, float)):
            return _python(node.value)
        raise _Refusal(f"constant {node.value!r}")

    def _expr_Name(self, node: ast.Name, scope: _Scope) -> Value:
        name = node.id
        if name in scope.constants:
            return _python(scope.constants[name])
        if name in scope.params:
            return scope.params[name]
        if name in scope.types:
            return Value(f"v_{name}", scope.types[name])
        if name in scope.names:
            return _python(scope.names[name])
        builtins = __builtins__ if isinstance(__builtins__, dict) else vars(__builtins__)
        if name in builtins:
            return _python(builtins[name])
        raise _Refusal(f"name {name!r} (read before it is assigned?)")

    def _expr_Attribute(self, node: ast.Attribute, scope: _Scope) -> Value:
        base = self._expr(node.value, scope)
        if base.known:
            try:
                return _python(getattr(base.py, node.attr))
            except AttributeError:
                raise _Refusal(f"attribute {node.attr!r}") from None
        if base.type.kind == PY and base.code:  # a struct argument: its field
            field_type = self._field_type(base.py, node.attr)
            return Value(f"{base.code}.{node.attr}", field_type, field_type.dtype if field_type.kind == ARRAY else None)
        raise _Refusal(f"attribute {node.attr!r} of a lane value")

    def _field_type(self, struct, name: str) -> LaneType:
        var = getattr(struct, "vars", {}).get(name)
        if var is None:
            raise _Refusal(f"struct field {name!r}")
        t = var.type
        wp = _warp()
        if wp.types.is_array(t):
            return LaneType(ARRAY, dtype=t.dtype)
        if _is_float_type(t):
            return scalar(FLOAT, False)
        if t in (int, wp.int32):
            return scalar(INT, False)
        raise _Refusal(f"struct field of type {t}")

    def _expr_Subscript(self, node: ast.Subscript, scope: _Scope) -> Value:
        base = self._expr(node.value, scope)
        index = self._index(node.slice, scope)
        if base.type.kind == VEC:
            if not index.known:
                raise _Refusal("vector index that is not a constant")
            if not 0 <= index.py < base.type.n:
                raise _Refusal("vector index out of range")
            return Value(f"{base.code}.v[{index.py}]", scalar(base.type.elem, base.type.varying))
        if base.type.kind == ARRAY:
            return self._gather(base, index, scope)
        if base.known and index.known:
            return _python(base.py[index.py])
        raise _Refusal("subscript of this kind")

    def _index(self, node: ast.expr, scope: _Scope) -> Value:
        index = self._expr(node, scope)
        if index.type.kind != INT:
            raise _Refusal("index that is not an int")
        return index

    def _expr_BinOp(self, node: ast.BinOp, scope: _Scope) -> Value:
        return self._binop(node, self._expr(node.left, scope), self._expr(node.right, scope))

    def _binop(self, node: ast.BinOp, a: Value, b: Value) -> Value:
        ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//", ast.Mod: "%"}
        op = ops.get(type(node.op))
        if op is None:
            raise _Refusal(f"operator {type(node.op).__name__}")
        if a.known and b.known and not isinstance(a.py, float) and not isinstance(b.py, float):
            try:  # ints known here: folded (Warp's int arithmetic, Python's semantics for //, %)
                return _python(eval(f"a {op} b", {}, {"a": a.py, "b": b.py}))
            except Exception:
                raise _Refusal("constant arithmetic") from None
        if op in ("//", "%"):
            raise _Refusal(f"operator {op} on lane values")
        if a.type.kind == VEC or b.type.kind == VEC:
            return self._vector_op(op, a, b)
        if a.type.kind != b.type.kind or a.type.kind not in (FLOAT, INT):
            raise _Refusal(f"arithmetic on {a.type.cpp} and {b.type.cpp}")
        return Value(f"({a.code} {op} {b.code})", scalar(a.type.kind, a.type.varying or b.type.varying))

    def _vector_op(self, op: str, a: Value, b: Value) -> Value:
        """Elementwise ``a op b`` of vectors, or of a vector and a scalar (as Warp's)."""
        vec = a if a.type.kind == VEC else b
        if a.type.kind == VEC and b.type.kind == VEC and a.type != b.type:
            raise _Refusal(f"arithmetic on {a.type.cpp} and {b.type.cpp}")
        t = LaneType(VEC, True, vec.type.n, vec.type.elem)
        self._need(t)
        left = "A.v[e]" if a.type.kind == VEC else "A"
        right = "B.v[e]" if b.type.kind == VEC else "B"
        code = (
            f"[&](const {a.type.cpp} A, const {b.type.cpp} B) {{ {t.cpp} r; "
            f"for (int e = 0; e < {t.n}; ++e) r.v[e] = {left} {op} {right}; return r; }}({a.code}, {b.code})"
        )
        return Value(code, t)

    def _expr_UnaryOp(self, node: ast.UnaryOp, scope: _Scope) -> Value:
        v = self._expr(node.operand, scope)
        if v.known:
            return _python(
                {ast.USub: lambda x: -x, ast.UAdd: lambda x: x, ast.Not: lambda x: not x}[type(node.op)](v.py)
            )
        if isinstance(node.op, ast.USub) and v.type.kind in (FLOAT, INT):
            return Value(f"(-{v.code})", v.type)
        if isinstance(node.op, ast.UAdd):
            return v
        if isinstance(node.op, ast.Not) and v.type.kind == BOOL:
            return Value(f"(~{v.code})" if v.type.varying else f"(!{v.code})", v.type)
        raise _Refusal(f"operator {type(node.op).__name__}")

    def _expr_Compare(self, node: ast.Compare, scope: _Scope) -> Value:
        if len(node.ops) != 1:
            raise _Refusal("chained comparison")
        ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
        op = ops.get(type(node.ops[0]))
        if op is None:
            raise _Refusal(f"comparison {type(node.ops[0]).__name__}")
        a, b = self._expr(node.left, scope), self._expr(node.comparators[0], scope)
        if a.known and b.known:
            return _python(eval(f"a {op} b", {}, {"a": a.py, "b": b.py}))
        if a.type.kind != b.type.kind or a.type.kind not in (FLOAT, INT):
            raise _Refusal(f"comparison of {a.type.cpp} and {b.type.cpp}")
        varying = a.type.varying or b.type.varying
        code = f"({a.code} {op} {b.code})"
        if varying and a.type.kind == INT:  # an int comparison's mask has 32-bit lanes
            code = f"__builtin_convertvector({code}, M)"
        return Value(code, scalar(BOOL, varying))

    def _expr_BoolOp(self, node: ast.BoolOp, scope: _Scope) -> Value:
        values = [self._expr(v, scope) for v in node.values]
        if any(v.type.kind != BOOL for v in values):
            raise _Refusal("and/or of what is not a bool")
        if all(v.known for v in values):
            return _python(all(v.py for v in values) if isinstance(node.op, ast.And) else any(v.py for v in values))
        if not any(v.type.varying for v in values):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return Value("(" + op.join(v.code for v in values) + ")", scalar(BOOL, False))
        op = " & " if isinstance(node.op, ast.And) else " | "
        return Value("(" + op.join(self._mask(v) for v in values) + ")", scalar(BOOL, True))

    def _mask(self, v: Value) -> str:
        return v.code if v.type.varying else f"({v.code} ? (M)(-1) : (M)(0))"

    def _expr_Tuple(self, node: ast.Tuple, scope: _Scope) -> Value:
        items = [self._expr(e, scope) for e in node.elts]
        for v in items:
            if v.type.kind not in (FLOAT, INT, BOOL, VEC):
                raise _Refusal("tuple of this kind")
        items = [self._convert(v, LaneType(v.type.kind, True, v.type.n, v.type.elem)) for v in items]
        t = LaneType(TUPLE, True, items=tuple(v.type for v in items))
        self._need(t)
        return Value(f"{t.cpp}{{{', '.join(v.code for v in items)}}}", t)

    def _expr_Call(self, node: ast.Call, scope: _Scope) -> Value:
        if node.keywords and not self._is_static(node):
            fn = self._expr(node.func, scope)
            if fn.known and not _is_function(fn.py):  # a Python call with keywords: types
                return self._python_call(fn, node, scope)
            raise _Refusal("keyword arguments")
        if self._is_static(node):
            env = {**scope.names, **{k: v for k, v in scope.constants.items() if k != "__nested__"}}
            try:
                return _python(eval(compile(ast.Expression(node.args[0]), "<wp.static>", "eval"), env))
            except Exception as exc:
                raise _Refusal(f"wp.static expression ({exc})") from None
        fn = self._expr(node.func, scope)
        args = [self._expr(a, scope) for a in node.args]
        if not fn.known:
            raise _Refusal("call of a lane value")
        f = fn.py
        if _is_function(f):
            if f.is_builtin():
                return self._builtin(f.key, args)
            return self.call(f, args)
        if _is_float_type(f):
            return self._to_float(args)
        if _is_vector_type(f):
            return self._construct(f, args)
        if f is type and len(args) == 1 and args[0].type.kind in (FLOAT, INT):
            return _python(float if args[0].type.kind == FLOAT else int)
        if f in (float, int) and len(args) == 1:
            return self._to_float(args) if f is float else self._to_int(args)
        if all(a.known for a in args):
            return self._python_call(fn, node, scope)
        raise _Refusal(f"call of {getattr(f, '__name__', f)!r}")

    def _python_call(self, fn: Value, node: ast.Call, scope: _Scope) -> Value:
        args = [self._expr(a, scope) for a in node.args]
        kwargs = {str(k.arg): self._expr(k.value, scope) for k in node.keywords}
        if not all(a.known for a in [*args, *kwargs.values()]):
            raise _Refusal("a Python call on lane values")
        try:
            return _python(fn.py(*[a.py for a in args], **{k: v.py for k, v in kwargs.items()}))
        except Exception as exc:
            raise _Refusal(f"a Python call ({exc})") from None

    @staticmethod
    def _is_static(node: ast.Call) -> bool:
        f = node.func
        return (
            isinstance(f, ast.Attribute) and f.attr == "static" and isinstance(f.value, ast.Name) and f.value.id == "wp"
        )

    def _to_float(self, args: list[Value]) -> Value:
        if len(args) != 1:
            raise _Refusal("float cast of several values")
        a = args[0]
        if a.known and isinstance(a.py, (int, float)) and not isinstance(a.py, bool):
            return _python(float(a.py))
        if a.type.kind == FLOAT:
            return a
        if a.type.kind == INT:
            return Value(
                f"__builtin_convertvector({a.code}, V)" if a.type.varying else f"((double)({a.code}))",
                scalar(FLOAT, a.type.varying),
            )
        raise _Refusal("float cast of this kind")

    def _to_int(self, args: list[Value]) -> Value:
        a = args[0]
        if a.known:
            return _python(int(a.py))
        raise _Refusal("int cast of a lane value")

    def _construct(self, vector_type, args: list[Value]) -> Value:
        n, elem = vector_type._length_, _element_kind(vector_type._wp_scalar_type_)
        t = LaneType(VEC, True, n, elem)
        self._need(t)
        element = scalar(elem, True)
        if not args:
            return Value(f"{t.cpp}{{}}", t)
        if len(args) == 1 and n > 1:
            fill = self._convert(args[0], element).code
            return Value(f"{t.cpp}{{{{{', '.join([fill] * n)}}}}}", t)
        if len(args) != n:
            raise _Refusal("vector constructor of this arity")
        return Value(f"{t.cpp}{{{{{', '.join(self._convert(a, element).code for a in args)}}}}}", t)

    def _convert(self, value: Value, to: LaneType) -> Value:
        """``value`` as type ``to``: a scalar broadcast to all lanes where ``to`` varies."""
        t = value.type
        if to.kind in (FLOAT, INT, BOOL):
            if t.kind == INT and to.kind == FLOAT and value.known:
                return _python(float(value.py)) if not to.varying else Value(f"((V)({_literal(value.py)}))", to)
            if t.kind != to.kind:
                raise _Refusal(f"a {t.cpp} where a {to.cpp} is needed")
            if to.varying and not t.varying:
                return Value(self._mask(value) if to.kind == BOOL else f"(({to.cpp})({value.code}))", to)
            return Value(value.code, to)
        if to.kind == VEC:
            if t.kind != VEC or t.n != to.n or t.elem != to.elem:
                raise _Refusal(f"a {t.cpp} where a {to.cpp} is needed")
            return value
        raise _Refusal(f"conversion to {to.kind}")

    # ----------------------------------------------------------------- builtins

    def _builtin(self, name: str, args: list[Value]) -> Value:
        if name == "where" and len(args) == 3:
            cond, a, b = args
            if cond.known:
                return a if cond.py else b
            kind = a.type.kind if a.type.kind == b.type.kind else None
            if kind != FLOAT:
                raise _Refusal("wp.where of what is not floats")
            self.helpers.add("where")
            return Value(
                f"L_where({self._mask(cond)}, {self._convert(a, scalar(FLOAT, True)).code}, "
                f"{self._convert(b, scalar(FLOAT, True)).code})",
                scalar(FLOAT, True),
            )
        if name in _LANEWISE or name == "sqrt":
            if any(a.type.kind != FLOAT for a in args):
                raise _Refusal(f"wp.{name} of what is not floats")
            if not any(a.type.varying for a in args):
                return Value(f"wp::{name}({', '.join(a.code for a in args)})", scalar(FLOAT, False))
            lanes = [self._convert(a, scalar(FLOAT, True)).code for a in args]
            if name == "sqrt":
                return Value(f"L_sqrt({lanes[0]})", scalar(FLOAT, True))
            self.helpers.add(f"{name}/{len(args)}")
            return Value(f"L_{name}({', '.join(lanes)})", scalar(FLOAT, True))
        raise _Refusal(f"Warp function wp.{name}")

    # ----------------------------------------------------------------- memory

    def _element_type(self, dtype) -> LaneType:
        if _is_vector_type(dtype):
            return LaneType(VEC, True, dtype._length_, _element_kind(dtype._wp_scalar_type_))
        return scalar(_element_kind(dtype), True)

    def _gather(self, array: Value, index: Value, scope: _Scope) -> Value:
        """``array[index]``: lane ``l`` reads element ``index[l]`` (a vector element: its
        components, slot by slot over the lanes)."""
        t = self._element_type(array.type.dtype)
        base, c = self._pointer(array, t), self._temp(self._convert(index, scalar(INT, True)), scope)
        self._need(t)
        if t.kind == VEC:
            name = f"g{len(scope.lines)}"
            scope.lines.append(f"{t.cpp} {name};")
            scope.lines.append(
                f"for (int e = 0; e < {t.n}; ++e) for (int l = 0; l < LANES; ++l) {name}.v[e][l] = {base}[{c}[l] * {t.n} + e];"
            )
            return Value(name, t)
        name = f"g{len(scope.lines)}"
        scope.lines.append(f"{t.cpp} {name};")
        scope.lines.append(f"for (int l = 0; l < LANES; ++l) {name}[l] = {base}[{c}[l]];")
        return Value(name, t)

    def _scatter(self, array: Value, index: Value, value: Value, scope: _Scope) -> None:
        """``array[index] = value``: lane ``l`` writes element ``index[l]``, slot by slot."""
        if scope.mask is not None:
            raise _Refusal("array store under a per-lane condition")
        t = self._element_type(array.type.dtype)
        base = self._pointer(array, t)
        c = self._temp(self._convert(index, scalar(INT, True)), scope)
        v = self._temp(self._convert(value, t), scope)
        if t.kind == VEC:
            scope.lines.append(
                f"for (int e = 0; e < {t.n}; ++e) for (int l = 0; l < LANES; ++l) {base}[{c}[l] * {t.n} + e] = {v}.v[e][l];"
            )
        else:
            scope.lines.append(f"for (int l = 0; l < LANES; ++l) {base}[{c}[l]] = {v}[l];")

    @staticmethod
    def _pointer(array: Value, t: LaneType) -> str:
        element = "double" if (t.elem if t.kind == VEC else t.kind) == FLOAT else "int"
        return f"(({element}*){array.code}.data)"


_MISSING = object()


def _baked(a: Value) -> bool:
    return a.known and a.type.kind in (INT, BOOL)


def _bound(a: Value) -> bool:
    """An argument bound into the lambda rather than passed: an array, a struct, a Python
    object, or a constant int or bool."""
    return a.type.kind in (ARRAY, PY) or _baked(a)
