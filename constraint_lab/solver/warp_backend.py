"""The Warp backend: the traced error function as compiled kernels, on CPU or CUDA.

``cl.Solver(scene, ..., backend="warp", device=None)`` runs the same plan as the numpy
backend (the same batches, colors and order, from :class:`~.schemes.Plan`) with NVIDIA Warp
(``pip install 'constraint-lab[warp]'``).  Per constraint type and dimension ONE Warp module is
generated (:func:`module_source`) from the sympy trace the codegen uses
(:func:`constraint_lab.codegen.warp_module.function_source`): the ``@wp.func`` of ``C`` and of
its exact gradient, the finite differences of ``C`` in the kernel with the numpy backend's
step rule, the XPBD update of :func:`~.kernel.xpbd_update`, and per gradient method two
kernels:

* ``block_<method>`` -- thread ``i`` projects instance ``i`` of a block: gather, ``C`` and
  the gradient, the correction, then scatter.  On CUDA ``colored`` launches it once per color
  (no particle repeats in a color, so plain stores scatter); ``jacobi`` once over every
  instance from the positions of the start of the sweep, the corrections accumulated with
  atomic adds and applied by one more launch;
* ``walk_<method>`` -- one thread projects its span of every block in turn, in order, and
  meets the other threads of its team at the end of each (:mod:`.cpu_team`).  On the CPU
  device every scheme runs this way, one launch per batch and sweep on each thread of the
  team (Warp runs a CPU launch on the calling thread), eight instances at a time in SIMD
  lanes where it can (:mod:`.warp_lanes`); Jacobi's walk stores each instance's corrections
  for a gather that sums them per coordinate in instance order.  A plan of one batch on the
  CPU runs a whole ``project`` or ``step`` in one walk launch per thread (its ``Program``
  argument: substeps, prediction, sweeps, residuals, velocities), so a team's threads are not
  handed back to Python between sweeps; a plan of several batches on a team does the same
  through a program module of its own (:func:`plan_source`: one kernel calling each batch's
  ``sweep_span_<method>`` in plan order).  On CUDA it is serial Gauss-Seidel, one thread
  walking a batch in its exact order (the reference order at compiled speed).

One module (compiled once per machine, then served from Warp's kernel cache) holds every
method and scheme; a program module, one per sequence of constraint modules, dimension and
method, is compiled the first time a plan of several types runs on a CPU team.  Everything
is float64.

The generated source is written to a real file (Warp reads a kernel's source) under
:func:`source_folder` and is deterministic per (constraint, dimension): Warp's on-disk kernel
cache then serves later processes without compiling.  ``project`` and ``step`` copy the
scene's positions, velocities and masses to the device at the start of the call and back at
the end; in between everything stays on the device, and nothing is allocated per sweep.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import importlib.util
import math
import os
import re
import shutil
import sys
import tempfile
import threading
import weakref
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..codegen.printing import tree_sum
from ..errors import NotTraceable, SceneError
from ..gradients import EXACT_METHOD, METHODS, quotients
from ..gradients.quotients import EXTRAPOLATION_STEPS, LEVELS_DISAGREE, NOISE_ULPS, ROUNDING_ULPS
from ..gradients.steps import EPS, relative_step
from . import warp_lanes
from .backends import Backend
from .cpu_team import BARRIER_SOURCE, TEAM, thread_count, yield_address
from .kernel import zero_gradient_ratio
from .schemes import Plan, Scheme

__all__ = ["FD_KERNELS", "WarpBackend", "module_source", "source_folder"]

# The combine functions of gradients.quotients, written in Warp for one coordinate
# (v<k> = C(x + offsets[k] h)).  Keyed by the method table's combine function, not by method
# name: a method whose combine has no Warp version here is refused by the backend, clearly.
_COMBINE = {
    quotients.forward: ["g[r * N + j] = quotient(v0[r], f0[r], y0 - xj)"],
    quotients.central: ["g[r * N + j] = quotient(v0[r], v1[r], (y0 - xj) - (y1 - xj))"],
    quotients.richardson: [
        "full = quotient(v0[r], v1[r], (y0 - xj) - (y1 - xj))",
        "half = quotient(v2[r], v3[r], (y2 - xj) - (y3 - xj))",
        "g[r * N + j] = (wp.float64(4.0) * half - full) / wp.float64(3.0)",
    ],
}


def _extrapolated_combine() -> list[str]:
    """:func:`constraint_lab.gradients.quotients.extrapolated` for one coordinate and row, as
    straight-line code: the central quotients ``d<i>`` at ``h/2^i``, the Neville table
    ``e<level>_<i>`` and, entry by entry in numpy's order, the one with the smallest Ridders
    error estimate plus amplified rounding (a strict ``<``: ties keep the earlier entry, a NaN
    estimate never wins)."""
    m = EXTRAPOLATION_STEPS
    # the table's central pairs, then the fallback's two (gradients.quotients.FALLBACK_SHIFT)
    step = [f"((y{2 * i} - xj) - (y{2 * i + 1} - xj))" for i in range(m + 2)]
    lines = [f"d{i} = quotient(v{2 * i}[r], v{2 * i + 1}[r], {step[i]})" for i in range(m + 2)]
    # ~|f| over every perturbed value, what the values are rounded against (numpy: np.max)
    scale = "wp.abs(v0[r])"
    for k in range(1, 2 * m + 4):
        scale = f"wp.max({scale}, wp.abs(v{k}[r]))"
    lines += [f"s = {scale}", f"best = d{m - 1}", "best_err = wp.float64(wp.inf)"]
    prev = [f"d{i}" for i in range(m)]
    for level in range(1, m):
        r = 4.0**level
        cur = []
        for i in range(1, len(prev)):
            name = f"e{level}_{i - 1}"
            lines += [
                f"{name} = (wp.float64({r!r}) * {prev[i]} - {prev[i - 1]}) / wp.float64({r - 1.0!r})",
                f"err = wp.max(wp.abs({name} - {prev[i]}), wp.abs({name} - {prev[i - 1]}))"
                f" + wp.float64({ROUNDING_ULPS * EPS!r}) * s / wp.abs({step[i - 1 + level]})",
                "better = err < best_err",
                f"best = wp.where(better, {name}, best)",
                "best_err = wp.where(better, err, best_err)",
            ]
            cur.append(name)
        prev = cur
    # the fallback: one Richardson level on the two small pairs, taken where its estimate is
    # smaller or where it and the table disagree beyond both estimates (numpy's _extrapolate)
    lines += [
        f"tf = (wp.float64(4.0) * d{m + 1} - d{m}) / wp.float64(3.0)",
        f"err = wp.max(wp.abs(tf - d{m + 1}), wp.abs(tf - d{m}))"
        f" + wp.float64({ROUNDING_ULPS * EPS!r}) * s / wp.abs({step[m + 1]})",
        "gap = wp.abs(best - tf)",
        f"big = wp.float64({LEVELS_DISAGREE!r}) * wp.max(wp.abs(tf), s / wp.abs({step[0]}))",
        "better = err < best_err or (gap > big and gap > best_err + err)",
        "best = wp.where(better, tf, best)",
    ]
    return lines + ["g[r * N + j] = best"]


_COMBINE[quotients.extrapolated] = _extrapolated_combine()
FD_KERNELS = tuple(m for m in METHODS.fd if METHODS[m].combine in _COMBINE)
"""Finite-difference methods of the method table computed in the kernel (with the exact
gradient, :data:`~constraint_lab.gradients.EXACT_METHOD`): the table's offsets, default
steps and ``binary_step`` rounding, the quotients of
:mod:`constraint_lab.gradients.quotients`.  Complex step has no Warp type; a method added to
the table later runs on numpy until it has a combine line here."""


NOISE = NOISE_ULPS * EPS  # a difference below this is rounding (gradients.quotients.quotient)


def warp_module():
    """``import warp`` (quiet: Warp's greeting and per-module load lines are for Warp's own
    users), or :class:`SceneError` saying how to install it."""
    try:
        import warp as wp
    except ImportError as exc:
        raise SceneError(
            f"solver backend 'warp' needs NVIDIA Warp, which is not importable ({exc}); "
            "pip install 'constraint-lab[warp]' (or warp-lang)"
        ) from None
    if not getattr(wp, "_constraint_lab_quiet", False):
        if hasattr(wp, "LOG_WARNING") and hasattr(wp.config, "log_level"):
            wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
        else:  # older Warp
            wp.config.quiet = True
        wp._constraint_lab_quiet = True
    return wp


def source_folder() -> Path:
    """Where generated modules are written: ``$CONSTRAINT_LAB_WARP_CACHE``, else
    ``$XDG_CACHE_HOME/constraint_lab/warp`` (``~/.cache/constraint_lab/warp``)."""
    env = os.environ.get("CONSTRAINT_LAB_WARP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "constraint_lab" / "warp"


# --------------------------------------------------------------------------- source


def _lines(*parts: str) -> str:
    return "\n".join(parts)


def module_source(constraint, d: int, lanes: bool = True) -> str:
    """The Warp module of one constraint in ``d`` dimensions (deterministic text); with
    ``lanes`` a CPU walk projects ``warp_lanes.LANES`` instances of a span at a time where it
    can (:mod:`.warp_lanes`; without, every instance by the scalar code: the A/B check).

    Raises :class:`constraint_lab.NotTraceable` when the error function cannot be traced or
    printed as Warp."""
    from ..codegen.warp_module import function_source, make

    kernel = make(constraint, d, "cl")
    lane_program = _lane_program(kernel) if lanes else None
    arity, rows = constraint.arity, constraint.rows_for(d)
    n = arity * d
    inequality = constraint.kind == "inequality"
    F = "cl"
    src = [
        f'"""Generated by constraint_lab for constraint {constraint.name!r} in {d}D; do not edit."""',
        "",
        "import warp as wp",
        "",
        function_source(kernel),
        "",
        f"ARITY = {arity}",
        f"D = {d}",
        f"N = {n}",
        f"ROWS = {rows}",
        f"cl_w = wp.types.vector(length={arity}, dtype=wp.float64)",
        f"cl_q = wp.types.vector(length={arity}, dtype=wp.int32)",
        f"cl_pt = wp.types.vector(length={d}, dtype=wp.float64)",
    ]
    if rows > 1:
        src.append(f"cl_m = wp.types.matrix(shape=({rows}, {rows}), dtype=wp.float64)")
    f64 = "wp.float64"
    zero, one = f"{f64}(0.0)", f"{f64}(1.0)"
    src += [
        "",
        "",
        "@wp.func",
        "def is_finite(v: wp.float64):",
        "    # v - v is 0 for every finite v and NaN for inf and NaN.  Not wp.isfinite: on the",
        "    # CPU device that is an opaque call into Warp's runtime (the registers live across",
        "    # it are spilled): ~2 ns of the distance kernel's ~23 (docs/performance.md)",
        f"    return v - v == {zero}",
        BARRIER_SOURCE,
    ]

    # --- the length scale: gradients.steps.length_scale_of_points, operation for operation
    ls = ["", "", "@wp.func", f"def length_scale(x: {F}_x):"]
    if arity == 2:
        terms = " + ".join(f"(x[{c}] - x[{d + c}]) * (x[{c}] - x[{d + c}])" for c in range(d))
        ls += [f"    scale = wp.sqrt({terms}) * {f64}(0.5)"]
    else:
        # relative to the first point, as numpy does (coincident points: exactly zero spread)
        for c in range(d):
            total = " + ".join(f"(x[{a * d + c}] - x[{c}])" for a in range(arity))
            ls.append(f"    m{c} = ({total}) / {f64}({float(arity)!r})")
        ls.append(f"    sq = {zero}")
        for a in range(arity):
            # numpy adds each point's dot(centred, centred) whole: sq + (c0^2 + c1^2 + c2^2),
            # not ((sq + c0^2) + c1^2) + c2^2, which rounds differently (an ulp of the step)
            ls.append(
                "    sq = sq + "
                + "({})".format(
                    " + ".join(f"(x[{a * d + c}] - x[{c}] - m{c}) * (x[{a * d + c}] - x[{c}] - m{c})" for c in range(d))
                )
            )
        ls.append(f"    scale = wp.sqrt(sq / {f64}({float(arity)!r}))")
    ls += [f"    if not (scale > {zero} and is_finite(scale)):", f"        scale = {one}", "    return scale"]
    src += ls

    src += [
        "",
        "",
        "@wp.func",
        "def quotient(f1: wp.float64, f0: wp.float64, step: wp.float64):",
        "    # gradients.finite._quotient: rounding noise is no slope; no step taken is NaN",
        "    num = f1 - f0",
        "    q = num / step",
        f"    if wp.abs(num) <= wp.abs(f1) * {f64}({NOISE!r}):",
        f"        q = {zero}",
        f"    if step == {zero}:",
        f"        q = {zero} / {zero}",
        "    return q",
        "",
        "",
        "@wp.func",
        f"def shifted(y: {F}_x, j: int, v: wp.float64):",
        "    z = y",
        "    z[j] = v",
        "    return z",
        "",
        "",
    ]
    # --- finite differences, one function per method; every loop has a constant trip count
    # (unrolled by Warp: vector indices become constants and the vectors live in registers)
    for method in FD_KERNELS:
        fd = _fd_spec(method)
        offsets = fd["offsets"]
        src += [
            "",
            "",
            "@wp.func",
            f"def fd_{method}(x: {F}_x, p: {F}_p, f0: {F}_c, rel: wp.float64):",
            f"    # gradients.finite, {method}: the step is relative to the length scale and",
            "    # the divisor is the step actually taken, (x + o h) - x",
            "    h = rel * length_scale(x)",
            *(
                [
                    "    # binary_step: a power of two (np.exp2(np.round(np.log2(h))); rint rounds",
                    "    # halves to even like np.round), so x +- h/2^i are exact",
                    f"    h = wp.pow({f64}(2.0), wp.rint(wp.log2(h)))",
                ]
                if fd["binary_step"]
                else []
            ),
            f"    g = {F}_grad()",
            "    for j in range(N):",
            "        xj = x[j]",
        ]
        for k, o in enumerate(offsets):
            shift = "h" if o == 1.0 else f"({f64}({o!r}) * h)"
            src += [f"        y{k} = xj + {shift}", f"        v{k} = {F}_value(shifted(x, j, y{k}), p)"]
        src.append("        for r in range(ROWS):")
        src += ["            " + line for line in fd["combine"]]
        src.append("    return g")

    def overflow_check(no_dlam: str) -> list[str]:
        # a finite but astronomically large step overflowed: skip it (x - x is 0 for every
        # finite x, NaN for inf and NaN, so one test covers all coordinates)
        return [
            f"    probe = {tree_sum([f'(dx[{j}] - dx[{j}])' for j in range(n)])}",
            "    if not is_finite(probe):",
            f"        dlam = {no_dlam}",
            f"        dx = {F}_x()",
        ]

    # --- the XPBD correction: kernel.xpbd_update for one instance
    src += [
        "",
        "",
        "@wp.func",
        f"def correction(C: {F}_c, G: {F}_grad, w: {F}_w, lam: {F}_c, at: wp.float64, scale: wp.float64,",
        "               ls: wp.float64):",
        "    # ls: the length scale, what a zero gradient is relative to (kernel.zero_gradient)",
    ]
    zero_gradient = f"{f64}({zero_gradient_ratio()!r})"
    if rows == 1:
        src += [
            f"    wg = {F}_x()",
            "    for j in range(N):",
            "        wg[j] = w[j // D] * G[j]",
            f"    wg2 = {tree_sum([f'wg[{j}] * G[{j}]' for j in range(n)])}",
            f"    g2 = {tree_sum([f'G[{j}] * G[{j}]' for j in range(n)])}",
            "    dlam = (-C[0] - at * lam[0]) / (wg2 + at)",
            f"    ok = wg2 > {zero} and wp.sqrt(g2) * ls > {zero_gradient} * wp.abs(C[0]) and is_finite(dlam * wg2)",
        ]
        if inequality:
            src.append(f"    dlam = wp.max(lam[0] + dlam, {zero}) - lam[0]")
        src += [
            "    if not ok:",
            f"        dlam = {zero}",
            f"        wg = {F}_x()",
            "    dlam = dlam * scale",
            "    dx = wg * dlam",
            *overflow_check(zero),
            f"    out = {F}_c()",
            "    out[0] = dlam",
            "    return dx, out",
        ]
    else:
        src += [
            f"    WG = {F}_grad()",
            "    for r in range(ROWS):",
            "        for j in range(N):",
            "            WG[r * N + j] = G[r * N + j] * w[j // D]",
            "    A = cl_m()",
            "    for r in range(ROWS):",
            "        for s in range(ROWS):",
            f"            acc = {zero}",
            "            for j in range(N):",
            "                acc = acc + WG[r * N + j] * G[s * N + j]",
            "            A[r, s] = acc",
            f"    rhs = {F}_c()",
            "    for r in range(ROWS):",
            "        rhs[r] = -C[r] - at * lam[r]",
        ]
        if inequality:
            src += [
                "    # rows that are satisfied and carry no push drop out of the block system",
                f"    active = {F}_c()",
                "    for r in range(ROWS):",
                f"        active[r] = wp.where(C[r] < {zero} or lam[r] > {zero}, {one}, {zero})",
                "    for r in range(ROWS):",
                "        for s in range(ROWS):",
                f"            A[r, s] = A[r, s] * (active[r] * active[s]) + wp.where(r == s, {one} - active[r], {zero})",
                "        rhs[r] = wp.where(active[r] > " + zero + ", rhs[r], " + zero + ")",
                "        for j in range(N):",
                "            WG[r * N + j] = WG[r * N + j] * active[r]",
            ]
        src += [
            "    for r in range(ROWS):",
            "        A[r, r] = A[r, r] + at",
            f"    size = {zero}",
            "    for r in range(ROWS):",
            "        size = size + A[r, r]",
            f"    size = size / {f64}({float(rows)!r})",
            "    # the rows in the system, their gradient zero to rounding? (kernel.zero_gradient)",
            f"    g2 = {zero}",
            f"    cmax = {zero}",
            "    for r in range(ROWS):",
            "        cr = C[r]",
        ]
        if inequality:
            src += [f"        cr = wp.where(active[r] > {zero}, C[r], {zero})"]
        src += [
            "        cmax = wp.max(cmax, wp.abs(cr))",
            "        for j in range(N):",
            "            gr = G[r * N + j]",
        ]
        if inequality:
            src += [f"            gr = wp.where(active[r] > {zero}, gr, {zero})"]
        src += [
            "            g2 = g2 + gr * gr",
            f"    ok = size > {zero} and wp.sqrt(g2) * ls > {zero_gradient} * cmax",
            "    for r in range(ROWS):",
            "        if not is_finite(rhs[r]):",
            "            ok = bool(False)",
            "        for s in range(ROWS):",
            "            if not is_finite(A[r, s]):",
            "                ok = bool(False)",
            "    if not ok:",
            "        A = wp.identity(n=ROWS, dtype=wp.float64)",
            "        size = " + one,
            "    # Gaussian elimination with partial pivoting (LAPACK's gesv); det from the pivots",
            "    LU = A",
            "    b = rhs",
            f"    det = {one}",
            "    for kk in range(ROWS):",
            "        piv = kk",
            "        best = wp.abs(LU[kk, kk])",
            "        for r in range(kk + 1, ROWS):",
            "            if wp.abs(LU[r, kk]) > best:",
            "                best = wp.abs(LU[r, kk])",
            "                piv = r",
            "        if piv != kk:",
            "            det = -det",
            "            for s in range(ROWS):",
            "                t = LU[kk, s]",
            "                LU[kk, s] = LU[piv, s]",
            "                LU[piv, s] = t",
            "            t = b[kk]",
            "            b[kk] = b[piv]",
            "            b[piv] = t",
            "        det = det * LU[kk, kk]",
            "        for r in range(kk + 1, ROWS):",
            "            f = LU[r, kk] / LU[kk, kk]",
            "            for s in range(kk, ROWS):",
            "                LU[r, s] = LU[r, s] - f * LU[kk, s]",
            "            b[r] = b[r] - f * b[kk]",
            f"    bound = {f64}(1e-12)",
            "    for r in range(ROWS):",
            "        bound = bound * size",
            "    if not wp.abs(det) > bound:",
            "        ok = bool(False)",
            f"    dlam = {F}_c()",
            "    if ok:",
            "        for q in range(ROWS):",
            "            kk = ROWS - 1 - q",
            "            acc = b[kk]",
            "            for s in range(kk + 1, ROWS):",
            "                acc = acc - LU[kk, s] * dlam[s]",
            "            dlam[kk] = acc / LU[kk, kk]",
        ]
        if inequality:
            src += ["    for r in range(ROWS):", f"        dlam[r] = wp.max(lam[r] + dlam[r], {zero}) - lam[r]"]
        src += [
            "    for r in range(ROWS):",
            "        if not is_finite(dlam[r]):",
            "            ok = bool(False)",
            "    if not ok:",
            f"        dlam = {F}_c()",
            f"        WG = {F}_grad()",
            "    dlam = dlam * scale",
            f"    dx = {F}_x()",
            "    for j in range(N):",
            f"        acc = {zero}",
            "        for r in range(ROWS):",
            "            acc = acc + WG[r * N + j] * dlam[r]",
            "        dx[j] = acc",
            *overflow_check(f"{F}_c()"),
            "    return dx, dlam",
        ]

    # Every array is 1D, of one vector per point (positions) or per instance (indices,
    # params, lambda): Warp's CPU code generator then specializes a kernel to unit strides
    # and an int task counter (its "linear contiguous" path), which LLVM optimizes far better
    # than the general strided loop a single 2D array argument forces, and one access per
    # vector carries one bounds wrap instead of one per component (docs/performance.md).
    arrays = (
        f"pos: wp.array(dtype={F}_pt), idx: wp.array(dtype={F}_q), "
        f"prm: wp.array(dtype={F}_p), comp: wp.array(dtype=wp.float64), "
        f"lam: wp.array(dtype={F}_c), scale: wp.array(dtype=wp.float64), "
        "inv_mass: wp.array(dtype=wp.float64), inv_dt2: wp.float64, rel: wp.float64, scaled: int"
    )
    # Per gradient method two kernels: one block (a CUDA color, or Jacobi's all-at-once) and
    # the walk (a CPU thread's spans; CUDA's serial Gauss-Seidel).  Each holds only its own
    # method's code; all live in this one module (one compile per constraint and dimension).
    src += ["", "", "wp.set_module_options({'enable_backward': False, 'max_unroll': 256})"]
    src += [
        STEP_FUNCTIONS,
        "",
        "",
        "@wp.func",
        f"def violation_of(pos: wp.array(dtype={F}_pt), idx: wp.array(dtype={F}_q), "
        f"prm: wp.array(dtype={F}_p), i: int):",
        "    # scene.largest_violation: |C| (inequality: max(0, -C)), the largest row; a",
        "    # non-finite instance is left out (-1)",
        f"    x = {F}_x()",
        "    q = idx[i]",
        "    for a in range(ARITY):",
        "        pa = pos[q[a]]",
        "        for c in range(D):",
        "            x[a * D + c] = pa[c]",
        "    p = prm[i]",
        f"    C = {F}_value(x, p)",
        f"    v = {zero}",
        "    for r in range(ROWS):",
        (f"        e = wp.max(-C[r], {zero})" if inequality else "        e = wp.abs(C[r])"),
        "        if not is_finite(C[r]):",
        f"            return {f64}(-1.0)",
        "        v = wp.max(v, e)",
        "    return v",
        "",
        "",
        *_native(
            "violation_lanes",
            lane_program and lane_program.violation(inequality=inequality),
            f"pos: wp.array(dtype={F}_pt), idx: wp.array(dtype={F}_q), prm: wp.array(dtype={F}_p), "
            "span: wp.vec2i, out: wp.array(dtype=wp.float64), slot: int",
            "the largest violation of the span's instances",
        ),
        "@wp.func",
        f"def violation_span(pos: wp.array(dtype={F}_pt), idx: wp.array(dtype={F}_q), "
        f"prm: wp.array(dtype={F}_p), span: wp.vec2i, out: wp.array(dtype=wp.float64), slot: int):",
        f"    v = {zero}",
        "    for i in range("
        + ("violation_lanes(pos, idx, prm, span, out, slot)" if lane_program else "span[0]")
        + ", span[1]):",
        "        v = wp.max(v, violation_of(pos, idx, prm, i))",
        "    out[slot] = wp.max(out[slot], v)",
        "",
        "",
        "@wp.func",
        f"def clear_span(lam: wp.array(dtype={F}_c), span: wp.vec2i):",
        "    for i in range(span[0], span[1]):",
        f"        lam[i] = {F}_c()",
        PROGRAM_SOURCE,
    ]

    def body(indent: str, grad: list[str], store: list[str]) -> list[str]:
        lines = [
            f"x = {F}_x()",
            f"w = {F}_w()",
            "q = idx[i]",
            "for a in range(ARITY):",
            "    w[a] = inv_mass[q[a]]",
            "    pa = pos[q[a]]",
            "    for c in range(D):",
            "        x[a * D + c] = pa[c]",
            "p = prm[i]",
            "lam_i = lam[i]",
            *grad,
            # the scheme's factor (Jacobi's relaxation); a scheme without any reads no array
            f"factor = {one}",
            "if scaled != 0:",
            "    factor = scale[i]",
            "dx, dlam = correction(C, G, w, lam_i, comp[i] * inv_dt2, factor, length_scale(x))",
            "lam[i] = lam_i + dlam",
            *store,
        ]
        return [indent + line for line in lines]

    # the scatter: a color's particles are distinct, so plain stores (the indices were read
    # once, at the gather)
    STORE = [
        "for a in range(ARITY):",
        f"    pa = {F}_pt()",
        "    for c in range(D):",
        "        pa[c] = x[a * D + c] + dx[a * D + c]",
        "    pos[q[a]] = pa",
    ]

    # Jacobi (simultaneous): every instance from the start-of-sweep positions.  On CUDA the
    # block kernel sums the corrections into acc per coordinate with atomic adds; a CPU walk
    # stores each instance's own corrections in acc (i * N + j) instead, and the steps module's
    # gather sums them per coordinate in instance order (Warp's CPU atomics are plain adds, so
    # threads must not share a target; the fixed order gives the same bits on any team).
    # Otherwise the plain stores.
    def stores(jacobi: list[str]) -> list[str]:
        return [
            "if simultaneous != 0:",
            *["    " + line for line in jacobi],
            "else:",
            *["    " + line for line in STORE],
        ]

    SCATTER = stores(
        ["for a in range(ARITY):", "    for c in range(D):", "        wp.atomic_add(acc, q[a] * D + c, dx[a * D + c])"]
    )
    OWN = stores(["for j in range(N):", "    acc[i * N + j] = dx[j]"])
    args = "pos, idx, prm, comp, lam, scale, inv_mass, inv_dt2, rel, scaled"
    for method in FD_KERNELS + (EXACT_METHOD,):
        if method == EXACT_METHOD:
            grad = [f"C, G = {F}_value_and_gradient(x, p)"]
        else:
            grad = [f"C = {F}_value(x, p)", f"G = fd_{method}(x, p, C, rel)"]
        snippet = _lane_projection(lane_program, method, inequality) if lane_program else None
        if snippet is not None:
            src += [
                "",
                "",
                *_native(
                    f"lanes_{method}",
                    snippet,
                    f"simultaneous: int, span: wp.vec2i, {arrays}, acc: wp.array(dtype=wp.float64)",
                    "the projection of the span's instances",
                ),
            ]
        src += [
            "",
            "",
            "@wp.kernel",
            f"def block_{method}(simultaneous: int, offset: int, {arrays}, acc: wp.array(dtype=wp.float64)):",
            "    # one block: thread i projects instance offset + i.  A color (simultaneous = 0):",
            "    # no particle repeats, plain stores scatter.  Jacobi (1): every instance from the",
            "    # start-of-sweep positions, corrections summed into acc (applied by the caller).",
            "    i = offset + wp.tid()",
            *body("    ", grad, SCATTER),
            "",
            "",
            "@wp.func",
            f"def sweep_span_{method}(simultaneous: int, span: wp.vec2i, {arrays}, acc: wp.array(dtype=wp.float64)):",
            "    # a thread's span of one block, in order (a color, a run of Gauss-Seidel, Jacobi)",
            *(
                ["    for i in range(span[0], span[1]):", *body("        ", grad, OWN)]
                if snippet is None
                else [
                    "    # in lanes while they can (a serial batch is one span across its runs: the lanes",
                    "    # stop at a group whose instances share a particle), then that group by the scalar",
                    "    # code (one failed test per group where neighbours share particles throughout, as",
                    "    # in a batch added row by row), then the lanes again",
                    "    first = span[0]",
                    "    while first < span[1]:",
                    f"        first = lanes_{method}(simultaneous, wp.vec2i(first, span[1]), {args}, acc)",
                    f"        stop = wp.min(first + {warp_lanes.LANES}, span[1])",
                    "        for i in range(first, stop):",
                    *body("            ", grad, OWN),
                    "        first = stop",
                ]
            ),
            "",
            "",
            "@wp.kernel",
            f"def walk_{method}(simultaneous: int, spans: wp.array(dtype=wp.vec2i), sync: wp.array(dtype=wp.int32), "
            f"parties: int, yield_fn: wp.uint64, {arrays}, acc: wp.array(dtype=wp.float64), run: Program):",
            "    # one thread walks its span of every block in turn, in order, and meets the other",
            "    # threads of its team at the end of each (solver.cpu_team): on the CPU device every",
            "    # scheme; on CUDA serial Gauss-Seidel (one span, one thread).",
            "    # The steps around the sweeps run only for a whole call (run: Program).",
            *program_lines(method, [_BatchNames("", "spans", "", "acc", 0)]),
        ]
    src += ["", ""]
    src += [
        "@wp.kernel",
        f"def violation(pos: wp.array(dtype={F}_pt), idx: wp.array(dtype={F}_q), "
        f"prm: wp.array(dtype={F}_p), out: wp.array(dtype=wp.float64), slot: int):",
        "    wp.atomic_max(out, slot, violation_of(pos, idx, prm, wp.tid()))",
        "",
        "",
        "@wp.kernel",
        f"def violation_walk(span: wp.vec2i, sync: wp.array(dtype=wp.int32), parties: int, yield_fn: wp.uint64, "
        f"pos: wp.array(dtype={F}_pt), idx: wp.array(dtype={F}_q), prm: wp.array(dtype={F}_p), "
        "out: wp.array(dtype=wp.float64), slot: int):",
        "    # one thread of a team: its span, into its own slot, then the barrier (the next",
        "    # sweep must not move a point another thread is still reading)",
        "    violation_span(pos, idx, prm, span, out, slot)",
        "    barrier(sync, parties, yield_fn)",
        "",
    ]
    return _lines(*src)


class _BatchNames(NamedTuple):
    """How a program kernel names one batch: its module (``""`` in its own module, else the
    alias and a dot), its spans argument, the suffix of its instance arrays (idx, prm, comp,
    lam, scale), its correction store and its index in ``run.shares``."""

    module: str
    spans: str
    suffix: str
    own: str
    k: int


def program_lines(method: str, batches: list[_BatchNames]) -> list[str]:
    """The body of a program kernel (indented once): what thread ``run.me`` of ``parties``
    does in one launch, for ``batches`` in plan order -- ``run.substeps`` times (with
    ``run.stepping``: the multipliers cleared after the call's first substep and the points
    predicted), ``run.iterations`` sweeps (each batch's blocks in turn; with ``run.gather``
    Jacobi's corrections summed; with ``run.residual`` the residual into history slot
    ``sweep * parties + me``; without ``run.sweeping`` only the residual), then
    (``run.stepping``) the velocities.  A barrier after every stage: the next reads what
    every thread wrote."""

    def each(fmt: str) -> list[str]:
        return [fmt.format(m=b.module, s=b.suffix, k=b.k) for b in batches]

    sync = "barrier(sync, parties, yield_fn)"
    lines = [
        "for substep in range(run.substeps):",
        "    if run.stepping != 0:",
        "        if run.substep0 + substep > 0:",
        *each("            {m}clear_span(lam{s}, run.shares[{k}])"),
        "        for k in range(run.coords[0], run.coords[1]):",
        "            predict_at(k, run.x, run.v, run.x_prev, run.kick, run.movable, run.decay, run.damped, run.h)",
        f"        {sync}",
        "    for sweep in range(run.iterations):",
        "        if run.sweeping != 0:",
    ]
    for b in batches:
        s = b.suffix
        lines += [
            f"            for b in range({b.spans}.shape[0]):",
            f"                {b.module}sweep_span_{method}(simultaneous, {b.spans}[b], pos, idx{s}, prm{s}, "
            f"comp{s}, lam{s}, scale{s}, inv_mass, inv_dt2, rel, scaled, {b.own})",
            f"                {sync}",
        ]
    lines += [
        "            if run.gather != 0:",
        "                for k in range(run.coords[0], run.coords[1]):",
        "                    gather_at(k, run.x, run.first, run.source, acc)",
        f"                {sync}",
        "        if run.residual != 0:",
        *each(
            "            {m}violation_span(pos, idx{s}, prm{s}, run.shares[{k}], run.history, "
            "(run.sweep0 + sweep) * parties + run.me)"
        ),
        f"            {sync}",
        "    if run.stepping != 0:",
        "        for k in range(run.coords[0], run.coords[1]):",
        "            velocity_at(k, run.x, run.v, run.x_prev, run.h)",
        f"        {sync}",
    ]
    return ["    " + line for line in lines]


PROGRAM_SOURCE = """

