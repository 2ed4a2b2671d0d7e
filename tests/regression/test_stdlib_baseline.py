"""Our own CI: the standard library must stay as accurate as tests/baselines/stdlib.json says.

A change that makes any shipped constraint less accurate (a step rule, a sampler, the solver,
the harness, a constraint's formula) fails here with the diff table.  If the change is meant,
regenerate the baseline from the repository root and commit it with the change:

    constraint-lab --no-entry-points baseline tests/baselines/stdlib.json
"""

from __future__ import annotations

from pathlib import Path

from constraint_lab.regression import baseline as bl
from constraint_lab.regression import render
from constraint_lab.regression.check import run_check

BASELINE = Path(__file__).resolve().parents[1] / "baselines" / "stdlib.json"
REGENERATE = "constraint-lab --no-entry-points baseline tests/baselines/stdlib.json"


def test_standard_library_holds_its_baseline(stdlib):
    baseline = bl.read(BASELINE)
    result = run_check(baseline, list(stdlib.values()), registry=stdlib)
    assert result.ok(strict=True), (
        f"\n{render.text(result)}\nIf this change is meant, regenerate the baseline from the "
        f"repository root: {REGENERATE}"
    )
    # every shipped constraint in every declared dimension is held to it
    assert sorted(result.compared) == sorted((c.name, d) for c in stdlib.values() for d in c.dims)


def test_baseline_file_is_what_the_baseline_command_writes():
    text = BASELINE.read_text(encoding="utf-8")
    assert bl.loads(text, str(BASELINE)).dumps() == text
