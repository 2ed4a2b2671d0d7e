"""The solver's per-instance math on the device, as Warp code.

Each factory here returns ``@wp.func`` s specialised for one :class:`~.kinds.Kind` (a
constraint type in one dimension) and, where it matters, one gradient method, by Warp's own
means: closures capture the shapes, the user's traced functions and the constants; loops
have constant trip counts (``range(N)``, unrolled: vector indices become constants and the
vectors live in registers); ``wp.static`` prunes the branches a kind does not take.

Every function is the device twin of the numpy reference, operation for operation:

============================  ==============================================================
here                          numpy
============================  ==============================================================
:func:`length_scale`          :func:`constraint_lab.gradients.steps.length_scale_of_points`
:func:`quotient`              :func:`constraint_lab.gradients.quotients.quotient`
:func:`finite_difference`     :func:`constraint_lab.gradients.finite.value_and_gradient`
                              (the stencil and step of the method table, the method's own
                              device combine from :mod:`constraint_lab.gradients.quotients`)
:func:`correction`            :func:`constraint_lab.solver.kernel.xpbd_update` (and its
                              :func:`~constraint_lab.solver.kernel.zero_gradient` rule)
:func:`projection`            :meth:`constraint_lab.solver.kernel.NumpyKernel.project`
:func:`violation`             :func:`constraint_lab.solver.scene.violation_of`
============================  ==============================================================

The tests hold them to numpy's bits where numpy's order is fixed (the length scale and the
finite differences) and to rounding elsewhere (the XPBD update sums its dot products
pairwise, :func:`pairwise_sum`, for a shorter dependency chain).  The CPU's SIMD lanes
(:mod:`.lanes`) are translated from this same source, so the two cannot drift apart.
"""

import functools
from typing import Any

from ...gradients import EXACT_METHOD, METHODS
from ...gradients.quotients import NOISE_ULPS
from ...gradients.steps import EPS
from ..kernel import zero_gradient_ratio
from .kinds import Kind, solve_struct, vector
from .runtime import warp_module

wp = warp_module()


@wp.func
def is_finite(v: Any):
    # v - v is 0 for every finite v and NaN for inf and NaN.  Not wp.isfinite: on the CPU
    # device that is an opaque call into Warp's runtime (the registers live across it are
    # spilled): ~2 ns of the distance kernel's ~23 (docs/performance.md)
    return v - v == type(v)(0.0)


def split(n: int) -> int:
    """Where a pairwise sum of ``n`` terms splits: the largest power of two below ``n`` (the
    balanced tree of :func:`constraint_lab.codegen.printing.tree_sum`, whose first level
    adds neighbours)."""
    half = 1
    while half * 2 < n:
        half *= 2
    return half


@functools.cache
def pairwise_sum(lo: int, hi: int):
    """``v[lo] + ... + v[hi - 1]`` summed pairwise.  A running sum over the ``arity*d``
    coordinates is one add latency per term; the pairwise sum is log2 of it, and the CPU
    overlaps independent instances up to the longest chain of one."""
    if hi - lo == 1:

        @wp.func
        def one(v: Any):
            return v[lo]

        return one
    mid = lo + split(hi - lo)
    left, right = pairwise_sum(lo, mid), pairwise_sum(mid, hi)

    @wp.func
    def both(v: Any):
        return left(v) + right(v)

    return both