@wp.struct
class Program:
    # What one program launch does (WarpBackend._calls): one sweep, or a whole project() or
    # step() (or a long one's part) on the CPU, so that a thread returns to Python once per
    # call, not once per sweep (a team's threads wait for each other's Python and the GIL at
    # every return)
    substeps: int
    substep0: int  # the call's substeps before this launch's
    iterations: int
    sweep0: int  # the call's sweeps before this launch's (their residual slots)
    sweeping: int  # 0: no sweep, the residual alone (the seam's residual())
    stepping: int  # step(): lambdas cleared and points predicted before the sweeps, velocities after
    gather: int  # Jacobi on the CPU: the instances' own corrections summed per coordinate
    residual: int  # after each sweep: the largest violation of this thread's instances
    me: int
    shares: wp.array(dtype=wp.vec2i)  # this thread's share of each batch's instances
    coords: wp.vec2i  # and of the coordinates
    history: wp.array(dtype=wp.float64)  # slot sweep * parties + me
    x: wp.array(dtype=wp.float64)  # the positions, one float per coordinate
    v: wp.array(dtype=wp.float64)
    x_prev: wp.array(dtype=wp.float64)
    kick: wp.array(dtype=wp.float64)
    movable: wp.array(dtype=wp.float64)
    decay: wp.float64
    damped: int
    h: wp.float64
    first: wp.array(dtype=wp.int32)
    source: wp.array(dtype=wp.int32)
