"""The contract of ``regression/baseline.py`` at its edges (module docstring, docs/ci.md,
docs/errors.md): the bounds of every setting and limit, accepted at the limit and refused one
past it; what a baseline keeps from a report; strict types with the kind named; and a file
swapped for a FIFO between the check and the open."""

from __future__ import annotations

import copy
import json
import os
import stat
import threading

import pytest

from constraint_lab.harness.run import MAX_SAMPLES, MAX_SEED
from constraint_lab.regression import baseline as bl


@pytest.fixture
def valid(make_report) -> dict:
    return json.loads(bl.from_report(make_report()).dumps())


def _loads(data) -> bl.Baseline:
    return bl.loads(data if isinstance(data, str) else json.dumps(data), where="b.json")


def _refused(data, words: str) -> str:
    with pytest.raises(bl.BaselineError) as info:
        _loads(data)
    message = str(info.value)
    assert message.startswith("baseline b.json is not a valid constraint_lab baseline: "), message
    assert words in message, message
    assert info.value.path == "b.json"
    return message


def _with(data: dict, path: tuple, value) -> dict:
    out = copy.deepcopy(data)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


def _entry(data: dict) -> dict:
    return data["constraints"]["spring"]["dims"]["2"]


# -- settings: the bounds of --samples, --seed and --dims ------------------------------------


@pytest.mark.parametrize(
    "key, good, bad",
    [
        ("samples", [1, 2, MAX_SAMPLES], [0, -1, MAX_SAMPLES + 1, True, 2.0, None, "8"]),
        ("seed", [0, 1, MAX_SEED], [-1, MAX_SEED + 1, False, 0.0, None, "0"]),
        ("dims", [None, [2], [3], [2, 3], [3, 2]], [[], [1], [4], [2, 2], [2.0], [True], 2, "2", {}]),
    ],
)
def test_settings_at_and_past_their_bounds(valid, key, good, bad):
    for value in good:
        b = _loads(_with(valid, ("settings", key), value))
        assert b.settings[key] == value
        assert set(b.settings) == {"samples", "seed", "dims"}
    for value in bad:
        _refused(_with(valid, ("settings", key), value), f"settings.{key} must be")


def test_settings_must_be_an_object(valid):
    _refused(_with(valid, ("settings",), [8, 0]), "'settings' is missing or not an object")


# -- integers and floats the parser refuses -----------------------------------------------


@pytest.mark.parametrize("digits", [bl.MAX_INT_DIGITS - 1, bl.MAX_INT_DIGITS])
def test_the_longest_integer_accepted(valid, digits):
    for sign in ("", "-"):
        literal = sign + "9" * digits
        text = json.dumps(valid).replace('"metadata": {', '"metadata": {"n": ' + literal + ", ", 1)
        assert _loads(text).metadata["n"] == int(literal)


def test_one_digit_more_is_refused(valid):
    assert bl.MAX_INT_DIGITS == 20  # 2**63 has 19 digits
    for sign in ("", "-"):
        literal = sign + "1" + "0" * bl.MAX_INT_DIGITS
        text = json.dumps(valid).replace('"metadata": {', '"metadata": {"n": ' + literal + ", ", 1)
        _refused(text, f"an integer of {bl.MAX_INT_DIGITS + 1} digits is too large")


@pytest.mark.parametrize(
    "literal, ok",
    [
        ("1.7976931348623157e308", True),
        ("-1.7976931348623157e308", True),
        ("1e308", True),
        ("1e309", False),
        ("-1e309", False),
        ("5e-324", True),
        ("1e-400", True),
    ],
)
def test_floats_up_to_the_largest_finite(valid, literal, ok):
    text = json.dumps(valid).replace('"metadata": {', '"metadata": {"x": ' + literal + ", ", 1)
    if ok:
        assert _loads(text).metadata["x"] == float(literal)
    else:
        _refused(text, f"the number '{literal}' is outside floating-point range")


