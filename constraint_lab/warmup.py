"""Compiling a compiled backend's kernels ahead of time: ``constraint-lab compile``.

The first Warp solver of a constraint type on a machine compiles its kernels (a few seconds
each); Warp's kernel cache then serves every later process.  :func:`warm` builds, now, the
solvers later runs will build -- one per selected constraint and dimension on a small scene
of its own sampled poses, and one per selected scene with its builder's settings -- with the
gradient methods and schemes asked for, so their kernels are in the cache before a CI job or a
notebook needs them (docs/ci.md caches ``$WARP_CACHE_PATH`` between jobs).  A kernel depends
on the constraint types it walks together, so a scene of several types warms its own program:
name the scenes your runs simulate.  A constraint the backend cannot run (not traceable) is
reported, not fatal.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .errors import ConstraintLabError
from .harness.sampling import draw_samples
from .registry import Registry
from .simulation import build_scene
from .solver import Scene, Solver, compile_log

SAMPLE_INSTANCES = 4
"""Instances of the small scene a constraint is warmed on (the kernels do not depend on it)."""


@dataclass(frozen=True)
class Warmed:
    """One solver built: what (``"distance 3D"`` or ``"scene cloth"``), with which settings,
    how many kernels it compiled (the rest came from the cache) and how long it took, or the
    sentence saying why it could not be built."""

    what: str
    gradient: str
    scheme: str
    compiled: int
    seconds: float
    error: str | None = None


def warm(
    registry: Registry,
    constraints: Sequence,
    scenes: Sequence[str],
    *,
    dims: Sequence[int] | None = None,
    gradients: Sequence[str] | None = None,
    schemes: Sequence[str] | None = None,
    backend: str = "warp",
    device: str | None = None,
    done: Callable[[Warmed], None] | None = None,
) -> list[Warmed]:
    """Build a ``backend`` solver for each of ``constraints`` in each of its declared
    dimensions (those in ``dims`` when given) and for each of ``scenes``, once per gradient
    method and scheme: their kernels compile now, or load from the cache.  Without
    ``gradients`` or ``schemes``, what a default solver uses (central, colored; a scene: its
    builder's settings).  ``done`` is told of each as it finishes."""
    jobs: list[tuple[str, Callable[[], tuple[Scene, dict]]]] = []
    for c in constraints:
        jobs += [(f"{c.name} {d}D", _sampled(c, d)) for d in c.dims if dims is None or d in dims]
    jobs += [(f"scene {name}", _built(registry, name)) for name in scenes]
    out = []
    for what, make in jobs:
        try:
            scene, settings = make()
        except ConstraintLabError as exc:  # a scene that cannot be built: said, the others go on
            out.append(_done(Warmed(what, "-", "-", 0, 0.0, str(exc)), done))
            continue
        for gradient, scheme in itertools.product(
            gradients or [settings.get("gradient", "central")], schemes or [settings.get("scheme", "colored")]
        ):
            before, start = compile_log.COMPILES, time.perf_counter()
            error = None
            try:
                Solver(scene, backend=backend, device=device, **{**settings, "gradient": gradient, "scheme": scheme})
            except ConstraintLabError as exc:  # not traceable, a method the backend lacks: said
                error = str(exc)
            seconds = time.perf_counter() - start
            out.append(_done(Warmed(what, gradient, scheme, compile_log.COMPILES - before, seconds, error), done))
    return out


def _done(result: Warmed, done: Callable[[Warmed], None] | None) -> Warmed:
    if done is not None:
        done(result)
    return result


def _sampled(c, d: int) -> Callable[[], tuple[Scene, dict]]:
    """A small scene of ``c`` on sampled poses of its own (the harness's sampler and params)."""

    def make() -> tuple[Scene, dict]:
        s = draw_samples(c, d, SAMPLE_INSTANCES, 0)
        scene = Scene(s.rest.reshape(-1, d))
        scene.add(c, [list(range(k * c.arity, (k + 1) * c.arity)) for k in range(SAMPLE_INSTANCES)], **s.params)
        return scene, {}

    return make


def _built(registry: Registry, name: str) -> Callable[[], tuple[Scene, dict]]:
    def make() -> tuple[Scene, dict]:
        scene, settings, _ = build_scene(name, registry)
        return scene, dict(settings)

    return make