"""


def plan_source(modules: list[str], method: str, d: int) -> str:
    """The program module of a plan of several batches on the CPU (deterministic text): one
    kernel, ``walk``, running ``program_lines`` over the batches in plan order, each through
    the functions of its constraint's module (``modules``, by name, imported: Warp compiles
    the functions it calls into this module, for ``method`` only)."""
    aliases = {name: f"b{k}" for k, name in enumerate(dict.fromkeys(modules))}
    args = [
        f"simultaneous: int, sync: wp.array(dtype=wp.int32), parties: int, yield_fn: wp.uint64, "
        f"pos: wp.array(dtype=wp.types.vector(length={d}, dtype=wp.float64)), "
        "inv_mass: wp.array(dtype=wp.float64), inv_dt2: wp.float64, rel: wp.float64, scaled: int, "
        "acc: wp.array(dtype=wp.float64)"
    ]
    batches = []
    for k, name in enumerate(modules):
        m = aliases[name]
        args.append(
            f"spans_{k}: wp.array(dtype=wp.vec2i), idx_{k}: wp.array(dtype={m}.cl_q), "
            f"prm_{k}: wp.array(dtype={m}.cl_p), comp_{k}: wp.array(dtype=wp.float64), "
            f"lam_{k}: wp.array(dtype={m}.cl_c), scale_{k}: wp.array(dtype=wp.float64), "
            f"own_{k}: wp.array(dtype=wp.float64)"
        )
        batches.append(_BatchNames(f"{m}.", f"spans_{k}", f"_{k}", f"own_{k}", k))
    return _lines(
        f'"""Generated by constraint_lab: the Warp backend\'s program of a plan of {len(modules)} batches, '
        f'{method} gradient; do not edit."""',
        "",
        "import warp as wp",
        "",
        *[f"import {name} as {alias}" for name, alias in aliases.items()],
        "",
        "wp.set_module_options({'enable_backward': False, 'max_unroll': 256})",
        BARRIER_SOURCE,
        STEP_FUNCTIONS,
        PROGRAM_SOURCE,
        "",
        "@wp.kernel",
        f"def walk({', '.join(args)}, run: Program):",
        *program_lines(method, batches),
        "",
    )


