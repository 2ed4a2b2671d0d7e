"""``WarpBackend``: a solver plan run as NVIDIA Warp kernels, on the CPU or CUDA.

``cl.Solver(scene, ..., backend="warp", device=None)`` runs the same plan as the numpy
backend (the same batches, colors and order, from :class:`~..schemes.Plan`).  Building one:

1. every constraint type becomes a :class:`~.kinds.Kind` (its traced error function printed
   as Warp code and loaded), or :class:`~constraint_lab.NotTraceable` before anything moves;
2. each batch's indices, params, compliance and multipliers go to the device in block order
   (:class:`DeviceBatch`), the positions, velocities and masses to flat arrays (``x``, and
   the same memory as one vector per point, ``points``);
3. the :class:`~.plan.LaunchPlan` picks the strategy and the number of CPU threads;
4. every launch of a call is recorded once per thread (``wp.launch(..., record_cmd=True)``):
   replaying a recorded launch skips packing its arguments, which for a launch per color
   costs as much as a small color's work.  Recording loads each kernel's module, compiling
   it where Warp's kernel cache does not have it (:func:`~.cache.load_with_mending`).

``project`` and ``step`` copy the scene's arrays to the device at the start of the call and
back at the end; in between everything stays on the device, and nothing is allocated per
sweep.  The numpy backend stays the reference: both give the same positions to rounding.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ...errors import SceneError
from ...gradients import EXACT_METHOD, METHODS
from ...gradients.steps import relative_step
from ..backends import Backend
from ..cpu_team import TEAM, Gauge, forced_thread_count, sleep_call, yield_address
from ..schemes import Plan
from .cache import UNWRITABLE, cache_error, ensure_loaded, kernel_label, write_error
from .device import device_methods
from .kinds import kind_of, solve_struct
from .lanes import lanes_enabled
from .plan import LaunchPlan, Strategy
from .programs import block_kernel, chain, program_kernel, program_struct, residual_kernel
from .runtime import check_device, warp_module
from .steps import step_kernels
from .team import team_struct

ROLES = ("sweep", "apply", "residual", "predict", "velocities")

_UNSET = object()


def _same(a: Any, b: Any) -> bool:
    """Whether a Program field's value is the one already packed: the same number, or the
    same object (arrays)."""
    if a is b:
        return True
    numbers = (int, float)
    return isinstance(a, numbers) and isinstance(b, numbers) and a == b and type(a) is type(b)


"""What a thread launches in a call made sweep by sweep, by role (see ``WarpBackend._calls``)."""


def share(offset: int, count: int, me: int, parties: int) -> tuple[int, int]:
    """Thread ``me``'s contiguous part of ``count`` items from ``offset`` (sizes differ by at
    most one)."""
    return offset + count * me // parties, offset + count * (me + 1) // parties


class DeviceBatch:
    """Device arrays of one plan batch, in block order."""

    def __init__(self, wp, kind, batch, device, serial_scheme: bool, simultaneous: bool):
        c, order = batch.constraint, batch.order
        self.kind = kind
        self.rows = kind.rows
        self.size = int(order.size)
        self.indices = np.ascontiguousarray(batch.indices[order], dtype=np.int32)  # (size, arity)
        self.idx = wp.array(self.indices, dtype=kind.Vq, device=device)
        cols = [np.asarray(batch.params[name], dtype=float)[order].reshape(self.size, -1) for name in c.param_specs]
        prm = np.concatenate(cols, axis=1) if cols else np.zeros((self.size, 0))
        if prm.shape[1] == 0:
            prm = np.zeros((self.size, 1))  # the unused slot
        self.prm = wp.array(np.ascontiguousarray(prm), dtype=kind.Vp, device=device)
        self.comp = wp.array(np.ascontiguousarray(batch.compliance[order], dtype=float), dtype=kind.F, device=device)
        self.lam = wp.zeros(self.size, dtype=kind.Vc, device=device)
        self.scale = wp.array(np.ones(self.size), dtype=kind.F, device=device)
        self.own = None  # Jacobi on the CPU: this batch's view of the backend's acc (else acc)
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
            not simultaneous and len(self.blocks) > 1 and (serial_scheme or all(n == 1 for _, n in self.blocks))
        )

    def spans(self, me: int, parties: int) -> np.ndarray:
        """What thread ``me`` of ``parties`` walks, one ``(start, stop)`` per block: its
        contiguous share of every block, or, for a serial batch, the whole batch on thread 0
        and nothing on the others (one span each, so every thread meets the same barriers)."""
        if self.serial:
            return np.array([(0, self.size if me == 0 else 0)], dtype=np.int32)
        spans = [share(offset, count, me, parties) for offset, count in self.blocks]
        return np.array(spans, dtype=np.int32).reshape(-1, 2)

    def struct(self, wp, device, me: int, parties: int):
        """Thread ``me``'s ``Batch`` struct: its spans and share, and the shared arrays."""
        b = self.kind.Batch()
        b.spans = wp.array(self.spans(me, parties), dtype=wp.vec2i, device=device)
        b.share = wp.vec2i(*share(0, self.size, me, parties))
        b.serial = int(self.serial)
        b.idx, b.prm, b.comp, b.lam, b.scale, b.own = self.idx, self.prm, self.comp, self.lam, self.scale, self.own
        return b


