"""Benchmark of the discrepancy workflow: how long a whole-library run takes.

    python benchmarks/discrepancy.py [--points N] [--selftest] [--json]

Times ``run_discrepancy`` (every library effect, cross-validation, up to two rounds) on a
synthetic test-bed campaign of about N points with three channels and a grouser hidden in
it, the README's real-data examples through the command line (report and plots
included), and optionally the self-test's confusion matrix. The issue's budget is 30 s
for 100 points; the script says whether it is met.

Run by hand; the tests never assert on timings.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from rover_hil.cli import main
from rover_hil.discrepancy.synthetic import make_dataset
from rover_hil.discrepancy.workflow import run_discrepancy
from rover_hil.wheel.model import WheelModel

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "rover_hil" / "data" / "yoshida-dp-vs-slip.csv"
CMU = REPO.parent / "shared" / "data" / "cmu-singlewheel" / "cmu_k10mini_singlewheel.csv"
BUDGET_S = 30.0


def synthetic(points: int, seed: int = 7) -> tuple[float, dict]:
    loads = (15.0, 22.5, 30.0, 37.5, 45.0)
    slips = tuple(np.round(np.linspace(-0.4, 0.9, max(points // (2 * len(loads)), 2)), 3))
    data = make_dataset({"grouser": 0.01}, seed=seed, slips=slips, loads=loads)
    run_discrepancy(make_dataset(seed=1, slips=(0.1, 0.5), loads=(20.0,)), WheelModel())
    start = time.perf_counter()
    result = run_discrepancy(data, WheelModel())
    elapsed = time.perf_counter() - start
    return elapsed, {"points": data.n_points, "verdict": result.verdict,
                     "named": [c.name for c in result.accepted], "phases_s": result.timings}


def cli(args: list[str]) -> tuple[float, str]:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        result = CliRunner().invoke(main, ["discrepancy", *args, "--out", tmp, "--json"])
        elapsed = time.perf_counter() - start
    if result.exit_code != 0:
        return elapsed, f"failed: {result.output.strip()}"
    return elapsed, json.loads(result.stdout)["verdict"]


def examples() -> list[dict]:
    out = []
    runs = [("paper, fit 24.5 N, hold out 34.3 N",
             [str(PAPER), "--where", "source=experiment", "--holdout", "load_N=34.3"]),
            ("paper, both loads",
             [str(PAPER), "--where", "source=experiment"])]
    if CMU.exists():
        with tempfile.TemporaryDirectory() as tmp:
            common = ["--columns", "drawbar_pull_N=Fx_drawbar_N,load_N=Fz_load_N",
                      "--where", "beta_deg=0", "--where", "slip>-0.05"]
            start = time.perf_counter()
            CliRunner().invoke(main, ["discrepancy", str(CMU), *common, "--where",
                                      "wheel=smooth", "--wheel-radius", "0.058",
                                      "--wheel-width", "0.05", "--out", tmp, "--quiet"])
            out.append({"example": "CMU smooth wheel", "seconds": time.perf_counter() - start})
            elapsed, verdict = cli([str(CMU), *common, "--where", "wheel=grouser", "--params",
                                    f"{tmp}/model.json", "--quiet"])
            out.append({"example": "CMU grousered wheel (prior from smooth)",
                        "seconds": elapsed, "verdict": verdict})
    for name, args in runs:
        elapsed, verdict = cli([*args, "--quiet"])
        out.append({"example": name, "seconds": elapsed, "verdict": verdict})
    return out


def main_() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=100)
    parser.add_argument("--selftest", action="store_true", help="also time the self-test")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    elapsed, info = synthetic(args.points)
    report = {"machine": platform.processor() or platform.machine(),
              "python": platform.python_version(),
              "whole_library": {"seconds": elapsed, **info, "budget_s": BUDGET_S,
                                "within_budget": elapsed < BUDGET_S},
              "examples": examples()}
    if args.selftest:
        from rover_hil.discrepancy.selftest import format_matrix, run_selftest

        selftest = run_selftest()
        report["selftest"] = {"seconds": selftest["seconds"], "cases": len(selftest["cases"]),
                              "workers": selftest["workers"], "rates": selftest["rates"],
                              "matrix": format_matrix(selftest)}
    if args.json:
        print(json.dumps(report, indent=1))
        return
    w = report["whole_library"]
    print(f"whole library on {w['points']} points: {w['seconds']:.1f} s "
          f"({'within' if w['within_budget'] else 'OVER'} the {BUDGET_S:g} s budget); "
          f"verdict {w['verdict']} {w['named']}")
    for e in report["examples"]:
        print(f"  {e['example']}: {e['seconds']:.1f} s" +
              (f", verdict {e['verdict']}" if "verdict" in e else ""))
    if "selftest" in report:
        s = report["selftest"]
        print(f"self-test: {s['cases']} cases in {s['seconds']:.0f} s on {s['workers']} "
              "processes")
        print(s["matrix"])


if __name__ == "__main__":
    main_()
