"""SIMD lanes for the Warp backend's CPU walk: ``LANES`` instances of one block at a time.

The instances of a block are independent -- a color's and a Gauss-Seidel run's share no
particle; Jacobi's read the start-of-sweep positions and write only their own corrections --
so a thread may project several at once.  One Warp thread per
instance keeps every instance in scalar registers: on the CPU, LLVM then packs the operations
of one instance (at most two wide, docs/performance.md), and the square roots and divisions
of a finite difference run one at a time.  Here ``LANES`` consecutive instances of a span go
through the same code in the lanes of clang vectors (``ext_vector_type``), like Box2D's wide
solver: one ``vsqrtpd`` serves eight instances.

This module writes that code as C++ (a ``wp.func_native`` snippet, so Warp compiles it into
the constraint's one module) for a constraint of one row:

* the error function and its exact gradient are the trace printed by the Warp printer
  (:mod:`constraint_lab.codegen.warp_module`), translated expression by expression
  (:class:`LaneExpressions`): the same operations in the same order, every function of the
  trace through Warp's own scalar function lane by lane, so each lane rounds exactly like the
  scalar kernel;
* the combine lines of the finite differences are the backend's own Warp lines, translated
  the same way;
* the step, the quotient, the XPBD update and the scatter mirror the scalar Warp functions
  of :func:`~.warp_backend.module_source` operation for operation.

The scalar code stays beside it and takes the rest of a span (fewer than ``LANES``
instances), a group whose instances share a particle (serial Gauss-Seidel walks a batch as
one span across its runs), every multi-row constraint, a trace
the translation has no form for, and everything on CUDA (where the snippet is a no-op: a GPU
thread is one instance already).  ``tests/solver/test_warp_lanes.py`` holds the
two to the same bits, instance by instance (the A/B check)."""

from __future__ import annotations

import ast
import os

from ..codegen.printing import tree_sum
from ..codegen.program import CodegenError, Kernel
from ..errors import SceneError

LANES = 8
"""Instances per lane vector: eight doubles fill an AVX-512 register (two AVX2 ones)."""

LANES_ENV = "CONSTRAINT_LAB_WARP_LANES"


def lanes_enabled() -> bool:
    """``$CONSTRAINT_LAB_WARP_LANES``: ``0`` runs the scalar kernel alone (the A/B check of a
    suspected lane bug: the positions must not change, bit for bit), ``1`` or unset the lanes;
    anything else is a :class:`SceneError` naming the variable."""
    text = os.environ.get(LANES_ENV, "").strip()
    if text not in ("", "0", "1"):
        raise SceneError(
            f"{LANES_ENV} must be 0 (the scalar kernels alone) or 1 (SIMD lanes, the default), got {text!r}"
        )
    return text != "0"


# Warp builtins of the trace and of the combine lines, applied lane by lane through Warp's
# own scalar function (its rounding and NaN rules; clang vectorizes the simple ones)
_LANEWISE = {
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "tanh",
    "exp",
    "log",
    "floor",
    "ceil",
    "cbrt",
    "abs",
    "log2",
    "log10",
    "min",
    "max",
    "pow",
    "rint",
}