STEP_FUNCTIONS = """

@wp.func
def predict_at(k: int, x: wp.array(dtype=wp.float64), v: wp.array(dtype=wp.float64),
               x_prev: wp.array(dtype=wp.float64), kick: wp.array(dtype=wp.float64),
               movable: wp.array(dtype=wp.float64), decay: wp.float64, damped: int, h: wp.float64):
    # solver.step: v *= exp(-damping h) (before the kick); v += g h; pins keep v = 0; predict
    vk = v[k]
    if damped != 0:
        vk = vk * decay
    vk = (vk + kick[k]) * movable[k]
    v[k] = vk
    x_prev[k] = x[k]
    x[k] = x[k] + vk * h


@wp.func
def velocity_at(k: int, x: wp.array(dtype=wp.float64), v: wp.array(dtype=wp.float64),
                x_prev: wp.array(dtype=wp.float64), h: wp.float64):
    v[k] = (x[k] - x_prev[k]) / h


@wp.func
def gather_at(k: int, x: wp.array(dtype=wp.float64), first: wp.array(dtype=wp.int32),
              source: wp.array(dtype=wp.int32), own: wp.array(dtype=wp.float64)):
    # Jacobi on the CPU: coordinate k gets the corrections own[source[first[k]:first[k + 1]]],
    # summed in the order the instances come (what one thread's atomic adds would sum)
    total = wp.float64(0.0)
    for t in range(first[k], first[k + 1]):
        total = total + own[source[t]]
    x[k] = x[k] + total
"""
"""The per-coordinate steps of a call, shared by the steps module's kernels and the programs
(the walk kernels of :func:`module_source`, the program modules of :func:`plan_source`)."""

