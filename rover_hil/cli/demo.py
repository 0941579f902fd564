"""``rover-hil emulate``, ``drive`` and ``demo``: the closed loop over the serial link.

- ``emulate`` (defined in `firmware_sim.cli`, also ``python -m firmware_sim``): the
  emulated boards and the plant process behind them, on a new pty or a given port.
- ``drive`` (defined in `rover_hil.host.cli`, also ``python -m rover_hil.host``):
  the host station against whatever is on a port, emulated or real.
- ``demo``: both, in separate processes over a real pty, and a scenario end to end.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import click

from rover_hil.cli.drive import run_station

from .can_options import CanSettings

# ---- demo ----------------------------------------------------------------------------------

def _process_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:  # a zombie nobody reaped yet has exited all the same
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")
    except (OSError, IndexError):
        return True


def start_emulator(out_dir: Path, *, terrain: str, seed: int, pace: bool, lockstep: bool = True,
                   extra: tuple[str, ...] = (), timeout_s: float = 300.0, link: str = "serial"):
    """Start ``python -m firmware_sim`` (= ``rover-hil emulate``) on a pty (serial), or with
    an emulated SLCAN adapter on a pty (CAN); wait until ready."""
    ready = out_dir / "emulator-ready.json"
    with contextlib.suppress(FileNotFoundError):
        ready.unlink()
    where = ["--pty"] if link == "serial" else ["--link", "can"]
    command = [sys.executable, "-m", "rover_hil", "emulate", *where, "--pace" if pace else "--no-pace",
               "--lockstep" if lockstep else "--realtime",
               "--terrain", terrain, "--seed", str(seed), "--truth-log", str(out_dir / "truth.csv"),
               "--ready-file", str(ready), "--stats-file", str(out_dir / "board-stats.json"), *extra]
    console = open(out_dir / "emulator.log", "w")  # noqa: SIM115 - handed to the child
    process = subprocess.Popen(command, stdout=console, stderr=subprocess.STDOUT,
                               stdin=subprocess.DEVNULL)
    console.close()
    deadline = time.monotonic() + timeout_s
    while not ready.exists():
        if process.poll() is not None:
            lines = (out_dir / "emulator.log").read_text().strip().splitlines()
            raise click.ClickException(f"the emulator exited during start-up: "
                                       f"{lines[-1] if lines else 'no message'}")
        if time.monotonic() > deadline:
            stop_emulator(process, None)
            raise click.ClickException(f"the emulator did not become ready within {timeout_s:g} s")
        time.sleep(0.005)
    return process, json.loads(ready.read_text())


def stop_emulator(process, info: dict | None, timeout_s: float = 15.0) -> list[int]:
    """SIGTERM the emulator, reap it, and return the pids still alive (should be none)."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    left = []
    if info is not None and not _process_gone(info["plant_pid"]):
        left.append(info["plant_pid"])
        with contextlib.suppress(ProcessLookupError):
            os.kill(info["plant_pid"], signal.SIGKILL)
    return left


def run_one(out_dir: Path, scenario, controller_name: str, *, seed: int, pace: bool,
            velocity_source: str, slip_target: float | None, label: str,
            link: str = "serial") -> dict:
    """One controller on one scenario, emulator and station in separate processes over a
    pty, in lockstep; returns the station's summary with the truth metrics under
    ``truth``."""
    from rover_hil.cli.drive import controller_from, link_from_ready, show_progress
    from rover_hil.host.station import StationConfig
    from rover_hil.reports.traction import load_truth, run_metrics

    out_dir.mkdir(parents=True, exist_ok=True)
    controller = controller_from(controller_name, scenario, slip_target=slip_target,
                                 velocity_source=velocity_source)
    process, info = start_emulator(out_dir, terrain=scenario.source_arg, seed=seed, pace=pace,
                                   link=link)
    try:
        # The watchdog is generous: the demo is about traction, not about a loaded machine.
        can_log = CanSettings(log=str(out_dir / "can.log")) if link == "can" else None
        summary = run_station(link_from_ready(info, can=can_log), controller=controller,
                              duration_s=scenario.duration_s, log_path=out_dir / "link.csv",
                              station_config=StationConfig(watchdog_timeout_s=2.0),
                              progress=lambda done, total: show_progress(done, total, label))
    finally:
        orphans = stop_emulator(process, info)
    if orphans:
        raise click.ClickException(f"the plant process {orphans} outlived the emulator (killed now)")
    if summary["stopped_by"].startswith("fault"):
        raise click.ClickException(f"the board reported a fault ({summary['fault']['fault_flags']})")
    summary["truth"] = run_metrics(load_truth(out_dir / "truth.csv"))
    return summary


