"""``report_entry``: one constraint measured in one dimension (the JSON ``constraints[]``
object), and the settings every measurement is bounded by.

An entry is measured independently (its own random stream), so one broken constraint is a
``"status": "failed"`` entry with the reason and the others are still reported.
:mod:`.parallel` measures many entries (serially or in processes) and :mod:`.document`
assembles them into the report; both sit above this module, which imports neither.
"""

from __future__ import annotations

import contextlib
import time
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..authoring.determinism import check_batch_independent, check_deterministic
from ..errors import PASS_THROUGH, ConstraintError, ConstraintLabError, NotTraceable
from ..gradients import DEFAULT_METHOD, EXACT_METHOD, METHODS
from ..validation import is_integer
from . import convergence as conv
from . import diagnostics, sampling
from .gradient_error import fd_gradient, method_error, seconds_per_gradient, unavailable
from .metrics import finite_max, finite_median, nonfinite_count, relative_errors
from .reference import compute_reference
from .schema import ConvergenceEntry, Entry, Findings, Probe, SymbolicInfo, failed_convergence, not_coupled
from .solver_cost import solver_cost

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

MAX_SAMPLES = 10000
"""Most random configurations per constraint and dimension (the cost of one entry grows
linearly with it; a baseline from a pull request must not make ``check`` run for hours)."""

MAX_SEED = 2**63 - 1


def check_settings(samples: Any, seed: Any, dims: Any) -> None:
    """Raise ``ValueError`` (one sentence) for settings the harness cannot use."""
    if not is_integer(samples) or not 1 <= samples <= MAX_SAMPLES:
        raise ValueError(f"samples must be an integer between 1 and {MAX_SAMPLES}, got {samples!r}")
    if not is_integer(seed) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed must be an integer between 0 and {MAX_SEED}, got {seed!r}")
    if dims is not None and (not dims or any(d not in (2, 3) for d in dims)):
        raise ValueError(f"dims must be drawn from 2 and 3, got {list(dims)!r}")


def skeleton(c: "Constraint", d: int, plugin: str | None) -> Entry:
    """An entry of ``c`` in ``d`` dimensions with every key present and nothing measured."""
    return Entry(
        name=c.name,
        plugin=plugin,
        arity=c.arity,
        rows=c.rows_for(d),
        kind=c.kind,
        dim=d,
        status="ok",
        failure=None,
        symbolic=SymbolicInfo(available=False, reason=None),
        reference=None,
        reference_method=None,
        samples=0,
        gradient={},
        convergence={},
        degenerate={},
        warnings=[],
        singularities=[],
        findings=diagnostics.no_findings(),
        seconds=0.0,
        seconds_by_phase={},
    )


def report_entry(
    c: "Constraint",
    d: int,
    *,
    samples: int,
    seed: int,
    plugin: str | None = None,
    backend: str = "numpy",
    device: str | None = None,
) -> Entry:
    """One constraint in one dimension (the JSON ``constraints[]`` object); ``backend`` and
    ``device`` run its coupled system (:func:`~.document.run_report`)."""
    t0 = time.perf_counter()
    entry = skeleton(c, d, plugin)
    try:
        _measure(entry, c, d, samples, seed, backend, device)
    except ConstraintLabError as exc:
        fail(entry, c, d, str(exc))
    except PASS_THROUGH:
        raise
    except BaseException as exc:  # the user's code misbehaved in a way we did not foresee
        fail(entry, c, d, f"constraint '{c.name}' ({d}D): measuring failed with {type(exc).__name__}: {exc}")
    entry["seconds"] = time.perf_counter() - t0
    return entry


def fail(entry: Entry, c: "Constraint", d: int, reason: str) -> None:
    """A failed entry keeps the document's shape: every method present, every metric null."""
    entry["status"], entry["failure"], entry["degenerate"], entry["warnings"] = "failed", reason, {}, [reason]
    entry["findings"] = diagnostics.no_findings()
    entry["gradient"] = {m: unavailable(m, c, d, reason) for m in METHODS.fd}
    entry["convergence"] = {m: failed_convergence() for m in METHODS.fd}


class _Phases:
    """Wall time per phase of one entry (``seconds_by_phase``: where the budget goes)."""

    def __init__(self, out: dict):
        self.out = out

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.out[name] = self.out.get(name, 0.0) + time.perf_counter() - t0