STEP_SOURCE = (
    '''"""Generated by constraint_lab: the Warp backend's time-stepping kernels; do not edit."""

import warp as wp

wp.set_module_options({"enable_backward": False})
'''
    + BARRIER_SOURCE
    + STEP_FUNCTIONS
    + """


# one thread per coordinate (CUDA)

@wp.kernel
def predict(x: wp.array(dtype=wp.float64), v: wp.array(dtype=wp.float64),
            x_prev: wp.array(dtype=wp.float64), kick: wp.array(dtype=wp.float64),
            movable: wp.array(dtype=wp.float64), decay: wp.float64, damped: int, h: wp.float64):
    predict_at(wp.tid(), x, v, x_prev, kick, movable, decay, damped, h)


@wp.kernel
def velocities(x: wp.array(dtype=wp.float64), v: wp.array(dtype=wp.float64),
               x_prev: wp.array(dtype=wp.float64), h: wp.float64):
    velocity_at(wp.tid(), x, v, x_prev, h)


@wp.kernel
def apply(x: wp.array(dtype=wp.float64), acc: wp.array(dtype=wp.float64)):
    k = wp.tid()
    x[k] = x[k] + acc[k]


# one thread of a CPU team per span of coordinates, then the barrier (solver.cpu_team)

@wp.kernel
def predict_walk(span: wp.vec2i, sync: wp.array(dtype=wp.int32), parties: int, yield_fn: wp.uint64,
                 x: wp.array(dtype=wp.float64), v: wp.array(dtype=wp.float64),
                 x_prev: wp.array(dtype=wp.float64), kick: wp.array(dtype=wp.float64),
                 movable: wp.array(dtype=wp.float64), decay: wp.float64, damped: int, h: wp.float64):
    for k in range(span[0], span[1]):
        predict_at(k, x, v, x_prev, kick, movable, decay, damped, h)
    barrier(sync, parties, yield_fn)


@wp.kernel
def velocities_walk(span: wp.vec2i, sync: wp.array(dtype=wp.int32), parties: int, yield_fn: wp.uint64,
                    x: wp.array(dtype=wp.float64), v: wp.array(dtype=wp.float64),
                    x_prev: wp.array(dtype=wp.float64), h: wp.float64):
    for k in range(span[0], span[1]):
        velocity_at(k, x, v, x_prev, h)
    barrier(sync, parties, yield_fn)


@wp.kernel
def gather_walk(span: wp.vec2i, sync: wp.array(dtype=wp.int32), parties: int, yield_fn: wp.uint64,
                x: wp.array(dtype=wp.float64), first: wp.array(dtype=wp.int32),
                source: wp.array(dtype=wp.int32), own: wp.array(dtype=wp.float64)):
    for k in range(span[0], span[1]):
        gather_at(k, x, first, source, own)
    barrier(sync, parties, yield_fn)
"""
)


_MODULES: dict[str, Any] = {}


SLP_DEPTH_FLAG = "-mllvm=-slp-recursion-max-depth="
"""The LLVM option that bounds how deep the SLP vectorizer follows one tree of operations."""


def _native(name: str, snippet: str | None, params: str, what: str) -> list[str]:
    """The source of a ``wp.func_native`` of the lanes (none without a snippet): ``what``
    ``warp_lanes.LANES`` instances at a time on the CPU, returning the first instance left for
    the scalar loop (on CUDA the span's first)."""
    if snippet is None:
        return []
    const = name.upper() + "_CPP"
    return [
        f"{const} = r'''",
        snippet + "'''",
        "",
        "",
        f"@wp.func_native({const})",
        f"def {name}({params}) -> int:",
        f"    # {what}, {warp_lanes.LANES} at a time in SIMD lanes on the CPU (warp_lanes); returns",
        "    # the first instance left for the scalar loop",
        "    ...",
        "",
        "",
    ]


def _lane_program(kernel) -> "warp_lanes.LaneProgram | None":
    """The lane C++ of a constraint (:mod:`.warp_lanes`), or ``None`` where the lanes cannot
    say it (its scalar code then projects every instance)."""
    try:
        return warp_lanes.LaneProgram(kernel)
    except NotTraceable:
        return None


def _fd_spec(method: str) -> dict:
    """A finite-difference method of the table as the kernels take it: the real offsets of its
    perturbed points, its ``binary_step`` rounding and its combine lines."""
    m = METHODS[method]
    return {"offsets": [float(o.real) for o in m.offsets], "binary_step": m.binary_step, "combine": _COMBINE[m.combine]}


def _lane_projection(lanes, method: str, inequality: bool) -> str | None:
    """The snippet of ``lanes_<method>``, or ``None`` (see :func:`_lane_program`)."""
    fd = None if method == EXACT_METHOD else _fd_spec(method)
    try:
        return lanes.projection(fd, inequality=inequality, noise=NOISE, zero_gradient=zero_gradient_ratio())
    except NotTraceable:
        return None


def cpu_compiler_flags(configured: str | None) -> str | None:
    """The CPU compiler flags of a generated module, from Warp's configured ones
    (``wp.config.cpu_compiler_flags``), or ``None`` to inherit them unchanged.

    Warp's default caps the SLP vectorizer's depth at 4 (LLVM's default is 12).  That cap
    keeps the finite differences of a generated kernel apart: each perturbed evaluation of
    ``C`` is a tree deeper than 4, so LLVM packs them two by two (``vsqrtpd xmm``) instead of
    across all of them.  Lifting it for our modules makes colored central 7 % faster on the
    3D cloth, does not change the compile time, and cannot change a bit: SLP packs
    operations, it never reorders them (docs/performance.md).  The rule: wherever the flags
    hold that cap, ``-mllvm=-slp-recursion-max-depth=4`` (Warp's default string does), it
    becomes 12 and every other flag is kept; flags without it (a user's own, ``""`` for the
    generic target, ``None``) are inherited as they are.

    >>> cpu_compiler_flags("-march=native -mllvm=-slp-recursion-max-depth=4 -ffp-contract=off")
    '-march=native -mllvm=-slp-recursion-max-depth=12 -ffp-contract=off'
    >>> cpu_compiler_flags("-march=native") is None
    True
    """
    capped = f"{SLP_DEPTH_FLAG}4"
    flags = configured.split() if isinstance(configured, str) else []
    if capped not in flags:
        return None
    return " ".join(f"{SLP_DEPTH_FLAG}12" if flag == capped else flag for flag in flags)


def load_source(source: str, stem: str):
    """Import generated source as a module of its own (written once, atomically, to a file
    named after its hash: Warp reads a kernel's source from its file), compiled with
    :func:`cpu_compiler_flags`."""
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    name = f"cl_warp_{stem}_{digest}"
    if name in _MODULES:
        return _MODULES[name]
    folder = source_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{name}.py"
        if not path.is_file() or path.read_text() != source:
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")
            with os.fdopen(fd, "w") as fh:
                fh.write(source)
            os.replace(tmp, path)
    except OSError as exc:
        raise SceneError(
            f"the warp backend cannot write its generated kernels to {folder} ({exc}); "
            "set CONSTRAINT_LAB_WARP_CACHE to a writable folder"
        ) from None
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # Warp looks a kernel's module up by name
    spec.loader.exec_module(module)
    wp = warp_module()
    flags = cpu_compiler_flags(getattr(wp.config, "cpu_compiler_flags", None))
    if flags is not None:
        wp.set_module_options({"cpu_compiler_flags": flags}, module=name)
    _MODULES[name] = module
    return module


def _stem(name: str) -> str:
    return "".join(ch if ch.isascii() and (ch.isalnum() or ch == "_") else "_" for ch in name)[:40]


_BY_CONSTRAINT: "weakref.WeakKeyDictionary[Any, dict[tuple[int, bool], Any]]" = weakref.WeakKeyDictionary()
"""Per constraint object, dimension and lanes (:func:`.warp_lanes.lanes_enabled`), its loaded module: printing the trace is the slow
part of building a solver once the kernels are in Warp's cache."""


def constraint_module(constraint, d: int):
    """The compiled-on-first-launch Warp module of ``constraint`` in ``d`` dims; raises
    :class:`NotTraceable` naming the constraint, the reason, and that numpy runs it."""
    known = _BY_CONSTRAINT.setdefault(constraint, {})
    lanes = warp_lanes.lanes_enabled()
    if (d, lanes) in known:
        return known[d, lanes]
    try:
        source = module_source(constraint, d, lanes)
    except NotTraceable as exc:
        reason = getattr(exc, "reason", str(exc))
        raise NotTraceable(
            constraint.name,
            f"{reason}. The warp backend compiles the traced "
            "error function; the numpy backend (backend='numpy') "
            "runs this constraint as it is",
        ) from None
    known[d, lanes] = load_source(source, f"{_stem(constraint.name)}_{d}d")
    return known[d, lanes]


# --------------------------------------------------------------------------- the backend


class _Batch:
    """Device arrays of one plan batch, in block order."""

    def __init__(self, wp, module, batch, d: int, device, serial_scheme: bool, simultaneous: bool):
        c = batch.constraint
        order = batch.order
        self.module = module
        self.rows = c.rows_for(d)
        self.size = int(order.size)
        # one vector per instance (the kernels take 1D arrays only: see module_source)
        self.indices = np.ascontiguousarray(batch.indices[order], dtype=np.int32)  # (size, arity)
        self.idx = wp.array(self.indices, dtype=module.cl_q, device=device)
        cols = [np.asarray(batch.params[name], dtype=float)[order].reshape(self.size, -1) for name in c.param_specs]
        prm = np.concatenate(cols, axis=1) if cols else np.zeros((self.size, 0))
        if prm.shape[1] == 0:
            prm = np.zeros((self.size, 1))  # the unused slot
        self.prm = wp.array(np.ascontiguousarray(prm), dtype=module.cl_p, device=device)
        self.comp = wp.array(
            np.ascontiguousarray(batch.compliance[order], dtype=float), dtype=wp.float64, device=device
        )
        self.lam = wp.zeros(self.size, dtype=module.cl_c, device=device)
        self.scale = wp.array(np.ones(self.size), dtype=wp.float64, device=device)
        # blocks as (offset, count) into the batch's block order
        self.blocks, at = [], 0
        for blk in batch.blocks:
            if len(blk):
                self.blocks.append((at, len(blk)))
            at += len(blk)
        # The blocks of a serial scheme (Gauss-Seidel's runs of instances that share no
        # particle), or blocks of one instance each (colors of one), are projected by one thread
        # walking the batch: the same order, one span instead of one per block.  (Blocks of a
        # simultaneous scheme all start from the sweep's positions: never a serial walk.)
        self.serial = (
            not simultaneous and len(self.blocks) > 1 and (serial_scheme or all(count == 1 for _, count in self.blocks))
        )

    def spans(self, me: int, parties: int) -> np.ndarray:
        """What thread ``me`` of ``parties`` walks, one ``(start, stop)`` per block: its
        contiguous share of every block, or, for a serial batch, the whole batch on thread 0
        and nothing on the others (one span each, so every thread meets the same barriers)."""
        if self.serial:
            return np.array([(0, self.size if me == 0 else 0)], dtype=np.int32)
        return np.array([share(offset, count, me, parties) for offset, count in self.blocks], dtype=np.int32).reshape(
            -1, 2
        )


