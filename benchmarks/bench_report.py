"""Wall time of a default ``constraint-lab report`` of the whole standard library.

Target (issue 4): under 60 s on the 2-core reference machine.  Measured three ways in one
process run: the harness (``run_report``, cold: the sympy traces are built here, as in a
fresh CLI process), each renderer on its document, and the CLI end to end in a subprocess
(imports and plugin discovery included).  Prints the per-entry and per-phase split and the
ratio to the budget.

    python benchmarks/bench_report.py [--samples 64] [--no-cli]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

BUDGET = 60.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--no-cli", action="store_true", help="skip the end-to-end CLI run")
    args = ap.parse_args()

    t0 = time.perf_counter()
    import constraint_lab as cl
    from constraint_lab.harness import run_report
    from constraint_lab.reports import html, junit, markdown, terminal

    reg = cl.load(plugins_dir=False, entry_points=False)
    t_import = time.perf_counter() - t0

    t0 = time.perf_counter()
    doc = run_report(reg, samples=args.samples)
    t_report = time.perf_counter() - t0

    phases: dict[str, float] = defaultdict(float)
    print(f"{'entry':<24} {'seconds':>8}")
    for e in doc["constraints"]:
        print(f"{e['name'] + ' ' + str(e['dim']) + 'D':<24} {e['seconds']:8.2f}")
        for k, v in e.get("seconds_by_phase", {}).items():
            phases[k] += v
    print("\nphase totals: " + ", ".join(f"{k} {v:.2f} s" for k, v in sorted(phases.items(), key=lambda kv: -kv[1])))

    renders = {}
    for name, mod in (("terminal", terminal), ("markdown", markdown), ("junit", junit), ("html", html)):
        t0 = time.perf_counter()
        mod.render(doc)
        renders[name] = time.perf_counter() - t0
    print("renderers: " + ", ".join(f"{k} {v:.2f} s" for k, v in renders.items()))

    print(f"\nimport + plugin load   {t_import:6.2f} s")
    print(
        f"run_report ({len(doc['constraints'])} entries) {t_report:6.2f} s   ratio to the {BUDGET:.0f} s budget: "
        f"{t_report / BUDGET:.3f}"
    )
    if not args.no_cli:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp)
            for extra in (
                [],
                [
                    "--html",
                    str(out / "r.html"),
                    "--json",
                    str(out / "r.json"),
                    "--markdown",
                    str(out / "r.md"),
                    "--junit",
                    str(out / "r.xml"),
                ],
            ):
                t0 = time.perf_counter()
                subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "constraint_lab",
                        "--no-entry-points",
                        "report",
                        "--samples",
                        str(args.samples),
                        *extra,
                    ],
                    cwd=tmp,
                    check=True,
                    stdout=subprocess.DEVNULL,
                )
                dt = time.perf_counter() - t0
                label = "CLI report (table only)" if not extra else "CLI report + all files"
                print(f"{label:<24} {dt:6.2f} s   ratio to the budget: {dt / BUDGET:.3f}")


if __name__ == "__main__":
    main()
