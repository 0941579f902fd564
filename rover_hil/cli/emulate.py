"""``rover-hil emulate``: the emulated boards and their plant, on a pty, a port or a CAN bus.

The terrain (a short form, or a scenario's) and the wheel model file are resolved and
checked here, before the slow plant start; the boards get a terrain spec and a path.
"""

from __future__ import annotations

import json

import click

from firmware_sim.config import BoardConfig
from firmware_sim.emulator import EmulatorError, ServeOptions, serve

from .can_options import can_bus_options, can_config_from


@click.command()
@click.option("--link", type=click.Choice(("serial", "can")), default="serial", show_default=True,
              help="The host link: RS-232C frames on a serial port or pty, or CAN frames on a "
                   "python-can bus (with no --can-interface: an emulated SLCAN USB-CAN adapter "
                   "on a new pty, for python-can's slcan driver).")
@click.option("--pty", "use_pty", is_flag=True,
              help="Listen on a new pseudo-terminal (the default); prints its /dev/pts/N.")
@click.option("--port", default=None, metavar="PATH",
              help="Serve on this serial device or pyserial URL instead of a pty.")
@click.option("--pty-link", default=None, metavar="PATH",
              help="A stable name for the pty (serial, or the emulated SLCAN adapter's), as "
                   "udev's /dev/serial/by-id/... for a USB adapter: a symbolic link to the "
                   "current pty, removed while a `disconnect` fault has it unplugged and "
                   "pointed at the new pty after; the ready file names it. Refused if PATH "
                   "exists and is not a stale link to a vanished pty; removed at exit.")
@click.option("--baud", type=click.IntRange(min=50, max=4_000_000), default=115_200,
              show_default=True, help="Line rate, 8N1.")
@click.option("--pace/--no-pace", default=None,
              help="Pace bytes at the baud rate (CAN: frames at the bitrate). Default: on for "
                   "a pty, off for --port (a UART paces itself); CAN: on in realtime, off in "
                   "lockstep.")
@click.option("--lockstep/--realtime", "lockstep", default=False, show_default=True,
              help="Lockstep: the plant advances one control period per SET_DUTY, as fast as "
                   "the loop goes, reproducible with a seed. Realtime: the plant follows the "
                   "wall clock.")
@click.option("--terrain", default="flat", show_default=True,
              help="flat, slope:ANGLE_DEG[:START_X_M], hump[:HEIGHT_M[:SIDE]], or a scenario "
                   "(fig12, fig12-steep, hump or a .toml file) whose terrain to use.")
@click.option("--scenario", default=None, metavar="NAME|FILE",
              help="Same as --terrain NAME|FILE: the scenario's terrain.")
@click.option("--suspension", type=click.Choice(("bogie", "rigid")), default="bogie",
              show_default=True)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the sensor noise and biases.")
@click.option("--control-period", type=click.FloatRange(min=0.001, max=1.0), default=0.01,
              show_default=True, help="Lockstep period (s) when the host asks for telemetry rate 0.")
@click.option("--telemetry-rate", type=click.FloatRange(min=0.0, max=1000.0), default=None,
              help="Power-up telemetry rate (Hz): default 50 in realtime, 0 in lockstep; the "
                   "host's CONFIGURE sets it.")
@click.option("--watchdog", type=click.FloatRange(min=0.0, max=65.535),
              default=BoardConfig.watchdog_timeout_s, show_default=True,
              help="Power-up watchdog timeout (s), the same as drive's default; CONFIGURE "
                   "sets it.")
@click.option("--response-time", type=click.FloatRange(min=0.0, max=1.0),
              default=BoardConfig.response_time_s, show_default=True,
              help="Paced: the firmware's time (s) from a command's last byte to its answer's "
                   "first, however long the plant process takes.")
@click.option("--truth-log", type=click.Path(dir_okay=False), default=None,
              help="Write the plant's ground truth (CSV) here.")
@click.option("--force", is_flag=True, help="Overwrite an existing --truth-log.")
@click.option("--new-host", type=click.Choice(("restart", "continue")), default="restart",
              show_default=True,
              help="Lockstep: a new host session (its first IDENTIFY) starts the scenario "
                   "again (a fresh plant at board time 0, its truth log in TRUTH.N.csv), or "
                   "continues the run where the last host left it.")
@click.option("--ready-file", type=click.Path(dir_okay=False), default=None,
              help='Write {"port", "pid", "plant_pid", ...} as JSON here once accepting bytes; '
                   "port is the --pty-link if given, else the pty: then, during a "
                   "`disconnect`, null with \"unplugged\": true, and the new pty after "
                   "(rewritten atomically).")
@click.option("--stats-file", type=click.Path(dir_okay=False), default=None,
              help="Write the boards' counters as JSON here on exit.")
@click.option("--model", "model", default=None, metavar="FILE",
              help="Run the plant with this fitted wheel model (the model.json of "
                   "`rover-hil discrepancy ... --out DIR`): its parameters, options and "
                   "physical effects. Default: the paper's dry sand, no effects.")
@can_bus_options
@click.option("--fault", "fault_specs", multiple=True, metavar="SPEC",
              help="Inject a fault: KIND[:PARAM=VALUE,...][@START_S[+DURATION_S]] in board "
                   "time, e.g. byte_loss:rate=0.01@2+3 (repeatable; `rover-hil faults` lists "
                   "the kinds). Added to the --scenario's [[faults]]; logged beside the truth "
                   "log (truth-faults.csv).")
@click.option("--effect", "effect_specs", multiple=True, metavar="NAME=VALUE",
              help="Run the plant with a rover effect, e.g. motor_friction=0.2 or "
                   "motor_friction=0.2,0.01 (all its parameters in order; repeatable; "
                   "`rover-hil effects` lists them). Overrides the same effect of the "
                   "--scenario's [effects] and of the --model's.")