def _measure(
    entry: Entry, c: "Constraint", d: int, n: int, seed: int, backend: str = "numpy", device: str | None = None
) -> None:
    phase = _Phases(entry.setdefault("seconds_by_phase", {}))
    with phase("sampling"):
        s = sampling.draw_samples(c, d, n, seed)
        # check=True: NaN, inf, wrong shape or a raising function fail the entry here, clearly
        c.evaluate(s.rest, s.params)
        c.evaluate(s.X, s.params)
        check_deterministic(c, s.X, s.params)  # noise that FD would divide by the step
        check_batch_independent(c, s.X, s.params)  # .sum()/.mean()/np.roll over the batch
    entry["samples"] = s.n

    with phase("reference"):
        ref = compute_reference(c, d, s.X, s.params)
        entry["reference"] = ref.label
        entry["reference_method"] = ref.method
        entry["symbolic"] = _symbolic_entry(ref, s)
    warnings: list[str] = []

    with phase("gradient"):
        gradient, g_default = {}, {}
        for method in METHODS.fd:
            gradient[method], g_default[method] = method_error(c, s.X, s.params, ref.grad, method)
        entry["gradient"] = gradient

    methods = [m for m in METHODS.fd if gradient[m]["available"]] + ([EXACT_METHOD] if ref.available else [])
    with phase("isolated"):
        # the isolated half of each method's entry; _coupled and _solver_cost add the rest
        isolated = {m: conv.isolated_projection(c, s.X, s.params, m, ref.grad) for m in methods}
        entry["convergence"] = cast(dict[str, ConvergenceEntry], isolated)
    with phase("coupled"):
        _coupled(entry["convergence"], c, s, methods, seed, warnings, backend, device)
    with phase("solver cost"):
        _solver_cost(entry["convergence"], c, s, methods, seed, warnings, backend, device)
    with phase("degenerate"):
        entry["degenerate"] = _degenerate(c, s, ref, seed)

    with phase("warnings"):
        found = entry["findings"]
        found["reference"] = ref.method
        warnings += _rank_warnings(c, d, ref, s, found)
        poses = [("rest", s.rest), ("perturbed", s.X)]
        warnings[:0] = (
            list(s.notes)
            + diagnostics.reference_warnings(ref)
            + diagnostics.kink_warnings(c, poses, s.params, ref.symbolic, found)
            + diagnostics.complex_warnings(c, g_default, found)
            + diagnostics.method_warnings(gradient, s.n)
            + diagnostics.extrapolation_warnings(c, poses, s.params, found)
            + diagnostics.translation_warnings(c, s.X, s.params, ref, found)
        )
        warnings += diagnostics.probe_warnings(entry["degenerate"], found)
    entry["warnings"] = warnings
    entry["singularities"] = diagnostics.expected_singularities(entry["degenerate"])
    found["expected_singularities"] = sorted(entry["singularities"])


RANK_NEWTON_STEPS = 20
"""Least-squares Newton steps that take the sampled poses to C = 0 for the rank check."""


def _rank_warnings(c: "Constraint", d: int, ref, s: sampling.Samples, found: Findings | None = None) -> list[str]:
    """A vector-valued constraint whose rows are not independent where it is satisfied.

    The rank of ``J W J^T`` (unit masses) is measured at the sampled poses taken to C = 0 by
    least-squares Newton steps -- where the solver ends up.  Dependent rows can look
    independent elsewhere: a point-on-line's error is always orthogonal to the line, so its
    three rows carry two directions, and only at C = 0 does the Jacobian show it.  There the
    block system is singular and the solver skips the instance (see
    :mod:`constraint_lab.solver.rank`).
    """
    rows = c.rows_for(d)
    if rows == 1:
        return []
    from ..solver.rank import block_ranks, rank_message

    def value_and_gradient(X):
        with np.errstate(all="ignore"):
            if ref.symbolic is not None:
                return ref.symbolic.value_and_gradient(X, s.params)
            return c.evaluate(X, s.params, check=False), fd_gradient(c, X, s.params, "central")

    X = np.array(s.X, dtype=float)
    n = len(X)
    for _ in range(RANK_NEWTON_STEPS):
        C, G = value_and_gradient(X)
        J = np.asarray(G, dtype=float).reshape(n, rows, -1)
        if not (np.isfinite(J).all() and np.isfinite(C).all()):
            return []  # a singular pose on the way: the degenerate probes report those
        X = X - np.einsum("kjr,kr->kj", np.linalg.pinv(J), np.asarray(C).reshape(n, rows)).reshape(X.shape)
    C, G = value_and_gradient(X)
    solved = np.max(np.abs(np.asarray(C).reshape(n, rows)), axis=-1) < 1e-9 * np.maximum(
        sampling.length_scale(X), 1e-300
    )
    rank, measurable = block_ranks(np.asarray(G, dtype=float).reshape(n, rows, c.arity, d), rtol=1e-8)
    if found is not None:
        found["rank_deficient"] = int(np.sum(measurable & solved & (rank < rows)))
    message = rank_message(c.name, rows, rank, measurable & solved, where=f"({d}D) where it is satisfied")
    return [message] if message else []


def _symbolic_entry(ref, s: sampling.Samples) -> SymbolicInfo:
    out = SymbolicInfo(available=ref.available, reason=ref.reason)
    if ref.symbolic is not None:
        err = relative_errors(ref.grad64, ref.grad)
        out["float64_median_error"] = finite_median(err)
        out["float64_max_error"] = finite_max(err)
        out["seconds_per_gradient"] = seconds_per_gradient(lambda: ref.symbolic.value_and_gradient(s.X, s.params), s.n)
    return out


