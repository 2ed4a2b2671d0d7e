"""The CPU team's side in the kernels: the barrier its threads meet at, and what it reads.

:mod:`constraint_lab.solver.cpu_team` runs one program on several host threads; each thread
launches the same kernels on its share of every block, and the kernels meet at
:func:`barrier` (a color must be complete before the next one reads its particles).  The
barrier is native code, not math: ``native/barrier.h``, compiled into each module that calls
it.
"""

import functools
from pathlib import Path

from .kinds import make_struct
from .runtime import warp_module

wp = warp_module()

NATIVE = Path(__file__).with_name("native")


@functools.cache
def team_struct():
    """``Team``: the barrier's state ``sync = [arrived, generation, abort, sleepers]`` (host
    memory the caller's threads share), the number of threads meeting there, and the C
    library's functions it calls: ``futex_fn`` (``syscall``, with ``futex_nr`` its futex
    number; 0 where there is none) to sleep, else ``yield_fn`` (``sched_yield``; 0: spin
    only) -- :func:`constraint_lab.solver.cpu_team.sleep_call` and ``yield_address``."""
    return make_struct(
        "Team",
        {
            "sync": wp.array(dtype=wp.int32),
            "parties": int,
            "yield_fn": wp.uint64,
            "futex_fn": wp.uint64,
            "futex_nr": int,
        },
    )


Team = team_struct()


@wp.func_native((NATIVE / "barrier.h").read_text())
def barrier(team: Team): ...  # type: ignore[valid-type]  # a Warp struct, built at run time
