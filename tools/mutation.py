"""Mutation testing of one module against its test subset, with cosmic-ray (docs/testing.md).

    python tools/mutation.py constraint_lab/gradients/steps.py
    python tools/mutation.py constraint_lab/solver/kernel.py --tests tests/solver/test_xpbd.py
    python tools/mutation.py constraint_lab/regression/compare.py --workdir /tmp/mut --keep

The module's test subset, the operators left out and the per-mutant timeout are in
``[tool.constraint_lab.mutation]`` of pyproject.toml.  The checkout is copied to a scratch
folder first and mutated there, never in place: cosmic-ray rewrites the module file for each
mutant, and a run that is interrupted must not leave a mutant in your working tree (nor may a
mutant be what your editor or another test run sees).  Prints the counts and every surviving
mutant's diff, and writes them as JSON (``--json``).  Exit code 0 when every mutant was
judged, 1 when the unmutated tests already fail, 2 for bad arguments.

Needs the development extras (``pip install -e '.[dev]'`` in a venv): cosmic-ray.  Not part
of CI: a module takes minutes to an hour on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(
    ".git", "__pycache__", "*.pyc", ".pytest_cache", ".hypothesis", "build", "dist", "*.egg-info", "mutants", "*.sqlite"
)


def settings() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["constraint_lab"]["mutation"]


def tool(name: str) -> str:
    """A cosmic-ray console script: next to this Python first (a venv), else on PATH."""
    here = Path(sys.executable).parent / name
    found = str(here) if here.exists() else shutil.which(name)
    if found is None:
        sys.exit(f"mutation: {name} not found; install the development extras (pip install -e '.[dev]')")
    return found


def toml_string(s: str) -> str:
    return json.dumps(s)  # a JSON string is a valid TOML basic string


def write_config(path: Path, module: str, tests: list[str], timeout: float, exclude: list[str]) -> None:
    # -x: the first failing test kills the mutant; the module itself is collected too, so
    # its doctests count; the project's own pytest settings (importlib import mode, doctest
    # flags, pythonpath) apply unchanged, from the copy's pyproject.toml
    command = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests, module]
    path.write_text(
        "\n".join(
            [
                "[cosmic-ray]",
                f"module-path = {toml_string(module)}",
                f"timeout = {float(timeout)}",
                "excluded-modules = []",
                f"test-command = {toml_string(shlex.join(command))}",
                "",
                "[cosmic-ray.distributor]",
                'name = "local"',
                "",
                "[cosmic-ray.filters.operators-filter]",
                "exclude-operators = [" + ", ".join(toml_string(e) for e in exclude) + "]",
                "",
            ]
        )
    )


def summarise(dump: str) -> dict:
    """Counts and survivors from ``cosmic-ray dump`` (one JSON ``[work_item, result]`` a line)."""
    counts = {"mutants": 0, "killed": 0, "survived": 0, "incompetent": 0, "timeout": 0, "skipped": 0, "pending": 0}
    survivors = []
    for line in dump.splitlines():
        item, result = json.loads(line)
        if result is None:
            counts["pending"] += 1
            continue
        if result["worker_outcome"] == "skipped":
            counts["skipped"] += 1
            continue
        counts["mutants"] += 1
        outcome = result.get("test_outcome")
        if outcome == "killed" and "timeout" in (result.get("output") or "").lower():
            counts["timeout"] += 1
        if outcome in counts:
            counts[outcome] += 1
        if outcome == "survived":
            m = item["mutations"][0]
            survivors.append(
                {
                    "line": m["start_pos"][0],
                    "operator": m["operator_name"],
                    "occurrence": m["occurrence"],
                    "diff": result.get("diff") or "",
                }
            )
    counts["survivors"] = sorted(survivors, key=lambda s: (s["line"], s["operator"]))
    return counts


def recheck(args, module: str, tests: list[str], copy: Path, cfg: Path) -> int:
    """Run each survivor of ``args.recheck`` again (``cosmic-ray mutate-and-test``, which
    restores the file afterwards) against the current tests; print and store what is left."""
    before = json.loads(args.recheck.read_text())
    command = tomllib.loads(cfg.read_text())["cosmic-ray"]["test-command"]
    left, killed = [], 0
    for s in before["survivors"]:
        out = subprocess.run(
            [tool("cosmic-ray"), "mutate-and-test", module, s["operator"], str(s["occurrence"]), command],
            cwd=copy,
            text=True,
            capture_output=True,
        )
        outcome = json.loads(out.stdout or "{}").get("test_outcome")
        if outcome == "survived":
            left.append(s)
        else:
            killed += 1
    result = dict(before, module=module, tests=tests, survived=len(left), survivors=left)
    result["killed"] = before["killed"] + killed
    print(
        f"{module}: of {len(before['survivors'])} earlier survivors {killed} are killed now, "
        f"{len(left)} survive; totals {result['mutants']} mutants, {result['killed']} killed"
    )
    for s in left:
        print(f"\n--- survived: line {s['line']} {s['operator']} #{s['occurrence']}\n{s['diff']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    conf = settings()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("module", help="the module file to mutate, e.g. constraint_lab/gradients/steps.py")
    ap.add_argument("--tests", nargs="+", help="test paths (default: the module's subset in pyproject.toml)")
    ap.add_argument("--timeout", type=float, default=conf.get("timeout", 120.0), help="seconds per mutant's test run")
    ap.add_argument("--workdir", type=Path, help="scratch folder (default: a new temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder (session.sqlite, config)")
    ap.add_argument("--json", type=Path, help="write the counts and survivors here")
    ap.add_argument(
        "--recheck",
        type=Path,
        metavar="JSON",
        help="re-test only the survivors of an earlier run's --json (after adding tests; "
        "the module must be unchanged since, so each mutant is found again)",
    )
    args = ap.parse_args(argv)

    module = Path(args.module).as_posix()
    if not (ROOT / module).is_file():
        print(f"mutation: no module {module} in {ROOT}", file=sys.stderr)
        return 2
    tests = args.tests or conf["tests"].get(module)
    if not tests:
        print(
            f"mutation: no test subset for {module}: add it to [tool.constraint_lab.mutation.tests] "
            "in pyproject.toml or pass --tests",
            file=sys.stderr,
        )
        return 2

    work = args.workdir or Path(tempfile.mkdtemp(prefix="cl-mutation-"))
    copy = work / "checkout"
    if copy.exists():
        shutil.rmtree(copy)
    shutil.copytree(ROOT, copy, ignore=IGNORE)
    cfg, session = work / "cosmic-ray.toml", work / "session.sqlite"
    session.unlink(missing_ok=True)
    write_config(cfg, module, tests, args.timeout, conf.get("exclude-operators", []))

    def run(*cmd: str, check: bool = True) -> subprocess.CompletedProcess:
        return subprocess.run(cmd, cwd=copy, check=check, text=True, capture_output=True)

    if args.recheck:
        try:
            return recheck(args, module, tests, copy, cfg)
        finally:
            if not args.keep and args.workdir is None:
                shutil.rmtree(work, ignore_errors=True)
    try:
        run(tool("cosmic-ray"), "init", str(cfg), str(session))
        run(tool("cr-filter-operators"), str(session), str(cfg))
        base = run(tool("cosmic-ray"), "baseline", str(cfg), check=False)
        if base.returncode != 0:
            print(
                f"mutation: the unmutated tests fail ({' '.join(tests)}):\n{base.stdout}{base.stderr}", file=sys.stderr
            )
            return 1
        print(f"mutation: {module} against {' '.join(tests)} in {copy}", flush=True)
        run(tool("cosmic-ray"), "exec", str(cfg), str(session))
        result = summarise(run(tool("cosmic-ray"), "dump", str(session)).stdout)
    finally:
        if not args.keep and args.workdir is None:
            shutil.rmtree(work, ignore_errors=True)
    result.update(module=module, tests=tests)
    n, killed = result["mutants"], result["killed"]
    print(
        f"{module}: {n} mutants, {killed} killed ({100 * killed / max(n, 1):.0f} %), "
        f"{result['survived']} survived, {result['incompetent']} incompetent, "
        f"{result['skipped']} skipped by the operator filter"
    )
    for s in result["survivors"]:
        print(f"\n--- survived: line {s['line']} {s['operator']} #{s['occurrence']}\n{s['diff']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
