"""The report document's schema, defined once.

:func:`constraint_lab.harness.run_report` produces a :class:`Document`; the renderers
(``reports/``), ``reports.json_report.check_document`` and ``regression/`` read it.  The
documents are plain JSON data (dicts and lists), so the schema is a set of ``TypedDict``\\ s:
a type checker holds the producer and the readers to it, and the tests check every produced
entry has exactly these keys.  Keys marked :data:`Contract` are the ones other tools may rely
on (``docs/report.md``); the others (timings, histories, per-phase seconds) are informational.

Every entry has every key, failed entries too (metrics ``None``), so a reader never needs a
special case; ``status`` says whether the numbers mean anything.
"""

# No ``from __future__ import annotations``: TypedDict reads ``NotRequired`` from evaluated
# annotations (``__required_keys__``).
from typing import Annotated, Any, NotRequired, TypedDict, TypeVar, cast, get_type_hints

T = TypeVar("T")

CONTRACT = "contract"
Contract = Annotated[T, CONTRACT]
"""``Contract[int]``: a key of the JSON contract (``docs/report.md``)."""

SCHEMA_VERSION = 2
"""2: entries carry ``findings`` (the diagnostics as data), convergence entries
``coupled_at_noise_floor``, probes ``flagged`` and ``jumps``; infinite residuals are ``null``
with a flag beside them (``final_residual_infinite``, ``coupled_infinite``) and NaN
instances are counted (``nonfinite``, ``coupled_nonfinite``) (``docs/report.md``)."""


class SweepPoint(TypedDict):
    step: float
    median_error: float | None


class GradientEntry(TypedDict):
    """``gradient.<method>``: one FD method against the reference."""

    available: bool
    reason: str | None
    step: Contract[float]
    median_error: Contract[float | None]
    max_error: Contract[float | None]
    best_step: Contract[float | None]
    best_error: Contract[float | None]
    order: Contract[float | None]
    expected_order: int
    evaluations: Contract[int]
    seconds_per_gradient: Contract[float | None]
    nonfinite: int | None
    sweep: Contract[list[SweepPoint]]


class ConvergenceEntry(TypedDict):
    """``convergence.<method or "symbolic">``: isolated projection and the coupled system.

    JSON has no infinity: an infinite residual (a C that overflowed) is written ``null``, and
    its flag says it was inf rather than not measured."""

    iterations: Contract[float | None]
    converged: Contract[float | None]
    order: Contract[float | None]
    final_residual: Contract[float | None]
    final_residual_infinite: bool  # final_residual is inf (null in JSON)
    nonfinite: int | None  # configurations left out of the isolated projection: C became NaN
    history: list[float | None]
    coupled_rate: Contract[float | None]
    coupled_at_noise_floor: Contract[bool]
    """The coupled system's first sweep was already at the scene's rounding noise: no rate is
    measurable (``coupled_rate`` is null; the text reads "at noise floor")."""
    coupled_history: list[float]
    coupled_infinite: bool  # a sweep of the coupled system left an infinite violation (null in JSON)
    coupled_nonfinite: int | None  # coupled instances whose C is NaN after the last sweep
    coupled_backend: str | None  # what ran the coupled system (None: not measured)
    # report --backend B: B's colored solver per constraint-iteration (harness/solver_cost.py)
    solver_seconds_per_constraint_iteration: float | None


class SymbolicInfo(TypedDict):
    """``symbolic``: whether the exact gradient exists (and its float64 quality when it does)."""

    available: Contract[bool]
    reason: Contract[str | None]
    float64_median_error: NotRequired[float | None]
    float64_max_error: NotRequired[float | None]
    seconds_per_gradient: NotRequired[float]


class ProbeGradient(TypedDict):
    median_error: float | None
    max_error: float | None


class ProbeJumps(TypedDict):
    """``degenerate.<kind>.jumps``: probes where ``C`` jumps (a branch cut), and the median jump."""

    count: int
    size: float | None


class Probe(TypedDict):
    """``degenerate.<kind>``: the gradient error at near-singular poses."""

    samples: int
    reference_nonfinite: int | None
    nonfinite: dict[str, int]
    gradient: dict[str, ProbeGradient]
    error: str | None
    formula_singular: NotRequired[bool | None]
    """The formula itself is singular at this kind of pose (the exact gradient is undefined or
    varies below any FD step there): large errors are expected.  None without an exact
    gradient; absent when the reference could not be evaluated at the probes."""
    flagged: NotRequired[int]
    """Probes where some gradient is non-finite or the central error is above the probe
    tolerance (``harness.diagnostics.PROBE_TOLERANCE``); absent when the reference could not
    be evaluated at the probes."""
    jumps: NotRequired[ProbeJumps]
    """Where ``C`` itself jumps at the probes (a branch cut: ``harness.diagnostics.branch_jumps``);
    absent when the reference could not be evaluated at the probes."""


