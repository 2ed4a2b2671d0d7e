"""The per-coordinate steps of a call on the device: prediction, velocities, Jacobi's gather.

:func:`step_functions` are the ``@wp.func`` s a program calls for its share of the
coordinates (:mod:`.programs`); :func:`step_kernels` launch them on their own where a call
runs sweep by sweep -- one device thread per coordinate on CUDA, one CPU thread of a team per
span of coordinates followed by the barrier.  The numpy reference is
:meth:`constraint_lab.solver.backends.Backend.step`.
"""

import functools
from types import SimpleNamespace

from .cache import LABELS, module_options
from .runtime import warp_module
from .team import barrier, team_struct

wp = warp_module()


@functools.cache
def step_functions(F):
    """``predict_at``, ``velocity_at`` and ``gather_at`` for coordinate ``k`` of the flat
    state, in the engine's float type ``F``."""
    Flat = wp.array(dtype=F)

    @wp.func
    def predict_at(k: int, x: Flat, v: Flat, x_prev: Flat, kick: Flat, movable: Flat, decay: F, damped: int, h: F):
        # solver.step: v *= exp(-damping h) (before the kick: damping must not weaken a
        # static load); v += g h; pins keep v = 0; predict
        vk = v[k]
        if damped != 0:
            vk = vk * decay
        vk = (vk + kick[k]) * movable[k]
        v[k] = vk
        x_prev[k] = x[k]
        x[k] = x[k] + vk * h

    @wp.func
    def velocity_at(k: int, x: Flat, v: Flat, x_prev: Flat, h: F):
        v[k] = (x[k] - x_prev[k]) / h

    @wp.func
    def gather_at(k: int, x: Flat, first: wp.array(dtype=wp.int32), source: wp.array(dtype=wp.int32), own: Flat):
        # Jacobi on the CPU: coordinate k gets the corrections own[source[first[k]:first[k + 1]]],
        # summed in the order the instances come (what one thread's atomic adds would sum)
        total = F(0.0)
        for t in range(first[k], first[k + 1]):
            total = total + own[source[t]]
        x[k] = x[k] + total

    return SimpleNamespace(predict_at=predict_at, velocity_at=velocity_at, gather_at=gather_at)


@functools.cache
def step_kernels(F):
    """The steps as kernels of their own: ``predict``, ``velocities``, ``apply`` (Jacobi's
    atomic sums) one device thread per coordinate (CUDA); ``predict_walk``,
    ``velocities_walk``, ``gather_walk`` one CPU thread per span, then the barrier."""
    Flat, Team = wp.array(dtype=F), team_struct()
    fn = step_functions(F)
    predict_at, velocity_at, gather_at = fn.predict_at, fn.velocity_at, fn.gather_at
    options = module_options()

    @wp.kernel(name=f"cl_steps_predict_{F.__name__}", module="unique", module_options=options)
    def predict(x: Flat, v: Flat, x_prev: Flat, kick: Flat, movable: Flat, decay: F, damped: int, h: F):
        predict_at(wp.tid(), x, v, x_prev, kick, movable, decay, damped, h)

    @wp.kernel(name=f"cl_steps_velocities_{F.__name__}", module="unique", module_options=options)
    def velocities(x: Flat, v: Flat, x_prev: Flat, h: F):
        velocity_at(wp.tid(), x, v, x_prev, h)

    @wp.kernel(name=f"cl_steps_apply_{F.__name__}", module="unique", module_options=options)
    def apply(x: Flat, acc: Flat):
        k = wp.tid()
        x[k] = x[k] + acc[k]

    @wp.kernel(name=f"cl_steps_predict_walk_{F.__name__}", module="unique", module_options=options)
    def predict_walk(
        span: wp.vec2i,
        team: Team,
        x: Flat,
        v: Flat,
        x_prev: Flat,
        kick: Flat,
        movable: Flat,
        decay: F,
        damped: int,
        h: F,
    ):
        for k in range(span[0], span[1]):
            predict_at(k, x, v, x_prev, kick, movable, decay, damped, h)
        barrier(team)

    @wp.kernel(name=f"cl_steps_velocities_walk_{F.__name__}", module="unique", module_options=options)
    def velocities_walk(span: wp.vec2i, team: Team, x: Flat, v: Flat, x_prev: Flat, h: F):
        for k in range(span[0], span[1]):
            velocity_at(k, x, v, x_prev, h)
        barrier(team)

    @wp.kernel(name=f"cl_steps_gather_walk_{F.__name__}", module="unique", module_options=options)
    def gather_walk(
        span: wp.vec2i,
        team: Team,
        x: Flat,
        first: wp.array(dtype=wp.int32),
        source: wp.array(dtype=wp.int32),
        own: Flat,
    ):
        for k in range(span[0], span[1]):
            gather_at(k, x, first, source, own)
        barrier(team)

    for kernel in (predict, velocities, apply, predict_walk, velocities_walk, gather_walk):
        LABELS[kernel.key] = "the time step (prediction, velocities, Jacobi's sums)"
    return SimpleNamespace(
        predict=predict,
        velocities=velocities,
        apply=apply,
        predict_walk=predict_walk,
        velocities_walk=velocities_walk,
        gather_walk=gather_walk,
    )
