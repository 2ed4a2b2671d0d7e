"""The Warp backend's kernels: a plan's program, and the CUDA block and residual kernels.

* :func:`program_kernel` -- what one CPU thread of a team does in one launch, for every
  batch of a plan in plan order: ``run.substeps`` times (with ``run.stepping``: the
  multipliers cleared after the call's first substep and the points predicted),
  ``run.iterations`` sweeps (each batch's blocks in turn, its share of each block, then the
  barrier; with ``run.gather`` Jacobi's corrections summed per coordinate; with
  ``run.residual`` the residual into history slot ``sweep * parties + me``; without
  ``run.sweeping`` only the residual), then (``run.stepping``) the velocities.  A whole
  ``project`` or ``step`` is then one launch per thread, so a team's threads meet only at
  in-kernel barriers; launched with one sweep, it is a sweep.  On CUDA it is serial
  Gauss-Seidel: one device thread walking a batch in its exact order.
* :func:`block_kernel` -- device thread ``i`` projects instance ``offset + i`` of a block: a
  CUDA color (no particle repeats: plain stores) or Jacobi's all-at-once (atomic adds);
* :func:`residual_kernel` -- the largest violation of a batch, by atomic max (CUDA).

The batches of a plan are one kernel argument, a :func:`chain` of structs (``head``: a batch,
``tail``: the rest), walked by functions built recursively: every constraint type's code is
specialised for its own types, with no kernel source written as text.
"""

import functools

from .cache import LABELS, module_options
from .device import projection, violation
from .kinds import Kind, make_struct, solve_struct
from .lanes import LANES, lane_projection, lane_violation
from .runtime import warp_module
from .steps import step_functions
from .team import barrier, team_struct

wp = warp_module()


@functools.cache
def program_struct(F):
    """``Program``: what one program launch does (see the module docstring) and the flat
    state it steps; set per call, so that a thread returns to Python once per call, not once
    per sweep (a team's threads would wait for each other's Python and the GIL at every
    return)."""
    Flat = wp.array(dtype=F)
    return make_struct(
        f"Program_{F.__name__}",
        {
            "substeps": int,
            "substep0": int,  # the call's substeps before this launch's
            "iterations": int,
            "sweep0": int,  # the call's sweeps before this launch's (their residual slots)
            "sweeping": int,  # 0: no sweep, the residual alone (the seam's residual())
            "stepping": int,  # step(): lambdas cleared and points predicted before the sweeps, velocities after
            "gather": int,  # Jacobi on the CPU: the instances' own corrections summed per coordinate
            "residual": int,  # after each sweep: the largest violation of this thread's instances
            "me": int,
            "coords": wp.vec2i,  # this thread's share of the coordinates
            "history": Flat,  # slot sweep * parties + me
            "x": Flat,  # the positions, one float per coordinate
            "v": Flat,
            "x_prev": Flat,
            "kick": Flat,
            "movable": Flat,
            "decay": F,
            "damped": int,
            "h": F,
            "first": wp.array(dtype=wp.int32),
            "source": wp.array(dtype=wp.int32),
        },
    )


@functools.cache
def span_walk(kind: Kind, method: str, lanes: bool):
    """``walk(simultaneous, span, batch, solve)``: a thread's span of one block, in order (a
    color, a run of Gauss-Seidel, Jacobi).  With ``lanes``, ``LANES`` instances at a time in
    SIMD lanes while they can (:mod:`.lanes`; a serial batch is one span across its runs: the
    lanes stop at a group whose instances share a particle), then that group by the scalar
    code (one failed test per group where neighbours share particles throughout, as in a
    batch added row by row), then the lanes again."""
    project = projection(kind, method, False)
    Solve = solve_struct(kind.d, kind.F)
    in_lanes = lane_projection(kind, method) if lanes else None
    if in_lanes is None:

        @wp.func
        def walk(simultaneous: int, span: wp.vec2i, b: kind.Batch, s: Solve):
            for i in range(span[0], span[1]):
                project(i, simultaneous, b, s)

        return walk

    @wp.func
    def walk_in_lanes(simultaneous: int, span: wp.vec2i, b: kind.Batch, s: Solve):
        first = span[0]
        while first < span[1]:
            first = in_lanes(simultaneous, wp.vec2i(first, span[1]), b, s)
            stop = wp.min(first + LANES, span[1])
            for i in range(first, stop):
                project(i, simultaneous, b, s)
            first = stop

    return walk_in_lanes


@functools.cache
def batch_functions(kind: Kind, method: str, lanes: bool):
    """``(sweep, residual, clear)`` of one batch: its blocks in turn (its thread's span of
    each, then the barrier); the largest violation of its thread's share into ``out[slot]``;
    the multipliers of that share to zero."""
    F = kind.F
    walk = span_walk(kind, method, lanes)
    violation_of = violation(kind)
    Solve, Team = solve_struct(kind.d, F), team_struct()
    in_lanes = lane_violation(kind) if lanes else None

    @wp.func
    def sweep(simultaneous: int, b: kind.Batch, s: Solve, team: Team):
        for k in range(b.spans.shape[0]):
            walk(simultaneous, b.spans[k], b, s)
            barrier(team)

    @wp.func
    def residual(b: kind.Batch, s: Solve, out: wp.array(dtype=F), slot: int):
        first = b.share[0]
        if wp.static(in_lanes is not None):
            first = in_lanes(b, s, out, slot)  # the lanes' groups, into out[slot]
        v = F(0.0)
        for i in range(first, b.share[1]):
            v = wp.max(v, violation_of(i, b, s))
        out[slot] = wp.max(out[slot], v)

    @wp.func
    def clear(b: kind.Batch):
        for i in range(b.share[0], b.share[1]):
            b.lam[i] = kind.Vc()

    return sweep, residual, clear


