"""Benchmark of the closed loop over a real pty: paced link efficiency, unpaced speed, start-up.

    python benchmarks/link.py [--repeat R] [--quick] [--json]

1. Paced: boards at 115200 baud with byte pacing, the host at telemetry rate 0 (one
   TELEMETRY per SET_DUTY); the achieved exchange rate against what the wire allows
   (`protocol.link_budget`: SET_DUTY + TELEMETRY back to back), in lockstep and in
   realtime, over the whole run and from the median exchange (which a shared machine's
   scheduling stalls do not move). Target ≥ 0.9.
2. Unpaced lockstep: control cycles per wall-clock second over a 12 s simulated run,
   truth log on, the host station in this process (target ≥ 2500), and the CPU time the
   three processes spend per cycle, summed (target ≤ 300 µs) and each: a figure a busy
   machine moves far less than the rate. Also the plant requests per control cycle (1).
   Both are also given as ratios of the machine's floor (`benchmarks/link_floor.py`: the
   same three processes passing the same bytes with no work, run beside each repeat): a
   ratio near 1 says the machine, not the harness, sets the figure.
3. Start-up included: the wall time of a 12 s simulated run from launching the emulator
   (``python -m rover_hil emulate``) to having reaped it, with the host as a
   ``python -m rover_hil drive`` process: three processes
   started from cold (numba's cache warm), the host either started together with the
   emulator (``drive --ready-file``) or once it is ready. Target ≤ 3 s. Also the whole
   ``rover-hil demo`` command (fig12 twice, with plots), which imports the full command line first.

Each figure is the median of ``--repeat`` runs (the machine may be shared). Run by hand;
the tests only check that it runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from link_floor import cpu_seconds, floor  # noqa: E402

from protocol import link_budget  # noqa: E402
from rover_hil.host.control import SpeedController  # noqa: E402
from rover_hil.host.recorder import Recorder  # noqa: E402
from rover_hil.host.session import SessionError, wait_for_ready_file  # noqa: E402
from rover_hil.host.station import Station, StationConfig  # noqa: E402
from rover_hil.link.serial import open_serial  # noqa: E402
from rover_hil.scenarios.run import RunError, start_emulator, stop_emulator  # noqa: E402

CLI = [sys.executable, "-c", "from rover_hil.cli import main; main()"]
DRIVE = [sys.executable, "-m", "rover_hil", "drive"]  # = rover-hil drive, without the whole CLI


def start(folder: Path, *, lockstep: bool, pace: bool, extra: tuple[str, ...] = ()):
    """The emulator on a new pty, flat ground, as `rover_hil.scenarios.run` starts it; each
    run writes over the last one's scratch truth log (--force)."""
    try:
        return start_emulator(folder, terrain="flat", seed=0, pace=pace, lockstep=lockstep,
                              extra=("--force", *extra))
    except RunError as exc:
        raise SystemExit(str(exc)) from None


def stop(process: subprocess.Popen, info: dict) -> None:
    left = stop_emulator(process, info)
    if left:
        raise SystemExit(f"the plant process {left} outlived the emulator (killed now)")


def station_run(port: str, duration_s: float, log_path: Path | None = None) -> dict:
    controller = SpeedController()
    with open(log_path or os.devnull, "w", newline="") as log:
        recorder = Recorder(log, tuple(controller.diagnostics()))
        station = Station(open_serial(port), controller, recorder,
                          StationConfig(watchdog_timeout_s=2.0))
        station.connect()
        summary = station.run(duration_s)
        station.link.close()
    return summary


def paced(folder: Path, mode: str, duration_s: float) -> tuple[float, float]:
    """Exchanges per wall second at 115200 baud, paced: over the whole run, and from the
    median time between commands (what the link does when the machine does not stall)."""
    process, info = start(folder, lockstep=mode == "lockstep", pace=True,
                          extra=("--baud", "115200"))
    log = folder / f"paced-{mode}.csv"
    try:
        summary = station_run(info["port"], duration_s, log)
    finally:
        stop(process, info)
    with open(log, newline="") as stream:
        sent = [float(r["wall_time_s"]) for r in csv.DictReader(stream)
                if r["direction"] == "tx" and r["msg_type"] == "SET_DUTY"]
    periods = [b - a for a, b in zip(sent, sent[1:], strict=False)]
    return summary["control_cycles"] / summary["wall_time_s"], 1.0 / statistics.median(periods)


