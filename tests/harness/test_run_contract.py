"""harness/run.py and harness/document.py against their docstrings: the settings it refuses (one sentence each), the
document ``run_report`` builds around ``measure_entries``, one entry's skeleton and its
failure shape, the phases, the order of an entry's warnings, the rank check at C = 0, the
coupled run and the solver cost on another backend (what falls back to numpy, what is a
warning), the formula-singular test and the degenerate probes.

Most pieces are called with the measurement under them replaced by recorders (the real,
slower, runs are ``test_harness_run.py``), so each test is milliseconds."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.errors import ConstraintError, NotTraceable, SceneError, StopMeasuring
from constraint_lab.gradients import EXACT_METHOD, METHODS
from constraint_lab.harness import diagnostics, sampling
from constraint_lab.harness import document as D
from constraint_lab.harness import run as R
from constraint_lab.harness.gradient_error import SWEEP_STEPS
from constraint_lab.harness.reference import compute_reference
from constraint_lab.harness.schema import SCHEMA_VERSION, failed_convergence


@cl.constraint(arity=3, rows="d", dims=(3,))
def point_on_line(p, a, b):
    """p on the line through a and b, one row per coordinate: rank 2 where it is satisfied."""
    u = ops.normalize(b - a)
    v = p - a
    return v - u * ops.dot(v, u)[..., None]


@cl.constraint(arity=2, rows="d")
def offset(a, b):
    """a - b: d independent rows everywhere."""
    return a - b - 1.0


def test_documented_constants():
    assert R.MAX_SAMPLES == 10000 and R.MAX_SEED == 2**63 - 1 and R.RANK_NEWTON_STEPS == 20


def test_harness_settings_are_the_budgets_of_the_modules():
    from constraint_lab.harness import convergence as conv

    out = D.harness_settings()
    assert list(out) == [
        "dps",
        "default_steps",
        "sweep_steps",
        "perturbation",
        "degenerate_offset",
        "degenerate_samples",
        "tolerance",
        "max_iterations",
        "coupled_instances",
        "coupled_sweeps",
    ]
    assert out["dps"] == 40 and out["sweep_steps"] == list(SWEEP_STEPS)
    assert out["default_steps"] == {m: METHODS[m].default_step for m in METHODS.fd}
    assert list(out["default_steps"]) == list(METHODS.fd)
    for key in ("perturbation", "degenerate_offset", "degenerate_samples"):
        assert out[key] == getattr(sampling, key.upper()), key
    for key in ("tolerance", "max_iterations", "coupled_instances", "coupled_sweeps"):
        assert out[key] == getattr(conv, key.upper()), key


# ---------------------------------------------------------------------------- check_settings


@pytest.mark.parametrize("samples", [1, 10000, np.int64(64)])
@pytest.mark.parametrize("seed", [0, 2**63 - 1, np.uint64(5)])
@pytest.mark.parametrize("dims", [None, [2], [3], [2, 3], (3, 2)])
def test_usable_settings_pass(samples, seed, dims):
    assert R.check_settings(samples, seed, dims) is None


@pytest.mark.parametrize("samples", [0, -1, 10001, 2.0, True, "8", None])
def test_bad_samples(samples):
    with pytest.raises(ValueError) as info:
        R.check_settings(samples, 0, None)
    assert str(info.value) == f"samples must be an integer between 1 and 10000, got {samples!r}"


@pytest.mark.parametrize("seed", [-1, 2**63, 1.0, False])
def test_bad_seed(seed):
    with pytest.raises(ValueError) as info:
        R.check_settings(8, seed, None)
    assert str(info.value) == f"seed must be an integer between 0 and {2**63 - 1}, got {seed!r}"


@pytest.mark.parametrize("dims", [[], [1], [4], [2, 4], [4, 2], [2, 3, 1]])
def test_bad_dims(dims):
    with pytest.raises(ValueError) as info:
        R.check_settings(8, 0, dims)
    assert str(info.value) == f"dims must be drawn from 2 and 3, got {list(dims)!r}"


# -------------------------------------------------------------------------------- run_report


@pytest.fixture
def measured(monkeypatch):
    """``measure_entries`` replaced: records its work and settings, returns one entry per
    work item (and takes 10 ms)."""
    calls = []

    def fake(work, **kw):
        calls.append((work, kw))
        time.sleep(0.01)
        return [{"name": c.name, "dim": d} for c, d, _ in work]

    monkeypatch.setattr(D, "measure_entries", fake)
    return calls


def test_the_document_around_the_entries(stdlib, measured):
    from constraint_lab import __version__

    t0 = time.perf_counter()
    doc = D.run_report([stdlib["distance"], stdlib["volume"]], samples=np.int64(8), seed=np.int64(3))
    elapsed = time.perf_counter() - t0
    [(work, kw)] = measured
    assert [(c.name, d) for c, d, _ in work] == [("distance", 2), ("distance", 3), ("volume", 3)]
    assert kw == {
        "samples": 8,
        "seed": 3,
        "jobs": 1,
        "timeout": None,
        "progress": None,
        "backend": "numpy",
        "device": None,
    }
    assert type(kw["samples"]) is int and type(kw["seed"]) is int
    assert doc["schema_version"] == SCHEMA_VERSION and doc["constraint_lab"] == __version__
    assert doc["settings"] == {"samples": 8, "seed": 3, "dims": None, "backend": "numpy", "device": None}
    assert type(doc["settings"]["samples"]) is int and type(doc["settings"]["seed"]) is int
    assert doc["harness"] == D.harness_settings()
    assert 0.01 <= doc["seconds"] <= elapsed  # the wall time of the measurements
    assert doc["constraints"] == [
        {"name": "distance", "dim": 2},
        {"name": "distance", "dim": 3},
        {"name": "volume", "dim": 3},
    ]
    assert list(doc) == ["schema_version", "constraint_lab", "settings", "harness", "seconds", "constraints"]


def test_the_options_are_keyword_only(stdlib, measured, monkeypatch):
    with pytest.raises(TypeError):
        D.run_report([stdlib["distance"]], stdlib)
    monkeypatch.setattr(R, "_measure", lambda *a: None)
    with pytest.raises(TypeError):
        R.report_entry(stdlib["distance"], 2, 4, 0)
    assert measured == []


def test_defaults(stdlib, measured):
    doc = D.run_report([stdlib["distance"]])
    [(_, kw)] = measured
    assert kw["samples"] == 64 and kw["seed"] == 0 and kw["jobs"] == 1
    assert doc["settings"]["samples"] == 64


def test_dims_select_and_are_ints(stdlib, measured):
    doc = D.run_report([stdlib["distance"], stdlib["volume"]], dims=(np.int64(3), 3.0))
    [(work, _)] = measured
    assert [(c.name, d) for c, d, _ in work] == [("distance", 3), ("volume", 3)]
    assert doc["settings"]["dims"] == [3, 3] and all(type(d) is int for d in doc["settings"]["dims"])
    D.run_report([stdlib["volume"]], dims=[2])  # declared for none of them: left out
    assert measured[1][0] == []


def test_jobs_timeout_and_backend_reach_the_entries(stdlib, measured, monkeypatch):
    import constraint_lab.solver.backends as backends

    class Other:
        @classmethod
        def check_device(cls, device):
            return f"normalized {device}"

    asked = []
    monkeypatch.setattr(backends, "backend_class", lambda name: asked.append(name) or Other)
    doc = D.run_report([stdlib["distance"]], dims=[2], jobs=3, timeout=2, backend="other", device="d0")
    [(_, kw)] = measured
    assert asked == ["other"]
    assert kw["jobs"] == 3 and kw["timeout"] == 2.0 and type(kw["timeout"]) is float
    assert kw["backend"] == "other" and kw["device"] == "normalized d0"
    assert doc["settings"]["backend"] == "other" and doc["settings"]["device"] == "normalized d0"


@pytest.mark.parametrize("timeout", [0.5, 1, 1e-3])
def test_any_positive_timeout_is_taken(stdlib, measured, timeout):
    D.run_report([stdlib["distance"]], timeout=timeout)
    assert measured[0][1]["timeout"] == float(timeout)


@pytest.mark.parametrize("timeout", [0, -1.0, float("nan"), 0.0])
def test_a_timeout_must_be_positive(stdlib, measured, timeout):
    with pytest.raises(ValueError) as info:
        D.run_report([stdlib["distance"]], timeout=timeout)
    assert str(info.value) == f"timeout must be a positive number of seconds, got {timeout!r}"
    assert measured == []


def test_settings_and_device_are_checked_before_anything_is_measured(stdlib, measured):
    with pytest.raises(ValueError, match="samples"):
        D.run_report([stdlib["distance"]], samples=0)
    with pytest.raises(SceneError, match="numpy backend runs on the host"):
        D.run_report([stdlib["distance"]], device="cpu")
    with pytest.raises(SceneError):
        D.run_report([stdlib["distance"]], backend="no-such-backend")
    assert measured == []
    assert D.check_backend("numpy", None) is None


def test_progress_gets_the_final_call(stdlib, measured):
    calls = []
    D.run_report([stdlib["distance"], stdlib["angle"]], dims=[2], progress=lambda *a: calls.append(a))
    assert calls == [(2, 2, "")]  # measure_entries makes the others
    assert measured[0][1]["progress"] is not None


def test_a_registry_names_the_plugins(stdlib, measured):
    D.run_report(stdlib, dims=[3])  # a registry: its plugin sources
    [(work, _)] = measured
    assert {c.name for c, _, _ in work} == {c.name for c in stdlib.values() if 3 in c.dims}
    for c, _, plugin in work:
        assert plugin == stdlib.plugin_of(c.name).source
    D.run_report({"d": stdlib["distance"]}, dims=[2])  # a plain mapping: no plugin_of
    assert measured[1][0] == [(stdlib["distance"], 2, stdlib["distance"].fn.__module__)]
    other = {"d": stdlib["angle"]}
    D.run_report(other, registry=stdlib, dims=[2])  # an explicit registry wins
    assert measured[2][0] == [(stdlib["angle"], 2, stdlib.plugin_of("angle").source)]


def test_a_given_registry_is_not_replaced_by_the_mapping(stdlib, measured):
    class Other(dict):
        def plugin_of(self, name):
            return SimpleNamespace(source=f"other:{name}")

    other = Other(distance=stdlib["distance"])
    D.run_report(stdlib, registry=other, dims=[2])
    by_name = {c.name: plugin for c, _, plugin in measured[0][0]}
    assert by_name["distance"] == "other:distance"
    assert by_name["angle"] == stdlib["angle"].fn.__module__  # not in the given registry


def test_plugin_of_a_constraint(stdlib):
    distance = stdlib["distance"]
    assert D._plugin(distance, stdlib) == stdlib.plugin_of("distance").source
    assert D._plugin(distance, None) == distance.fn.__module__
    assert D._plugin(point_on_line, stdlib) == __name__  # not in the registry
    impostor = cl.constraint(arity=2, name="distance")(lambda a, b, rest: ops.norm(a - b) - rest)
    assert D._plugin(impostor, stdlib) == __name__  # the registry's 'distance' is another one


# -------------------------------------------------------------------- report_entry and fail


def test_the_skeleton(stdlib, monkeypatch):
    monkeypatch.setattr(R, "_measure", lambda entry, *a: time.sleep(0.01))
    t0 = time.perf_counter()
    e = R.report_entry(stdlib["attachment"], 3, samples=4, seed=0, plugin="here")
    elapsed = time.perf_counter() - t0
    seconds = e.pop("seconds")
    assert 0.01 <= seconds <= elapsed
    assert e == {
        "name": "attachment",
        "plugin": "here",
        "arity": 1,
        "rows": 3,
        "kind": "equality",
        "dim": 3,
        "status": "ok",
        "failure": None,
        "symbolic": {"available": False, "reason": None},
        "reference": None,
        "reference_method": None,
        "samples": 0,
        "gradient": {},
        "convergence": {},
        "degenerate": {},
        "warnings": [],
        "singularities": [],
        "findings": diagnostics.no_findings(),
        "seconds_by_phase": {},
    }
    assert R.report_entry(stdlib["distance"], 2, samples=4, seed=0)["plugin"] is None


def test_measure_gets_the_settings(stdlib, monkeypatch):
    seen = []
    monkeypatch.setattr(R, "_measure", lambda *a: seen.append(a[1:]))
    R.report_entry(stdlib["distance"], 2, samples=4, seed=7, backend="b", device="dev")
    assert seen == [(stdlib["distance"], 2, 4, 7, "b", "dev")]
    R.report_entry(stdlib["distance"], 3, samples=5, seed=1)
    assert seen[1] == (stdlib["distance"], 3, 5, 1, "numpy", None)


def _failing(monkeypatch, exc):
    def measure(entry, *a):
        entry["warnings"].append("half-way")
        entry["degenerate"] = {"coincident": {}}
        raise exc

    monkeypatch.setattr(R, "_measure", measure)


def _assert_failed_shape(e, c, d, reason):
    assert e["status"] == "failed" and e["failure"] == reason and e["warnings"] == [reason]
    assert e["degenerate"] == {}
    assert list(e["gradient"]) == list(METHODS.fd) and list(e["convergence"]) == list(METHODS.fd)
    for m in METHODS.fd:
        g = e["gradient"][m]
        assert g["available"] is False and g["reason"] == reason and g["median_error"] is None
        assert g["evaluations"] == METHODS[m].evaluations(c.arity, d)
        assert e["convergence"][m] == failed_convergence()
    assert 0 <= e["seconds"] < 5.0


@pytest.mark.parametrize(
    "exc", [ConstraintError("constraint 'distance': it broke"), NotTraceable("distance", "no"), SceneError("a scene")]
)
def test_our_errors_fail_the_entry_with_their_message(stdlib, monkeypatch, exc):
    _failing(monkeypatch, exc)
    e = R.report_entry(stdlib["distance"], 2, samples=4, seed=0)
    _assert_failed_shape(e, stdlib["distance"], 2, str(exc))


@pytest.mark.parametrize("exc", [ZeroDivisionError("surprise"), SystemExit(3), KeyError("k")])
def test_other_errors_fail_the_entry_naming_the_type(stdlib, monkeypatch, exc):
    _failing(monkeypatch, exc)
    e = R.report_entry(stdlib["angle"], 3, samples=4, seed=0)
    reason = f"constraint 'angle' (3D): measuring failed with {type(exc).__name__}: {exc}"
    _assert_failed_shape(e, stdlib["angle"], 3, reason)


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), StopMeasuring(), GeneratorExit()])
def test_stop_signals_pass_through(stdlib, monkeypatch, exc):
    _failing(monkeypatch, exc)
    with pytest.raises(type(exc)):
        R.report_entry(stdlib["distance"], 2, samples=4, seed=0)


# ----------------------------------------------------------------------------------- _Phases


def test_phases_add_up_per_name_also_when_the_block_raises():
    out = {"before": 1.0}
    phase = R._Phases(out)
    with phase("a"):
        time.sleep(0.01)
    with phase("b"):
        pass
    with pytest.raises(KeyError):
        with phase("a"):
            time.sleep(0.01)
            raise KeyError("x")
    assert list(out) == ["before", "a", "b"] and out["before"] == 1.0
    assert 0.02 <= out["a"] < 2.0 and 0 <= out["b"] < 0.01


# ---------------------------------------------------------------------------------- _measure


def test_a_measured_entry(stdlib):
    e = R.report_entry(stdlib["distance"], 2, samples=5, seed=0)
    assert e["status"] == "ok" and e["samples"] == 5
    assert e["reference"] == "symbolic (mpmath 40 digits)" and e["reference_method"] == "symbolic"
    assert list(e["seconds_by_phase"]) == [
        "sampling",
        "reference",
        "gradient",
        "isolated",
        "coupled",
        "solver cost",
        "degenerate",
        "warnings",
    ]
    assert all(0 <= t < 30 for t in e["seconds_by_phase"].values())
    assert list(e["gradient"]) == list(METHODS.fd)
    assert list(e["convergence"]) == list(METHODS.fd) + [EXACT_METHOD]
    for entry in e["convergence"].values():
        assert entry["coupled_backend"] == "numpy" and entry["solver_seconds_per_constraint_iteration"] is None
    assert set(e["degenerate"]) == {"coincident"}
    assert e["symbolic"]["available"] is True and e["symbolic"]["float64_max_error"] < 1e-12


def test_methods_are_the_available_ones_and_exact_only_with_a_reference(stdlib, cases, monkeypatch):
    # hyp: not traceable, so no exact method
    e = R.report_entry(cases.hyp, 2, samples=4, seed=0)
    assert e["status"] == "ok" and EXACT_METHOD not in e["convergence"]
    assert list(e["convergence"]) == [m for m in METHODS.fd if e["gradient"][m]["available"]]
    # a method that cannot run (complex step here) has no convergence entry; the others do
    real = R.method_error

    def method_error(c, X, params, g_ref, method):
        if method == "complex":
            return R.unavailable(method, c, X.shape[-1], "not here"), None
        return real(c, X, params, g_ref, method)

    monkeypatch.setattr(R, "method_error", method_error)
    e = R.report_entry(stdlib["distance"], 2, samples=4, seed=0)
    assert e["gradient"]["complex"]["available"] is False
    assert list(e["convergence"]) == ["forward", "central", "richardson", "extrapolated", EXACT_METHOD]


def test_the_order_of_an_entrys_warnings(stdlib, monkeypatch):
    @cl.constraint(arity=2)
    def spring(a, b, rest, stiffness):
        return stiffness * (ops.norm(a - b) - rest)

    for name in ("reference_warnings", "complex_warnings", "method_warnings", "extrapolation_warnings"):
        monkeypatch.setattr(diagnostics, name, lambda *a, _n=name: [_n])
    monkeypatch.setattr(
        diagnostics,
        "kink_warnings",
        lambda c, poses, params, symbolic, found: ["kink " + ",".join(p for p, _ in poses)],
    )
    monkeypatch.setattr(diagnostics, "translation_warnings", lambda *a: ["translation"])
    monkeypatch.setattr(diagnostics, "probe_warnings", lambda degenerate, found: ["probe " + ",".join(degenerate)])
    monkeypatch.setattr(diagnostics, "expected_singularities", lambda degenerate: ["sing"] + list(degenerate))

    def coupled(convergence, c, s, methods, seed, warnings, backend, device):
        warnings.append("coupled")

    def cost(convergence, c, s, methods, seed, warnings, backend, device):
        warnings.append("cost")

    monkeypatch.setattr(R, "_coupled", coupled)
    monkeypatch.setattr(R, "_solver_cost", cost)
    monkeypatch.setattr(R, "_rank_warnings", lambda c, d, ref, s, found: ["rank"])
    e = R.report_entry(spring, 2, samples=4, seed=0)
    assert e["status"] == "ok", e["failure"]
    note = sampling.draw_samples(spring, 2, 4, 0).notes[0]
    assert e["warnings"] == [
        note,
        "reference_warnings",
        "kink rest,perturbed",
        "complex_warnings",
        "method_warnings",
        "extrapolation_warnings",
        "translation",
        "coupled",
        "cost",
        "rank",
        "probe coincident",
    ]
    assert e["singularities"] == ["sing", "coincident"]


@cl.constraint(arity=2)
def noisy(a, b, rest):
    return ops.norm(a - b) - rest + 1e-6 * np.random.default_rng().normal(size=a.shape[:-1])


@cl.constraint(arity=2)
def pooled(a, b, rest):
    return ops.norm(a - b) - rest + 1e-3 * (a[..., 0] - a[..., 0].mean())


@cl.constraint(arity=2)
def nan_when_perturbed(a, b, rest):
    r = ops.norm(a - b) - rest
    return np.where(np.abs(r) > 1e-9, np.nan, r)


@pytest.mark.parametrize("c, words", [(noisy, "noisy"), (pooled, "pooled"), (nan_when_perturbed, "nan_when_perturbed")])
def test_the_sampled_poses_are_checked_before_anything_is_measured(c, words, monkeypatch):
    called = []
    monkeypatch.setattr(R, "compute_reference", lambda *a: called.append(a))
    e = R.report_entry(c, 2, samples=6, seed=0)
    assert e["status"] == "failed" and words in e["failure"] and called == []
    assert e["seconds_by_phase"] and list(e["seconds_by_phase"]) == ["sampling"]


# ------------------------------------------------------------------------------ _rank_warnings


@pytest.fixture(scope="module")
def line_case():
    s = sampling.draw_samples(point_on_line, 3, 8, 0)
    return s, compute_reference(point_on_line, 3, s.X, s.params)


def test_dependent_rows_are_warned_where_the_constraint_is_satisfied(line_case):
    s, ref = line_case
    [message] = R._rank_warnings(point_on_line, 3, ref, s)
    assert message.startswith(
        "constraint 'point_on_line' (3D) where it is satisfied: its 3 rows "
        "have rank 2 at 8 of 8 configurations (J W J^T is singular)"
    )


def test_the_rank_is_measured_after_the_newton_steps(line_case, monkeypatch):
    s, ref = line_case
    monkeypatch.setattr(R, "RANK_NEWTON_STEPS", 0)  # at the perturbed poses: rank 3, no message
    assert R._rank_warnings(point_on_line, 3, ref, s) == []


def test_without_the_exact_gradient_central_differences_are_used(line_case):
    s, ref = line_case
    plain = SimpleNamespace(symbolic=None)
    [message] = R._rank_warnings(point_on_line, 3, plain, s)
    assert "where it is satisfied: its 3 rows have rank 2 at 8 of 8" in message


@cl.constraint(arity=3, rows="d", dims=(3,))
def nowhere(p, a, b):
    """NaN everywhere: no pose on the way to C = 0 is finite."""
    return (p - a) * np.nan


def test_a_non_finite_value_without_the_exact_gradient_gives_no_message(line_case):
    s, _ = line_case  # evaluated unchecked: no ConstraintError, just no message
    assert R._rank_warnings(nowhere, 3, SimpleNamespace(symbolic=None), s) == []


def test_independent_rows_and_scalars_give_no_message(stdlib, monkeypatch):
    s = sampling.draw_samples(offset, 3, 6, 0)
    assert R._rank_warnings(offset, 3, SimpleNamespace(symbolic=None), s) == []
    monkeypatch.setattr(R, "fd_gradient", lambda *a: pytest.fail("a scalar constraint is not checked"))
    d = sampling.draw_samples(stdlib["distance"], 3, 4, 0)
    assert R._rank_warnings(stdlib["distance"], 3, SimpleNamespace(symbolic=None), d) == []


def test_only_poses_taken_to_c_0_are_counted(line_case):
    """|C| below 1e-9 length scales after the steps counts as satisfied."""
    s, _ = line_case
    L = sampling.length_scale(s.X)
    factors = np.array([0.5, 0.5, 0.9, 1.0, 1.01, 2.0, 10.0, 0.0])  # 1.0: not below

    class Symbolic:  # rank 1 everywhere; row 2 (no gradient) keeps its value, so X never moves
        def value_and_gradient(self, X, params):
            C = np.zeros((len(X), 3))
            C[:, 2] = factors * 1e-9 * L
            G = np.zeros((len(X), 3, 3, 3))
            G[:, 0, 0, 0] = 1.0
            return C, G

    [message] = R._rank_warnings(point_on_line, 3, SimpleNamespace(symbolic=Symbolic()), s)
    assert "its 3 rows have rank 1 at 4 of 4 configurations" in message
    # small poses: the threshold is relative to their own length scale, however small
    small = SimpleNamespace(X=s.X * 1e-3, params=s.params)
    L = sampling.length_scale(small.X)
    assert np.all(L < 0.1)
    [message] = R._rank_warnings(point_on_line, 3, SimpleNamespace(symbolic=Symbolic()), small)
    assert "its 3 rows have rank 1 at 4 of 4 configurations" in message


@pytest.mark.parametrize("small, rank", [(5e-8, 2), (0.5e-8, 1)])
def test_an_eigenvalue_counts_above_1e_8_of_the_largest(line_case, small, rank):
    s, _ = line_case

    class Symbolic:
        def value_and_gradient(self, X, params):
            G = np.zeros((len(X), 3, 3, 3))
            G[:, 0, 0, 0] = 1.0
            G[:, 1, 0, 1] = np.sqrt(small)  # J J^T has eigenvalues 1, small, 0
            return np.zeros((len(X), 3)), G

    [message] = R._rank_warnings(point_on_line, 3, SimpleNamespace(symbolic=Symbolic()), s)
    assert f"its 3 rows have rank {rank} at 8 of 8 configurations" in message


def test_a_non_finite_pose_on_the_way_gives_no_message(line_case):
    s, _ = line_case

    class Symbolic:
        def __init__(self, bad):
            self.bad, self.calls = bad, 0

        def value_and_gradient(self, X, params):
            self.calls += 1
            C = np.zeros((len(X), 3))
            G = np.zeros((len(X), 3, 3, 3))
            G[:, 0, 0, 0] = 1.0
            if self.calls == 3 and self.bad:
                (C if self.bad == "C" else G)[0].flat[0] = np.nan
            return C, G

    for bad in ("C", "G"):
        sym = Symbolic(bad)
        assert R._rank_warnings(point_on_line, 3, SimpleNamespace(symbolic=sym), s) == []
        assert sym.calls == 3  # stopped there
    sym = Symbolic(None)  # finite throughout: rank 1 of 3 at C = 0
    [message] = R._rank_warnings(point_on_line, 3, SimpleNamespace(symbolic=sym), s)
    assert sym.calls == R.RANK_NEWTON_STEPS + 1 and "rank 1 at 8 of 8" in message


# ----------------------------------------------------------------------------- _symbolic_entry


def test_the_symbolic_entry(monkeypatch):
    s = SimpleNamespace(X=np.zeros((3, 2, 2)), params={"rest": 1.0}, n=3)
    plain = SimpleNamespace(available=False, reason="why", symbolic=None)
    assert R._symbolic_entry(plain, s) == {"available": False, "reason": "why"}
    calls = []
    sym = SimpleNamespace(value_and_gradient=lambda X, params: calls.append((X, params)))
    grad = np.ones((3, 1, 2, 2))
    grad64 = grad.copy()
    grad64[1] *= 1 + 1e-10
    grad64[2] *= 1 + 4e-10
    timed = []

    def timer(fn, n):
        fn()
        timed.append(n)
        return 1.25

    monkeypatch.setattr(R, "seconds_per_gradient", timer)
    out = R._symbolic_entry(SimpleNamespace(available=True, reason=None, symbolic=sym, grad=grad, grad64=grad64), s)
    assert out["available"] is True and out["reason"] is None
    assert out["float64_median_error"] == pytest.approx(1e-10, rel=1e-4)
    assert out["float64_max_error"] == pytest.approx(4e-10, rel=1e-4)
    assert out["seconds_per_gradient"] == 1.25 and timed == [3]
    assert calls == [(s.X, s.params)]


# ------------------------------------------------------------------------- _coupled, _solver_cost


METHODS3 = ["forward", "central", "symbolic"]


def _rates(methods, backend):
    return {m: {"coupled_rate": 0.5, "coupled_history": [1.0, 0.5], "coupled_backend": backend} for m in methods}


@pytest.fixture
def rates(monkeypatch):
    calls = []

    def fake(c, s, methods, seed, backend="numpy", device=None):
        calls.append((list(methods), seed, backend, device))
        if backend == "other":
            return _rates([m for m in methods if m != "central"], backend)
        return _rates(methods, backend)

    monkeypatch.setattr(R.conv, "coupled_rates", fake)
    return calls


def _convergence():
    return {m: {"iterations": 1.0} for m in METHODS3}


def test_coupled_on_numpy(rates):
    conv, warnings = _convergence(), []
    R._coupled(conv, "c", "s", METHODS3, 4, warnings)
    assert rates == [(METHODS3, 4, "numpy", None)]
    assert warnings == []
    for m in METHODS3:
        assert conv[m] == {"iterations": 1.0, **_rates([m], "numpy")[m]}


def test_coupled_on_another_backend_falls_back_per_method(rates):
    conv, warnings = _convergence(), []
    R._coupled(conv, "c", "s", METHODS3, 4, warnings, "other", "dev")
    assert rates == [(METHODS3, 4, "other", "dev"), (["central"], 4, "numpy", None)]
    assert [conv[m]["coupled_backend"] for m in METHODS3] == ["other", "numpy", "other"]
    assert warnings == []


def test_any_backend_but_numpy_is_another_backend(rates, costs):
    """A backend whose name sorts before "numpy" (``BACKENDS`` takes any name)."""
    conv, warnings = _convergence(), []
    R._coupled(conv, "c", "s", METHODS3, 4, warnings, "alt", None)
    assert rates[0] == (METHODS3, 4, "alt", None)
    R._solver_cost(conv, "c", "s", METHODS3, 4, warnings, "alt", None)
    assert costs == [("c", "s", METHODS3, 4, "alt", None)]


def test_coupled_on_another_backend_that_runs_everything(monkeypatch):
    calls = []
    monkeypatch.setattr(
        R.conv, "coupled_rates", lambda c, s, methods, seed, **kw: calls.append(kw) or _rates(methods, "other")
    )
    conv = _convergence()
    R._coupled(conv, "c", "s", METHODS3, 4, [], "other", None)
    assert calls == [{"backend": "other", "device": None}]  # nothing left for numpy


def test_an_untraceable_constraint_is_coupled_on_numpy_with_a_warning(monkeypatch):
    calls = []

    def fake(c, s, methods, seed, backend="numpy", device=None):
        calls.append(backend)
        if backend != "numpy":
            raise NotTraceable("c", "a Python branch")
        return _rates(methods, backend)

    monkeypatch.setattr(R.conv, "coupled_rates", fake)
    conv, warnings = _convergence(), ["earlier"]
    R._coupled(conv, "c", "s", METHODS3, 0, warnings, "warp", None)
    assert calls == ["warp", "numpy"]
    assert warnings == [
        "earlier",
        "coupled system measured on the numpy backend: the warp backend cannot run it (a Python branch)",
    ]
    assert all(conv[m]["coupled_backend"] == "numpy" for m in METHODS3)


@pytest.mark.parametrize("exc", [ValueError("glued scene refused"), ConstraintError("it raised")])
@pytest.mark.parametrize("backend", ["numpy", "other"])
def test_a_refused_coupled_scene_is_a_warning(monkeypatch, exc, backend):
    def fake(*a, **kw):
        raise exc

    monkeypatch.setattr(R.conv, "coupled_rates", fake)
    conv, warnings = _convergence(), []
    R._coupled(conv, "c", "s", METHODS3, 0, warnings, backend, None)
    assert warnings == [f"coupled system not measured: {exc}"]
    for m in METHODS3:
        assert conv[m] == {
            "iterations": 1.0,
            "coupled_rate": None,
            "coupled_at_noise_floor": False,
            "coupled_history": [],
            "coupled_infinite": False,
            "coupled_nonfinite": None,
            "coupled_backend": None,
        }


def test_a_numpy_failure_after_the_other_backend_is_a_warning(monkeypatch):
    def fake(c, s, methods, seed, backend="numpy", device=None):
        if backend == "numpy":
            raise ValueError("no")
        return _rates(methods[:1], backend)

    monkeypatch.setattr(R.conv, "coupled_rates", fake)
    conv, warnings = _convergence(), []
    R._coupled(conv, "c", "s", METHODS3, 0, warnings, "other", None)
    assert warnings == ["coupled system not measured: no"]
    assert all(conv[m]["coupled_rate"] is None for m in METHODS3)


def test_other_errors_of_the_coupled_run_propagate(monkeypatch):
    def fake(*a, **kw):
        raise TypeError("a bug")

    monkeypatch.setattr(R.conv, "coupled_rates", fake)
    with pytest.raises(TypeError):
        R._coupled(_convergence(), "c", "s", METHODS3, 0, [], "numpy", None)


@pytest.fixture
def costs(monkeypatch):
    calls = []

    def fake(c, s, methods, seed, *, backend, device=None):
        calls.append((c, s, list(methods), seed, backend, device))
        return {m: 1e-8 for m in methods if m != "forward"}

    monkeypatch.setattr(R, "solver_cost", fake)
    return calls


def test_no_solver_cost_on_numpy(costs):
    conv, warnings = _convergence(), []
    R._solver_cost(conv, "c", "s", METHODS3, 0, warnings, "numpy", None)
    assert costs == [] and warnings == []
    assert all(conv[m] == {"iterations": 1.0, "solver_seconds_per_constraint_iteration": None} for m in METHODS3)


def test_solver_cost_on_another_backend(costs):
    conv, warnings = _convergence(), []
    R._solver_cost(conv, "c", "s", METHODS3, 9, warnings, "other", "dev")
    assert costs == [("c", "s", METHODS3, 9, "other", "dev")] and warnings == []
    assert [conv[m]["solver_seconds_per_constraint_iteration"] for m in METHODS3] == [None, 1e-8, 1e-8]


@pytest.mark.parametrize(
    "exc, warned",
    [
        (NotTraceable("c", "a branch"), []),  # the coupled run said so already
        (ValueError("bad"), ["solver cost on the other backend not measured: bad"]),
        (ConstraintError("raised"), ["solver cost on the other backend not measured: raised"]),
    ],
)
def test_solver_cost_failures(monkeypatch, exc, warned):
    def fake(*a, **kw):
        raise exc

    monkeypatch.setattr(R, "solver_cost", fake)
    conv, warnings = _convergence(), []
    R._solver_cost(conv, "c", "s", METHODS3, 0, warnings, "other", None)
    assert warnings == warned
    assert all(conv[m]["solver_seconds_per_constraint_iteration"] is None for m in METHODS3)


# ------------------------------------------------------------------- _formula_singular, _degenerate


@pytest.fixture(scope="module")
def angle_samples(stdlib):
    return sampling.draw_samples(stdlib["angle"], 2, 10, 0)


class FixedGradient:
    """A stand-in for the traced exact gradient: returns ``g`` (or raises ``exc``)."""

    def __init__(self, g=None, exc=None):
        self.g, self.exc, self.seen = g, exc, []

    def value_and_gradient(self, X, params):
        self.seen.append((X, params))
        if self.exc is not None:
            raise self.exc
        return None, self.g


def test_formula_singular(angle_samples):
    s = angle_samples
    g = np.ones((8, 1, 3, 2))
    assert R._formula_singular(SimpleNamespace(symbolic=None), "coincident", s, 0, "angle", g) is None
    for exc in (ZeroDivisionError("x"), FloatingPointError("x"), ValueError("x")):
        assert (
            R._formula_singular(SimpleNamespace(symbolic=FixedGradient(exc=exc)), "coincident", s, 0, "angle", g)
            is True
        )
    bad = g.copy()
    bad[3, 0, 1, 1] = np.inf
    assert R._formula_singular(SimpleNamespace(symbolic=FixedGradient(bad)), "coincident", s, 0, "angle", g) is True
    same = FixedGradient(g.copy())
    assert R._formula_singular(SimpleNamespace(symbolic=same), "near-collinear", s, 3, "angle", g) is False
    X0, params = sampling.degenerate_probe("near-collinear", s, 3, "angle", offset=0.0)
    [(X, p)] = same.seen
    np.testing.assert_array_equal(X, X0)  # the singular pose itself
    np.testing.assert_array_equal(p["rest"], params["rest"])
    # the median relative change against the tolerance (0.001), strictly above
    for change, singular in [(0.5e-3, False), (2e-3, True)]:
        moved = g * (1 + change)
        assert (
            R._formula_singular(SimpleNamespace(symbolic=FixedGradient(moved)), "coincident", s, 0, "angle", g)
            is singular
        )
    at = np.zeros_like(g)
    at[:, 0, 0, 0] = 1000.0
    exactly = at.copy()
    exactly[:, 0, 0, 0] = 1001.0  # a relative change of exactly 1 / 1000 = PROBE_TOLERANCE
    assert (
        R._formula_singular(SimpleNamespace(symbolic=FixedGradient(exactly)), "coincident", s, 0, "angle", at) is False
    )
    probe_nan = np.full_like(g, np.nan)  # nothing to compare: no finite change
    assert (
        R._formula_singular(SimpleNamespace(symbolic=FixedGradient(g)), "coincident", s, 0, "angle", probe_nan) is True
    )


def test_other_errors_of_the_exact_gradient_propagate(angle_samples):
    with pytest.raises(TypeError):
        R._formula_singular(
            SimpleNamespace(symbolic=FixedGradient(exc=TypeError("bug"))),
            "coincident",
            angle_samples,
            0,
            "angle",
            np.ones((8, 1, 3, 2)),
        )


def test_a_probe_whose_reference_fails_says_so_and_the_next_is_measured(stdlib, angle_samples):
    calls = []

    def evaluate(c, X, params):
        calls.append(len(X))
        if len(calls) == 1:
            raise ValueError("singular")
        return np.ones((len(X), 1, 3, 2))

    ref = SimpleNamespace(evaluate=evaluate, symbolic=None)
    out = R._degenerate(stdlib["angle"], angle_samples, ref, 0)
    assert list(out) == ["coincident", "near-collinear"]
    assert out["coincident"] == {
        "samples": 8,
        "reference_nonfinite": None,
        "nonfinite": {},
        "gradient": {},
        "error": "the reference cannot be evaluated: ValueError: singular",
    }
    assert out["near-collinear"]["error"] is None and out["near-collinear"]["formula_singular"] is None
    assert calls == [8, 8]


def test_a_probe_per_kind_with_every_method_that_runs(stdlib, angle_samples, monkeypatch):
    c = stdlib["angle"]
    s = angle_samples
    ref = compute_reference(c, 2, s.X, s.params)
    real = R.fd_gradient

    def fd(c, X, params, method):
        if method == "forward":
            raise ConstraintError("forward cannot")
        g = real(c, X, params, method)
        if method == "central":
            g = g.copy()
            g[0, 0, 0, 0] = np.nan
        return g

    monkeypatch.setattr(R, "fd_gradient", fd)
    out = R._degenerate(c, s, ref, 0)
    assert list(out) == sampling.degenerate_kinds(3, 2)
    for kind, probe in out.items():
        X, params = sampling.degenerate_probe(kind, s, 0, "angle")
        g_ref = ref.evaluate(c, X, params)
        assert probe["samples"] == 8 and probe["error"] is None
        assert probe["reference_nonfinite"] == int(np.sum(~np.isfinite(g_ref))) == 0
        assert probe["formula_singular"] is True
        assert list(probe["gradient"]) == [m for m in METHODS.fd if m != "forward"]
        from constraint_lab.harness.metrics import finite_max, finite_median, nonfinite_count, relative_errors

        assert probe["nonfinite"] == {m: nonfinite_count(fd(c, X, params, m)) for m in METHODS.fd if m != "forward"}
        assert probe["nonfinite"]["central"] >= 1

        err = relative_errors(real(c, X, params, "richardson"), g_ref)
        assert probe["gradient"]["richardson"] == {"median_error": finite_median(err), "max_error": finite_max(err)}


def test_the_kinds_are_those_of_the_arity_and_dimension(stdlib):
    c = stdlib["dihedral"]  # 4 points in 3-D: every kind
    s = sampling.draw_samples(c, 3, 4, 0)

    def evaluate(c, X, params):
        raise ArithmeticError("no")

    out = R._degenerate(c, s, SimpleNamespace(evaluate=evaluate), 0)
    assert list(out) == ["coincident", "near-collinear", "near-flat"]
    assert all(p["samples"] == 4 and "ArithmeticError: no" in p["error"] for p in out.values())


def test_no_probes_for_one_point(stdlib):
    c = stdlib["attachment"]
    s = sampling.draw_samples(c, 3, 4, 0)
    assert R._degenerate(c, s, SimpleNamespace(evaluate=lambda *a: pytest.fail("evaluated")), 0) == {}
