"""``rover-hil demo``: the paper's Fig. 12 over the HIL loop, speed control then slip control.

Each run is the real harness (`rover_hil.scenarios.run`): the emulated boards and their
plant in a child process, the host station in this one, over a real pty in lockstep.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import click

from rover_hil.host.estimation.velocity import VELOCITY_SOURCES
from rover_hil.outputs import OutputError, prepare_folder, write_atomically

from .options import controller_from, end_progress_line, show_progress


@click.command(short_help="The paper's Fig. 12 over the HIL loop: speed control, then slip control.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("demo-out"), show_default=True, help="Folder for the logs, plots and summary.")
@click.option("--scenario", "scenario_name", default="fig12", show_default=True,
              help="A built-in scenario (fig12, fig12-steep, hump) or a scenario TOML file.")
@click.option("--velocity-source", type=click.Choice(tuple(VELOCITY_SOURCES)),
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
@click.option("--force", is_flag=True, help="Write into an --out folder that holds an earlier run.")
@click.option("--json", "as_json", is_flag=True, help='Print {"speed": {...}, "slip": {...}} as JSON.')
def demo(out_dir, scenario_name, velocity_source, slip_target, seed, pace, link, force, as_json):
    """The paper's Fig. 12 over the HIL loop: speed control, then slip-based control.

    Each run starts an emulated rover (boards + plant, `rover-hil emulate`) and the host
    station in separate processes over a real pty, in lockstep. The rover starts at
    rest, accelerates on level sand, then meets a slope. Writes, per controller,
    link.csv (every frame) and truth.csv (the plant's ground truth) under
    OUT/speed and OUT/slip, and SCENARIO.png (slip vs time), panels.png (duty, wheel
    speed, travel speed, sinkage, position), summary.md and summary.json into OUT.
    --velocity-source and --slip-target apply to the slip run. SIGINT, SIGTERM or SIGHUP
    stop the demo: the current run ends with zero duties, no other run starts, no table
    or plot is written, and the exit status is 128 + the signal's number (130 for
    Ctrl-C)."""
    from rover_hil.host.shutdown import Interrupted, StopSignals
    from rover_hil.reports.traction import figure_name, format_table, plot_fig12, plot_panels
    from rover_hil.scenarios import ScenarioError, load_scenario
    from rover_hil.scenarios.run import RunError, run_scenario

    try:
        scenario = load_scenario(scenario_name)
    except ScenarioError as exc:
        raise click.BadParameter(str(exc), param_hint="--scenario") from None
    try:
        prepare_folder(out_dir, force=force)
    except OutputError as exc:
        raise click.ClickException(str(exc)) from None
    started = time.monotonic()
    summaries, truths = {}, {}
    for name in ("speed", "slip"):
        click.echo(f"{scenario.name}: {name} control ...", err=True)
        slip_only = ({"slip_target": slip_target, "velocity_source": velocity_source}
                     if name == "slip" else {})
        controller = controller_from(name, scenario, **slip_only)
        label = f"  {name:5s} "
        stops = StopSignals()
        try:
            with stops:
                summaries[name], truths[name] = run_scenario(
                    out_dir / name, scenario, controller, seed=seed, pace=pace, link=link,
                    progress=lambda done, total, label=label: show_progress(done, total, label),
                    stops=stops, force=force)
        except RunError as exc:
            raise click.ClickException(str(exc)) from None
        except Interrupted:
            truths[name] = None
        finally:
            end_progress_line()
        if truths[name] is None:  # interrupted: nothing partial is shown as whole
            click.echo(f"interrupted by {stops.name or 'SIGINT'} during the {name} run: it "
                       f"stopped with zero duties; no table or plots written (its logs are in "
                       f"{out_dir / name})", err=True)
            sys.exit(128 + (stops.signum or signal.SIGINT))
    title = f"{scenario.name}: {scenario.description}"
    plot_name = figure_name(scenario.name)
    plot_fig12(truths, out_dir / plot_name, title, scenario.terrain.get("start_x_m"))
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
    table = format_table(results)
    write_atomically(out_dir / "summary.json", json.dumps(results, indent=1) + "\n", "summary")
    write_atomically(out_dir / "summary.md", f"# {title}\n\n{table}\n", "summary")
    wall = time.monotonic() - started
    if as_json:
        click.echo(json.dumps(results))
        return
    over = "a pty" if link == "serial" else "CAN through an emulated SLCAN adapter on a pty"
    click.echo(f"\n{title} — {wall:.1f} s wall for both runs over {over}\n")
    click.echo(table)
    click.echo(f"\n{plot_name}, panels.png, summary.md, summary.json and the logs are in {out_dir}")


commands = [demo]