def unpaced(folder: Path, duration_s: float) -> dict:
    """Also the CPU each process spent per cycle: a figure a busy machine does not move."""
    process, info = start(folder, lockstep=True, pace=False)
    try:
        board0, plant0, host0 = cpu_seconds(process.pid), cpu_seconds(info["plant_pid"]), time.process_time()
        summary = station_run(info["port"], duration_s)
        cycles = summary["control_cycles"]
        summary["cpu_us_per_cycle"] = {
            "host": (time.process_time() - host0) / cycles * 1e6,
            "boards": (cpu_seconds(process.pid) - board0) / cycles * 1e6,
            "plant": (cpu_seconds(info["plant_pid"]) - plant0) / cycles * 1e6,
        }
    finally:
        stop(process, info)
    stats = json.loads((folder / "board-stats.json").read_text())
    # Every SET_DUTY (the cycles, the first and the stopping one) asks the plant once; so
    # do the start-up sample and the CONFIGURE-free handshake, none.
    summary["plant_requests_per_cycle"] = (stats["plant_requests"] - 1) / (cycles + 2)
    return summary


def end_to_end(folder: Path, duration_s: float, together: bool) -> float:
    """Launch to reaped. ``together``: the host starts with the emulator and takes the port
    from its ready file; otherwise it starts once the emulator is ready."""
    ready = folder / "ready.json"
    if ready.exists():
        ready.unlink()
    started = time.monotonic()
    # Each repeat writes over the last one's scratch logs: --force.
    drive = [*DRIVE, "--duration", str(duration_s), "--watchdog", "2", "--log", str(folder / "link.csv"),
             "--force"]
    emulator = subprocess.Popen([sys.executable, "-m", "rover_hil", "emulate", "--pty", "--lockstep",
                                 "--no-pace", "--ready-file", str(ready), "--truth-log",
                                 str(folder / "truth.csv"), "--force"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        if together:
            command = [*drive, "--ready-file", str(ready)]
        else:
            info = wait_for_ready_file(ready, 300, lambda: None if emulator.poll() is None
                                       else "the emulator exited during start-up")
            command = [*drive, "--port", info["port"]]
        result = subprocess.run(command, capture_output=True, text=True, timeout=300)
        if result.returncode != 0:
            raise SystemExit(f"drive failed: {result.stderr}")
    except SessionError as exc:
        raise SystemExit(str(exc)) from None
    finally:
        stop_emulator(emulator, None)
    return time.monotonic() - started


def demo_command(folder: Path) -> float:
    """The whole `rover-hil demo`: fig12 twice (speed, then slip control), with plots."""
    started = time.monotonic()
    subprocess.run([*CLI, "demo", "--out", str(folder / "demo")], check=True, capture_output=True,
                   timeout=300)
    return time.monotonic() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quick", action="store_true",
                        help="short runs, lockstep only, no demo command (a smoke test)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    paced_s, run_s = (0.3, 0.5) if args.quick else (5.0, 12.0)
    floor_s = 0.3 if args.quick else 3.0
    budget = link_budget(115_200)
    results: dict = {"link_budget_115200": budget.as_dict(), "python": platform.python_version(),
                     "cpus": os.cpu_count(), "repeat": args.repeat, "quick": args.quick}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # Warm-up: numba's cache and the OS's file cache, so that no figure pays for them.
        unpaced(folder, 0.1)
        wire = budget.lockstep_exchanges_per_s
        modes = ("lockstep",) if args.quick else ("lockstep", "realtime")
        floors = []

        def beside_floor(measure):
            floors.append(floor(floor_s))
            return measure()

        for mode in modes:
            runs = [beside_floor(lambda mode=mode: paced(folder, mode, paced_s))
                    for _ in range(args.repeat)]
            mean_rate = statistics.median(r[0] for r in runs)
            median_rate = statistics.median(r[1] for r in runs)
            results[f"paced_{mode}_exchanges_per_s"] = mean_rate
            results[f"paced_{mode}_fraction_of_wire"] = mean_rate / wire
            results[f"paced_{mode}_median_exchanges_per_s"] = median_rate
            results[f"paced_{mode}_median_fraction_of_wire"] = median_rate / wire
        runs = [beside_floor(lambda: unpaced(folder, run_s)) for _ in range(args.repeat)]
        results["floor"] = {name: statistics.median(f[name] for f in floors) for name in floors[0]}
        results["unpaced_lockstep_cycles_per_s"] = statistics.median(r["wall_cycles_per_s"] for r in runs)
        results["unpaced_lockstep_cycles"] = runs[0]["control_cycles"]
        results["unpaced_cpu_us_per_cycle"] = {
            name: statistics.median(r["cpu_us_per_cycle"][name] for r in runs)
            for name in ("host", "boards", "plant")}
        results["unpaced_cpu_us_per_cycle"]["total"] = statistics.median(
            sum(r["cpu_us_per_cycle"].values()) for r in runs)
        results["plant_requests_per_cycle"] = statistics.median(
            r["plant_requests_per_cycle"] for r in runs)
        results["load_average_1min"] = os.getloadavg()[0]
        results["end_to_end_wall_s"] = statistics.median(end_to_end(folder, run_s, True)
                                                         for _ in range(args.repeat))
        results["end_to_end_sequential_wall_s"] = statistics.median(
            end_to_end(folder, run_s, False) for _ in range(args.repeat))
        if not args.quick:
            results["demo_command_wall_s"] = statistics.median(demo_command(folder)
                                                               for _ in range(args.repeat))
        results["simulated_s"] = run_s
    if args.json:
        print(json.dumps(results))
        return
    wire = budget.lockstep_exchanges_per_s
    print(f"link budget at 115200 baud: TELEMETRY {budget.telemetry_wire_bytes} B, SET_DUTY "
          f"{budget.set_duty_wire_bytes} B, exchange {budget.exchange_time_s * 1e3:.2f} ms, "
          f"at most {wire:.1f} exchanges/s")
    bare = results["floor"]
    print(f"the machine's floor (no-work processes, same bytes): paced "
          f"{bare['paced_fraction_of_wire']:.3f} of the wire over the run, "
          f"{bare['paced_median_fraction_of_wire']:.3f} per exchange (median); unpaced "
          f"{bare['unpaced_exchanges_per_s']:.0f} exchanges/s at "
          f"{bare['unpaced_cpu_us_per_exchange']:.0f} µs of CPU each (three processes)")
    for mode in modes:
        run, median = (results[f"paced_{mode}_fraction_of_wire"],
                       results[f"paced_{mode}_median_fraction_of_wire"])
        print(f"paced {mode:8s}: {results[f'paced_{mode}_exchanges_per_s']:6.1f} exchanges/s = "
              f"{run:.3f} of the wire over the run ({run / bare['paced_fraction_of_wire']:.2f} of "
              f"the floor); per exchange (median) {median:.3f} "
              f"({median / bare['paced_median_fraction_of_wire']:.2f} of the floor) (target >= 0.9)")
    cpu = results["unpaced_cpu_us_per_cycle"]
    rate = results["unpaced_lockstep_cycles_per_s"]
    print(f"unpaced lockstep: {rate:.0f} control cycles/s (target >= 2500; "
          f"{rate / bare['unpaced_exchanges_per_s']:.2f} of the floor); CPU per cycle "
          f"{cpu['total']:.0f} µs in all (target <= 300; "
          f"{cpu['total'] / bare['unpaced_cpu_us_per_exchange']:.1f} times the floor's): host "
          f"{cpu['host']:.0f} µs, boards {cpu['boards']:.0f} µs, plant {cpu['plant']:.0f} µs; "
          f"{results['plant_requests_per_cycle']:.2f} plant requests per cycle")
    print(f"machine load average (1 min) at the end: {results['load_average_1min']:.2f} on "
          f"{results['cpus']} CPUs")
    print(f"{run_s:g} s simulated, emulator + drive processes from launch to exit: "
          f"{results['end_to_end_wall_s']:.2f} s started together (target <= 3 s), "
          f"{results['end_to_end_sequential_wall_s']:.2f} s with drive started once the "
          "emulator is ready")
    if "demo_command_wall_s" in results:
        print("`rover-hil demo` (fig12 twice, 12 s simulated each), the whole command: "
              f"{results['demo_command_wall_s']:.2f} s")


if __name__ == "__main__":
    main()
