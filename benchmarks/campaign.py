"""Benchmark of campaigns: runs per minute on Dask against a plain loop, and what a run costs.

    python benchmarks/campaign.py [--runs-none N] [--runs-serial N] [--duration S] [--json]

For ``--link none`` (boards, plant and station in one process) and ``--link serial``
(boards and plant in a child ``rover-hil emulate`` over a pty), the same runs (a grid over
slope and controller, ``--duration`` s of simulated time each):

1. a plain loop in this process (`rover_hil.campaign.execute.execute_run` one after the
   other, after one warm-up run that loads the plant's compiled code), in runs per minute;
2. on an embedded LocalCluster of 1 and of 2 worker processes (one thread each), through
   `rover_hil.campaign.engine.run_campaign` with its Parquet parts: runs per minute from
   the first submission to the last row written, the cluster's start-up and one warm-up
   run on each worker (as the loop had) apart; the ratio
   to the loop (1 worker) and to twice the loop (2 workers) is the scheduler's overhead
   (above 1: slower);
3. the per-run cost from the rows: start-up (processes, plant, handshake, teardown),
   simulation (the control loop), bookkeeping on the worker (inputs, metrics, row), and
   on the client the Parquet writes per row and Dask's own share (the campaign's wall
   time × workers / runs, less the runs' own wall time).

Run by hand (a few minutes on 2 cores); no test runs it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rover_hil.campaign.engine import open_cluster, run_campaign  # noqa: E402
from rover_hil.campaign.execute import execute_run  # noqa: E402
from rover_hil.campaign.runs import plan  # noqa: E402
from rover_hil.campaign.spec import campaign_from_dict  # noqa: E402
from rover_hil.campaign.table import PartWriter, read_rows  # noqa: E402


def _campaign(count: int, duration_s: float):
    slopes = [2.0 + 6.0 * i / max(1, count // 2 - 1) for i in range(max(1, count // 2))]
    data = {"campaign": {"name": "bench", "base": "fig12", "seed": 1, "duration_s": duration_s,
                         "criteria": ["max_slip < 0.9"]},
            "axes": {"slope_deg": slopes, "controller": ["speed", "slip"]}}
    return campaign_from_dict(data, "benchmark", ROOT)


def _loop(runs, link, campaign) -> dict:
    execute_run(runs[0], link, campaign.criteria, campaign.seed)  # warm-up, not counted
    clock = time.perf_counter()
    rows = [execute_run(run, link, campaign.criteria, campaign.seed) for run in runs]
    wall = time.perf_counter() - clock
    return {"runs_per_min": 60 * len(runs) / wall, "wall_s": wall, "rows": rows}


def _dask(runs, link, campaign, workers: int) -> dict:
    clock = time.perf_counter()
    with open_cluster(workers) as (client, _):
        client.wait_for_workers(workers)
        # One run on every worker first, as the loop had: imports, the plant's compiled code.
        client.run(execute_run, runs[0], link, campaign.criteria, campaign.seed)
        started = time.perf_counter()
        with tempfile.TemporaryDirectory() as out:
            writer = PartWriter(Path(out))
            run_campaign(client, runs, out_dir=Path(out), link=link, criteria=campaign.criteria,
                         campaign_seed=campaign.seed, done_keys=set(), writer=writer)
            wall = time.perf_counter() - started
            rows = read_rows(Path(out))
    return {"runs_per_min": 60 * len(runs) / wall, "wall_s": wall,
            "cluster_start_s": started - clock, "write_s_per_row": writer.write_s / len(runs),
            "parts": writer.parts_written, "cost": _costs(rows, wall, workers)}


def _costs(rows, wall_s: float, workers: int) -> dict:
    mean = {name: statistics.fmean(row[name] for row in rows)
            for name in ("startup_s", "simulation_s", "bookkeeping_s", "wall_time_s")}
    # What the runs do not account for: Dask's scheduling and transfers, the Parquet writes,
    # a worker idle at the end while the other finishes.
    mean["other_s"] = wall_s * workers / len(rows) - mean["wall_time_s"]
    return mean


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs-none", type=int, default=16)
    parser.add_argument("--runs-serial", type=int, default=8)
    parser.add_argument("--duration", type=float, default=2.0, help="simulated s per run")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results = {"cpus": len(os.sched_getaffinity(0)), "duration_s": args.duration}
    for link, count in (("none", args.runs_none), ("serial", args.runs_serial)):
        campaign = _campaign(count, args.duration)
        runs = plan(campaign, link)
        loop = _loop(runs, link, campaign)
        entry = {"runs": len(runs), "loop_runs_per_min": loop["runs_per_min"],
                 "cost_loop": _costs(loop["rows"], loop["wall_s"], 1)}
        for workers in (1, 2):
            on = _dask(runs, link, campaign, workers)
            ideal = loop["runs_per_min"] * workers
            entry[f"dask{workers}"] = {**on, "overhead_ratio": ideal / on["runs_per_min"]}
        results[link] = entry
        if not args.json:
            print(f"--link {link}: {len(runs)} runs of {args.duration:g} s simulated")
            print(f"  plain loop      {loop['runs_per_min']:7.1f} runs/min")
            for workers in (1, 2):
                on = entry[f"dask{workers}"]
                print(f"  dask {workers} worker(s) {on['runs_per_min']:7.1f} runs/min "
                      f"(loop × {workers} / dask = {on['overhead_ratio']:.2f}; cluster start "
                      f"{on['cluster_start_s']:.1f} s; Parquet {1e3 * on['write_s_per_row']:.2f} "
                      f"ms per row in {on['parts']} parts; per run {on['cost']['wall_time_s']:.3f} "
                      f"s in the run, {on['cost']['other_s']:.3f} s around it)")
            cost = entry["cost_loop"]
            print(f"  per run (loop): start-up {cost['startup_s']:.3f} s, simulation "
                  f"{cost['simulation_s']:.3f} s, bookkeeping {cost['bookkeeping_s']:.3f} s, "
                  f"total {cost['wall_time_s']:.3f} s")
    if args.json:
        print(json.dumps(results, default=float))


if __name__ == "__main__":
    main()
