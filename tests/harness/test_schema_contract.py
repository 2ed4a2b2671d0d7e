"""The report schema against its module docstring and docs/report.md ("the keys marked
``Contract[...]`` there are the contract: ..."): which keys are the contract, every key in
definition order, the required keys, the version, a failed convergence entry."""

from __future__ import annotations

import json
from typing import TypedDict

from constraint_lab.harness import schema

# docs/report.md, the JSON contract, key by key
DOCUMENT = ("schema_version", "constraint_lab", "settings", "constraints")
ENTRY = (
    "name",
    "plugin",
    "arity",
    "rows",
    "kind",
    "dim",
    "status",
    "failure",
    "symbolic",
    "reference",
    "reference_method",
    "gradient",
    "convergence",
    "degenerate",
    "warnings",
    "findings",
)
FINDINGS = (
    "reference",
    "piecewise",
    "kinks",
    "branch_cuts",
    "nonanalytic",
    "extrapolation",
    "expected_singularities",
    "singular_configurations",
    "conditioning_growth",
    "rank_deficient",
)
SYMBOLIC = ("available", "reason")
GRADIENT = (
    "step",
    "median_error",
    "max_error",
    "best_step",
    "best_error",
    "order",
    "evaluations",
    "seconds_per_gradient",
    "sweep",
)
CONVERGENCE = ("iterations", "converged", "order", "final_residual", "coupled_rate", "coupled_at_noise_floor")


def test_contract_keys_are_the_documented_ones_in_order():
    assert schema.contract_keys(schema.Document) == DOCUMENT
    assert schema.contract_keys(schema.Entry) == ENTRY
    assert schema.contract_keys(schema.SymbolicInfo) == SYMBOLIC
    assert schema.contract_keys(schema.GradientEntry) == GRADIENT
    assert schema.contract_keys(schema.ConvergenceEntry) == CONVERGENCE
    assert schema.contract_keys(schema.Findings) == FINDINGS
    assert schema.contract_keys(schema.Probe) == ()
    assert schema.contract_keys(schema.Settings) == ()


def test_keys_are_every_key_in_definition_order():
    assert schema.keys(schema.Document) == (
        "schema_version",
        "constraint_lab",
        "settings",
        "harness",
        "seconds",
        "constraints",
    )
    assert schema.keys(schema.SweepPoint) == ("step", "median_error")
    assert schema.keys(schema.SymbolicInfo) == (
        "available",
        "reason",
        "float64_median_error",
        "float64_max_error",
        "seconds_per_gradient",
    )
    assert schema.keys(schema.Settings) == ("samples", "seed", "dims", "backend", "device")
    # the contract keys are among them, in the same order
    for td in (schema.Document, schema.Entry, schema.SymbolicInfo, schema.GradientEntry, schema.ConvergenceEntry):
        every = schema.keys(td)
        assert [k for k in every if k in schema.contract_keys(td)] == list(schema.contract_keys(td))


def test_contract_marks_only_keys_annotated_with_the_contract_tag():
    class Local(TypedDict):
        plain: int
        tagged: schema.Contract[int | None]
        other: "schema.Annotated[int, 'not the contract']"

    assert schema.keys(Local) == ("plain", "tagged", "other")
    assert schema.contract_keys(Local) == ("tagged",)
    assert schema.CONTRACT == "contract"


def test_required_keys_leave_out_the_not_required_ones():
    assert schema.required_keys(schema.SymbolicInfo) == frozenset({"available", "reason"})
    assert schema.required_keys(schema.Probe) == frozenset(schema.keys(schema.Probe)) - {
        "formula_singular",
        "flagged",
        "jumps",
    }
    assert schema.required_keys(schema.Entry) == frozenset(schema.keys(schema.Entry))
    assert isinstance(schema.required_keys(schema.Document), frozenset)


def test_schema_version_is_2():
    assert schema.SCHEMA_VERSION == 2 and isinstance(schema.SCHEMA_VERSION, int)


def test_a_failed_convergence_entry_has_every_key_and_no_metric():
    entry = schema.failed_convergence()
    assert tuple(entry) == schema.keys(schema.ConvergenceEntry)
    assert entry == {
        "iterations": None,
        "converged": None,
        "order": None,
        "final_residual": None,
        "final_residual_infinite": False,
        "nonfinite": None,
        "history": [],
        "coupled_rate": None,
        "coupled_at_noise_floor": False,
        "coupled_history": [],
        "coupled_infinite": False,
        "coupled_nonfinite": None,
        "coupled_backend": None,
        "solver_seconds_per_constraint_iteration": None,
    }
    json.dumps(entry)  # plain JSON data
    again = schema.failed_convergence()
    assert again == entry and again is not entry and again["history"] is not entry["history"]
    assert again["coupled_history"] is not entry["coupled_history"]