def test_nan_and_infinity_literals_name_themselves(valid):
    for literal in ("NaN", "Infinity", "-Infinity"):
        text = json.dumps(valid).replace('"metadata": {', '"metadata": {"x": ' + literal + ", ", 1)
        _refused(text, f"{literal} is not valid JSON (the baseline writer stores missing values as null)")


def test_a_duplicate_key_anywhere_is_refused(valid):
    text = json.dumps(valid).replace('"settings": {', '"settings": {"seed": 3, ', 1)
    _refused(text, "the key 'seed' appears twice in one object")


def test_the_json_error_names_line_and_column():
    with pytest.raises(bl.BaselineError) as info:
        bl.loads('{\n  "a": 1,\n  oops\n}', where="b.json")
    assert str(info.value).startswith("baseline b.json is not valid JSON: ")
    assert "at line 3 column 3" in str(info.value)


def test_loads_names_its_text_by_default_and_records_where():
    with pytest.raises(bl.BaselineError) as info:
        bl.loads("[]")
    assert str(info.value).startswith("baseline <baseline> is not a valid constraint_lab baseline: ")
    assert info.value.path == "<baseline>"


def test_a_loaded_baseline_knows_where_it_came_from(valid, tmp_path):
    assert _loads(valid).path == "b.json"
    p = tmp_path / "x.json"
    p.write_text(json.dumps(valid))
    assert bl.read(p).path == str(p)
    assert bl.BaselineError("m").path is None and bl.BaselineError("m", path=p).path == str(p)


# -- lone surrogates anywhere -------------------------------------------------------------


@pytest.mark.parametrize(
    "inject", ['"\\udc80": 1', '"k": "a\\ud800b"', '"l": [[["\\udfff"]]]'], ids=["key", "value", "deep list"]
)
def test_a_lone_surrogate_anywhere_is_refused(valid, inject):
    text = json.dumps(valid).replace('"metadata": {', '"metadata": {' + inject + ", ", 1)
    _refused(text, "holds a lone surrogate, not text")


# -- top level, metadata, tolerances, constraints -----------------------------------------


def test_schema_and_version(valid):
    _refused(_with(valid, ("schema",), None), "'schema' is None, expected 'constraint_lab.baseline'")
    for version in (0, 3, "1", "2", None):
        _refused(
            _with(valid, ("schema_version",), version),
            "is not supported (this constraint_lab reads versions 1 and 2, an integer)",
        )
    no_version = {k: v for k, v in valid.items() if k != "schema_version"}
    _refused(no_version, "schema_version None is not supported")


@pytest.mark.parametrize("value, kind", [([1], "a list"), ({"a": 1}, "an object")])
def test_metadata_holds_flat_scalars_only(valid, value, kind):
    _refused(_with(valid, ("metadata", "k"), value), f"metadata.'k' must be a string, number or null, got {kind}")


def test_metadata_scalars_and_no_metadata_are_fine(valid):
    b = _loads(_with(valid, ("metadata",), {"a": "x", "b": 1, "c": 1.5, "d": None, "e": True}))
    assert b.metadata == {"a": "x", "b": 1, "c": 1.5, "d": None, "e": True}
    assert _loads({k: v for k, v in valid.items() if k != "metadata"}).metadata == {}
    _refused(_with(valid, ("metadata",), [1]), "'metadata' is not an object")
    _refused(_with(valid, ("metadata",), "x"), "'metadata' is not an object")


def test_no_tolerance_table_is_the_default_one(valid):
    b = _loads({k: v for k, v in valid.items() if k != "tolerances"})
    assert b.tolerances == bl.tol.default_table()
    assert b.settings == valid["settings"] and b.constraints == valid["constraints"]