@click.command(short_help="The paper's Fig. 12 over the HIL loop: speed control, then slip control.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("demo-out"), show_default=True, help="Folder for the logs, plots and summary.")
@click.option("--scenario", "scenario_name", default="fig12", show_default=True,
              help="A built-in scenario (fig12, fig12-steep, hump) or a scenario TOML file.")
@click.option("--velocity-source", type=click.Choice(("external", "imu", "fused")),
              default="external", show_default=True,
              help="Travel-velocity source of the slip controller's slip estimate.")
@click.option("--slip-target", type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True),
              default=None, help="Desired slip sd.  [default: the scenario's]")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the boards' sensor noise.")
@click.option("--pace/--no-pace", default=False, show_default=True,
              help="Pace the link at 115200 baud (about 100 cycles/s), or the CAN bus at "
                   "500 kbit/s, instead of running flat out.")
@click.option("--link", type=click.Choice(("serial", "can")), default="serial", show_default=True,
              help="The host link: RS-232C frames over a pty, or CAN frames through an emulated "
                   "SLCAN USB-CAN adapter on a pty (python-can's slcan driver on the host).")
@click.option("--json", "as_json", is_flag=True, help='Print {"speed": {...}, "slip": {...}} as JSON.')
def demo(out_dir, scenario_name, velocity_source, slip_target, seed, pace, link, as_json):
    """The paper's Fig. 12 over the HIL loop: speed control, then slip-based control.

    Each run starts an emulated rover (boards + plant, `rover-hil emulate`) and the host
    station in separate processes over a real pty, in lockstep. The rover starts at
    rest, accelerates on level sand, then meets a slope. Writes, per controller,
    link.csv (every frame) and truth.csv (the plant's ground truth) under
    OUT/speed and OUT/slip, and fig12.png (slip vs time), panels.png (duty, wheel
    speed, travel speed, sinkage, position), summary.md and summary.json into OUT."""
    from rover_hil.reports.traction import (
        format_table,
        load_truth,
        plot_fig12,
        plot_panels,
        slope_start_time_s,
    )
    from rover_hil.scenarios import ScenarioError, load_scenario

    try:
        scenario = load_scenario(scenario_name)
    except ScenarioError as exc:
        raise click.BadParameter(str(exc), param_hint="--scenario") from None
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise click.ClickException(f"cannot create output folder {out_dir}: {exc.strerror}") from None
    started = time.monotonic()
    summaries = {}
    for name in ("speed", "slip"):
        click.echo(f"{scenario.name}: {name} control ...", err=True)
        summaries[name] = run_one(out_dir / name, scenario, name, seed=seed, pace=pace,
                                  velocity_source=velocity_source, slip_target=slip_target,
                                  label=f"  {name:5s} ", link=link)
    truths = {name: load_truth(out_dir / name / "truth.csv") for name in summaries}
    start_x = scenario.terrain_spec.get("start_x_m")
    onset = slope_start_time_s(truths["speed"], start_x) if start_x is not None else None
    title = f"{scenario.name}: {scenario.description}"
    plot_fig12(truths, out_dir / "fig12.png", title, onset)
    plot_panels(truths, out_dir / "panels.png", title)
    results = {}
    for name, summary in summaries.items():
        link_stats = {key: summary[key] for key in ("link", "frames_rx", "frames_tx", "crc_errors",
                                                    "seq_gaps", "nacks", "control_cycles",
                                                    "duration_s", "wall_time_s")}
        if "bus" in summary:
            link_stats["bus"] = summary["bus"]
        results[name] = {**summary["truth"], "scenario": scenario.name, "seed": seed,
                         "link": link_stats, "files": {"link": str(out_dir / name / "link.csv"),
                                                 "truth": str(out_dir / name / "truth.csv")}}
    results["slip"]["velocity_source"] = velocity_source
    table = format_table({name: r for name, r in results.items()})
    (out_dir / "summary.json").write_text(json.dumps(results, indent=1) + "\n")
    (out_dir / "summary.md").write_text(f"# {title}\n\n{table}\n")
    wall = time.monotonic() - started
    if as_json:
        click.echo(json.dumps(results))
        return
    over = "a pty" if link == "serial" else "CAN through an emulated SLCAN adapter on a pty"
    click.echo(f"\n{title} — {wall:.1f} s wall for both runs over {over}\n")
    click.echo(table)
    click.echo(f"\nfig12.png, panels.png, summary.md, summary.json and the logs are in {out_dir}")


commands = [demo]
