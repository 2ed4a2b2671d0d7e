"""When a comparison advises re-baselining, and what counts as a changed reference (the truth
the errors are measured against): the state logic of ``regression/compare.py`` case by case."""

from __future__ import annotations

import pytest

from constraint_lab.regression.compare import Comparison, Finding, _reference_changed, failed_finding


def gain(regressed=False, improved=True):
    return Finding("spring", 2, "gradient.central.median_error", 1e-8, 1e-10, "<= 1e-07", regressed, improved)


@pytest.mark.parametrize(
    "base,now,changed",
    [
        ({"symbolic": True}, {"symbolic": True}, False),
        ({"symbolic": True}, {"symbolic": False}, True),  # the exact gradient lost
        ({"symbolic": False}, {"symbolic": True}, True),  # ... or gained
        ({"symbolic": True, "status": "failed"}, {"symbolic": False}, False),  # a failed entry has no reference
        ({"symbolic": True}, {"symbolic": False, "status": "failed"}, False),
        ({"reference_method": "complex"}, {"reference_method": "richardson"}, True),
        ({"reference_method": "complex"}, {"reference_method": "complex"}, False),
        # no method on one side: the label decides
        ({"reference": "exact"}, {"reference_method": "complex", "reference": "complex step"}, True),
        ({"reference": "exact"}, {"reference": "exact"}, False),
        ({"reference_method": "complex", "reference": "a"}, {"reference_method": "complex", "reference": "b"}, False),
        ({}, {"reference_method": "complex"}, False),  # nothing to compare with
    ],
)
def test_reference_changed(base, now, changed):
    assert _reference_changed(base, now) is changed


def test_advise_rebaseline_only_for_a_clean_gain():
    assert Comparison(findings=[gain()]).advise_rebaseline
    assert not Comparison(findings=[gain(improved=False)]).advise_rebaseline
    # a gain with a regression elsewhere
    assert not Comparison(findings=[gain(), gain(regressed=True, improved=False)]).advise_rebaseline
    # a gain with a baseline entry whose constraint is gone
    assert not Comparison(findings=[gain()], unused=[("rod", 3)]).advise_rebaseline
    # a gain measured against another reference is no gain
    assert not Comparison(findings=[gain()], reference_changed=[("spring", 2, "exact", "complex")]).advise_rebaseline


def test_a_failed_entry_is_a_regression_never_an_improvement():
    f = failed_finding("spring", 2, {"failure": "it raised"})
    assert f.regressed and not f.improved and f.note == "it raised"
    assert Finding("a", 2, "m", 1, 1, "<= 1", False).improved is False


def test_findings_are_values():
    f = gain()
    with pytest.raises(AttributeError):
        f.regressed = True