def test_constraints_must_be_an_object_of_named_specs(valid):
    _refused({k: v for k, v in valid.items() if k != "constraints"}, "'constraints' is missing or not an object")
    spec = valid["constraints"]["spring"]
    _refused(_with(valid, ("constraints",), {"bad name": spec}), "constraint name ")
    _refused(
        _with(valid, ("constraints", "spring"), [spec]), "constraint 'spring' must be an object with a 'dims' object"
    )
    _refused(_with(valid, ("constraints", "spring"), {"tolerances": {}}), "must be an object with a 'dims' object")
    _refused(_with(valid, ("constraints", "spring", "dims"), []), "must be an object with a 'dims' object")
    _refused(_with(valid, ("constraints", "spring", "tolerances"), {"nope": {}}), "constraint 'spring' tolerances")
    b = _loads(_with(valid, ("constraints", "spring", "tolerances"), {"max_error": {"factor": 100}}))
    assert b.tolerance("spring", "gradient.central.max_error").factor == 100
    assert b.tolerance("other", "gradient.central.max_error").factor == 10.0


@pytest.mark.parametrize(
    "key, ok",
    [
        ("1", True),
        ("2", True),
        ("9", True),
        ("10", True),
        ("999", True),
        ("1000", False),
        ("0", False),
        ("02", False),
        ("", False),
        ("2 ", False),
        ("-2", False),
        ("+2", False),
    ],
)
def test_dimension_keys(valid, key, ok):
    entry = _entry(valid)
    data = _with(valid, ("constraints", "spring", "dims"), {key: entry})
    if ok:
        assert _loads(data).entry("spring", int(key)) == entry
    else:
        _refused(data, "is not a positive integer written in ASCII digits")


def test_entries_are_sorted_by_name_then_numerically_by_dimension(valid):
    entry = _entry(valid)
    data = _with(
        valid,
        ("constraints",),
        {
            "zeta": {"dims": {"3": entry}},
            "spring": {"dims": {"10": entry, "9": entry, "2": entry}},
        },
    )
    b = _loads(data)
    assert [(n, d) for n, d, _ in b.entries()] == [("spring", 2), ("spring", 9), ("spring", 10), ("zeta", 3)]
    assert b.entry("spring", 4) is None and b.entry("nobody", 2) is None


# -- entries --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "value, kind",
    [([], "a list"), ("ok", "a string"), (True, "a boolean"), (None, "null"), (3, "a number"), (1.5, "a number")],
)
def test_an_entry_that_is_not_an_object_names_its_kind(valid, value, kind):
    _refused(
        _with(valid, ("constraints", "spring", "dims", "2"), value),
        f"constraint 'spring' dim 2 is {kind}, not an object",
    )


@pytest.mark.parametrize(
    "value, kind", [("x", "a string"), (True, "a boolean"), ([1], "a list"), ({"a": 1}, "an object")]
)
def test_a_metric_must_be_a_number_or_null(valid, value, kind):
    _refused(
        _with(valid, ("constraints", "spring", "dims", "2", "gradient", "central", "order"), value),
        f"gradient.central.order must be a number or null, got {kind}",
    )


def test_numbers_of_both_kinds_and_null_are_metrics(valid):
    data = _with(valid, ("constraints", "spring", "dims", "2", "gradient", "central", "order"), 2)
    data = _with(data, ("constraints", "spring", "dims", "2", "gradient", "central", "median_error"), None)
    assert _loads(data).entry("spring", 2)["gradient"]["central"]["order"] == 2


def test_sections_and_methods_must_be_objects(valid):
    _refused(_with(valid, ("constraints", "spring", "dims", "2", "gradient"), []), "'gradient' is not an object")
    _refused(_with(valid, ("constraints", "spring", "dims", "2", "convergence"), 1), "'convergence' is not an object")
    _refused(
        _with(valid, ("constraints", "spring", "dims", "2", "gradient", "central"), [1]),
        "gradient.central is not an object",
    )
    _refused(
        _with(valid, ("constraints", "spring", "dims", "2", "gradient", "symbolic"), {"order": 2.0}),
        "unknown key 'symbolic'",
    )  # no FD method: the exact gradient has no gradient error
    ok = _with(valid, ("constraints", "spring", "dims", "2", "convergence", "symbolic"), {"iterations": 3})
    assert _loads(ok)


