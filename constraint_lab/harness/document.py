"""``run_report``: measure every constraint in every dimension; the JSON document.

The entries are measured by :mod:`.parallel` (one after the other, or in processes), each by
:func:`~.run.report_entry`.  The document is plain Python data of the schema in :mod:`.schema`;
``constraint_lab.io.dumps_json`` writes it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from ..gradients import METHODS
from ..version import __version__
from . import convergence as conv
from . import sampling
from .gradient_error import SWEEP_STEPS
from .parallel import measure_entries
from .reference import DPS
from .run import check_settings
from .schema import SCHEMA_VERSION, Document, Settings

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint
    from ..registry import Registry

Progress = Callable[[int, int, str], None]


def harness_settings() -> dict[str, Any]:
    """The fixed budgets of the harness (the top-level ``harness`` object of the JSON)."""
    return {
        "dps": DPS,
        "default_steps": {m: METHODS[m].default_step for m in METHODS.fd},
        "sweep_steps": list(SWEEP_STEPS),
        "perturbation": sampling.PERTURBATION,
        "degenerate_offset": sampling.DEGENERATE_OFFSET,
        "degenerate_samples": sampling.DEGENERATE_SAMPLES,
        "tolerance": conv.TOLERANCE,
        "max_iterations": conv.MAX_ITERATIONS,
        "coupled_instances": conv.COUPLED_INSTANCES,
        "coupled_sweeps": conv.COUPLED_SWEEPS,
    }


def run_report(
    constraints: Iterable["Constraint"] | Mapping[str, "Constraint"],
    *,
    registry: "Registry | None" = None,
    dims: Iterable[int] | None = None,
    samples: int = 64,
    seed: int = 0,
    progress: Progress | None = None,
    jobs: int = 1,
    timeout: float | None = None,
    backend: str = "numpy",
    device: str | None = None,
) -> Document:
    """The comparison report of ``constraints`` as the JSON document (plain Python data).

    ``dims`` restricts the dimensions (default: each constraint's declared ones; a constraint
    not declared for any of them is left out).  ``registry`` supplies each constraint's plugin
    source.  ``progress(done, total, label)`` is called before each entry, after each (with
    its outcome) and once at the end.  ``jobs`` > 1 measures the entries in that many
    processes, ``timeout`` fails an entry that takes longer than that many seconds
    (:mod:`~constraint_lab.harness.parallel`).  The same ``seed`` gives the same numbers (the
    ``seconds*`` fields aside), serial or parallel.  ``backend``/``device`` choose what runs
    the coupled-system convergence run (``cl.Solver``'s: ``"warp"`` runs it as compiled
    kernels; a constraint or method that backend cannot run is measured on numpy, with a
    warning); every other measurement is the backend-independent harness.

    >>> import constraint_lab as cl
    >>> reg = cl.load(plugins_dir=False, entry_points=False)
    >>> doc = run_report([reg["distance"]], registry=reg, dims=[2], samples=8)
    >>> e = doc["constraints"][0]
    >>> e["name"], e["dim"], e["status"], e["reference"]
    ('distance', 2, 'ok', 'symbolic (mpmath 40 digits)')
    >>> 1e-14 < e["gradient"]["central"]["median_error"] < 1e-8
    True
    """
    if isinstance(constraints, Mapping):
        if registry is None and hasattr(constraints, "plugin_of"):
            registry = constraints  # type: ignore[assignment]
        constraints = list(constraints.values())
    constraints = list(constraints)
    dims = None if dims is None else [int(d) for d in dims]
    check_settings(samples, seed, dims)
    device = check_backend(backend, device)
    if timeout is not None and not (float(timeout) > 0):
        raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
    work = [(c, d, _plugin(c, registry)) for c in constraints for d in c.dims if dims is None or d in dims]
    t0 = time.perf_counter()
    entries = measure_entries(
        work,
        samples=int(samples),
        seed=int(seed),
        jobs=jobs,
        timeout=None if timeout is None else float(timeout),
        progress=progress,
        backend=backend,
        device=device,
    )
    if progress is not None:
        progress(len(work), len(work), "")
    return Document(
        schema_version=SCHEMA_VERSION,
        constraint_lab=__version__,
        settings=Settings(samples=int(samples), seed=int(seed), dims=dims, backend=backend, device=device),
        harness=harness_settings(),
        seconds=time.perf_counter() - t0,
        constraints=entries,
    )


def check_backend(backend: Any, device: Any) -> Any:
    """``device`` checked for ``backend`` (``cl.Solver``'s rules, before anything is
    measured); :class:`~constraint_lab.SceneError` (a ``ValueError``, one sentence) for an
    unknown backend, one that cannot be loaded, or a device it does not have."""
    from ..solver.backends import backend_class  # looked up per call: tests replace it

    return backend_class(backend).check_device(device)


def _plugin(c: "Constraint", registry) -> str | None:
    if registry is not None and c.name in registry and registry[c.name] is c:
        return registry.plugin_of(c.name).source
    return getattr(c.fn, "__module__", None)
