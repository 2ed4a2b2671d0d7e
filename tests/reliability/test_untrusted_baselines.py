"""Baselines are untrusted input (issue 14 section 2): a pull request can change them.

The catalogue below is the red team's list of tampered baselines.  Each one, given to
``check``, must be exit 2 with one sentence naming the file -- never exit 0 (a silent pass of
a constraint nobody compared), never exit 4, never a traceback.  The last test re-runs the
whole catalogue and counts.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path

import pytest
from reliability_helpers import Result, assert_clean, bad_input_folder

import constraint_lab.regression.baseline as bl


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> str:
    """The text of a real baseline: ``distance`` in 2-D, 2 samples."""
    return (bad_input_folder(tmp_path_factory.mktemp("good")) / "good.json").read_text()


def _data(edit: Callable[[dict], None]) -> Callable[[str], str]:
    def apply(text: str) -> str:
        data = json.loads(text)
        edit(data)
        return json.dumps(data)

    return apply


def _entry(d: dict) -> dict:
    return d["constraints"]["distance"]["dims"]["2"]


def _set_entry(value) -> Callable[[str], str]:
    return _data(lambda d: d["constraints"]["distance"]["dims"].__setitem__("2", value))


def _metric(raw: str) -> Callable[[str], str]:
    """Replace central's median_error by ``raw`` JSON text (NaN, 1e999, 5000 digits ...)."""

    def apply(text: str) -> str:
        out, n = re.subn(r'("median_error": )[^,\n}]+', lambda m: m.group(1) + raw, text, count=1)
        assert n == 1
        return out

    return apply


def _rename(old: str, new: str, count: int = 1) -> Callable[[str], str]:
    def apply(text: str) -> str:
        assert old in text
        return text.replace(old, new, count)

    return apply


def _nested(depth: int) -> Callable[[str], str]:
    deep = "[" * depth + "]" * depth
    return _data(lambda d: _entry(d)["gradient"]["central"].__setitem__("median_error", json.loads(deep)))


def _deep_metadata(depth: int) -> Callable[[str], str]:
    return _data(lambda d: d["metadata"].__setitem__("x", json.loads("[" * depth + "]" * depth)))