def test_one_compared_metric_per_section_is_enough(valid):
    entry = {
        "status": "ok",
        "gradient": {"central": {"median_error": None, "order": 2.0}},
        "convergence": {"forward": {"iterations": 0}},
    }
    assert _loads(_with(valid, ("constraints", "spring", "dims", "2"), entry))
    for section in ("gradient", "convergence"):
        emptied = copy.deepcopy(entry)
        for metrics in emptied[section].values():
            for k in metrics:
                metrics[k] = None
        _refused(
            _with(valid, ("constraints", "spring", "dims", "2"), emptied),
            f'has status "ok" but no {section} metric to compare',
        )
    _refused(
        _with(valid, ("constraints", "spring", "dims", "2"), {"status": "ok"}),
        "but no gradient or convergence metric to compare",
    )


def test_a_failed_entry_needs_no_metric(valid):
    entry = {"status": "failed", "failure": "it raised", "symbolic": False, "reference": None}
    b = _loads(_with(valid, ("constraints", "spring", "dims", "2"), entry))
    assert b.entry("spring", 2) == entry
    assert _loads(_with(valid, ("constraints", "spring", "dims", "2"), {"status": "failed"}))


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("status", None, 'status must be "ok" or "failed", got None'),
        ("status", "OK", "got 'OK'"),
        ("symbolic", None, "symbolic must be true or false"),
        ("symbolic", "true", "symbolic must be true or false"),
        ("reference", ["x"], "reference must be a string or null, got a list"),
        ("failure", 1, "failure must be a string or null, got a number"),
        ("failure", {}, "failure must be a string or null, got an object"),
    ],
)
def test_entry_fields_are_strictly_typed(valid, key, value, words):
    _refused(_with(valid, ("constraints", "spring", "dims", "2", key), value), words)


def test_entry_fields_that_may_be_left_out_or_null(valid):
    entry = _entry(valid)
    for key in ("symbolic", "reference", "failure"):
        trimmed = {k: v for k, v in entry.items() if k != key}
        assert _loads(_with(valid, ("constraints", "spring", "dims", "2"), trimmed))
    assert _loads(_with(valid, ("constraints", "spring", "dims", "2", "reference"), None))
    assert _loads(_with(valid, ("constraints", "spring", "dims", "2", "failure"), "why"))


def test_unknown_keys_list_the_known_ones(valid):
    message = _refused(_with(valid, ("settings", "sample"), 1), "'settings' has unknown key 'sample'")
    assert message.endswith("(known: samples, seed, dims)")
    message = _refused(_with(valid, ("constraints", "spring", "dim"), {}), "constraint 'spring' has unknown key 'dim'")
    assert message.endswith("(known: dims, tolerances)")
    message = _refused(_with(valid, ("extra",), 1), "the top level has unknown key 'extra'")
    assert message.endswith("(known: schema, schema_version, metadata, plugins, settings, tolerances, constraints)")


# -- what a baseline keeps from a report ------------------------------------------------------


def test_entry_of_keeps_state_and_known_metrics_only(make_entry):
    result = make_entry()
    result["gradient"]["central"]["not_a_metric"] = 1.0
    result["gradient"]["a_junk"] = "not a mapping"  # sorts first: the methods after it are kept
    result["convergence"]["richardson"] = {"seconds": 1.0}  # nothing baselined: dropped
    e = bl.entry_of(result)
    assert list(e) == ["status", "symbolic", "reference", "findings", "gradient", "convergence"]
    assert "not_a_metric" not in e["gradient"]["central"] and "a_junk" not in e["gradient"]
    assert list(e["gradient"]) == ["central", "complex", "forward", "richardson"]
    assert "richardson" not in e["convergence"] and list(e["gradient"]) == sorted(e["gradient"])
    assert e["reference"] == "symbolic (mpmath 40 digits)"