class LaneExpressions:
    """Warp expression text (what the Warp printer and the combine lines say) as lane C++.

    ``V`` is the lane vector of doubles, ``M`` the lane mask (a comparison's result);
    ``wp.f(...)`` becomes ``L_f(...)``, defined by :func:`lane_helpers` for the functions used.
    Anything else (a construct the translation does not know) is a :class:`CodegenError`:
    the constraint then runs on the scalar kernel alone."""

    def __init__(self, constraint: str, rename: dict[str, str] | None = None, local=()):
        self.constraint = constraint
        self.rename = rename or {}  # a Warp name -> its C++ name
        self.local = set(local)  # names the snippet declares under the same name
        self.used: set[str] = set()

    def fail(self, what: str):
        raise CodegenError(self.constraint, "Warp lanes", f"the lane translation has no {what}")

    def __call__(self, text: str) -> str:
        return self.expr(ast.parse(text, mode="eval").body)

    def expr(self, node: ast.AST) -> str:
        if isinstance(node, ast.Name):
            if node.id in self.rename:
                return self.rename[node.id]
            if node.id in self.local:
                return node.id
            self.fail(f"name {node.id!r}")
        if isinstance(node, ast.Constant) and isinstance(node.value, bool):
            return "((M)(-1))" if node.value else "((M)(0))"
        if isinstance(node, ast.Subscript):  # v0[r]: one row, the value itself
            if isinstance(node.slice, ast.Name) and node.slice.id == "r":
                return self.expr(node.value)
            if isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, int):
                return f"{self.expr(node.value)}[{node.slice.value}]"
            self.fail("subscript but a constant or a row")
        if isinstance(node, ast.BinOp):
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
            if type(node.op) not in ops:
                self.fail(f"operator {type(node.op).__name__}")
            return f"({self.expr(node.left)} {ops[type(node.op)]} {self.expr(node.right)})"
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return f"(-{self.expr(node.operand)})"
            if isinstance(node.op, ast.UAdd):
                return self.expr(node.operand)
            if isinstance(node.op, ast.Not):
                return f"(~{self.expr(node.operand)})"
            self.fail(f"operator {type(node.op).__name__}")
        if isinstance(node, ast.Compare) and len(node.ops) == 1:
            ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
            if type(node.ops[0]) not in ops:
                self.fail(f"comparison {type(node.ops[0]).__name__}")
            return f"({self.expr(node.left)} {ops[type(node.ops[0])]} {self.expr(node.comparators[0])})"
        if isinstance(node, ast.BoolOp):
            op = " & " if isinstance(node.op, ast.And) else " | "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and isinstance(node.func.value, ast.Name)
            and node.func.value.id == "wp"
            and not node.keywords
        ):
            name, args = node.func.attr, node.args
            if name == "float64" and len(args) == 1:
                return f"((V)({self.constant(args[0])}))"
            if name == "where" and len(args) == 3:
                self.used.add("where")
                return f"L_where({', '.join(self.expr(a) for a in args)})"
            if name == "sqrt" and len(args) == 1:  # correctly rounded in every lane at once
                return f"L_sqrt({self.expr(args[0])})"
            if name in _LANEWISE:
                self.used.add(f"{name}/{len(args)}")
                return f"L_{name}({', '.join(self.expr(a) for a in args)})"
            self.fail(f"Warp function wp.{name}")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in self.rename:
            return f"{self.rename[node.func.id]}({', '.join(self.expr(a) for a in node.args)})"
        self.fail(f"form {ast.dump(node)[:60]}")

    def constant(self, node: ast.AST) -> str:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            text = repr(float(node.value))
            return {"inf": "INFINITY", "-inf": "(-INFINITY)", "nan": "NAN"}.get(text, text)
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id == "wp"
            and node.attr == "inf"
        ):
            return "INFINITY"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return f"(-{self.constant(node.operand)})"
        self.fail("constant of this form")


def lane_helpers(used: set[str]) -> list[str]:
    """The lambdas of the functions ``used``: ``"where"`` a lane select, ``"name/arity"``
    Warp's scalar function in every lane."""
    lines = []
    if "where" in used:
        lines.append("auto L_where = [](M c, V a, V b) -> V { return c ? a : b; }; (void)L_where;")
    for key in sorted(used - {"where"}):
        name, n = key.split("/")
        params = ", ".join(f"V a{k}" for k in range(int(n)))
        call = ", ".join(f"a{k}[l]" for k in range(int(n)))
        lines.append(
            f"auto L_{name} = []({params}) {{ V r; for (int l = 0; l < LANES; ++l) "
            f"r[l] = wp::{name}({call}); return r; }}; (void)L_{name};"
        )
    return lines


