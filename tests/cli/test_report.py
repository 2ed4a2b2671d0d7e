"""``constraint-lab report``: selection, outputs, exit codes."""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from constraint_lab.cli import main
from constraint_lab.reports.json_report import check_document

CASES = Path(__file__).parent.parent / "harness" / "harness_cases.py"


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no ./plugins folder
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)


def run(capsys, *argv):
    code = main(["--no-entry-points", "--plugin", str(CASES), *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_to_stdout_holds_only_json_for_just_the_named_constraint(capsys):
    code, out, err = run(capsys, "report", "distance", "--dim", "2", "--samples", "4", "--json", "-")
    assert code == 0
    doc = json.loads(out)
    assert [(e["name"], e["dim"]) for e in doc["constraints"]] == [("distance", 2)]
    assert check_document(doc) == []
    assert doc["settings"] == {"samples": 4, "seed": 0, "dims": [2], "backend": "numpy", "device": None}
    # stderr is not a terminal: a progress line per finished entry, nothing else
    assert err.startswith("constraint-lab: [1/1] distance 2D ok in ") and err.count("\n") == 1


def test_table_and_every_file_format(capsys, tmp_path, monkeypatch):
    summary = tmp_path / "summary.md"
    summary.write_text("earlier\n")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    code, out, _ = run(
        capsys,
        "report",
        "distance",
        "npnorm",
        "--samples",
        "4",
        "--seed",
        "3",
        "--json",
        "r.json",
        "--markdown",
        "r.md",
        "--html",
        "r.html",
        "--junit",
        "r.xml",
    )
    assert code == 0
    assert out.splitlines()[2].startswith("constraint")
    doc = json.loads((tmp_path / "r.json").read_text())
    assert len(doc["constraints"]) == 4 and doc["settings"]["seed"] == 3
    md = (tmp_path / "r.md").read_text()
    assert "| distance | 2 |" in md
    assert summary.read_text() == "earlier\n" + md
    assert (tmp_path / "r.html").read_text().count("data:image/png;base64,") == 4
    cases = ET.parse(tmp_path / "r.xml").getroot().iter("testcase")
    assert [c.get("name") for c in cases] == ["distance[2D]", "distance[3D]", "npnorm[2D]", "npnorm[3D]"]
    assert not list(tmp_path.glob(".r.*"))  # no temporary files left behind


def test_a_failing_constraint_is_reported_and_exits_1(capsys):
    code, out, _ = run(capsys, "report", "raiser", "distance", "--dim", "2", "--samples", "4")
    assert code == 1
    assert "raiser 2D: FAILED: constraint 'raiser': the error function raised RuntimeError: boom" in out
    assert any(l.startswith("distance") for l in out.splitlines())


@pytest.mark.parametrize(
    "args, words",
    [
        (["--samples", "0"], "--samples must be between 1"),
        (["--samples", "many"], "--samples must be an integer"),
        (["--seed", "-1"], "--seed must be between 0"),
        (["--dim", "4"], "invalid choice"),
    ],
)
def test_bad_arguments_exit_2_with_one_sentence(capsys, args, words):
    code, out, err = run(capsys, "report", "distance", *args)
    assert code == 2
    assert out == ""
    assert words in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_unknown_names_exit_5(capsys):
    code, _, err = run(capsys, "report", "nosuch")
    assert code == 5 and "nosuch" in err


def test_no_selected_constraint_declared_for_the_dim_exits_5(capsys):
    code, _, err = run(capsys, "report", "volume", "--dim", "2")
    assert code == 5 and "declared for dim 2" in err


def test_missing_output_folder_exits_2_before_measuring(capsys, tmp_path):
    code, out, err = run(capsys, "report", "distance", "--html", str(tmp_path / "nope" / "r.html"))
    assert code == 2 and "does not exist" in err and out == ""


def render(doc) -> str:
    """The throw-away format of the test below: one line per entry."""
    return "".join(f"{e['name']},{e['dim']},{e['reference_method']}\n" for e in doc["constraints"])


def test_a_format_registered_in_formats_alone_becomes_an_option(capsys, tmp_path, monkeypatch):
    """A new report format is one module with render(doc) plus one FORMATS line."""
    from constraint_lab.reports import FORMATS, Format

    monkeypatch.setitem(FORMATS, "csv", Format("csv", __name__, "one line per entry"))
    code, out, _ = run(capsys, "report", "distance", "--dim", "2", "--samples", "4", "--csv", "r.csv")
    assert code == 0 and out.splitlines()[2].startswith("constraint")
    assert (tmp_path / "r.csv").read_text() == "distance,2,symbolic\n"
    code, _, err = run(capsys, "report", "distance", "--csv", str(tmp_path / "no" / "r.csv"))
    assert code == 2 and "--csv" in err  # checked before measuring, like the built-in formats