def test_entry_of_defaults_and_failures(make_entry):
    bare = bl.entry_of({"name": "x", "dim": 2})
    assert bare == {"status": "ok", "symbolic": False, "reference": None}
    failed = bl.entry_of(make_entry(status="failed", symbolic=False))
    assert failed == {
        "status": "failed",
        "symbolic": False,
        "reference": "symbolic (mpmath 40 digits)",
        "failure": "it raised",
    }
    assert bl.entry_of({"symbolic": None, "gradient": None, "convergence": {}})["symbolic"] is False


def test_entry_of_turns_numpy_scalars_into_python_numbers(make_entry):
    import numpy as np

    result = make_entry()
    result["gradient"]["central"]["order"] = np.float64(2.0)
    result["gradient"]["central"]["evaluations"] = np.int64(9)
    e = bl.entry_of(result)["gradient"]["central"]
    assert type(e["order"]) is float and type(e["evaluations"]) is int


def test_from_report_settings_metadata_and_carry_over(make_entry, make_report):
    report = make_report(make_entry("spring", 2), make_entry("spring", 3), samples=5, seed=3)
    report["settings"]["extra"] = 1
    report["schema_version"] = 7
    b = bl.from_report(report)
    assert b.settings == {"samples": 5, "seed": 3, "dims": None}
    assert b.metadata["report_schema_version"] == 7 and b.tolerances == bl.tol.default_table()
    assert set(b.constraints) == {"spring"} and set(b.constraints["spring"]["dims"]) == {"2", "3"}
    assert "tolerances" not in b.constraints["spring"]

    previous = bl.from_report(make_report(make_entry("spring", 2), make_entry("other", 2)))
    previous.tolerances = {**previous.tolerances, "max_error": {"factor": 50.0}}
    previous.constraints["spring"]["tolerances"] = {"order": {"slack": 1.0}}
    previous.constraints["other"]["tolerances"] = {"order": {"slack": 2.0}}
    again = bl.from_report(make_report(make_entry("spring", 2)), previous=previous)
    assert set(again.constraints) == {"spring"}
    assert again.constraints["spring"]["tolerances"] == {"order": {"slack": 1.0}}
    assert again.tolerances["max_error"] == {"factor": 50.0}
    assert again.tolerances is not previous.tolerances
    kept = bl.from_report(make_report(make_entry("spring", 2)), previous=previous, keep_unselected=True)
    assert set(kept.constraints) == {"spring", "other"}
    assert kept.constraints["other"] == previous.constraints["other"]
    assert kept.constraints["other"] is not previous.constraints["other"]  # a copy
    assert set(bl.from_report(make_report(make_entry("spring", 2)), keep_unselected=True).constraints) == {"spring"}


def test_from_report_with_no_settings():
    b = bl.from_report({"constraints": []})
    assert b.settings == {"samples": None, "seed": None, "dims": None} and b.constraints == {}
    assert b.metadata["report_schema_version"] is None


def test_environment_names_every_version(monkeypatch):
    env = bl.environment()
    assert set(env) == {"constraint_lab", "numpy", "sympy", "mpmath", "python", "platform"}
    assert env["platform"] == env["platform"].strip() and " " in env["platform"]

    def missing(dist):
        raise bl.PackageNotFoundError(dist)

    monkeypatch.setattr(bl, "_dist_version", missing)
    env = bl.environment()
    assert all(env[k] == "unknown" for k in ("constraint_lab", "numpy", "sympy", "mpmath"))


def test_to_dict_is_the_file_layout(valid):
    b = _loads(valid)
    d = b.to_dict()
    assert list(d) == ["schema", "schema_version", "metadata", "settings", "tolerances", "constraints"]
    assert d["schema"] == "constraint_lab.baseline" and d["schema_version"] == 2
    assert json.loads(b.dumps()) == valid


# -- files ------------------------------------------------------------------------------------


def test_the_size_limit_is_named_in_mebibytes(tmp_path, monkeypatch, valid):
    monkeypatch.setattr(bl, "MAX_BYTES", 3 * 1024 * 1024)
    p = tmp_path / "big.json"
    p.write_bytes(b" " * (3 * 1024 * 1024 + 1))
    with pytest.raises(bl.BaselineError) as info:
        bl.read(p)
    assert str(info.value) == f"baseline {p} is larger than 3 MiB, too large to be a baseline"
    text = json.dumps(valid)
    p.write_text(text + " " * (3 * 1024 * 1024 - len(text)))  # exactly at the limit: read
    assert bl.read(p).settings == valid["settings"]