def share(offset: int, count: int, me: int, parties: int) -> tuple[int, int]:
    """Thread ``me``'s contiguous part of ``count`` items from ``offset`` (sizes differ by at
    most one)."""
    return offset + count * me // parties, offset + count * (me + 1) // parties


_NATIVE_STDERR = threading.Lock()


class _HeldLines:
    """What :func:`_native_stderr` yields: ``no_cuda``, true once Warp found no CUDA device;
    set ``init_failed`` when Warp's initialisation raised, so that our one-line error is not
    followed by Warp's CUDA lines and Warp is not asked again."""

    def __init__(self) -> None:
        self.no_cuda = False
        self.init_failed = False


@contextlib.contextmanager
def _native_stderr(wp):
    """Hold back what Warp's native library writes to file descriptor 2 while it looks for a
    CUDA driver, and drop its "Warp CUDA ..." lines when it finds no CUDA device: every
    CPU-only machine would otherwise print "Warp CUDA warning: Could not find or load the
    NVIDIA CUDA driver" (and, asked for ``cuda``, two more "Warp CUDA error" lines beside our
    own one-line error).  Anything else, and everything on a machine with a CUDA device, is
    passed on to stderr as written.  Yields a :class:`_HeldLines`."""
    held_lines = _HeldLines()
    stream = sys.stderr
    with _NATIVE_STDERR:  # fd 2 is the process's: two threads swapping it would lose it
        try:
            if stream is None:  # pythonw, or a service: nowhere to pass lines on to
                raise OSError
            stream.flush()
            saved = os.dup(2)
        except (OSError, ValueError):  # no stderr at all (or a closed one): nothing to hold back
            yield held_lines
            return
        with tempfile.TemporaryFile() as held:
            os.dup2(held.fileno(), 2)
            try:
                yield held_lines
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                held.seek(0)
                text = held.read().decode("utf-8", "replace")
                if not held_lines.init_failed:
                    try:
                        held_lines.no_cuda = wp.get_cuda_device_count() == 0
                    except Exception:  # Warp's initialisation itself failed: pass everything on
                        pass
                if held_lines.no_cuda or held_lines.init_failed:
                    text = "".join(line for line in text.splitlines(keepends=True) if not line.startswith("Warp CUDA "))
                if text:
                    stream.write(text)
                    stream.flush()


def _cache_error(wp, exc: OSError, *, starting: bool = False) -> SceneError:
    """One sentence for Warp's kernel cache (``$WARP_CACHE_PATH``, else ``~/.cache/warp``)
    failing on the file system: it cannot be made (``starting``: Warp's initialisation; a
    file in the way, a read-only home) or written (the first compile: a read-only disk, no
    permission, no space left)."""
    folder = getattr(wp.config, "kernel_cache_dir", None) or exc.filename or "(unknown)"
    doing, fails = ("start Warp", "made") if starting else ("compile its kernels", "written")
    return SceneError(
        f"the warp backend cannot {doing}: Warp's kernel cache {folder} cannot be {fails} "
        f"({exc.strerror or exc}); set WARP_CACHE_PATH to a writable folder and run again"
    )


def _write_error(wp, exc: OSError) -> SceneError:
    """A file the first compile could not write: in Warp's kernel cache, :func:`_cache_error`;
    elsewhere (a temporary folder of Warp's) one sentence naming that file."""
    cache = getattr(wp.config, "kernel_cache_dir", None)
    name = exc.filename
    if name is None or (cache and Path(os.path.abspath(name)).is_relative_to(os.path.abspath(cache))):
        return _cache_error(wp, exc)
    return SceneError(f"the warp backend cannot compile its kernels: {name} cannot be written ({exc.strerror or exc})")


_UNWRITABLE = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOTDIR}
"""The errors of a kernel cache that cannot be written (a read-only or full disk, no
permission, a file in the way)."""

_LOAD_FAILURE = re.compile(r"Failed to load CPU module '([^']+)' \(.*module_hash=([0-9a-f]+)\)")


def _damaged_cache_entry(wp, exc: BaseException) -> Path | None:
    """The folder in Warp's kernel cache of a CPU module Warp failed to load, if that is what
    ``exc`` says (Warp 1.x: "Failed to load CPU module 'NAME' (..., module_hash=H)" when the
    object file is not one), and it is a folder of the cache (``wp_NAME_H``, exactly: the
    build folders of processes compiling it beside, ``wp_NAME_H_p<pid>_t<tid>``, are not);
    else ``None``.  (A module whose metadata file is gone Warp compiles again by itself.)"""
    cache = getattr(wp.config, "kernel_cache_dir", None)
    m = _LOAD_FAILURE.search(str(exc))
    if not cache or not m:
        return None
    folder = Path(cache).resolve() / f"wp_{m.group(1)}_{m.group(2)}"
    return folder if folder.is_dir() and not folder.is_symlink() else None