class LaneProgram:
    """The lane C++ of one constraint of one row in one dimension: its pieces are shared by
    the projection of each gradient method (:meth:`projection`) and the residual
    (:meth:`violation`).  Raises :class:`CodegenError` when built for what the lanes cannot
    say (the scalar kernel then runs alone)."""

    def __init__(self, k: Kernel):
        from ..codegen.warp_module import expression_printer

        c = k.constraint
        if c.rows_for(k.d) != 1:
            raise CodegenError(c.name, "Warp lanes", "vector-valued rows are solved per instance")
        self.k, self.d, self.arity = k, k.d, c.arity
        self.n = self.arity * self.d
        self.n_params = max(k.n_params, 1)
        self.printer = expression_printer(k)
        # the trace's identifiers get a prefix: a name valid in Warp may be a C++ keyword
        # (new, class) or one of this snippet's own (x, N, V, L_where)
        self.own = {name: f"n_{name}" for name in k.names.values()}
        # the value lambda and the helpers it calls, shared by every snippet of the constraint
        self.value_lines, self.used = self.function(
            "auto value = [&](const V* x, const V* p) -> V {",
            list(k.program.values),
            lambda out: [f"    return {out[0]};"],
        )

    def function(self, head: str, outputs: list, result_lines) -> tuple[list[str], set[str]]:
        """A lambda of the trace computing ``outputs`` (reads of its inputs, its temporaries),
        each expression printed by the Warp printer and translated (:class:`LaneExpressions`),
        and the helpers it calls; raises :class:`CodegenError` for an expression the
        translation does not know."""
        from ..codegen.warp_module import function_parts

        k, tr = self.k, LaneExpressions(self.k.constraint.name, self.own)
        inputs, temps = function_parts(k, outputs)
        body = [f"    const V {self.own[k.names[i.symbol]]} = {i.array}[{i.index}];" for i in inputs]
        body += [f"    const auto {self.own[k.names[sym]]} = {tr(self.printer.code(e))};" for sym, e in temps]
        lines = [head, *body, *result_lines([tr(self.printer.code(e)) for e in outputs]), "};"]
        return lines, tr.used | {"where"}

    def snippet(self, body: list[str], used: set[str]) -> str:
        """A whole ``wp.func_native`` snippet around ``body`` (one C++ statement per line): a
        no-op on CUDA, the lane types and the helpers ``used``."""
        return (
            "\n".join(
                [
                    "#if defined(__CUDA_ARCH__)",
                    "return span[0];  // a GPU thread is one instance: the scalar loop does all",
                    "#else",
                    "#pragma clang fp contract(off)",
                    f"enum {{ LANES = {LANES}, N = {self.n}, D = {self.d}, ARITY = {self.arity}, P = {self.n_params} }};",
                    "typedef double V __attribute__((ext_vector_type(LANES)));",
                    "typedef decltype(V() < V()) M;",
                    "typedef int VI __attribute__((ext_vector_type(LANES)));",
                    "auto L_finite = [](V v) -> M { return v - v == ((V)(0.0)); };  // is_finite",
                    # one vsqrtpd for every lane (correctly rounded, as wp::sqrt is); a clang without the
                    # builtin (Warp's bundled clang 15 on some platforms) gets the lane loop
                    "#if __has_builtin(__builtin_elementwise_sqrt)",
                    "auto L_sqrt = [](V v) -> V { return __builtin_elementwise_sqrt(v); };",
                    "#else",
                    "auto L_sqrt = [](V v) -> V { V r; for (int l = 0; l < LANES; ++l) r[l] = wp::sqrt(v[l]); return r; };",
                    "#endif",
                    "(void)L_sqrt;",
                    *lane_helpers(set(used) | self.used),
                    *body,
                    "#endif",
                ]
            )
            + "\n"
        )

    @staticmethod
    def gather() -> list[str]:
        """The group's coordinates ``x``, params ``p``, inverse masses ``w``, multipliers,
        ``at = comp * inv_dt2`` and factors, lane ``l`` from instance ``i + l``."""
        return [
            "for (int a = 0; a < ARITY; ++a)",
            "    for (int c = 0; c < D; ++c)",
            "        for (int l = 0; l < LANES; ++l) x[a * D + c][l] = X[q[a][l] * D + c];",
            "for (int s = 0; s < P; ++s)",
            "    for (int l = 0; l < LANES; ++l) p[s][l] = PR[(i + l) * P + s];",
            "for (int a = 0; a < ARITY; ++a)",
            "    for (int l = 0; l < LANES; ++l) w[a][l] = IM[q[a][l]];",
            "for (int l = 0; l < LANES; ++l) lam_i[l] = LA[i + l];",
            "for (int l = 0; l < LANES; ++l) at[l] = CO[i + l] * inv_dt2;",
            "if (scaled != 0)",
            "    for (int l = 0; l < LANES; ++l) factor[l] = SC[i + l];",
        ]

    def projection(self, fd: dict | None, *, inequality: bool, noise: float, zero_gradient: float) -> str:
        """The snippet of ``lanes_<method>`` (the module docstring): the span's instances
        projected ``LANES`` at a time while a group's instances share no particle, returning
        the first instance left for the scalar loop.
        ``fd``: the finite difference (``offsets``, ``binary_step``, the ``combine`` lines),
        ``None`` for the exact gradient; ``zero_gradient``: ``kernel.zero_gradient_ratio()``."""
        n = self.n
        used: set[str] = set()
        lines = list(self.value_lines) + self.length_scale()  # every method: the zero-gradient rule
        if fd is None:  # the exact gradient: the trace's, no step taken
            k = self.k
            exact, used = self.function(
                "auto value_and_gradient = [&](const V* x, const V* p, V* G) -> V {",
                list(k.program.values) + list(k.program.gradient),
                lambda out: [f"    G[{j}] = {g};" for j, g in enumerate(out[1:])] + [f"    return {out[0]};"],
            )
            lines += exact
            grad = ["const V C = value_and_gradient(x, p, G);"]
        else:  # the step and the quotient of the scalar module, then its fd_<method>
            used.add("abs/1")
            lines += [
                "auto quotient = [&](V f1, V f0, V step) -> V {",
                "    // gradients.finite._quotient: rounding noise is no slope; no step taken is NaN",
                "    const V num = f1 - f0;",
                "    V q = num / step;",
                f"    q = L_where(L_abs(num) <= L_abs(f1) * ((V)({noise!r})), (V)(0.0), q);",
                "    q = L_where(step == ((V)(0.0)), ((V)(0.0)) / ((V)(0.0)), q);",
                "    return q;",
                "};",
            ]
            grad = ["const V C = value(x, p);", "V h = ((V)(rel)) * length_scale(x);"]
            if fd["binary_step"]:
                grad.append("h = L_pow((V)(2.0), L_rint(L_log2(h)));")
                used |= {"pow/2", "rint/1", "log2/1"}
            # unrolled: the coordinate j is then a constant, and the perturbed copies of x
            # live in registers (a loop keeps them in memory, stored and reloaded per value)
            grad += [
                "#pragma clang loop unroll(full)",
                "for (int j = 0; j < N; ++j) {",
                "    const V xj = x[j];",
                "    V xs[N];",
            ]
            for q, o in enumerate(fd["offsets"]):
                shift = "h" if o == 1.0 else f"(((V)({o!r})) * h)"
                grad += [
                    f"    const V y{q} = xj + {shift};",
                    "    for (int s = 0; s < N; ++s) xs[s] = x[s];",
                    f"    xs[j] = y{q};",
                    f"    const V v{q} = value(xs, p);",
                ]
            # the backend's combine lines (f0 is C; g[r * N + j] the gradient's slot j)
            perturbed = [f"{v}{q}" for q in range(len(fd["offsets"])) for v in "vy"]
            combine = LaneExpressions(
                self.k.constraint.name, {"quotient": "quotient", "f0": "C"}, local=["xj", *perturbed]
            )
            for line in fd["combine"]:
                target, _, text = (part.strip() for part in line.partition(" = "))
                code = combine(text)
                if target == "g[r * N + j]":
                    target = "G[j]"
                elif target not in combine.local:  # the first assignment declares (V or M: auto)
                    combine.local.add(target)
                    target = f"auto {target}"
                grad.append(f"    {target} = {code};")
            used |= combine.used
            grad.append("}")

        # kernel.xpbd_update for one row, as correction() of the scalar module
        update = [
            "V wg[N];",
            "for (int j = 0; j < N; ++j) wg[j] = w[j / D] * G[j];",
            f"const V wg2 = {tree_sum([f'wg[{j}] * G[{j}]' for j in range(n)])};",
            f"const V g2 = {tree_sum([f'G[{j}] * G[{j}]' for j in range(n)])};",
            "const V ls = length_scale(x);",
            "V dlam = (-C - at * lam_i) / (wg2 + at);",
            f"const M ok = (wg2 > ((V)(0.0))) & ((L_sqrt(g2) * ls) > (((V)({zero_gradient!r})) * L_abs(C)))"
            " & L_finite(dlam * wg2);",
        ]
        used.add("abs/1")  # the zero-gradient rule's |C|
        if inequality:
            update.append("dlam = L_max(lam_i + dlam, (V)(0.0)) - lam_i;")
            used.add("max/2")
        update += [
            "dlam = L_where(ok, dlam, (V)(0.0));",
            "for (int j = 0; j < N; ++j) wg[j] = L_where(ok, wg[j], (V)(0.0));",
            "dlam = dlam * factor;",
            "V dx[N];",
            "for (int j = 0; j < N; ++j) dx[j] = wg[j] * dlam;",
            # a finite but astronomically large step overflowed: skip it
            f"const M fine = L_finite({tree_sum([f'(dx[{j}] - dx[{j}])' for j in range(n)])});",
            "dlam = L_where(fine, dlam, (V)(0.0));",
            "for (int j = 0; j < N; ++j) dx[j] = L_where(fine, dx[j], (V)(0.0));",
            "const V lam_new = lam_i + dlam;",
        ]
        body = [
            *lines,
            *self.arrays(),
            "double* LA = (double*)lam.data;",
            "const double* CO = (const double*)comp.data;",
            "const double* SC = (const double*)scale.data;",
            "const double* IM = (const double*)inv_mass.data;",
            "double* AC = (double*)acc.data;",
            "int i = span[0];",
            "for (; i + LANES <= span[1]; i += LANES) {",
            *["    " + line for line in self.indices() + self.independent()],
            "    V x[N], w[ARITY], p[P], lam_i, at, factor = (V)(1.0);",
            *["    " + line for line in self.gather()],
            "    V G[N];",
            *["    " + g for g in grad + update],
            "    // the scatter (a block's particles are distinct; slot after slot, as the scalar code)",
            "    for (int l = 0; l < LANES; ++l) LA[i + l] = lam_new[l];",
            "    if (simultaneous != 0) {",
            "        for (int l = 0; l < LANES; ++l)",
            "            for (int j = 0; j < N; ++j) AC[(i + l) * N + j] = dx[j][l];",
            "    } else {",
            "        for (int a = 0; a < ARITY; ++a)",
            "            for (int c = 0; c < D; ++c) {",
            "                const V nx = x[a * D + c] + dx[a * D + c];",
            "                for (int l = 0; l < LANES; ++l) X[q[a][l] * D + c] = nx[l];",
            "            }",
            "    }",
            "}",
            "return i;",
        ]
        return self.snippet(body, used)

    def length_scale(self) -> list[str]:
        """gradients.steps.length_scale_of_points, as length_scale() of the scalar module."""
        d, arity = self.d, self.arity
        lines = ["auto length_scale = [&](const V* x) -> V {"]
        if arity == 2:
            terms = " + ".join(f"(x[{q}] - x[{d + q}]) * (x[{q}] - x[{d + q}])" for q in range(d))
            lines.append(f"    V scale = L_sqrt({terms}) * ((V)(0.5));")
        else:
            for q in range(d):
                total = " + ".join(f"(x[{a * d + q}] - x[{q}])" for a in range(arity))
                lines.append(f"    const V m{q} = ({total}) / ((V)({float(arity)!r}));")
            lines.append("    V sq = (V)(0.0);")
            for a in range(arity):
                lines.append(
                    "    sq = sq + ("
                    + " + ".join(
                        f"(x[{a * d + q}] - x[{q}] - m{q}) * (x[{a * d + q}] - x[{q}] - m{q})" for q in range(d)
                    )
                    + ");"
                )
            lines.append(f"    V scale = L_sqrt(sq / ((V)({float(arity)!r})));")
        return lines + ["    return L_where(~((scale > ((V)(0.0))) & L_finite(scale)), (V)(1.0), scale);", "};"]

    @staticmethod
    def indices() -> list[str]:
        """The group's particle indices, one lane vector per point slot: the gather, the
        scatter and the shared-particle test go slot by slot over them (lane by lane, with
        the slots inside, a colored central sweep took 1.3x as long)."""
        return [
            "VI q[ARITY];",
            "for (int a = 0; a < ARITY; ++a)",
            "    for (int l = 0; l < LANES; ++l) q[a][l] = Q[(i + l) * ARITY + a];",
        ]

    @staticmethod
    def independent() -> list[str]:
        """Stop before a group whose instances share a particle, outside Jacobi (whose
        instances write no position during the sweep: they may share).  A color's never do; a
        serial Gauss-Seidel batch is walked as one span across its runs, and an instance that
        shares a particle with an earlier one must see its correction first: the scalar loop
        takes that group, in order, then the lanes try the next.  Every point slot's indices
        against every rotation of every slot's: ARITY^2 (LANES - 1) compares of eight at once
        (a loop over the pairs cost a colored central sweep 15 %)."""
        rotate = ", ".join(str((lane + 1) % LANES) for lane in range(LANES))
        return [
            "if (simultaneous == 0) {",
            "    VI clash = (VI)(0);",
            "    for (int t = 0; t < ARITY; ++t) {",
            "        VI r = q[t];",
            "        for (int k = 1; k < LANES; ++k) {",
            f"            r = __builtin_shufflevector(r, r, {rotate});",
            "            for (int s = 0; s < ARITY; ++s) clash |= (VI)(q[s] == r);",
            "        }",
            "    }",
            "    if (__builtin_reduce_or(clash)) break;",
            "}",
        ]

    @staticmethod
    def arrays() -> list[str]:
        return [
            "double* X = (double*)pos.data;",
            "const int* Q = (const int*)idx.data;",
            "const double* PR = (const double*)prm.data;",
        ]

    def violation(self, *, inequality: bool) -> str:
        """The snippet of ``violation_lanes``: violation_of() of the scalar module for the
        span's instances ``LANES`` at a time, their largest into ``out[slot]``; returns the
        first instance left for the scalar loop.  (The largest of the same values in any
        order: a non-finite instance counts -1, so no NaN reaches a maximum.)"""
        e = "L_max(-C, (V)(0.0))" if inequality else "L_abs(C)"
        body = [
            *self.value_lines,
            *self.arrays(),
            "int i = span[0];",
            "V most = (V)(0.0);",
            "for (; i + LANES <= span[1]; i += LANES) {",
            "    V x[N], p[P];",
            # lane by lane here (0.85 against 1.2 ns an instance slot by slot, the other way
            # round from the projection's: a value alone is too short to hide the inserts)
            "    for (int l = 0; l < LANES; ++l) {",
            "        const int t = i + l;",
            "        for (int a = 0; a < ARITY; ++a) {",
            "            const int k = Q[t * ARITY + a];",
            "            for (int c = 0; c < D; ++c) x[a * D + c][l] = X[k * D + c];",
            "        }",
            "        for (int s = 0; s < P; ++s) p[s][l] = PR[t * P + s];",
            "    }",
            "    const V C = value(x, p);",
            f"    most = L_max(most, L_where(L_finite(C), {e}, (V)(-1.0)));",
            "}",
            "double v = out.data[slot];",
            "for (int l = 0; l < LANES; ++l) v = wp::max(v, most[l]);",
            "out.data[slot] = v;",
            "return i;",
        ]
        return self.snippet(body, {"abs/1", "max/2"})
