"""Benchmark of the slip estimators: each travel-velocity source against ground truth.

    python benchmarks/estimation.py [--scenario NAME ...] [--json]

For every scenario (default: flat ground, and fig12) and every velocity source
(external, imu, fused) it runs the slip controller over the real HIL loop — emulator,
plant and host station in separate processes over a pty, lockstep, seeded — and
compares the estimates the controller logged (velocity and per-wheel slip, as
diagnostics on every SET_DUTY) with the plant's ground-truth log at the same board
time. It prints the RMS and worst errors after the first second (the start-up), and
the ratio of each source's RMS slip error to the external sensor's, the baseline run
in the same process.

Run by hand; the tests assert only stated tolerances, never timings.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rover_hil.host.estimation.velocity import VELOCITY_SOURCES
from rover_hil.reports.traction import estimates_against_truth
from rover_hil.scenarios.run import start_emulator, stop_emulator

SOURCES = tuple(VELOCITY_SOURCES)


def run(folder: Path, terrain: str, source: str, seconds: float, seed: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    # A rerun writes over the last one's logs: --force.
    emulator, info = start_emulator(folder, terrain=terrain, seed=seed, pace=False,
                                    extra=("--force",))
    try:
        result = subprocess.run(
            [sys.executable, "-m", "rover_hil", "drive", "--port", info["port"], "--controller", "slip",
             "--velocity-source", source, "--duration", str(seconds), "--log", str(folder / "link.csv"),
             "--force"],
            capture_output=True, text=True, stdin=subprocess.DEVNULL)
        if result.returncode != 0:
            raise SystemExit(f"drive failed: {result.stderr.strip()}")
    finally:
        stop_emulator(emulator, info)
    return folder


def errors(folder: Path) -> dict:
    pairs = estimates_against_truth(folder / "link.csv", folder / "truth.csv")
    velocity_error = pairs["velocity_estimate_m_s"] - pairs["velocity_true_m_s"]
    slip_error = pairs["slip_estimate"] - pairs["slip_true"]
    return {
        "velocity_rms_m_s": float(np.sqrt(np.mean(velocity_error**2))),
        "velocity_max_m_s": float(np.abs(velocity_error).max()),
        "slip_rms": float(np.sqrt(np.mean(slip_error**2))),
        "slip_max": float(np.abs(slip_error).max()),
        "samples": int(pairs["time_s"].size),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", action="append", default=None,
                        help="terrain or scenario (repeatable); default: flat and fig12")
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    scenarios = args.scenario or ["flat", "fig12"]
    results: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for terrain in scenarios:
            results[terrain] = {}
            for source in SOURCES:
                folder = run(Path(tmp) / terrain / source, terrain, source, args.seconds, args.seed)
                results[terrain][source] = errors(folder)
            baseline = results[terrain]["external"]["slip_rms"]
            for source in SOURCES:
                results[terrain][source]["slip_rms_vs_external"] = (
                    results[terrain][source]["slip_rms"] / baseline)
    if args.json:
        print(json.dumps(results, indent=1))
        return
    print(f"slip estimation against ground truth, slip control, {args.seconds:g} s, seed {args.seed}")
    print(f"{'terrain':10s} {'source':9s} {'v RMS mm/s':>11s} {'v max mm/s':>11s} "
          f"{'slip RMS':>9s} {'slip max':>9s} {'× external':>11s}")
    for terrain, by_source in results.items():
        for source, r in by_source.items():
            print(f"{terrain:10s} {source:9s} {r['velocity_rms_m_s'] * 1e3:11.1f} "
                  f"{r['velocity_max_m_s'] * 1e3:11.1f} {r['slip_rms']:9.3f} {r['slip_max']:9.3f} "
                  f"{r['slip_rms_vs_external']:11.1f}")


if __name__ == "__main__":
    main()