class Findings(TypedDict):
    """``findings``: what the diagnostics found, as data (``harness.diagnostics``); the
    warnings say the same in sentences.  Baselines keep it (``regression``).  Lists are sorted
    sets."""

    reference: Contract[str | None]
    """The reference kind: ``symbolic`` or the FD method of an untraceable constraint."""
    piecewise: Contract[list[str]]
    """Piecewise ops in the traced expression (``Abs``, ``Min``, ``Max``, ``Piecewise``, ...)."""
    kinks: Contract[list[str]]
    """Pose sets (``rest poses``, ``perturbed poses``) where forward and backward differences disagree."""
    branch_cuts: Contract[list[str]]
    """Pose sets and probe kinds (``near-collinear probes``) where ``C`` itself jumps."""
    nonanalytic: Contract[list[str]]
    """Ops seen to be non-analytic under complex step (``abs``, ``minimum``, ...)."""
    extrapolation: Contract[list[str]]
    """Pose sets where the extrapolated method's levels disagreed (a kink within its steps)."""
    expected_singularities: Contract[list[str]]
    """Probe kinds where the formula is singular (the entry's ``singularities``)."""
    singular_configurations: Contract[dict[str, int]]
    """Probe kind -> flagged probes, for the kinds warned about as singular configurations."""
    conditioning_growth: Contract[float | None]
    """The conditioning probe's growth of the central error, where it warns; None otherwise."""
    rank_deficient: Contract[int | None]
    """Configurations whose rows are rank-deficient where satisfied; None for one row."""


class Entry(TypedDict):
    """``constraints[]``: one constraint in one dimension."""

    name: Contract[str]
    plugin: Contract[str | None]
    arity: Contract[int]
    rows: Contract[int]
    kind: Contract[str]
    dim: Contract[int]
    status: Contract[str]
    failure: Contract[str | None]
    symbolic: Contract[SymbolicInfo]
    reference: Contract[str | None]
    """The reference's label, for people (``symbolic (mpmath 40 digits)``)."""
    reference_method: Contract[str | None]
    """The reference's method name, for programs: ``symbolic`` or the FD method used."""
    samples: int
    gradient: Contract[dict[str, GradientEntry]]
    convergence: Contract[dict[str, ConvergenceEntry]]
    degenerate: Contract[dict[str, Probe]]
    warnings: Contract[list[str]]
    singularities: list[str]
    """The degenerate kinds at which the formula is singular: expected, not warnings."""
    findings: Contract[Findings]
    seconds: float
    seconds_by_phase: dict[str, float]


class Settings(TypedDict):
    samples: int
    seed: int
    dims: list[int] | None
    backend: str  # what ran the coupled-system convergence run ("numpy" unless chosen)
    device: str | None  # its device (None: the backend's default; numpy: always None)


class Document(TypedDict):
    """The whole report."""

    schema_version: Contract[int]
    constraint_lab: Contract[str]
    settings: Contract[Settings]
    harness: dict[str, Any]
    seconds: float
    constraints: Contract[list[Entry]]


def keys(schema: type) -> tuple[str, ...]:
    """Every key of ``schema`` (a TypedDict above), in definition order."""
    return tuple(get_type_hints(schema))


def contract_keys(schema: type) -> tuple[str, ...]:
    """The keys of ``schema`` marked :data:`Contract`, in definition order."""
    hints = get_type_hints(schema, include_extras=True)
    return tuple(k for k, v in hints.items() if CONTRACT in getattr(v, "__metadata__", ()))


def required_keys(schema: Any) -> frozenset[str]:
    """The keys every instance of ``schema`` (a TypedDict class: typing has no type for "any
    TypedDict") has, ``NotRequired`` ones left out."""
    return frozenset(schema.__required_keys__)


def not_coupled() -> dict[str, Any]:
    """The coupled-system keys of a method whose coupled system was not measured."""
    return {
        "coupled_rate": None,
        "coupled_at_noise_floor": False,
        "coupled_history": [],
        "coupled_infinite": False,
        "coupled_nonfinite": None,
        "coupled_backend": None,
    }


def failed_convergence() -> ConvergenceEntry:
    """The convergence entry of a method that was not measured (every metric ``None``)."""
    entry = dict(
        iterations=None,
        converged=None,
        order=None,
        final_residual=None,
        final_residual_infinite=False,
        nonfinite=None,
        history=[],
        **not_coupled(),
        solver_seconds_per_constraint_iteration=None,
    )
    return cast(ConvergenceEntry, entry)  # the coupled keys are not_coupled()'s