def _coupled(
    convergence: dict,
    c,
    s: sampling.Samples,
    methods: list[str],
    seed: int,
    warnings: list[str],
    backend: str = "numpy",
    device: str | None = None,
) -> None:
    """Add ``coupled_rate``/``coupled_history``/``coupled_backend`` to each method's
    convergence entry, measured on ``backend``; what it cannot run on numpy: a method it does
    not have (complex step on Warp), or every method of a constraint it cannot compile (an
    untraceable one: said in a warning)."""
    try:
        coupled = {}
        if backend != "numpy":
            try:
                coupled = conv.coupled_rates(c, s, methods, seed, backend=backend, device=device)
            except NotTraceable as exc:
                warnings.append(
                    f"coupled system measured on the numpy backend: the {backend} backend "
                    f"cannot run it ({getattr(exc, 'reason', exc)})"
                )
        missing = [m for m in methods if m not in coupled]
        if missing:
            coupled.update(conv.coupled_rates(c, s, missing, seed))
    except (ValueError, ConstraintError) as exc:  # the solver refused the glued scene
        coupled = {}
        warnings.append(f"coupled system not measured: {exc}")
    for m in methods:
        convergence[m].update(coupled.get(m) or not_coupled())


def _solver_cost(
    convergence: dict,
    c,
    s: sampling.Samples,
    methods: list[str],
    seed: int,
    warnings: list[str],
    backend: str,
    device: str | None,
) -> None:
    """Add ``solver_seconds_per_constraint_iteration`` to each method's convergence entry:
    measured on a backend other than numpy (:mod:`.solver_cost`), else None."""
    cost: dict[str, float] = {}
    if backend != "numpy":
        try:
            cost = solver_cost(c, s, methods, seed, backend=backend, device=device)
        except NotTraceable:
            pass  # the coupled run said so already
        except (ValueError, ConstraintError) as exc:
            warnings.append(f"solver cost on the {backend} backend not measured: {exc}")
    for m in methods:
        convergence[m]["solver_seconds_per_constraint_iteration"] = cost.get(m)


def _formula_singular(ref, kind: str, s: sampling.Samples, seed: int, name: str, g_probe: np.ndarray) -> bool | None:
    """Is the formula singular at the degenerate pose?  Then finite differences near it are
    inaccurate as theory says -- expected, not a problem.  None when there is no exact
    gradient to tell.

    Singular means the exact gradient at the pose itself (offset 0) is not finite (normalize
    of a zero vector) or differs from the exact gradient at the probes, a relative
    ``DEGENERATE_OFFSET`` away, by more than ``PROBE_TOLERANCE``: the gradient varies on the
    scale of the offset, far below any finite-difference step (points projected onto a line
    are collinear only to rounding, where 1/|cross| is 1e16 rather than inf)."""
    if ref.symbolic is None:
        return None
    X0, params = sampling.degenerate_probe(kind, s, seed, name, offset=0.0)
    try:
        with np.errstate(all="ignore"):
            g0 = ref.symbolic.value_and_gradient(X0, params)[1]
    except (ArithmeticError, ValueError):
        return True
    if not np.all(np.isfinite(g0)):
        return True
    change = finite_median(relative_errors(g0, np.asarray(g_probe, dtype=float)))
    return bool(change is None or change > diagnostics.PROBE_TOLERANCE)


def _degenerate(c, s: sampling.Samples, ref, seed: int) -> dict[str, Probe]:
    """Gradient error at the degenerate probes, per kind (separate from the main statistics)."""
    out = {}
    for kind in sampling.degenerate_kinds(c.arity, s.X.shape[-1]):
        X, params = sampling.degenerate_probe(kind, s, seed, c.name)
        m = len(X)
        probe = Probe(samples=m, reference_nonfinite=None, nonfinite={}, gradient={}, error=None)
        try:
            g_ref = ref.evaluate(c, X, params)
        except Exception as exc:  # the reference itself may fail at a singular pose
            probe["error"] = f"the reference cannot be evaluated: {type(exc).__name__}: {exc}"
            out[kind] = probe
            continue
        probe["reference_nonfinite"] = nonfinite_count(g_ref)
        probe["formula_singular"] = _formula_singular(ref, kind, s, seed, c.name, g_ref)
        jumped, size = diagnostics.branch_jumps(c, X, params)
        probe["jumps"] = {"count": int(np.sum(jumped)), "size": finite_median(size)}
        flagged = np.zeros(m, dtype=bool)  # probes with a non-finite gradient or a bad central error
        for method in METHODS.fd:
            try:
                g = fd_gradient(c, X, params, method)
            except ConstraintError:
                continue
            err = relative_errors(g, g_ref)
            probe["nonfinite"][method] = nonfinite_count(g)
            probe["gradient"][method] = {"median_error": finite_median(err), "max_error": finite_max(err)}
            flagged |= ~np.all(np.isfinite(g.reshape(m, -1)), axis=1)
            if method == DEFAULT_METHOD:
                flagged |= err > diagnostics.PROBE_TOLERANCE
        probe["flagged"] = int(np.sum(flagged))
        out[kind] = probe
    return out