class WarpBackend(Backend):
    """The plan as Warp kernels (see the module docstring)."""

    name = "warp"
    GRADIENTS = FD_KERNELS + (EXACT_METHOD,)
    """The gradient methods this backend runs (no complex step: Warp has no complex type)."""
    WHOLE_CALLS = True
    """On the CPU a whole ``project``/``step`` is one launch per thread (a one-batch plan's
    walk, or several batches' program on a team); ``False`` launches every walk sweep by
    sweep, as serial Gauss-Seidel's runs are (kept for A/B checks: the same bits; it also
    picks the thread count by ``MIN_SHARE`` instead of ``MIN_SHARE_WHOLE_CALL``)."""
    SWEEP_WORK_PER_LAUNCH = 2_000_000
    """A long whole call is cut into launches of about this many coordinate-sweeps (its
    instances x arity x d, times its sweeps: 4-100 ms of work for distance to dihedral
    constraints), each covering whole sweeps (at least one whole substep for ``step``):
    between them Python runs, so Ctrl-C stops a long projection after the launch it came in
    (every thread: the abort flag), and the hand-off (~20 us) stays far below the work."""

    @classmethod
    def check_device(cls, device: Any) -> str:
        wp = warp_module()
        with _native_stderr(wp) as held:
            try:
                wp.init()
            except OSError as exc:  # its kernel cache cannot be made (read-only home, a file in the way)
                held.init_failed = True
                raise _cache_error(wp, exc, starting=True) from None
            try:
                return str(wp.get_device(device))
            except Exception:  # Warp raises ValueError / RuntimeError for an unknown device
                available = ", ".join(str(x) for x in wp.get_devices())
        asked_cuda = str(device).startswith("cuda")
        why = "; Warp found no CUDA device or driver on this machine" if asked_cuda and held.no_cuda else ""
        raise SceneError(f"solver device {device!r} is not a Warp device here (available: {available}{why})")

    def __init__(self, plan: Plan, *, gradient: str, step: float | None, device: Any = None):
        super().__init__(plan, gradient=gradient, step=step, device=device)
        if gradient not in self.GRADIENTS:
            available = ", ".join(self.GRADIENTS)
            raise SceneError(
                f"gradient {gradient!r} is not available on the warp backend ("
                + ("Warp has no complex type; " if gradient == "complex" else "")
                + f"choose from {available}, or use backend='numpy')"
            )
        self.rel = 0.0 if gradient == EXACT_METHOD else relative_step(METHODS[gradient].default_step, step)
        wp = self.wp = warp_module()
        dev = self.device = self.check_device(device)
        modules = {}
        for b in plan.batches:  # every constraint is compiled-or-refused before anything moves
            key = id(b.constraint)
            if key not in modules:
                modules[key] = constraint_module(b.constraint, plan.d)
        self.steps = load_source(STEP_SOURCE, "steps")
        self.batches = [
            _Batch(wp, modules[id(b.constraint)], b, plan.d, dev, plan.scheme.serial, plan.scheme.simultaneous)
            for b in plan.batches
        ]
        for db in self.batches:
            db.block = getattr(db.module, f"block_{gradient}")
            db.walk = getattr(db.module, f"walk_{gradient}")
        self.cpu = self._walks_on_host(wp.get_device(dev))
        # On the CPU a whole project() or step() is one launch per thread (a Program loops over
        # the substeps and sweeps): the team's threads then meet only at in-kernel barriers.
        # Returning to Python after every sweep costs a team of two ~20 us a sweep (each
        # thread's launch in turn, under the GIL), a quarter of the 64x64 cloth's
        # exact-gradient sweep (docs/performance.md).  One batch: its module's walk kernel.
        # Several, on a team: the plan's program module (a kernel of its own calling the
        # batches' functions, for this gradient method only).  Per sweep: serial Gauss-Seidel's
        # runs (batches of their own: a program per run count, walked by one thread anyway),
        # and several batches on one thread (~5 us a launch, less than compiling one more
        # module).
        walked = self._walked = [db for db in self.batches if db.blocks]  # the batches a sweep projects
        one_launch = bool(self.WHOLE_CALLS and self.cpu and walked and (len(walked) == 1 or not plan.scheme.serial))
        # CPU threads (solver.cpu_team): every block split into one share per thread, as many
        # threads as the blocks' coordinates (instances x arity x d) make worthwhile.  CUDA:
        # one launch per block, one thread per instance.
        blocks = [count * db.module.N for db in self.batches if not db.serial for _, count in db.blocks]
        self.parties = (
            thread_count(sum(blocks) / len(blocks) if blocks else 0.0, whole_calls=one_launch) if self.cpu else 1
        )
        self.sync = wp.zeros(3, dtype=wp.int32, device=dev)  # the barrier's [arrived, generation, abort]
        self._sync_host = self.sync.numpy() if self.cpu else None  # the same memory on the CPU
        self.yield_fn = yield_address() if self.cpu else 0
        self._team = [self.sync, self.parties, self.yield_fn]  # every walk's barrier arguments
        size = plan.n * plan.d
        self.x = wp.zeros(size, dtype=wp.float64, device=dev)
        # the same memory as one vector per point, for the constraint kernels (self.x owns it)
        self.points = (
            wp.array(
                ptr=self.x.ptr,
                dtype=wp.types.vector(length=plan.d, dtype=wp.float64),
                shape=(plan.n,),
                device=dev,
                copy=False,
            )
            if size
            else self.x
        )
        self.v = wp.zeros(size, dtype=wp.float64, device=dev)
        self.x_prev = wp.zeros(size, dtype=wp.float64, device=dev)
        self.kick = wp.zeros(size, dtype=wp.float64, device=dev)
        self.movable = wp.zeros(size, dtype=wp.float64, device=dev)
        self.inv_mass = wp.zeros(plan.n, dtype=wp.float64, device=dev)
        self._jacobi_arrays(plan.scheme.simultaneous, size)
        self.history = wp.zeros(self.parties, dtype=wp.float64, device=dev)
        several = one_launch and len(walked) > 1 and self.parties > 1
        self.program = (
            load_source(
                plan_source([db.module.__name__ for db in walked], gradient, plan.d),
                f"program_{len(walked)}b_{gradient}",
            )
            if several
            else None
        )
        self.whole_calls = several or (one_launch and len(walked) == 1 and self._walks(walked[0]))
        self.coordinates = sum(db.size * db.module.N for db in self.batches)  # one sweep's
        self.inv_dt2 = 1.0
        self._scheme_refresh = type(plan.scheme).refresh is not Scheme.refresh
        self.scaled = int(self._scheme_refresh)  # the kernels read the scheme's factors
        self._record_or_recompile()

    @staticmethod
    def _walks_on_host(device) -> bool:
        """True on the CPU device: walks on a team of host threads.  Else (CUDA) one launch per
        block, one device thread per instance.  Both are plain Warp kernels, so the tests run
        the CUDA plan on the CPU device too, by patching this."""
        return bool(device.is_cpu)

    def _jacobi_arrays(self, simultaneous: bool, size: int) -> None:
        """Jacobi's accumulator.  CUDA: ``acc`` per coordinate, summed into with atomic adds.
        The CPU (``self.gather``, one thread or a team): ``acc`` holds every instance's own
        corrections (batch after batch, ``N`` per instance; ``db.own`` each batch's view), and
        coordinate ``k`` sums ``acc[source[first[k]:first[k + 1]]]``: the instances that move
        it, in the order one thread's atomic adds would take them (batch, instance, point), so
        any team gives the bits of one thread."""
        wp, dev = self.wp, self.device
        # one CPU thread too: in SIMD lanes the walk and gather are the faster way to the same
        # sums (28 vs 42 ns per constraint-iteration on the 64x64 cloth; before the lanes the
        # block kernel's atomic adds were, 33 vs 40: docs/performance.md)
        self.gather = bool(simultaneous and self.cpu)
        if not self.gather:
            self.acc = wp.zeros(size if simultaneous else 0, dtype=wp.float64, device=dev)
            return
        n = [db.size * db.module.N for db in self.batches]
        self.acc = wp.zeros(sum(n), dtype=wp.float64, device=dev)
        at = 0
        for db, count in zip(self.batches, n):
            db.own = self.acc[at : at + count] if count else self.acc
            at += count
        # the coordinate each slot of acc moves, slot by slot: (batch, instance, point, c)
        d = self.plan.d
        coords = np.concatenate(
            [(db.indices[:, :, None] * d + np.arange(d)).reshape(-1) for db in self.batches]
            or [np.zeros(0, dtype=np.int64)]
        )
        source = np.argsort(coords, kind="stable")  # slots by coordinate, in slot order within one
        first = np.concatenate([[0], np.cumsum(np.bincount(coords, minlength=size))])
        self.first = wp.array(first.astype(np.int32), dtype=wp.int32, device=dev)
        self.source = wp.array(source.astype(np.int32), dtype=wp.int32, device=dev)

    def _record_or_recompile(self) -> None:
        """:meth:`_record`, whose first launches compile every kernel or load it from Warp's
        kernel cache (CPU modules).  A damaged entry of the cache (an object file cut short by
        a full disk or a killed process) is only a cache miss: its folder is removed and the
        module compiled again, each folder once (Warp's native linker has printed a line about
        the file by then).  A cache Warp cannot write is one sentence."""
        wp = self.wp
        removed: set[Path] = set()
        while True:
            try:
                return self._record()
            except Exception as exc:  # Warp raises bare Exceptions for a module it cannot load
                damaged = _damaged_cache_entry(wp, exc)
                said = f"the warp backend cannot load its compiled kernels: {damaged} in Warp's kernel cache is damaged"
                if damaged is None or damaged in removed:
                    if isinstance(exc, OSError) and exc.errno in _UNWRITABLE:
                        raise _write_error(wp, exc) from None
                    if damaged is not None:
                        raise SceneError(
                            f"{said} and compiling it again did not mend it ({exc}); "
                            "delete that folder or set WARP_CACHE_PATH to another one"
                        ) from None
                    raise
            problems: list[str] = []
            shutil.rmtree(damaged, onerror=lambda _f, path, info: problems.append(f"{path}: {info[1]}"))  # noqa: B023
            if damaged.exists():
                raise SceneError(
                    f"{said} and cannot be removed ({problems[0] if problems else '?'}); "
                    "delete that folder or set WARP_CACHE_PATH to a writable one"
                )
            removed.add(damaged)  # a cache miss now: compiled again

    def _record(self) -> None:
        """Record every launch of a call once per thread (``wp.launch(..., record_cmd=True)``):
        replaying a recorded launch skips packing its arguments, which for a launch per color
        costs as much as a small color's work.  Only ``inv_dt2`` (per refresh), the step's
        scalars (per step), the residual's slot (per sweep) and a whole call's ``Program``
        (per call, :meth:`_configure`) change afterwards.

        ``self._cmds[me]`` is what thread ``me`` launches, by role: ``sweep`` (in order),
        ``apply`` (Jacobi), ``residual``, ``predict``, ``velocities``; with whole calls
        (``self.whole_calls``) ``sweep`` is the one launch, also in ``self._whole[me]``."""
        wp, dev, parties, team, record = self.wp, self.device, self.parties, self._team, self._recorded
        simultaneous = int(self.plan.scheme.simultaneous)
        size = self.x.shape[0]
        walked = self._walked
        self._kept = []  # the device arrays and structs the recorded launches point at
        self._cmds = []
        self._whole = []  # per thread, its whole-call launch and Program: (launch, run)
        no_ints = wp.zeros(1, dtype=wp.int32, device=dev)

        def kept(value):
            self._kept.append(value)
            return value

        def program(module, me: int, coords, batches):
            # thread me's Program: one sweep (a per-sweep walk keeps it), or set per call
            # (_configure) for a whole call
            run = kept(module.Program())
            for name, value in {**self._call_fields(1, 1), "decay": 1.0, "damped": 0, "h": 1.0}.items():
                setattr(run, name, value)
            # a whole call's Jacobi gathers in its launch (through the plan's acc: a one-batch
            # plan's own corrections are all of acc, other batches being empty)
            run.gather = int(self.whole_calls and self.gather)
            run.me, run.coords = me, coords
            run.shares = kept(wp.array([share(0, db.size, me, parties) for db in batches], dtype=wp.vec2i, device=dev))
            run.history, run.x, run.v, run.x_prev, run.kick, run.movable = (
                self.history,
                self.x,
                self.v,
                self.x_prev,
                self.kick,
                self.movable,
            )
            run.first, run.source = (self.first, self.source) if self.gather else (no_ints, no_ints)
            return run

        def spans_of(db, me: int):
            return kept(wp.array(db.spans(me, parties), dtype=wp.vec2i, device=dev))

        for me in range(parties):
            cmds = {"sweep": [], "apply": [], "residual": [], "predict": [], "velocities": []}
            coords = wp.vec2i(*share(0, size, me, parties))
            if self.program is not None:  # several batches, one launch per call: the plan's program
                run = program(self.program, me, coords, walked)
                per_batch = [
                    [spans_of(db, me), db.idx, db.prm, db.comp, db.lam, db.scale, db.own if self.gather else self.acc]
                    for db in walked
                ]
                cmd = record(
                    self.program.walk,
                    1,
                    [
                        simultaneous,
                        *team,
                        self.points,
                        self.inv_mass,
                        self.inv_dt2,
                        self.rel,
                        self.scaled,
                        self.acc,
                        *[a for arrays in per_batch for a in arrays],
                        run,
                    ],
                )
                cmds["sweep"].append(cmd)
                self._whole.append((cmd, run))
            else:
                for db in walked:  # block after block, in order
                    if self._walks(db):
                        own = db.own if self.gather else self.acc
                        run = program(db.module, me, coords, [db])
                        cmd = record(db.walk, 1, [simultaneous, spans_of(db, me), *team, *self._inputs(db), own, run])
                        cmds["sweep"].append(cmd)
                        if self.whole_calls:
                            self._whole.append((cmd, run))
                    else:
                        cmds["sweep"] += [
                            record(db.block, count, [simultaneous, offset, *self._inputs(db), self.acc])
                            for offset, count in db.blocks
                        ]
            if not self.whole_calls:  # (a whole call's one launch does all of these)
                self._record_steps(cmds, me, coords)
            self._cmds.append(cmds)

    def _recorded(self, kernel, dim: int, inputs: list):
        return self.wp.launch(kernel, dim=dim, inputs=inputs, device=self.device, record_cmd=True)

    def _record_steps(self, cmds: dict, me: int, coords) -> None:
        """The launches around the sweeps of a call launched per sweep: the residual, the
        prediction and velocities of a step, Jacobi's apply."""
        wp, parties, size, team, record = self.wp, self.parties, self.x.shape[0], self._team, self._recorded
        steps = self.steps
        for db in self.batches:
            if not db.size:
                continue
            if self.cpu:
                cmds["residual"].append(
                    record(
                        db.module.violation_walk,
                        1,
                        [
                            wp.vec2i(*share(0, db.size, me, parties)),
                            *team,
                            self.points,
                            db.idx,
                            db.prm,
                            self.history,
                            0,
                        ],
                    )
                )
            else:
                cmds["residual"].append(
                    record(db.module.violation, db.size, [self.points, db.idx, db.prm, self.history, 0])
                )
        if not size:
            return
        state = [self.x, self.v, self.x_prev, self.kick, self.movable, 1.0, 0, 1.0]
        if self.cpu:
            cmds["predict"].append(record(steps.predict_walk, 1, [coords, *team, *state]))
            cmds["velocities"].append(
                record(steps.velocities_walk, 1, [coords, *team, self.x, self.v, self.x_prev, 1.0])
            )
        else:
            cmds["predict"].append(record(steps.predict, size, state))
            cmds["velocities"].append(record(steps.velocities, size, [self.x, self.v, self.x_prev, 1.0]))
        if self.gather:  # Jacobi on the CPU
            cmds["apply"].append(
                record(steps.gather_walk, 1, [coords, *team, self.x, self.first, self.source, self.acc])
            )
        elif self.plan.scheme.simultaneous:  # Jacobi's atomic sums (CUDA)
            cmds["apply"].append(record(steps.apply, size, [self.x, self.acc]))

    def _walks(self, db) -> bool:
        """Whether batch ``db`` is projected by walk kernels: every batch on the CPU, and a
        serial batch anywhere (one thread, its exact order).  Else one block kernel launch
        per block."""
        return (self.cpu and (self.gather or not self.plan.scheme.simultaneous)) or db.serial

    def _all(self, role: str):
        return [cmd for cmds in self._cmds for cmd in cmds[role]]

    # ----------------------------------------------------------------- transfers

    def _put(self, dst, host: np.ndarray) -> None:
        dst.assign(np.ascontiguousarray(host, dtype=float).reshape(-1))

    def _get(self, src, host: np.ndarray) -> None:
        host.reshape(-1)[...] = src.numpy()

    # ----------------------------------------------------------------- the seam

    def refresh(self, inv_mass: np.ndarray, inv_dt2: float) -> None:
        if float(inv_dt2) != self.inv_dt2:
            self.inv_dt2 = float(inv_dt2)
            for cmd in self._all("sweep"):
                cmd.set_param_by_name("inv_dt2", self.inv_dt2)
        self._put(self.inv_mass, inv_mass)
        if self._scheme_refresh:  # the scheme's per-block factors (Jacobi's relaxation)
            plan = self.plan
            for blk in plan.blocks:
                blk.refresh(inv_mass, inv_dt2)
            plan.scheme.refresh(plan)
            for b, db in zip(plan.batches, self.batches):
                scale = (
                    np.concatenate([np.ones(len(blk)) if blk.scale is None else blk.scale for blk in b.blocks])
                    if b.blocks
                    else np.ones(0)
                )
                self._put(db.scale, scale)
        self.reset()

    def reset(self) -> None:
        for db in self.batches:
            db.lam.zero_()

    def sweep(self, x: np.ndarray) -> None:
        self._put(self.x, x)
        self._run(self._sweep)
        self._get(self.x, x)

    def residual(self, x: np.ndarray) -> float:
        self._put(self.x, x)
        self._ensure_history(1)
        self.history.zero_()
        if self.whole_calls:  # the program without its sweep
            self._run(lambda me: self._calls(me, 1, 1, residual=True, sweeping=False))
        else:
            self._run(lambda me: self._residual(me, 0))
        return float(self.history.numpy()[: self.parties].max())

    def lambdas(self) -> list[np.ndarray]:
        return self.plan.lambdas([db.lam.numpy().reshape(db.size, db.rows).copy() for db in self.batches])

    # ----------------------------------------------------------------- device loops

    def _inputs(self, db):
        return [
            self.points,
            db.idx,
            db.prm,
            db.comp,
            db.lam,
            db.scale,
            self.inv_mass,
            self.inv_dt2,
            self.rel,
            self.scaled,
        ]

    def _run(self, program) -> None:
        """``program(me)`` on each of the backend's threads (one: the caller; CUDA: always)."""
        if self.parties > 1:
            self._sync_host[...] = 0
        TEAM.run(self.parties, program, self._abort)

    def _abort(self) -> None:
        self._sync_host[2] = 1  # read by every thread waiting in a barrier

    def _calls(
        self,
        me: int,
        substeps: int,
        iterations: int,
        *,
        stepping: bool = False,
        residual: bool = False,
        sweeping: bool = True,
    ) -> None:
        """Thread ``me``'s part of a call: ``substeps`` times (with ``stepping``: the
        multipliers cleared and the points predicted), ``iterations`` sweeps (with
        ``residual``: each followed by the residual into history slot ``sweep * parties +
        me``; without ``sweeping`` only the residual), then (``stepping``) the velocities.
        With whole calls all in one launch (a long call in several: ``SWEEP_WORK_PER_LAUNCH``,
        whole substeps for a step); else launched sweep by sweep.  A thread stops launching
        once another failed or Ctrl-C came (the barrier's abort flag): the call raises."""

        def aborted() -> bool:
            return self.parties > 1 and bool(self._sync_host[2])

        if self.whole_calls:
            cmd = self._whole[me][0]
            sweeps = max(1, self.SWEEP_WORK_PER_LAUNCH // max(1, self.coordinates))  # per launch
            if stepping:
                chunk = max(1, sweeps // max(1, iterations))
                launches = [
                    self._call_fields(min(chunk, substeps - first), iterations, substep0=first, stepping=True)
                    for first in range(0, substeps, chunk)
                ]
            else:
                launches = [
                    self._call_fields(
                        1, min(sweeps, iterations - first), sweep0=first, sweeping=sweeping, residual=residual
                    )
                    for first in range(0, iterations, sweeps)
                ]
            for fields in launches:
                if aborted():
                    return
                self._configure(me, **fields)
                cmd.launch()
            return
        cmds = self._cmds[me]
        for substep in range(substeps):
            if stepping:
                if substep and me == 0:
                    # thread 0 clears the multipliers before its prediction; the others read
                    # them only after the prediction's barrier
                    self.reset()
                cmds["predict"][0].launch()
            for sweep in range(iterations):
                if aborted():
                    return
                self._sweep(me)
                if residual:
                    self._residual(me, sweep)
            if stepping:
                cmds["velocities"][0].launch()

    @staticmethod
    def _call_fields(
        substeps: int,
        iterations: int,
        *,
        substep0: int = 0,
        sweep0: int = 0,
        sweeping: bool = True,
        stepping: bool = False,
        residual: bool = False,
    ) -> dict:
        """The ``Program`` fields of one launch of a call (``me``, the shares, the arrays and
        ``gather`` are set when recorded; ``decay``, ``damped`` and ``h`` per step)."""
        return {
            "substeps": substeps,
            "substep0": substep0,
            "iterations": iterations,
            "sweep0": sweep0,
            "sweeping": int(sweeping),
            "stepping": int(stepping),
            "residual": int(residual),
        }

    def _configure(self, me: int, **fields) -> None:
        """Write ``fields`` into thread ``me``'s whole-call Program, every call (nothing is
        cached: an interrupted call cannot leave one thread's Program behind the others')."""
        cmd, run = self._whole[me]
        for name, value in fields.items():
            setattr(run, name, value)
        cmd.set_param_by_name("run", run)

    def _sweep(self, me: int = 0) -> None:
        if self.whole_calls:
            self._calls(me, 1, 1)
            return
        cmds = self._cmds[me]
        if self.plan.scheme.simultaneous and not self.gather:  # atomic sums (one thread)
            self.acc.zero_()
        for cmd in cmds["sweep"]:
            cmd.launch()
        for cmd in cmds["apply"]:
            cmd.launch()

    def _ensure_history(self, n: int) -> None:
        if self.history.shape[0] < n * self.parties:
            self.history = self.wp.zeros(n * self.parties, dtype=self.wp.float64, device=self.device)
            for cmd in self._all("residual"):
                cmd.set_param_by_name("out", self.history)
            for me in range(len(self._whole)):
                self._configure(me, history=self.history)

    def _residual(self, me: int, sweep: int) -> None:
        for cmd in self._cmds[me]["residual"]:  # one slot per thread and sweep
            cmd.set_param_by_name("slot", sweep * self.parties + me)
            cmd.launch()

    # ----------------------------------------------------------------- whole calls

    def project(self, x: np.ndarray, inv_mass: np.ndarray, iterations: int, inv_dt2: float) -> list[float]:
        self.refresh(inv_mass, inv_dt2)
        self._put(self.x, x)
        self._ensure_history(iterations)
        self.history.zero_()
        self._run(lambda me: self._calls(me, 1, iterations, residual=True))
        self._get(self.x, x)
        slots = self.history.numpy()[: iterations * self.parties].reshape(iterations, self.parties)
        return [float(r) for r in slots.max(axis=1)]

    def step(
        self,
        x: np.ndarray,
        v: np.ndarray,
        inv_mass: np.ndarray,
        *,
        h: float,
        substeps: int,
        iterations: int,
        gravity: np.ndarray,
        damping: float,
    ) -> None:
        movable = (inv_mass > 0)[:, None]
        self._put(self.kick, np.broadcast_to(np.where(movable, gravity * h, 0.0), x.shape))
        self._put(self.movable, np.broadcast_to(movable, x.shape).astype(float))
        decay = math.exp(-damping * h)
        self.refresh(inv_mass, 1.0 / (h * h))
        self._put(self.x, x)
        self._put(self.v, v)
        if not self.x.shape[0]:
            return
        stepping = {"decay": decay, "damped": int(decay != 1.0), "h": h}
        for cmd in self._all("predict"):
            for name, value in stepping.items():
                cmd.set_param_by_name(name, value)
        for cmd in self._all("velocities"):
            cmd.set_param_by_name("h", h)
        for me in range(len(self._whole)):
            self._configure(me, **stepping)
        self._run(lambda me: self._calls(me, substeps, iterations, stepping=True))
        self._get(self.x, x)
        self._get(self.v, v)