@functools.cache
def length_scale(kind: Kind):
    """The RMS distance of the points from their centroid (``|a - b| / 2`` for two), or 1
    for coincident points: what the FD step is relative to."""
    F, ARITY, D = kind.F, kind.arity, kind.d
    Point = kind.Vpt

    @wp.func
    def scale_of(x: kind.Vx):
        if wp.static(ARITY == 2):
            sq = F(0.0)
            for c in range(D):
                diff = x[c] - x[D + c]
                sq = sq + diff * diff
            scale = wp.sqrt(sq) * F(0.5)
        else:
            # relative to the first point, as numpy does (coincident points: exactly zero spread)
            mean = Point()
            for c in range(D):
                total = F(0.0)
                for a in range(ARITY):
                    total = total + (x[a * D + c] - x[c])
                mean[c] = total / F(float(ARITY))
            sq = F(0.0)
            for a in range(ARITY):
                # numpy adds each point's dot(centred, centred) whole: sq + (c0^2 + c1^2 + c2^2)
                point = F(0.0)
                for c in range(D):
                    centred = x[a * D + c] - x[c] - mean[c]
                    point = point + centred * centred
                sq = sq + point
            scale = wp.sqrt(sq / F(float(ARITY)))
        if not (scale > F(0.0) and is_finite(scale)):
            scale = F(1.0)
        return scale

    return scale_of


@functools.cache
def quotient(F):
    """``(f1 - f0) / step``, 0 where the difference is rounding noise, NaN where no step was
    taken (:func:`constraint_lab.gradients.quotients.quotient`)."""
    noise = NOISE_ULPS * EPS

    @wp.func
    def difference_quotient(f1: F, f0: F, step: F):
        num = f1 - f0
        q = num / step
        if wp.abs(num) <= wp.abs(f1) * F(noise):
            q = F(0.0)
        if step == F(0.0):
            q = F(0.0) / F(0.0)
        return q

    return difference_quotient


def device_methods() -> tuple[str, ...]:
    """The finite-difference methods of the method table that run on the device: those whose
    entry has a ``device_combine`` (complex step has none: Warp has no complex type)."""
    return tuple(m for m in METHODS.fd if METHODS[m].device_combine is not None)


@functools.cache
def finite_difference(kind: Kind, method: str):
    """``fd(x, p, f0, rel) -> dC/dx`` by the stencil of ``method``: the step relative to the
    length scale (a power of two for ``binary_step`` methods: ``x +- h/2^i`` are then exact),
    and per coordinate the method's device combine of the perturbed values and the steps
    actually taken, ``(x + o h) - x``."""
    m = METHODS[method]
    F, N, ROWS = kind.F, kind.N, kind.rows
    OFFSETS = tuple(float(o.real) for o in m.offsets)
    K = len(OFFSETS)
    VK = vector(K, F)
    Table = wp.types.matrix(shape=(K, ROWS), dtype=F)  # the values of a coordinate, offset by row
    combine = m.device_combine(wp, F, quotient(F), EPS)
    scale_of, value, BINARY = length_scale(kind), kind.value, m.binary_step

    @wp.func
    def shifted(x: kind.Vx, j: int, y: F):
        z = x
        z[j] = y
        return z

    @wp.func
    def fd(x: kind.Vx, p: kind.Vp, f0: kind.Vc, rel: F):
        h = rel * scale_of(x)
        if wp.static(BINARY):
            # np.exp2(np.round(np.log2(h))): rint rounds halves to even like np.round
            h = wp.pow(F(2.0), wp.rint(wp.log2(h)))
        g = kind.Vgrad()
        for j in range(N):
            xj = x[j]
            taken = VK()
            if wp.static(ROWS == 1):
                values = VK()
                for k in range(K):
                    y = xj + F(wp.static(OFFSETS[k])) * h
                    values[k] = value(shifted(x, j, y), p)[0]
                    taken[k] = y - xj
                g[j] = combine(f0[0], values, taken)
            else:
                table = Table()
                for k in range(K):
                    y = xj + F(wp.static(OFFSETS[k])) * h
                    row = value(shifted(x, j, y), p)
                    for r in range(ROWS):
                        table[k, r] = row[r]
                    taken[k] = y - xj
                for r in range(ROWS):
                    values = VK()
                    for k in range(K):
                        values[k] = table[k, r]
                    g[r * N + j] = combine(f0[r], values, taken)
        return g

    return fd