class Recording:
    """The recorded launches of one thread count: per thread its launches by role
    (:data:`ROLES`; with whole calls ``sweep`` is the one launch, also in ``whole`` with its
    ``Program``), the ``Program`` of each residual launch (``None`` on CUDA: a slot argument),
    and the ``Team`` struct its barriers meet at."""

    def __init__(self, parties: int, team):
        self.parties = parties
        self.team = team
        self.cmds: list[dict[str, list]] = []
        self.whole: list[tuple] = []
        self.residual_runs: list[list] = []


class _Gradients:
    """``WarpBackend.GRADIENTS``, read from the method table each time: a method registered
    later with a device combine runs here too."""

    def __get__(self, obj, owner) -> tuple[str, ...]:
        return (*device_methods(), EXACT_METHOD)


class WarpBackend(Backend):
    """The plan as Warp kernels (see the module docstring)."""

    name = "warp"
    GRADIENTS = _Gradients()
    """The gradient methods this backend runs: those of the method table with a device form,
    and the exact gradient (no complex step: Warp has no complex type)."""
    WHOLE_CALLS = True
    """On the CPU a whole ``project``/``step`` is one launch of the plan's program per thread;
    ``False`` launches it sweep by sweep (``sweep-by-sweep``, kept for A/B checks: the same
    bits; it also picks the thread count by ``MIN_SHARE`` instead of
    ``MIN_SHARE_WHOLE_CALL``)."""
    SWEEP_WORK_PER_LAUNCH = 2_000_000
    """A long whole call is cut into launches of about this many coordinate-sweeps (its
    instances x arity x d, times its sweeps: 4-100 ms of work for distance to dihedral
    constraints), each covering whole sweeps (at least one whole substep for ``step``):
    between them Python runs, so Ctrl-C stops a long projection after the launch it came in
    (every thread: the abort flag), and the hand-off (~20 us) stays far below the work."""

    @classmethod
    def check_device(cls, device: Any) -> str:
        return check_device(device, cache_error)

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
        kinds: dict[int, Any] = {}
        for b in plan.batches:  # every constraint is compiled-or-refused before anything moves
            if id(b.constraint) not in kinds:
                kinds[id(b.constraint)] = kind_of(b.constraint, plan.d)
        self.lanes = lanes_enabled()
        scheme = plan.scheme
        self.batches = [
            DeviceBatch(wp, kinds[id(b.constraint)], b, dev, scheme.serial, scheme.simultaneous) for b in plan.batches
        ]
        self.walked = [db for db in self.batches if db.blocks]  # the batches a sweep projects
        self.launch = LaunchPlan.choose(
            cpu=self._walks_on_host(wp.get_device(dev)),
            whole_calls=self.WHOLE_CALLS,
            simultaneous=scheme.simultaneous,
            walked=self.walked,
            block_coordinates=[n * db.kind.N for db in self.batches if not db.serial for _, n in db.blocks],
        )
        self.parties = self.launch.parties  # the team's size (what a call runs on: self.rec.parties)
        self.gauge = Gauge(self.parties) if self.cpu and not forced_thread_count() else None
        self.steps = step_kernels(wp.float64)
        self._state_arrays(plan.n, plan.d)
        self._jacobi_arrays(scheme.simultaneous, plan.n * plan.d)
        self.coordinates = sum(db.size * db.kind.N for db in self.batches)  # one sweep's
        self.inv_dt2 = 1.0
        self.solve = solve_struct(plan.d, wp.float64)()
        self.solve.pos, self.solve.inv_mass, self.solve.acc = self.points, self.inv_mass, self.acc
        self.solve.inv_dt2, self.solve.rel, self.solve.scaled = 1.0, self.rel, int(scheme.scaled)
        self._host_memory = bool(wp.get_device(dev).is_cpu)
        self._views: dict[int, tuple] = {}
        self._packed: dict[int, dict] = {}  # per whole-call launch: the Program fields last packed into it
        self._kicked: tuple | None = None  # the step's kick and movable mask: for (h, gravity) and ...
        self._kicked_w = np.zeros(0)  # ... these masses
        try:
            self._record()  # loads (compiles) each kernel's module: cache.ensure_loaded
        except OSError as exc:  # a file the compile could not write (Warp's headers, say)
            if exc.errno in UNWRITABLE:
                raise write_error(wp, exc) from None
            raise

    @staticmethod
    def _walks_on_host(device) -> bool:
        """True on the CPU device: walks on a team of host threads.  Else (CUDA) one launch per
        block, one device thread per instance.  Both are plain Warp kernels, so the tests run
        the CUDA plan on the CPU device too, by patching this."""
        return bool(device.is_cpu)

    @property
    def cpu(self) -> bool:
        return self.launch.cpu

    @property
    def gather(self) -> bool:
        """Jacobi on the CPU: each instance's corrections in its own slots, gathered per
        coordinate in a fixed order (:meth:`_jacobi_arrays`)."""
        return self.launch.gather

    @property
    def whole_calls(self) -> bool:
        return self.launch.strategy is Strategy.WHOLE_CALL

    def _state_arrays(self, n: int, d: int) -> None:
        wp, dev, F = self.wp, self.device, self.wp.float64
        size = n * d
        self.sync = wp.zeros(4, dtype=wp.int32, device=dev)  # the barrier's [arrived, generation, abort, sleepers]
        self._sync_host: Any = self.sync.numpy() if self.cpu else None  # the same memory on the CPU
        self.x = wp.zeros(size, dtype=F, device=dev)
        Point = wp.types.vector(length=d, dtype=F)
        # the same memory as one vector per point, for the constraint kernels (self.x owns it)
        self.points = (
            wp.array(ptr=self.x.ptr, dtype=Point, shape=(n,), device=dev, copy=False)
            if size
            else wp.zeros(0, dtype=Point, device=dev)
        )
        self.v, self.x_prev, self.kick, self.movable = (wp.zeros(size, dtype=F, device=dev) for _ in range(4))
        self.inv_mass = wp.zeros(n, dtype=F, device=dev)
        self.history = wp.zeros(self.parties, dtype=F, device=dev)

    def _team(self, parties: int):
        team = team_struct()()
        team.sync, team.parties, team.yield_fn = self.sync, parties, yield_address() if self.cpu else 0
        team.futex_fn, team.futex_nr = sleep_call() if self.cpu else (0, 0)
        return team

    def _jacobi_arrays(self, simultaneous: bool, size: int) -> None:
        """Jacobi's accumulator.  CUDA: ``acc`` per coordinate, summed into with atomic adds.
        The CPU (``self.gather``, one thread or a team): ``acc`` holds every instance's own
        corrections (batch after batch, ``N`` per instance; ``db.own`` each batch's view), and
        coordinate ``k`` sums ``acc[source[first[k]:first[k + 1]]]``: the instances that move
        it, in the order one thread's atomic adds would take them (batch, instance, point), so
        any team gives the bits of one thread (in SIMD lanes the walk and gather are also the
        faster way to the same sums: 28 vs 42 ns per constraint-iteration on the 64x64 cloth,
        docs/performance.md)."""
        wp, dev = self.wp, self.device
        self.first = self.source = wp.zeros(1, dtype=wp.int32, device=dev)
        if not self.gather:
            self.acc = wp.zeros(size if simultaneous else 0, dtype=wp.float64, device=dev)
            for db in self.batches:
                db.own = self.acc
            return
        n = [db.size * db.kind.N for db in self.batches]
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

    # ----------------------------------------------------------------- recording

    def _record(self) -> None:
        """Record every launch of a call once per thread, for the team and (where a
        :class:`~..cpu_team.Gauge` may pick it) for one thread: the same kernels, the same
        bits.  Only the ``Solve`` struct (per refresh: ``inv_dt2``), the step's scalars (per
        step), the residual's slot (per sweep) and a program's ``Program`` (per call,
        :meth:`_configure`) change afterwards."""
        self._kept: list = []  # the device arrays and structs the recorded launches point at
        counts = [self.parties] if self.gauge is None else [self.parties, 1]
        self.recordings = {parties: self._recording(parties) for parties in counts}
        self.rec = self.recordings[self.parties]

    def _recording(self, parties: int) -> Recording:
        rec = Recording(parties, self._team(parties))
        for me in range(parties):
            cmds: dict[str, list] = {role: [] for role in ROLES}
            coords = self.wp.vec2i(*share(0, self.x.shape[0], me, parties))
            rec.residual_runs.append([])
            if self.whole_calls:
                run = self._program(me, coords, gather=int(self.gather))
                cmd = self._program_launch(rec, self.walked, me, run)
                cmds["sweep"].append(cmd)
                rec.whole.append((cmd, run))
            else:
                self._record_sweeps(rec, cmds, me, coords)
                self._record_steps(rec, cmds, coords)
            rec.cmds.append(cmds)
        return rec

    def _record_sweeps(self, rec: Recording, cmds: dict, me: int, coords) -> None:
        """The launches of one sweep and of the residual, batch after batch: a CPU walk of
        each batch's own program; on CUDA a block kernel per block, or one device thread's
        walk of a serial batch."""
        wp, dev = self.wp, self.device
        simultaneous = int(self.plan.scheme.simultaneous)
        for db in self.walked:
            if self.cpu or db.serial:
                cmds["sweep"].append(self._program_launch(rec, [db], me, self._program(me, coords)))
            else:
                b = self._keep(db.struct(wp, dev, me, rec.parties))
                kernel = block_kernel(db.kind, self.gradient)
                cmds["sweep"] += [
                    self._recorded(kernel, count, [simultaneous, offset, b, self.solve]) for offset, count in db.blocks
                ]
        for db in self.batches:
            if not db.size:
                continue
            if self.cpu:
                run = self._program(me, coords, sweeping=0, residual=1)
                cmds["residual"].append(self._program_launch(rec, [db], me, run))
                rec.residual_runs[me].append(run)
            else:
                b = self._keep(db.struct(wp, dev, me, rec.parties))
                kernel = residual_kernel(db.kind)
                cmds["residual"].append(self._recorded(kernel, db.size, [b, self.solve, self.history, 0]))
                rec.residual_runs[me].append(None)

    def _record_steps(self, rec: Recording, cmds: dict, coords) -> None:
        """The launches around the sweeps of a call made sweep by sweep: the prediction and
        velocities of a step, Jacobi's apply (CUDA) or gather (the CPU)."""
        size, steps, record, team = self.x.shape[0], self.steps, self._recorded, rec.team
        if not size:
            return
        state = [self.x, self.v, self.x_prev, self.kick, self.movable, 1.0, 0, 1.0]
        if self.cpu:
            cmds["predict"].append(record(steps.predict_walk, 1, [coords, team, *state]))
            cmds["velocities"].append(
                record(steps.velocities_walk, 1, [coords, team, self.x, self.v, self.x_prev, 1.0])
            )
        else:
            cmds["predict"].append(record(steps.predict, size, state))
            cmds["velocities"].append(record(steps.velocities, size, [self.x, self.v, self.x_prev, 1.0]))
        if self.gather:
            cmds["apply"].append(
                record(steps.gather_walk, 1, [coords, team, self.x, self.first, self.source, self.acc])
            )
        elif self.plan.scheme.simultaneous:  # Jacobi's atomic sums (CUDA)
            cmds["apply"].append(record(steps.apply, size, [self.x, self.acc]))

    def _keep(self, value):
        self._kept.append(value)
        return value

    def _program(self, me: int, coords, **fields):
        """Thread ``me``'s ``Program``: one sweep unless ``fields`` or :meth:`_configure` say
        otherwise (a whole call sets it per call)."""
        run = self._keep(program_struct(self.wp.float64)())
        values = {**self._call_fields(1, 1), "gather": 0, "decay": 1.0, "damped": 0, "h": 1.0, **fields}
        for name, value in values.items():
            setattr(run, name, value)
        run.me, run.coords = me, coords
        run.history, run.x, run.v, run.x_prev = self.history, self.x, self.v, self.x_prev
        run.kick, run.movable, run.first, run.source = self.kick, self.movable, self.first, self.source
        return run

    def _program_launch(self, rec: Recording, batches: list[DeviceBatch], me: int, run):
        """The recorded launch of the program of ``batches`` (in plan order) for thread
        ``me`` of ``rec``: one device thread (CUDA: serial Gauss-Seidel), or this thread of
        the team."""
        wp, dev = self.wp, self.device
        kinds = tuple(db.kind for db in batches)
        structs = [self._keep(db.struct(wp, dev, me, rec.parties)) for db in batches]
        inputs = [int(self.plan.scheme.simultaneous), rec.team, self.solve, self._chained(kinds, structs), run]
        return self._recorded(program_kernel(kinds, self.gradient, self.lanes), 1, inputs)

    def _chained(self, kinds: tuple, structs: list):
        """The :func:`~.programs.chain` struct of per-batch structs, in plan order."""
        if len(structs) == 1:
            return structs[0]
        c = self._keep(chain(kinds, self.gradient, self.lanes)[0]())
        c.head, c.tail = structs[0], self._chained(kinds[1:], structs[1:])
        return c

    def _recorded(self, kernel, dim: int, inputs: list):
        ensure_loaded(kernel, self.device, kernel_label(kernel))
        return self.wp.launch(kernel, dim=dim, inputs=inputs, device=self.device, record_cmd=True)

    def _all(self, role: str):
        return [cmd for rec in self.recordings.values() for cmds in rec.cmds for cmd in cmds[role]]

    @property
    def _cmds(self) -> list[dict[str, list]]:
        """What each thread of the active recording launches, by role (:data:`ROLES`)."""
        return self.rec.cmds

    @property
    def _whole(self) -> list[tuple]:
        return self.rec.whole

    # ----------------------------------------------------------------- transfers

    def _view(self, arr) -> np.ndarray | None:
        """The numpy view of a device array's memory when it is host memory (Warp's CPU
        device), cached: a transfer is then one ``np.copyto``.  A small scene's call is mostly
        such transfers: through Warp's ``assign`` each made a temporary array, about 15 us."""
        if not self._host_memory:
            return None
        entry = self._views.get(id(arr))
        if entry is None or entry[0] is not arr:
            entry = self._views[id(arr)] = (arr, arr.numpy())
        return entry[1]

    def _put(self, dst, host: np.ndarray) -> None:
        view = self._view(dst)
        if view is None:
            dst.assign(np.ascontiguousarray(host, dtype=float).reshape(-1))
        else:
            np.copyto(view.reshape(-1), np.reshape(host, -1))

    def _get(self, src, host: np.ndarray) -> None:
        view = self._view(src)
        host.reshape(-1)[...] = src.numpy() if view is None else view.reshape(-1)

    def _zero(self, arr) -> None:
        view = self._view(arr)
        if view is None:
            arr.zero_()
        else:
            view.fill(0)

    def _read(self, arr) -> np.ndarray:
        view = self._view(arr)
        return arr.numpy() if view is None else view

    # ----------------------------------------------------------------- the seam

    def refresh(self, inv_mass: np.ndarray, inv_dt2: float) -> None:
        if float(inv_dt2) != self.inv_dt2:
            self.inv_dt2 = self.solve.inv_dt2 = float(inv_dt2)
            for cmd in self._all("sweep") + self._all("residual"):
                cmd.set_param_by_name("s", self.solve)
        self._put(self.inv_mass, inv_mass)
        plan = self.plan
        if plan.scheme.scaled:  # the scheme's per-instance factors (Jacobi's relaxation)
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
            self._zero(db.lam)

    def sweep(self, x: np.ndarray) -> None:
        self._put(self.x, x)
        self._run(self._sweep)
        self._get(self.x, x)

    def residual(self, x: np.ndarray) -> float:
        self._put(self.x, x)
        self._ensure_history(1)
        self._zero(self.history)
        if self.whole_calls:  # the program without its sweep
            self._run(lambda me: self._calls(me, 1, 1, residual=True, sweeping=False))
        else:
            self._run(lambda me: self._residual(me, 0))
        return float(self._read(self.history)[: self.rec.parties].max())

    def lambdas(self) -> list[np.ndarray]:
        return self.plan.lambdas([self._read(db.lam).reshape(db.size, db.rows).copy() for db in self.batches])

    # ----------------------------------------------------------------- device loops

    def _run(self, program) -> None:
        """``program(me)`` on each thread of the active recording (one: the caller; CUDA:
        always)."""
        if self.rec.parties > 1:
            self._sync_host[...] = 0
        TEAM.run(self.rec.parties, program, self._abort)

    def _gauged(self, program, work: float) -> None:
        """:meth:`_run` of a whole call on the thread count the gauge picks (and the time it
        took, for the gauge): the team's or one thread's launches, the same bits."""
        if self.gauge is None:
            self._run(program)
            return
        self.rec = self.recordings[self.gauge.next()]
        start = time.perf_counter()
        self._run(program)
        self.gauge.record(self.rec.parties, time.perf_counter() - start, work)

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
            return self.rec.parties > 1 and bool(self._sync_host[2])

        if self.whole_calls:
            if not self._whole:
                return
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
                for cmd in cmds["predict"]:
                    cmd.launch()
            for sweep in range(iterations):
                if aborted():
                    return
                self._sweep(me)
                if residual:
                    self._residual(me, sweep)
            if stepping:
                for cmd in cmds["velocities"]:
                    cmd.launch()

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
        """Write ``fields`` into thread ``me``'s whole-call Program and its launch.  What was
        last packed into the launch is remembered (only after the packing, so an interrupted
        call cannot leave a thread's launch behind its Program): a call that changes nothing
        packs nothing (a small scene's calls repeat their fields)."""
        cmd, run = self._whole[me]
        packed = self._packed.setdefault(id(cmd), {})
        changed = {name: value for name, value in fields.items() if not _same(packed.get(name, _UNSET), value)}
        if not changed:
            return
        for name, value in changed.items():
            setattr(run, name, value)
        cmd.set_param_by_name("run", run)
        packed.update(changed)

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
            active = self.rec
            for rec in self.recordings.values():
                self.rec = rec
                for me, cmds in enumerate(rec.cmds):
                    for cmd, run in zip(cmds["residual"], rec.residual_runs[me]):
                        if run is None:
                            cmd.set_param_by_name("out", self.history)
                        else:
                            run.history = self.history
                            cmd.set_param_by_name("run", run)
                for me in range(len(rec.whole)):
                    self._configure(me, history=self.history)
            self.rec = active

    def _residual(self, me: int, sweep: int) -> None:
        """Thread ``me``'s residual launches, into history slot ``sweep * parties + me``."""
        for cmd, run in zip(self.rec.cmds[me]["residual"], self.rec.residual_runs[me]):
            if run is None:  # CUDA: one slot per sweep
                cmd.set_param_by_name("slot", sweep * self.rec.parties + me)
            else:
                run.sweep0 = sweep
                cmd.set_param_by_name("run", run)
            cmd.launch()

    # ----------------------------------------------------------------- whole calls

    def project(self, x: np.ndarray, inv_mass: np.ndarray, iterations: int, inv_dt2: float) -> list[float]:
        self.refresh(inv_mass, inv_dt2)
        self._put(self.x, x)
        self._ensure_history(iterations)
        self._zero(self.history)
        self._gauged(lambda me: self._calls(me, 1, iterations, residual=True), iterations * self.coordinates)
        self._get(self.x, x)
        parties = self.rec.parties
        slots = self._read(self.history)[: iterations * parties].reshape(iterations, parties)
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
        key = (h, np.asarray(gravity, dtype=float).tobytes())
        if self._kicked != key or not np.array_equal(self._kicked_w, inv_mass):  # (a small scene repeats them)
            movable = (inv_mass > 0)[:, None]
            self._put(self.kick, np.broadcast_to(np.where(movable, gravity * h, 0.0), x.shape))
            self._put(self.movable, np.broadcast_to(movable, x.shape).astype(float))
            self._kicked, self._kicked_w = key, inv_mass.copy()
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
        active = self.rec
        for rec in self.recordings.values():
            self.rec = rec
            for me in range(len(rec.whole)):
                self._configure(me, **stepping)
        self.rec = active
        self._gauged(
            lambda me: self._calls(me, substeps, iterations, stepping=True), substeps * iterations * self.coordinates
        )
        self._get(self.x, x)
        self._get(self.v, v)
