"""How the Warp backend launches a solver plan: one of three named strategies.

A scheme decides which instances form a block and in what order (:mod:`..schemes`); the
launch plan decides only how the device runs those blocks.  It is chosen once per topology
from the device, the scheme and the batches, and everything the backend records follows from
it:

``whole-call`` (the CPU)
    A whole ``project`` or ``step`` is one launch of the plan's program per thread of the
    team (:func:`.programs.program_kernel`: substeps, prediction, sweeps, residuals,
    velocities), so a team's threads meet only at in-kernel barriers.  Returning to Python
    after every sweep cost a team of two ~20 us a sweep (each thread's launch in turn, under
    the GIL), a quarter of the 64x64 cloth's exact-gradient sweep (docs/performance.md).
``sweep-by-sweep`` (the CPU, many batches)
    Serial Gauss-Seidel keeps one batch per scene group, in the order added: a scene built
    row by row has hundreds.  Their program would be one function per batch, so past
    :data:`MAX_PROGRAM_BATCHES` each batch's own program is launched once per sweep (and the
    residual, the prediction and the velocities by launches of their own).  One thread
    walks a serial batch anyway: the hand-off costs nothing there.
``device-blocks`` (CUDA)
    One launch per block, one device thread per instance (a color's instances share no
    particle; Jacobi sums its corrections with atomic adds), and a serial batch walked in its
    exact order by one device thread.  The tests run this plan on the CPU device too
    (:meth:`LaunchPlan.choose` with ``cpu=False``), with the same kernels.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from ..cpu_team import thread_count

MAX_PROGRAM_BATCHES = 8
"""The most batches one program walks (each is a function of its own in the program's
module); a plan of more runs ``sweep-by-sweep``."""


class Strategy(enum.Enum):
    WHOLE_CALL = "whole-call"
    SWEEP_BY_SWEEP = "sweep-by-sweep"
    DEVICE_BLOCKS = "device-blocks"


@dataclass(frozen=True)
class LaunchPlan:
    """The strategy (the module docstring), the number of threads that run it, and whether
    Jacobi's corrections are gathered per coordinate (the CPU: each instance stores its own,
    summed in a fixed order, so any team gives the bits of one thread) or summed by atomic
    adds (CUDA)."""

    strategy: Strategy
    parties: int
    gather: bool

    @property
    def cpu(self) -> bool:
        return self.strategy is not Strategy.DEVICE_BLOCKS

    @classmethod
    def choose(
        cls, *, cpu: bool, simultaneous: bool, walked: list, block_coordinates: list[int], whole_calls: bool = True
    ):
        """The plan for a solver: ``cpu`` (Warp's CPU device; else CUDA), the scheme's
        ``simultaneous`` flag, the ``walked`` batches (those with blocks) and
        the coordinates (instances x arity x d) of every block of a batch that is not walked
        serially, which decide how many threads pay (:func:`..cpu_team.thread_count`);
        ``whole_calls=False`` runs a CPU plan sweep by sweep whatever its size (the A/B check
        of the program: the same bits)."""
        if not cpu:
            return cls(Strategy.DEVICE_BLOCKS, 1, False)
        whole = whole_calls and 0 < len(walked) <= MAX_PROGRAM_BATCHES  # (no batch: the steps' own kernels)
        average = sum(block_coordinates) / len(block_coordinates) if block_coordinates else 0.0
        parties = thread_count(average, whole_calls=whole)
        strategy = Strategy.WHOLE_CALL if whole else Strategy.SWEEP_BY_SWEEP
        return cls(strategy, parties, simultaneous)