@functools.cache
def gradient(kind: Kind, method: str):
    """``(C, dC/dx) = grad(x, p, rel)`` by ``method``: the trace's exact gradient
    (``symbolic``), or ``C`` and its finite differences."""
    if method == EXACT_METHOD:
        exact = kind.value_and_gradient

        @wp.func
        def by_the_trace(x: kind.Vx, p: kind.Vp, rel: kind.F):
            return exact(x, p)

        return by_the_trace
    value, fd = kind.value, finite_difference(kind, method)

    @wp.func
    def by_differences(x: kind.Vx, p: kind.Vp, rel: kind.F):
        C = value(x, p)
        return C, fd(x, p, C, rel)

    return by_differences


def overflowed(total):
    """A factory's guard: whether the corrections ``dx`` overflowed (a finite but
    astronomically large step): ``dx - dx`` is 0 for every finite entry, NaN otherwise, so
    one sum tests them all."""

    @wp.func
    def any_overflow(dx: Any):
        return not is_finite(total(dx - dx))

    return any_overflow


@functools.cache
def correction(kind: Kind):
    """``(dx, dlam) = correct(C, G, w, lam, at, scale, ls)``: the XPBD update of one
    instance (:func:`constraint_lab.solver.kernel.xpbd_update`): one row's closed form, or
    the block system of a vector-valued constraint.  ``ls`` is the instance's length scale,
    what a gradient zero to rounding is relative to (:func:`~constraint_lab.solver.kernel.zero_gradient`)."""
    if kind.rows > 1:
        return block_correction(kind)
    F, N, D, INEQUALITY = kind.F, kind.N, kind.d, kind.inequality
    total = pairwise_sum(0, N)
    overflow = overflowed(total)
    RATIO = zero_gradient_ratio()

    @wp.func
    def one_row(C: kind.Vc, G: kind.Vgrad, w: kind.Vw, lam: kind.Vc, at: F, scale: F, ls: F):
        wg = kind.Vx()
        products = kind.Vx()
        squares = kind.Vx()
        for j in range(N):
            wg[j] = w[j // D] * G[j]
            products[j] = wg[j] * G[j]
            squares[j] = G[j] * G[j]
        wg2 = total(products)
        dlam = (-C[0] - at * lam[0]) / (wg2 + at)
        # NaN compares False, and dlam * wg2 is finite only when C, the gradient and their
        # product are: the tests reject NaN/inf values, zero gradients (also to rounding
        # against C over the length scale) and all-pinned instances
        resolved = wp.sqrt(total(squares)) * ls > F(RATIO) * wp.abs(C[0])
        ok = wg2 > F(0.0) and resolved and is_finite(dlam * wg2)
        if wp.static(INEQUALITY):
            dlam = wp.max(lam[0] + dlam, F(0.0)) - lam[0]  # it can push, never pull
        if not ok:
            dlam = F(0.0)
            wg = kind.Vx()
        dlam = dlam * scale
        dx = wg * dlam
        if overflow(dx):
            dlam = F(0.0)
            dx = kind.Vx()
        out = kind.Vc()
        out[0] = dlam
        return dx, out

    return one_row


@functools.cache
def block_correction(kind: Kind):
    """The XPBD update of a vector-valued constraint: ``(J W J^T + at I) dlam = -C - at lam``
    by Gaussian elimination with partial pivoting (LAPACK's gesv); rows of an inequality that
    are satisfied and carry no push drop out; a singular or non-finite system is skipped."""
    F, N, D, ROWS, INEQUALITY = kind.F, kind.N, kind.d, kind.rows, kind.inequality
    Matrix = wp.types.matrix(shape=(ROWS, ROWS), dtype=F)
    total = pairwise_sum(0, N)
    overflow, solve = overflowed(total), gaussian_elimination(kind)
    RATIO = zero_gradient_ratio()

    @wp.func
    def rows(C: kind.Vc, G: kind.Vgrad, w: kind.Vw, lam: kind.Vc, at: F, scale: F, ls: F):
        WG = kind.Vgrad()
        for r in range(ROWS):
            for j in range(N):
                WG[r * N + j] = G[r * N + j] * w[j // D]
        A = Matrix()
        for r in range(ROWS):
            for s in range(ROWS):
                acc = F(0.0)
                for j in range(N):
                    acc = acc + WG[r * N + j] * G[s * N + j]
                A[r, s] = acc
        rhs = kind.Vc()
        for r in range(ROWS):
            rhs[r] = -C[r] - at * lam[r]
        active = kind.Vc()  # 1 for the rows in the system
        for r in range(ROWS):
            active[r] = F(1.0)
        if wp.static(INEQUALITY):
            # rows that are satisfied and carry no push drop out of the block system (as
            # numpy: multiplied by 0, so a non-finite entry still fails the test below)
            for r in range(ROWS):
                active[r] = wp.where(C[r] < F(0.0) or lam[r] > F(0.0), F(1.0), F(0.0))
            for r in range(ROWS):
                for s in range(ROWS):
                    A[r, s] = A[r, s] * (active[r] * active[s]) + wp.where(r == s, F(1.0) - active[r], F(0.0))
                rhs[r] = wp.where(active[r] > F(0.0), rhs[r], F(0.0))
                for j in range(N):
                    WG[r * N + j] = WG[r * N + j] * active[r]
        size = F(0.0)
        for r in range(ROWS):
            A[r, r] = A[r, r] + at
            size = size + A[r, r]
        size = size / F(float(ROWS))
        # the rows in the system: their gradient zero to rounding against their largest |C|?
        g2 = F(0.0)
        cmax = F(0.0)
        for r in range(ROWS):
            if active[r] > F(0.0):
                cmax = wp.max(cmax, wp.abs(C[r]))
                for j in range(N):
                    g2 = g2 + G[r * N + j] * G[r * N + j]
        ok = size > F(0.0) and wp.sqrt(g2) * ls > F(RATIO) * cmax
        for r in range(ROWS):
            if not is_finite(rhs[r]):
                ok = False
            for s in range(ROWS):
                if not is_finite(A[r, s]):
                    ok = False
        if not ok:
            A = wp.identity(n=ROWS, dtype=F)
            size = F(1.0)
        dlam, det = solve(A, rhs)
        bound = F(1e-12)
        for _ in range(ROWS):  # 1e-12 size^ROWS
            bound = bound * size
        if not wp.abs(det) > bound:
            ok = False
        if wp.static(INEQUALITY):
            for r in range(ROWS):
                dlam[r] = wp.max(lam[r] + dlam[r], F(0.0)) - lam[r]
        for r in range(ROWS):
            if not is_finite(dlam[r]):
                ok = False
        if not ok:
            dlam = kind.Vc()
            WG = kind.Vgrad()
        dlam = dlam * scale
        dx = kind.Vx()
        for j in range(N):
            acc = F(0.0)
            for r in range(ROWS):
                acc = acc + WG[r * N + j] * dlam[r]
            dx[j] = acc
        if overflow(dx):
            dlam = kind.Vc()
            dx = kind.Vx()
        return dx, dlam

    return rows


@functools.cache
def gaussian_elimination(kind: Kind):
    """``(x, det) = solve(A, b)`` for the ``rows x rows`` system of a vector-valued kind:
    forward elimination with row swaps (partial pivoting, as LAPACK's gesv), the determinant
    from the pivots, then back substitution."""
    F, ROWS = kind.F, kind.rows
    Matrix = wp.types.matrix(shape=(ROWS, ROWS), dtype=F)

    @wp.func
    def solve(A: Matrix, rhs: kind.Vc):
        LU = A
        b = rhs
        det = F(1.0)
        for kk in range(ROWS):
            piv = kk
            best = wp.abs(LU[kk, kk])
            for r in range(kk + 1, ROWS):
                if wp.abs(LU[r, kk]) > best:
                    best = wp.abs(LU[r, kk])
                    piv = r
            if piv != kk:
                det = -det
                for s in range(ROWS):
                    t = LU[kk, s]
                    LU[kk, s] = LU[piv, s]
                    LU[piv, s] = t
                t = b[kk]
                b[kk] = b[piv]
                b[piv] = t
            det = det * LU[kk, kk]
            for r in range(kk + 1, ROWS):
                f = LU[r, kk] / LU[kk, kk]
                for s in range(kk, ROWS):
                    LU[r, s] = LU[r, s] - f * LU[kk, s]
                b[r] = b[r] - f * b[kk]
        dlam = kind.Vc()
        for q in range(ROWS):
            kk = ROWS - 1 - q
            acc = b[kk]
            for s in range(kk + 1, ROWS):
                acc = acc - LU[kk, s] * dlam[s]
            dlam[kk] = acc / LU[kk, kk]
        return dlam, det

    return solve


@functools.cache
def projection(kind: Kind, method: str, atomic: bool):
    """``project(i, simultaneous, batch, solve)``: instance ``i`` of a batch projected in
    place -- gather, ``C`` and its gradient, the correction, the multiplier, the scatter.
    ``simultaneous`` (Jacobi): the corrections go to the accumulator instead of the points,
    with atomic adds per coordinate (``atomic``: CUDA, where threads share particles) or into
    the instance's own slots (``batch.own``, summed per coordinate by the steps' gather in a
    fixed order: Warp's CPU atomics are plain adds, and the order gives every team the bits
    of one thread)."""
    F, N, D, ARITY = kind.F, kind.N, kind.d, kind.arity
    grad, correct, scale_of = gradient(kind, method), correction(kind), length_scale(kind)
    Solve = solve_struct(D, F)

    @wp.func
    def project(i: int, simultaneous: int, b: kind.Batch, s: Solve):
        q = b.idx[i]
        x = kind.Vx()
        w = kind.Vw()
        for a in range(ARITY):
            w[a] = s.inv_mass[q[a]]
            pa = s.pos[q[a]]
            for c in range(D):
                x[a * D + c] = pa[c]
        p = b.prm[i]
        lam_i = b.lam[i]
        C, G = grad(x, p, s.rel)
        factor = F(1.0)  # the scheme's factor (Jacobi's relaxation): no array read without one
        if s.scaled != 0:
            factor = b.scale[i]
        dx, dlam = correct(C, G, w, lam_i, b.comp[i] * s.inv_dt2, factor, scale_of(x))
        b.lam[i] = lam_i + dlam
        if simultaneous != 0:
            if wp.static(atomic):
                for a in range(ARITY):
                    for c in range(D):
                        wp.atomic_add(s.acc, q[a] * D + c, dx[a * D + c])
            else:
                for j in range(N):
                    b.own[i * N + j] = dx[j]
        else:  # a block's particles are distinct: plain stores (the indices were read once)
            for a in range(ARITY):
                pa = kind.Vpt()
                for c in range(D):
                    pa[c] = x[a * D + c] + dx[a * D + c]
                s.pos[q[a]] = pa

    return project


@functools.cache
def violation(kind: Kind):
    """``violation_of(i, batch, solve)``: the largest violation of instance ``i``'s rows,
    ``|C|`` (an inequality: ``max(0, -C)``), as
    :func:`constraint_lab.solver.scene.largest_violation` counts them: an overflowed ``C`` is
    an infinite violation, a NaN row is left out (``Scene.nonfinite`` counts those), so an
    instance of NaN rows only is 0, which no residual's max sees."""
    F, D, ARITY, ROWS, INEQUALITY = kind.F, kind.d, kind.arity, kind.rows, kind.inequality
    value = kind.value
    Solve = solve_struct(D, F)

    @wp.func
    def violation_of(i: int, b: kind.Batch, s: Solve):
        q = b.idx[i]
        x = kind.Vx()
        for a in range(ARITY):
            pa = s.pos[q[a]]
            for c in range(D):
                x[a * D + c] = pa[c]
        C = value(x, b.prm[i])
        v = F(0.0)
        for r in range(ROWS):
            if wp.static(INEQUALITY):
                e = wp.max(-C[r], F(0.0))
            else:
                e = wp.abs(C[r])
            v = wp.where(C[r] == C[r], wp.max(v, e), v)  # NaN == NaN is false: the row is left out
        return v

    return violation_of