CATALOGUE: dict[str, tuple[Callable[[str], str], str]] = {
    # entries that compare no metric
    "entry is {}": (_set_entry({}), "status must be"),
    "entry is status ok": (_set_entry({"status": "ok"}), "no gradient or convergence metric"),
    "empty gradient section": (_data(lambda d: _entry(d).__setitem__("gradient", {})), "no gradient metric"),
    "empty convergence section": (_data(lambda d: _entry(d).__setitem__("convergence", {})), "no convergence metric"),
    "empty method": (_data(lambda d: _entry(d)["gradient"].__setitem__("central", {})), "gradient.central is empty"),
    "all metrics null": (
        _data(
            lambda d: _entry(d).__setitem__(
                "convergence", {m: {k: None for k in v} for m, v in _entry(d)["convergence"].items()}
            )
        ),
        "no convergence metric",
    ),
    # values that are not JSON or not numbers
    "raw NaN": (_metric("NaN"), "NaN is not valid JSON"),
    "raw Infinity": (_metric("-Infinity"), "-Infinity is not valid JSON"),
    "float overflow": (_metric("1e999"), "outside floating-point range"),
    "5000-digit integer": (_metric("9" * 5000), "an integer of 5000 digits"),
    "boolean metric": (_metric("true"), "must be a number or null, got a boolean"),
    # misspelled or unknown keys
    "misspelled metric": (_rename('"median_error"', '"median_eror"'), "unknown key 'median_eror'"),
    "capitalised section": (_rename('"gradient"', '"Gradient"'), "unknown key 'Gradient'"),
    "unknown method": (_rename('"central"', '"centrl"'), "unknown key 'centrl'"),
    "unknown entry key": (_data(lambda d: _entry(d).__setitem__("statu", "ok")), "unknown key 'statu'"),
    "unknown top-level key": (_data(lambda d: d.__setitem__("constraint", {})), "unknown key 'constraint'"),
    "unknown settings key": (_data(lambda d: d["settings"].__setitem__("sample", 5)), "unknown key 'sample'"),
    "unknown constraint key": (
        _data(lambda d: d["constraints"]["distance"].__setitem__("dim", {})),
        "unknown key 'dim'",
    ),
    "duplicate constraints key": (
        lambda t: t.rstrip().rstrip("}") + ', "constraints": {}}',
        "'constraints' appears twice",
    ),
    # settings out of the CLI's ranges
    "samples 1e6": (_data(lambda d: d["settings"].__setitem__("samples", 10**6)), "up to 10000"),
    "samples 2**70": (_data(lambda d: d["settings"].__setitem__("samples", 2**70)), "digits is too large"),
    "samples as float": (_data(lambda d: d["settings"].__setitem__("samples", 2.0)), "settings.samples"),
    "seed 2**64": (_data(lambda d: d["settings"].__setitem__("seed", 2**64)), "settings.seed"),
    "dims twice": (_data(lambda d: d["settings"].__setitem__("dims", [2, 2])), "settings.dims"),
    # strict types
    "schema_version true": (_data(lambda d: d.__setitem__("schema_version", True)), "schema_version True"),
    "schema_version 1.0": (_data(lambda d: d.__setitem__("schema_version", 1.0)), "schema_version 1.0"),
    "symbolic as number": (_data(lambda d: _entry(d).__setitem__("symbolic", 1)), "symbolic must be"),
    "reference as number": (_data(lambda d: _entry(d).__setitem__("reference", 3)), "reference must be"),
    "lone surrogate in a name": (_rename('"distance"', '"dist\\ud800ance"'), "lone surrogate"),
    "escape sequence in a name": (_rename('"distance"', '"\\u001b[31mdistance"'), "plain identifier"),
    "newline in a name": (_rename('"distance"', '"x\\nimport os"'), "plain identifier"),
    "zero-width space in a name": (_rename('"distance"', '"distance\\u200b"'), "plain identifier"),
    "markdown in a name": (_rename('"distance"', '"![x](http://evil/x.png)"'), "plain identifier"),
    "superscript dim key": (_rename('"2": {', '"\\u00b2": {'), "dimension key"),
    "leading zero dim key": (_rename('"2": {', '"02": {'), "dimension key"),
    "arabic-indic dim key": (_rename('"2": {', '"\\u0662": {'), "dimension key"),
    # the diagnostic findings, the value snapshot and the plugin record (baseline version 2)
    "unknown finding": (_data(lambda d: _entry(d)["findings"].__setitem__("kinkz", [])), "unknown key 'kinkz'"),
    "finding as number": (
        _data(lambda d: _entry(d)["findings"].__setitem__("kinks", 3)),
        "findings.kinks must be a list",
    ),
    "finding list of numbers": (
        _data(lambda d: _entry(d)["findings"].__setitem__("piecewise", [1])),
        "findings.piecewise must be a list",
    ),
    "finding list too long": (
        _data(lambda d: _entry(d)["findings"].__setitem__("kinks", ["x"] * 65)),
        "at most 64 strings",
    ),
    "negative growth": (
        _data(lambda d: _entry(d)["findings"].__setitem__("conditioning_growth", -1.0)),
        "findings.conditioning_growth must be a non-negative number",
    ),
    "count as boolean": (
        _data(lambda d: _entry(d)["findings"].__setitem__("singular_configurations", {"coincident": True})),
        "findings.singular_configurations must be a non-negative number",
    ),
    "findings as list": (_data(lambda d: _entry(d).__setitem__("findings", [])), "'findings' is a list"),
    "snapshot unknown key": (_data(lambda d: _entry(d)["snapshot"].__setitem__("C", [])), "unknown key 'C'"),
    "snapshot pose of strings": (
        _data(lambda d: _entry(d)["snapshot"]["poses"][0][0].__setitem__(0, "0.5")),
        "snapshot.poses must hold only numbers",
    ),
    "snapshot of another dimension": (
        _data(lambda d: _entry(d)["snapshot"].__setitem__("poses", [[[0.0, 0.0, 0.0]] * 2] * 4)),
        "in 2D, got shape (4, 2, 3)",
    ),
    "snapshot of 10000 poses": (
        _data(lambda d: _entry(d)["snapshot"].__setitem__("poses", [[[0.0, 0.0]] * 2] * 10000)),
        "1 to 16 poses",
    ),
    "snapshot values ragged": (
        _data(lambda d: _entry(d)["snapshot"]["values"][0].append(1.0)),
        "snapshot.values is ragged",
    ),
    "snapshot params per pose": (
        _data(lambda d: _entry(d)["snapshot"]["params"].__setitem__("rest", [1.0])),
        "one value per pose",
    ),
    "snapshot in a version 1 file": (
        _data(lambda d: d.__setitem__("schema_version", 1) or d.pop("plugins")),
        "unknown key 'findings'",
    ),
    "plugins as list": (_data(lambda d: d.__setitem__("plugins", [])), "'plugins' is not an object"),
    "plugin source as number": (
        _data(lambda d: d["plugins"].__setitem__("loaded", [{"name": "x", "kind": "file", "source": 3}])),
        "plugins.loaded[0].source must be a string or null",
    ),
    "plugin unknown key": (
        _data(lambda d: d["plugins"].__setitem__("loaded", [{"name": "x", "kind": "file", "sha": "1"}])),
        "unknown key 'sha'",
    ),
    # nesting
    "deep list in a metric": (_nested(500), "must be a number or null, got a list"),
    "deep metadata": (_deep_metadata(500), "metadata.'x' must be a string, number or null"),
    "nested past the parser": (lambda t: "[" * 200000 + "]" * 200000, "nested too deeply"),
}