def test_unreadable_paths_are_one_sentence(tmp_path):
    (tmp_path / "afile").write_text("x")
    p = tmp_path / "afile" / "b.json"
    with pytest.raises(bl.BaselineError) as info:
        bl.read(p)
    assert str(info.value) == f"cannot read baseline {p}: Not a directory" and info.value.path == str(p)
    missing = tmp_path / "nope.json"
    with pytest.raises(bl.BaselineError) as info:
        bl.read(missing)
    assert str(info.value) == (
        f"baseline {missing} does not exist (write one with 'constraint-lab baseline {missing}')"
    )
    with pytest.raises(bl.BaselineError) as info:
        bl.read(tmp_path)
    assert str(info.value) == f"baseline {tmp_path} is a directory, not a baseline file"


def test_a_link_to_a_baseline_is_read(tmp_path, valid):
    (tmp_path / "real.json").write_text(json.dumps(valid))
    (tmp_path / "link.json").symlink_to("real.json")
    assert bl.read(tmp_path / "link.json").settings == valid["settings"]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_swapped_in_after_the_check_does_not_block(tmp_path, monkeypatch):
    """The file is checked, then opened: a FIFO put in its place in between is opened without
    blocking (no writer ever comes) and refused by the check on the open file."""
    fifo = tmp_path / "b.json"
    os.mkfifo(fifo)
    regular = os.stat(__file__)
    real_stat = os.stat

    def stat_before_the_swap(p, *a, **k):
        return regular if str(p) == str(fifo) else real_stat(p, *a, **k)

    monkeypatch.setattr(os, "stat", stat_before_the_swap)
    outcome = []

    def read():
        try:
            bl.read(fifo)
        except bl.BaselineError as exc:
            outcome.append(str(exc))

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(10)
    monkeypatch.undo()
    if t.is_alive():  # unblock the thread: a writer opens and closes the FIFO
        with open(fifo, "wb"):
            pass
        t.join(10)
        pytest.fail("opening the swapped-in FIFO blocked")
    assert outcome == [f"baseline {fifo} is not a regular file (a device, FIFO or socket)"]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_of_several_unknown_keys_the_first_is_named(valid):
    data = _with(_with(valid, ("settings", "aaa"), 1), ("settings", "zzz"), 2)
    _refused(data, "'settings' has unknown key 'aaa'")
    text = json.dumps(valid).replace('"settings": {', '"settings": {"zzz": 1, "aaa": 2, ', 1)
    _refused(text, "'settings' has unknown key 'zzz'")  # the file's order, not sorted


def test_an_out_of_range_literal_is_shown_cut_to_30_characters(valid):
    fits = "1." + "0" * 22 + "e999"  # quoted: 30 characters, shown whole
    text = json.dumps(valid).replace('"metadata": {', '"metadata": {"x": ' + fits + ", ", 1)
    _refused(text, f"the number '{fits}' is outside floating-point range")
    longer = "1." + "0" * 23 + "e999"
    text = json.dumps(valid).replace('"metadata": {', '"metadata": {"x": ' + longer + ", ", 1)
    message = _refused(text, "is outside floating-point range")
    assert f"the number '{longer[:25]}...' is outside" in message


def test_the_optional_arguments_are_keyword_only(make_report):
    """``path``, ``previous`` and ``keep_unselected`` are named at every call (a positional
    baseline passed as ``previous`` by mistake is an error, not a merge)."""
    with pytest.raises(TypeError):
        bl.BaselineError("message", "where.json")
    report = make_report()
    previous = bl.from_report(report)
    with pytest.raises(TypeError):
        bl.from_report(report, previous)
    with pytest.raises(TypeError):
        bl.from_report(report, previous, True)
