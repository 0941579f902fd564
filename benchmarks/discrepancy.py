"""Benchmark of the discrepancy workflow: a whole-library run, or the self-test.

How long a whole-library run takes, or the self-test's confusion matrices:

    python benchmarks/discrepancy.py [--points N] [--json]
    python benchmarks/discrepancy.py --selftest [--seeds S] [--clean-seeds C]
        [--first-seed K] [--design NAME ...] [--strength-scale F] [--workers W] [--json]
    python benchmarks/discrepancy.py --selftest --sweep NAME[=V1,V2,...] [...]

Without ``--selftest`` it times ``run_discrepancy`` (every library effect,
cross-validation, up to two rounds) on a synthetic test-bed campaign of about N points
with three channels and a grouser hidden in it, and the README's real-data examples
through the command line (report and plots included); the issue's budget is 30 s for 100
points. With ``--selftest`` it runs only the self-test (:mod:`rover_hil.discrepancy.selftest`:
every design, every effect hidden, clean runs), printing progress as it goes, then the
confusion matrix of each design and the total time against the 3-minute budget.
``--sweep`` runs the self-test at several values of one threshold of
``rover_hil.discrepancy.settings.Settings`` (default: 0.6×, 1× and 1.4× its default) and
prints how false names, misses and right names move.

Run by hand; the tests never assert on timings.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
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
SELFTEST_BUDGET_S = 180.0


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


def _progress(stream):
    start = time.perf_counter()

    def show(done: int, total: int, text: str) -> None:
        print(f"[{done:>4d}/{total} {100 * done / total:5.1f} % {time.perf_counter() - start:5.0f} s]"
              f" {text}", file=stream, flush=True)
    return show


def _cpu_seconds() -> float:
    """CPU time of this process and its finished workers: what the work cost, whatever
    else the machine was running."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), \
        resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _sweep_arg(text: str) -> tuple[str, list[float] | None]:
    name, _, values = text.partition("=")
    try:
        return name.strip(), [float(v) for v in values.split(",")] if values else None
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sweep {text!r}: write NAME or NAME=V1,V2,...") \
            from None


def selftest(args) -> None:
    from rover_hil.discrepancy.confusion import format_confusion
    from rover_hil.discrepancy.selftest import format_sweep, run_selftest, sweep

    common = {"designs": args.design, "seeds": args.seeds, "clean_seeds": args.clean_seeds,
              "first_seed": args.first_seed, "workers": args.workers,
              "strength_scale": args.strength_scale,
              "progress": _progress(sys.stderr if args.json else sys.stdout)}
    start = time.perf_counter()
    load_before = os.getloadavg()[0]
    try:
        if args.sweep:
            name, values = args.sweep
            rows = sweep(name, values, **common)
            elapsed = time.perf_counter() - start
            if args.json:
                print(json.dumps({"sweep": rows, "seconds": elapsed}, indent=1, default=str))
            else:
                print(format_sweep(rows))
                print(f"sweep of {name} in {elapsed:.0f} s")
            return
        report = run_selftest(**common)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from None
    elapsed = time.perf_counter() - start
    cpu = _cpu_seconds()
    within = elapsed < SELFTEST_BUDGET_S
    if args.json:
        print(json.dumps({"machine": platform.processor() or platform.machine(),
                          "python": platform.python_version(), "seconds": elapsed,
                          "budget_s": SELFTEST_BUDGET_S, "within_budget": within,
                          "cpu_s": cpu, "load_average_before": load_before,
                          "runs": report["runs"], "workers": report["workers"],
                          "false_names": report["false_names"],
                          "clean_false_names": report["clean_false_names"],
                          "confusion": report["confusion"], "cases": report["cases"]},
                         indent=1, default=str))
        return
    print(format_confusion(report))
    print(f"self-test: {report['runs']} workflow runs ({report['work_items']} pieces of work) "
          f"in {elapsed:.0f} s on {report['workers']} processes, {cpu:.0f} CPU s "
          f"({'within' if within else 'OVER'} the {SELFTEST_BUDGET_S:g} s budget; load "
          f"average {load_before:.1f} at the start, {os.getloadavg()[0]:.1f} at the end); "
          f"false names {report['false_names']}, on clean data {report['clean_false_names']}")


def main_() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=100)
    parser.add_argument("--selftest", action="store_true",
                        help="run the self-test (only) and print its confusion matrices")
    parser.add_argument("--design", action="append", help="self-test design (repeatable; "
                        "default all)")
    parser.add_argument("--seeds", type=int, default=2, help="self-test seeds per effect")
    parser.add_argument("--clean-seeds", type=int, default=3, help="self-test clean runs")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--strength-scale", type=float, default=1.0,
                        help="self-test: every hidden strength times this")
    parser.add_argument("--sweep", type=_sweep_arg, metavar="NAME[=V1,V2,...]",
                        help="with --selftest: run it at several values of a setting")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.sweep and not args.selftest:
        parser.error("--sweep needs --selftest")
    if args.selftest:
        selftest(args)
        return
    elapsed, info = synthetic(args.points)
    report = {"machine": platform.processor() or platform.machine(),
              "python": platform.python_version(),
              "whole_library": {"seconds": elapsed, **info, "budget_s": BUDGET_S,
                                "within_budget": elapsed < BUDGET_S},
              "examples": examples()}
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


if __name__ == "__main__":
    main_()