@click.option("--json", "as_json", is_flag=True, help="Print the exit statistics as JSON.")
def emulate(link, use_pty, port, pty_link, baud, pace, lockstep, terrain, scenario, suspension, seed,
            control_period, telemetry_rate, watchdog, response_time, truth_log, force, new_host,
            ready_file, stats_file, model, fault_specs, effect_specs, as_json, **can_kwargs):
    """Emulated rover boards and the plant behind them, until SIGINT, SIGTERM or SIGHUP.

    In --lockstep a new host session (an IDENTIFY after the plant has moved) starts the
    scenario again (--new-host), its injected faults too."""
    can_config = can_config_from(can_kwargs)
    if use_pty and port:
        raise click.UsageError("give either --pty or --port, not both")
    if link == "can" and (use_pty or port):
        raise click.UsageError("--pty and --port are for --link serial; a CAN bus is "
                               "--can-interface/--can-channel")
    if link == "serial" and can_config.any_given:
        raise click.UsageError("the --can-* options need --link can")
    if pty_link is not None and (port or can_config.names_a_bus):
        raise click.UsageError("--pty-link names the emulator's own pty: not with --port or a "
                               "named CAN bus")
    if scenario is not None:
        terrain = scenario
    terrain_spec = _terrain(terrain)
    scenario_file = _scenario_file(scenario)
    faults = _faults(scenario_file, fault_specs, link)
    model_description = _model_description(model)
    rover_effects = _rover_effects(model, scenario_file, effect_specs)
    if rover_effects:
        model_description += f"; rover effects {', '.join(f'{n}={v[0]:g}' for n, v in rover_effects)}"
    try:
        config = BoardConfig(time_mode="lockstep" if lockstep else "realtime",
                             control_period_s=control_period, telemetry_rate_hz=telemetry_rate,
                             watchdog_timeout_s=watchdog, seed=seed,
                             response_time_s=response_time)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    options = ServeOptions(port=port, pty_link=pty_link, baud=baud, pace=pace, terrain=terrain_spec,
                           terrain_name=terrain, suspension=suspension, truth_log=truth_log,
                           ready_file=ready_file, stats_file=stats_file, link=link,
                           can=can_config, model=model, model_description=model_description,
                           faults=faults, new_host=new_host, force=force,
                           rover_effects=rover_effects)
    try:
        # With --json, stdout is the JSON alone: the human lines go to stderr.
        stats = serve(config, options, announce=lambda text: click.echo(text, err=as_json))
    except EmulatorError as exc:
        raise click.ClickException(str(exc)) from None
    if as_json:
        click.echo(json.dumps(stats))
    elif "board" not in stats:  # a signal during start-up: the boards never ran
        click.echo("stopped during start-up")
    else:
        board = stats["board"]
        click.echo(f"stopped: {board['frames_rx']} frames in, {board['frames_tx']} out, "
                   f"board time {stats['board_time_s']:.3f} s")


def _terrain(text: str) -> dict:
    """The terrain spec of ``--terrain``/``--scenario``, built once to check it."""
    from rover_hil.plant.terrain import TerrainError, terrain_from_spec
    from rover_hil.scenarios import resolve_terrain

    try:
        spec = resolve_terrain(text)
        terrain_from_spec(spec)
    except TerrainError as exc:
        raise click.ClickException(str(exc)) from None
    return spec


def _scenario_file(scenario: str | None):
    """The scenario ``--scenario`` names, loaded once; None for none or a terrain's short
    form (which has no faults or effects)."""
    from rover_hil.plant.terrain import TerrainError, parse_terrain
    from rover_hil.scenarios import ScenarioError, load_scenario

    if scenario is None:
        return None
    try:
        parse_terrain(scenario)
        return None
    except TerrainError:
        pass
    try:
        return load_scenario(scenario)
    except ScenarioError as exc:
        raise click.UsageError(str(exc)) from None


def _faults(scenario, specs: tuple[str, ...], link: str) -> tuple:
    """The scenario's [[faults]] then the --fault specs, each checked for ``link``."""
    from rover_hil.fault_catalog import FaultError, check_link, parse_fault

    faults = list(scenario.faults) if scenario is not None else []
    try:
        faults += [parse_fault(text) for text in specs]
        for spec in faults:
            check_link(spec, link)
    except FaultError as exc:
        raise click.UsageError(str(exc)) from None
    return tuple(faults)


def _rover_effects(model: str | None, scenario, specs: tuple[str, ...]) -> tuple:
    """The model file's rover effects, then the scenario's [effects], then --effect: a later
    one replaces an earlier one of the same name."""
    from rover_hil.plant.build import model_rover_effects
    from rover_hil.plant.effects import RoverEffectError, parse_effect
    from rover_hil.wheel.errors import ModelFileError

    chosen: dict = {}
    try:
        if model is not None:
            chosen.update(model_rover_effects(model))
        if scenario is not None:
            chosen.update(scenario.rover_effects)
        chosen.update(parse_effect(text) for text in specs)
    except ModelFileError as exc:
        raise click.ClickException(str(exc)) from None
    except RoverEffectError as exc:
        raise click.UsageError(str(exc)) from None
    return tuple(chosen.items())


def _model_description(path: str | None) -> str:
    """The plant's wheel model in one line; a file the plant cannot run is one sentence."""
    if path is None:
        return ServeOptions.model_description
    from rover_hil.plant.build import describe_model, load_plant_model
    from rover_hil.wheel.errors import ModelFileError

    try:
        return describe_model(load_plant_model(path), path)
    except ModelFileError as exc:
        raise click.ClickException(str(exc)) from None


commands = [emulate]