@functools.cache
def chain(kinds: tuple[Kind, ...], method: str, lanes: bool):
    """``(Chain, sweep_all, residual_all, clear_all)``: the struct of a plan's batches (one
    batch: its own struct; more: ``head`` and ``tail``) and the functions that do each
    batch's part in plan order."""
    head = kinds[0]
    sweep, residual, clear = batch_functions(head, method, lanes)
    if len(kinds) == 1:
        return head.Batch, sweep, residual, clear
    Tail, sweep_rest, residual_rest, clear_rest = chain(kinds[1:], method, lanes)
    F = head.F
    Chain = make_struct(f"Chain{len(kinds)}_{head.Batch.key}_{Tail.key}", {"head": head.Batch, "tail": Tail})
    Solve, Team = solve_struct(head.d, F), team_struct()

    @wp.func
    def sweep_all(simultaneous: int, c: Chain, s: Solve, team: Team):
        sweep(simultaneous, c.head, s, team)
        sweep_rest(simultaneous, c.tail, s, team)

    @wp.func
    def residual_all(c: Chain, s: Solve, out: wp.array(dtype=F), slot: int):
        residual(c.head, s, out, slot)
        residual_rest(c.tail, s, out, slot)

    @wp.func
    def clear_all(c: Chain):
        clear(c.head)
        clear_rest(c.tail)

    return Chain, sweep_all, residual_all, clear_all


def _label(kinds: tuple[Kind, ...], what: str) -> str:
    names = ", ".join(f"{k.name} {k.d}D" for k in kinds[:3]) + (f" and {len(kinds) - 3} more" if len(kinds) > 3 else "")
    return f"{names}: {what}"


def _stems(kinds: tuple[Kind, ...]) -> str:
    """The kinds of a program in its name: the first three, and how many more."""
    names = "_".join(k.stem for k in kinds[:3])
    return names + (f"_and{len(kinds) - 3}more" if len(kinds) > 3 else "")


@functools.cache
def program_kernel(kinds: tuple[Kind, ...], method: str, lanes: bool):
    """The program of a plan whose batches are of ``kinds``, in order (the module docstring);
    its ``batches`` argument is a :func:`chain` struct."""
    F, d = kinds[0].F, kinds[0].d
    Chain, sweep_all, residual_all, clear_all = chain(kinds, method, lanes)
    Solve, Team, Program = solve_struct(d, F), team_struct(), program_struct(F)
    steps = step_functions(F)
    predict_at, velocity_at, gather_at = steps.predict_at, steps.velocity_at, steps.gather_at

    @wp.kernel(name=f"cl_program_{_stems(kinds)}_{method}", module="unique", module_options=module_options())
    def program(simultaneous: int, team: Team, s: Solve, batches: Chain, run: Program):
        for substep in range(run.substeps):
            if run.stepping != 0:
                if run.substep0 + substep > 0:
                    clear_all(batches)
                for k in range(run.coords[0], run.coords[1]):
                    predict_at(k, run.x, run.v, run.x_prev, run.kick, run.movable, run.decay, run.damped, run.h)
                barrier(team)
            for sweep in range(run.iterations):
                if run.sweeping != 0:
                    sweep_all(simultaneous, batches, s, team)
                    if run.gather != 0:
                        for k in range(run.coords[0], run.coords[1]):
                            gather_at(k, run.x, run.first, run.source, s.acc)
                        barrier(team)
                if run.residual != 0:
                    residual_all(batches, s, run.history, (run.sweep0 + sweep) * team.parties + run.me)
                    barrier(team)
            if run.stepping != 0:
                for k in range(run.coords[0], run.coords[1]):
                    velocity_at(k, run.x, run.v, run.x_prev, run.h)
                barrier(team)

    LABELS[program.key] = _label(kinds, f"the solver's program, {method}" + ("" if lanes else ", scalar"))
    return program


@functools.cache
def block_kernel(kind: Kind, method: str):
    """One block, device thread ``i`` projecting instance ``offset + i`` (the module
    docstring): a color (``simultaneous = 0``) or Jacobi's all-at-once (``1``: corrections
    summed into ``solve.acc`` with atomic adds, applied by the steps' ``apply``)."""
    project = projection(kind, method, True)
    Solve = solve_struct(kind.d, kind.F)

    @wp.kernel(name=f"cl_block_{kind.stem}_{method}", module="unique", module_options=module_options())
    def block(simultaneous: int, offset: int, b: kind.Batch, s: Solve):
        project(offset + wp.tid(), simultaneous, b, s)

    LABELS[block.key] = _label((kind,), f"a block of instances, {method}")
    return block


@functools.cache
def residual_kernel(kind: Kind):
    """The largest violation of a batch's instances into ``out[slot]``, one device thread per
    instance (CUDA)."""
    violation_of = violation(kind)
    F, Solve = kind.F, solve_struct(kind.d, kind.F)

    @wp.kernel(name=f"cl_residual_{kind.stem}", module="unique", module_options=module_options())
    def residual(b: kind.Batch, s: Solve, out: wp.array(dtype=F), slot: int):
        wp.atomic_max(out, slot, violation_of(wp.tid(), b, s))

    LABELS[residual.key] = _label((kind,), "the residual")
    return residual