def _check(cli, folder: Path, text: str, *extra: str) -> Result:
    (folder / "tampered.json").write_text(text, encoding="utf-8", errors="surrogatepass")
    return cli("--no-entry-points", "check", "--baseline", "tampered.json", *extra)


@pytest.mark.parametrize("case", sorted(CATALOGUE))
def test_tampered_baseline_is_exit_2_in_one_sentence(cli, good, tmp_path, monkeypatch, case):
    edit, words = CATALOGUE[case]
    monkeypatch.chdir(tmp_path)
    text = edit(good)
    r = _check(cli, tmp_path, text)
    assert_clean(r, codes={2})
    line = r.error_lines()[0]
    assert "baseline tampered.json" in line and words in line, line
    assert line.isascii() or "\x1b" not in line  # never a raw escape sequence on the terminal
    assert (tmp_path / "tampered.json").read_text(encoding="utf-8", errors="surrogatepass") == text


def test_the_untampered_baseline_passes(cli, good, tmp_path, monkeypatch):
    """The catalogue's edits are what fails: the original itself checks fine."""
    monkeypatch.chdir(tmp_path)
    r = _check(cli, tmp_path, good, "distance", "--strict")
    assert_clean(r, codes={0})


def test_the_catalogue_re_run_counts_zero_silent_passes(cli, good, tmp_path, monkeypatch):
    """The red team's totals, recomputed: every tampered baseline refused with exit 2, none
    passing (exit 0), none an internal error (exit 4), no traceback."""
    monkeypatch.chdir(tmp_path)
    outcome = {"exit 2": 0, "silent pass": [], "internal": [], "traceback": []}
    for case, (edit, _) in sorted(CATALOGUE.items()):
        r = _check(cli, tmp_path, edit(good))
        if r.code == 0:
            outcome["silent pass"].append(case)
        elif r.code == 4:
            outcome["internal"].append(case)
        if "Traceback" in r.out + r.err:
            outcome["traceback"].append(case)
        outcome["exit 2"] += r.code == 2
    assert outcome == {"exit 2": len(CATALOGUE), "silent pass": [], "internal": [], "traceback": []}
    assert len(CATALOGUE) >= 35


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_baseline_that_links_to_a_fifo_is_refused_without_blocking(cli, tmp_path, monkeypatch):
    """What a link to /dev/zero does (read without end), reproduced with a FIFO of our own:
    only regular files are read."""
    monkeypatch.chdir(tmp_path)
    os.mkfifo("pipe")
    Path("b.json").symlink_to("pipe")
    r = cli("--no-entry-points", "check", "--baseline", "b.json")
    assert_clean(r, codes={2})
    assert "not a regular file" in r.error_lines()[0]


def test_a_baseline_larger_than_the_limit(cli, good, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(bl, "MAX_BYTES", len(good) - 1)
    Path("b.json").write_text(good)
    r = cli("--no-entry-points", "check", "--baseline", "b.json")
    assert_clean(r, codes={2})
    assert "too large to be a baseline" in r.error_lines()[0]
    monkeypatch.setattr(bl, "MAX_BYTES", len(good.encode()))
    assert cli("--no-entry-points", "check", "--baseline", "b.json").code == 0


def test_the_documented_limit():
    assert bl.MAX_BYTES == 64 * 1024 * 1024
    assert "64 MiB" in (Path(__file__).parents[2] / "docs" / "ci.md").read_text()


def test_partial_rebaseline_of_a_deeply_nested_file(cli, good, tmp_path, monkeypatch):
    """Used to be a RecursionError (exit 4) when the old entries were copied: now the file is
    refused as a baseline -- a partial re-baseline would lose its other entries, so it stops
    and touches nothing -- and re-baselining all of it replaces it with a warning."""
    monkeypatch.chdir(tmp_path)
    nested = _nested(900)(good)
    Path("b.json").write_text(nested)
    r = cli("--no-entry-points", "baseline", "b.json", "distance", "--dim", "2", "--samples", "2")
    assert_clean(r, codes={2})
    assert r.err.endswith(
        "; re-baselining only distance would lose its other entries: restore the file, "
        "or re-baseline all of it (give no NAMES)\n"
    ), r.err
    assert Path("b.json").read_text() == nested
    r = cli("--no-entry-points", "baseline", "b.json", "--dim", "2", "--samples", "2")
    assert_clean(r, codes={0})
    assert "writing a new one in its place" in r.err
    assert bl.read("b.json").entry("distance", 2)["status"] == "ok"


def test_a_partial_rebaseline_of_a_file_with_a_merge_conflict_loses_nothing(cli, good, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    conflicted = f"<<<<<<< HEAD\n{good}=======\n{good}>>>>>>> theirs\n"
    Path("b.json").write_text(conflicted)
    r = cli("--no-entry-points", "baseline", "b.json", "dist*", "--dim", "2", "--samples", "2")
    assert_clean(r, codes={2})
    assert r.err.startswith("constraint-lab: error: baseline b.json") and "would lose its other entries" in r.err
    assert Path("b.json").read_text() == conflicted and r.out == ""
