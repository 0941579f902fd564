"""Benchmark and self-test of the discrepancy workflow on whole run logs.

    python benchmarks/runlogs.py [--seconds S] [--workers W] [--json]
    python benchmarks/runlogs.py --selftest [--seeds N] [--duration S] [--workers W]
        [--effect NAME ...] [--json]

Without ``--selftest``: records one log of S seconds of board time (default 120) through
the real harness (boards and plant in one process, the station with its slip controller
in this one, over a pty, lockstep) on the fig12 terrain with motor friction hidden, then
times ``run_log_discrepancy`` on it with one worker and with W (default 2) and prints the
time per simulated second of log, with the cost of one open-loop replay of the same log
measured in the same process (the workflow's time in replays).

With ``--selftest``: for every rover effect (at the value in ``HIDDEN``), a clean run and
one outside the library (a 40 % torque loss on one wheel), N seeds each, it records a log
through the harness, analyses it, and prints what was named against what was hidden (a
confusion matrix) and the share of right answers per row: the name for an effect, ``none``
for the clean run, anything but a library name for the outside one.

Run by hand; the tests never assert on timings.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rover_hil.discrepancy.runs.log import read_run_log  # noqa: E402
from rover_hil.discrepancy.runs.replay import Replay  # noqa: E402
from rover_hil.discrepancy.runs.workflow import run_log_discrepancy  # noqa: E402
from rover_hil.host.control import make_controller  # noqa: E402
from rover_hil.plant.effects import LIBRARY  # noqa: E402
from rover_hil.scenarios import load_scenario  # noqa: E402
from rover_hil.scenarios.run import run_scenario, with_hidden  # noqa: E402
from rover_hil.wheel.model import WheelModel  # noqa: E402

# What the self-test hides: a value of each effect a user would care about on this rover.
HIDDEN = {
    "motor_friction": (0.15, 0.0),
    "pwm_deadband": (0.08,),
    "wheel_radius_error": (0.05,),
    "velocity_sensor_lag": (0.3,),
    "imu_bias": (0.3,),
    "unmodelled_slope": (1.5,),
    "sinkage_lag": (1.0,),
}
OUTSIDE = {"kind": "torque_loss", "wheel": "fl", "fraction": 0.4}
SCENARIO = "fig12"


def record(folder: Path, seed: int, duration_s: float, rover_effects=(), faults=()) -> Path:
    scenario = with_hidden(load_scenario(SCENARIO), folder, rover_effects=rover_effects,
                           faults=faults, duration_s=duration_s)
    run_scenario(folder / "run", scenario, make_controller("slip", scenario.slip), seed=seed)
    return folder / "run" / "link.csv"


def analyse(log: Path):
    replay = Replay(read_run_log(log), load_scenario(SCENARIO).terrain)
    return run_log_discrepancy([replay], WheelModel())


def one_case(case: str, seed: int, duration_s: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        effects = [(case, HIDDEN[case])] if case in HIDDEN else []
        faults = [OUTSIDE] if case == "outside" else []
        log = record(Path(tmp), seed, duration_s, effects, faults)
        t0 = time.perf_counter()
        result = analyse(log)
        seconds = time.perf_counter() - t0
    named = [c.name for c in result.accepted]
    answer = named[0] if named else result.verdict
    if case in HIDDEN:
        right = answer == case
    elif case == "clean":
        right = answer == "none"
    else:
        right = answer not in LIBRARY
    return {"case": case, "seed": seed, "answer": answer, "right": right, "seconds": seconds,
            "values": [c.values for c in result.accepted]}


def selftest(seeds: int, duration_s: float, workers: int, cases: list[str]) -> dict:
    jobs = [(case, seed, duration_s) for case in cases for seed in range(1, seeds + 1)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        rows = []
        for row in pool.map(one_case, *zip(*jobs, strict=True)):
            rows.append(row)
            print(f"  {row['case']:20s} seed {row['seed']:2d}: {row['answer']:20s} "
                  f"{'right' if row['right'] else 'WRONG'} ({row['seconds']:.1f} s)",
                  file=sys.stderr, flush=True)
    answers = sorted({r["answer"] for r in rows})
    table = {case: {a: sum(1 for r in rows if r["case"] == case and r["answer"] == a)
                    for a in answers} for case in cases}
    rates = {case: sum(r["right"] for r in rows if r["case"] == case) / seeds for case in cases}
    return {"rows": rows, "confusion": table, "right": rates,
            "wall_s": time.perf_counter() - t0, "duration_s": duration_s, "seeds": seeds}


def timing(seconds: float, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        log = record(Path(tmp), 1, seconds, [("motor_friction", HIDDEN["motor_friction"])])
        replay = Replay(read_run_log(log), load_scenario(SCENARIO).terrain)
        replay.run(None)  # compiled and warm
        t0 = time.perf_counter()
        replay.run(None)
        one = time.perf_counter() - t0
        runs = {}
        for n in sorted({1, workers}):
            t0 = time.perf_counter()
            result = run_log_discrepancy([replay], WheelModel(), workers=n)
            runs[n] = {"analysis_s": time.perf_counter() - t0, "verdict": result.verdict,
                       "named": [c.name for c in result.accepted], "timings_s": result.timings}
    simulated = replay.log.duration_s
    return {"log_s": simulated, "replay_s": one, "replay_per_simulated_s": one / simulated,
            "workers": {n: {**r, "analysis_per_simulated_s": r["analysis_s"] / simulated,
                            "replays": r["analysis_s"] / one} for n, r in runs.items()},
            "machine": f"{platform.machine()}, {os.cpu_count()} cores"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--selftest", action="store_true")
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--effect", action="append", default=None,
                        help="cases to run (effect names, clean, outside); default all")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.selftest:
        cases = args.effect or [*HIDDEN, "clean", "outside"]
        out = selftest(args.seeds, args.duration, args.workers, cases)
        if args.json:
            print(json.dumps(out, indent=1))
            return
        answers = sorted({a for row in out["confusion"].values() for a in row})
        print("hidden \\ named | " + " | ".join(answers) + " | right")
        for case, row in out["confusion"].items():
            print(f"{case} | " + " | ".join(str(row.get(a, 0)) for a in answers)
                  + f" | {out['right'][case]:.0%}")
        print(f"{len(out['rows'])} logs of {args.duration:g} s in {out['wall_s']:.0f} s wall")
        return
    out = timing(args.seconds, args.workers)
    if args.json:
        print(json.dumps(out, indent=1))
        return
    print(f"log of {out['log_s']:.0f} s simulated, {out['machine']}")
    print(f"  one open-loop replay   {out['replay_s']:7.2f} s  "
          f"({1000 * out['replay_per_simulated_s']:.1f} ms per simulated second)")
    for n, r in out["workers"].items():
        print(f"  workflow, {n} worker{'s' if n > 1 else ' '}  {r['analysis_s']:7.2f} s  "
              f"({r['analysis_per_simulated_s']:.3f} s per simulated second, "
              f"{r['replays']:.0f}× one replay): {r['verdict']} {r['named']}")


if __name__ == "__main__":
    main()
