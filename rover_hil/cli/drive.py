"""``rover-hil drive``: the host station against the boards on a port, emulated or real.

Defined here rather than in ``rover_hil.cli`` so that ``python -m rover_hil.host``
starts the host without importing the rest of the command line: the same command
either way.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import click

from rover_hil.cli.can_options import CanSettings, can_bus_options, can_settings_from
from rover_hil.host.control import CONTROLLERS
from rover_hil.host.recorder import BASE_COLUMNS

_LOG_HELP = (
    "The log (--log) is CSV, one row per frame sent or received and per decoder error: "
    + ", ".join(BASE_COLUMNS)
    + ", then every message field in SI units (protocol/SPEC.md), diag_* controller "
    "diagnostics on SET_DUTY rows, diagnostics_extra. wall_time_s is the host's clock; all "
    "other columns are identical between two lockstep runs with one seed."
)


def _controller_kwargs(options: tuple[str, ...]) -> dict[str, float | str]:
    """``NAME=VALUE`` pairs; a VALUE that reads as a number is passed as one."""
    kwargs: dict[str, float | str] = {}
    for option in options:
        name, sep, value = option.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise click.BadParameter(f"{option!r}: use NAME=VALUE", param_hint="--set")
        try:
            kwargs[name.strip()] = float(value)
        except ValueError:
            kwargs[name.strip()] = value.strip()
    return kwargs


def make_controller(name: str, options: tuple[str, ...] = ()):
    return _build_controller(name, _controller_kwargs(options))


def controller_from(name: str, scenario=None, *, slip_target: float | None = None,
                    velocity_source: str | None = None, options: tuple[str, ...] = ()):
    """A controller from its name: the scenario's settings for it, then the explicit
    options (``--slip-target``, ``--velocity-source``), then ``--set`` pairs."""
    kwargs: dict = dict(getattr(scenario, name, {}) or {}) if scenario is not None else {}
    if name == "slip":
        if slip_target is not None:
            kwargs["target_slip"] = slip_target
        if velocity_source is not None:
            kwargs["estimator"] = velocity_source
    elif slip_target is not None or velocity_source not in (None, "external"):
        raise click.UsageError("--slip-target and --velocity-source apply to --controller slip")
    kwargs.update(_controller_kwargs(options))
    return _build_controller(name, kwargs)


def _build_controller(name: str, kwargs: dict):
    try:
        return CONTROLLERS[name](**kwargs)
    except TypeError as exc:
        raise click.BadParameter(f"controller {name!r} does not take {sorted(kwargs)}: {exc}",
                                 param_hint="--set") from None
    except ValueError as exc:
        raise click.BadParameter(f"controller {name!r}: {exc}", param_hint="--set") from None


def wait_for_ready_file(path: Path, timeout_s: float) -> dict:
    """The JSON an emulator writes once it accepts bytes; waits for it to appear."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            info = json.loads(path.read_text())
            if isinstance(info, dict) and isinstance(info.get("port"), str):
                return info
            raise click.ClickException(f"{path} is not an emulator's ready file (no port in it)")
        except FileNotFoundError:
            pass
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise click.ClickException(f"{path} is not an emulator's ready file (not JSON)") from None
        except OSError as exc:
            raise click.ClickException(f"cannot read {path}: {exc.strerror}") from None
        if time.monotonic() > deadline:
            raise click.ClickException(f"no emulator wrote {path} within {timeout_s:g} s")
        time.sleep(0.005)


def _open_log(path: Path | None):
    if path is None:
        return None
    try:
        return open(path, "w", newline="", buffering=1 << 16)  # noqa: SIM115 - closed by the caller
    except OSError as exc:
        raise click.ClickException(f"cannot write the log {path}: {exc.strerror}") from None


def show_progress(done_s: float, total_s: float, label: str = "") -> None:
    """A status line rewritten in place on a terminal's stderr (a --json stdout stays
    pure; logs and pipes get nothing, so errors stay one sentence)."""
    if sys.stderr.isatty():
        click.echo(f"\r{label}t = {done_s:6.2f} / {total_s:g} s board time ", err=True, nl=False)


@dataclass(frozen=True)
class LinkSpec:
    """Where the boards are: a serial port at a baud rate, or a CAN bus."""

    kind: str = "serial"  # or "can"
    port: str | None = None
    baud: int = 115_200
    can: CanSettings = CanSettings()

    def open(self):
        """The host's transport; `TransportError` with one sentence if it cannot open."""
        if self.kind == "can":
            from rover_hil.transport.can_bus import CanTransport

            return CanTransport.open(self.can.resolved(), board_node=self.can.node,
                                     log_path=self.can.log)
        from rover_hil.transport import SerialTransport

        return SerialTransport(self.port, self.baud)


def link_from_ready(info: dict, link: str | None = None, *, baud: int | None = None,
                    can: CanSettings | None = None) -> LinkSpec:
    """The link an emulator's ready file describes; explicit options win."""
    kind = link or info.get("link", "serial")
    if kind != info.get("link", "serial"):
        raise click.UsageError(f"the emulator's ready file is for a {info.get('link', 'serial')} "
                               f"link, not {kind}")
    if kind == "serial":
        return LinkSpec("serial", info["port"], baud or info.get("baud") or 115_200)
    given = can or CanSettings()
    options = {**info.get("can_options", {}), **given.options}
    return LinkSpec("can", can=replace(
        given, interface=given.interface or info["can_interface"],
        channel=given.channel or info["can_channel"], bitrate=given.bitrate or info["can_bitrate"],
        node=info.get("can_node", given.node), options=options))


def run_station(link: LinkSpec, *, controller, duration_s: float, log_path: Path | None,
                station_config, progress=None) -> dict:
    """Open the link, run the station, return its summary; user errors as ClickException."""
    from rover_hil.host.recorder import Recorder
    from rover_hil.host.station import Station, StationError
    from rover_hil.transport import TransportError

    try:
        transport = link.open()
    except TransportError as exc:
        raise click.ClickException(str(exc)) from None
    try:
        log = _open_log(log_path)
        try:
            recorder = Recorder(log, diagnostic_names=_diagnostic_names(controller),
                                wire_format=transport.wire_format)
            station = Station(transport, controller, recorder, station_config, progress=progress)
            try:
                station.connect()
                summary = station.run(duration_s)
            except StationError as exc:
                raise click.ClickException(str(exc)) from None
            except KeyboardInterrupt:
                station.abort()
                summary = station.summary()
                summary["stopped_by"] = "interrupted"
            finally:
                recorder.close()
        finally:
            if log is not None:
                log.close()
    finally:
        transport.close()
    if progress is not None and sys.stderr.isatty():
        click.echo("", err=True)  # end the progress line
    if log_path is not None:
        summary["log"] = str(log_path)
    if link.kind == "can" and link.can.log:
        summary["can_log"] = str(link.can.log)
    return summary


def _diagnostic_names(controller) -> tuple[str, ...]:
    controller.reset()
    return tuple(controller.diagnostics())


def print_summary(summary: dict) -> None:
    click.echo(
        f"{summary['control_cycles']} control cycles over {summary['duration_s']:.2f} s of board "
        f"time in {summary['wall_time_s']:.2f} s wall ({summary['control_rate_hz']:.1f} Hz "
        f"control, {summary['wall_cycles_per_s']:.0f} cycles per wall second)")
    click.echo(
        f"frames rx {summary['frames_rx']}, tx {summary['frames_tx']}; crc errors "
        f"{summary['crc_errors']}, framing {summary['framing_errors']}, oversize "
        f"{summary['oversize_frames']}; seq gaps {summary['seq_gaps']}, nacks {summary['nacks']}, "
        f"faults {summary['faults']}, reply timeouts {summary['reply_timeouts']}")
    bus = summary.get("bus")
    if bus:
        click.echo(
            f"CAN bus at {bus['bitrate']} bit/s: {bus['can_frames']} frames, "
            f"{bus['frames_per_s']:.0f} frames per board second = {bus['load_percent']:.1f} % load "
            f"({bus['load_percent_worst_stuffing']:.1f} % with worst-case bit stuffing); "
            f"incomplete messages {summary['incomplete_messages']}, stray segments "
            f"{summary['stray_segments']}")
    if summary.get("log"):
        click.echo(f"log: {summary['log']}")
    if summary.get("can_log"):
        click.echo(f"CAN log: {summary['can_log']}")


def _station_config(**kwargs):
    from rover_hil.host.station import StationConfig

    try:
        return StationConfig(**kwargs)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None


@click.command(epilog=_LOG_HELP)
@click.option("--link", type=click.Choice(("serial", "can")), default=None,
              help="RS-232C frames on --port, or CAN frames on a python-can bus (--can-*).  "
                   "[default: the ready file's, else serial]")
@click.option("--port", default=None, help="Serial device or pyserial URL (socket://, rfc2217://, spy://).")
@click.option("--ready-file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Instead of --port: the port (and baud) from an emulator's --ready-file, "
                   "waiting for it to appear, so that both can be started at once.")
@click.option("--ready-timeout", type=click.FloatRange(min=0.0, min_open=True), default=300.0,
              show_default=True, help="How long to wait for --ready-file (s); the first start "
                                      "on a machine compiles the plant.")
@click.option("--baud", type=click.IntRange(min=50, max=4_000_000), default=None,
              help="Line rate, 8N1.  [default: the ready file's, else 115200]")
@click.option("--controller", type=click.Choice(sorted(CONTROLLERS)), default="speed", show_default=True)
@click.option("--set", "controller_options", multiple=True, metavar="NAME=VALUE",
              help="A controller argument, e.g. --set target_omega_rad_s=2 (repeatable; numbers are "
                   "passed as numbers, anything else as text).")
@click.option("--scenario", "scenario_name", default=None, metavar="NAME|FILE",
              help="Take the controller settings and the duration from a scenario (fig12, "
                   "fig12-steep, hump or a TOML file); the boards must run its terrain.")
@click.option("--slip-target", type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True),
              default=None, help="Slip control: desired slip sd.")
@click.option("--velocity-source", type=click.Choice(("external", "imu", "fused")), default=None,
              help="Slip control: where the travel velocity for the slip estimate comes from "
                   "(the external sensor, accelerometer integration, or a Kalman fusion of "
                   "accelerometer and wheel odometry).  [default: external]")
@click.option("--duration", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Seconds of board time (simulated time in lockstep).  [default: the "
                   "scenario's, else 10]")
@click.option("--rate", "telemetry_rate", type=click.FloatRange(0.0, 1000.0), default=0.0,
              show_default=True,
              help="Telemetry rate to configure (Hz); 0: one TELEMETRY per SET_DUTY.")
@click.option("--watchdog", type=click.FloatRange(0.0, 65.535), default=0.25, show_default=True,
              help="Board watchdog timeout to configure (s); 0 disables it (bench only).")
@click.option("--connect-timeout", type=click.FloatRange(min=0.0, min_open=True), default=3.0,
              show_default=True, help="How long to wait for the board to answer (s).")
@click.option("--reply-timeout", type=click.FloatRange(min=0.0, min_open=True), default=0.5,
              show_default=True, help="Resend the command after this long without telemetry (s).")
@click.option("--on-fault", type=click.Choice(("stop", "reconfigure")), default="stop",
              show_default=True, help="On a board FAULT: stop the run, or clear it and go on.")
@click.option("--busy-wait/--no-busy-wait", default=None,
              help="With --rate 0, poll for each reply for up to 2 ms before sleeping, as "
                   "the boards do. Default: while replies come within that, where two or "
                   "more CPUs are usable (emulated boards in unpaced lockstep, not a real "
                   "board at 115200 baud).")
@click.option("--log", "log_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="CSV log of every frame (columns below).")
@can_bus_options
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def drive(link, port, ready_file, ready_timeout, baud, controller, controller_options, scenario_name,
          slip_target, velocity_source, duration, telemetry_rate, watchdog, connect_timeout,
          reply_timeout, on_fault, busy_wait, log_path, as_json, **can_kwargs):
    """The host station against the boards on PORT or a CAN bus, emulated or real.

    Handshake (IDENTIFY, CONFIGURE), then one SET_DUTY per TELEMETRY from the chosen
    controller, for DURATION seconds of board time, ending with zero duties. The same
    station runs over both links; only the frames on the wire differ."""
    can_settings = can_settings_from(can_kwargs)
    if port is not None and ready_file is not None:
        raise click.UsageError("give either --port or --ready-file, not both")
    if link == "can" and port is not None:
        raise click.UsageError("--port is a serial port; on CAN use --can-interface/--can-channel")
    if ready_file is None and link != "can" and port is None:
        raise click.UsageError("give --port (or --ready-file, or --link can)")
    scenario = None
    if scenario_name is not None:
        from rover_hil.scenarios import ScenarioError, load_scenario

        try:
            scenario = load_scenario(scenario_name)
        except ScenarioError as exc:
            raise click.BadParameter(str(exc), param_hint="--scenario") from None
    if duration is None:
        duration = scenario.duration_s if scenario is not None else 10.0
    chosen = controller_from(controller, scenario, slip_target=slip_target,
                             velocity_source=velocity_source, options=controller_options)
    if ready_file is not None:
        info = wait_for_ready_file(ready_file, ready_timeout)
        spec = link_from_ready(info, link, baud=baud, can=can_settings)
    elif link == "can":
        spec = LinkSpec("can", can=can_settings)
    else:
        if can_settings.any_given:
            raise click.UsageError("the --can-* options need --link can")
        spec = LinkSpec("serial", port, baud or 115_200)
    config = _station_config(telemetry_rate_hz=telemetry_rate, watchdog_timeout_s=watchdog,
                             connect_timeout_s=connect_timeout, reply_timeout_s=reply_timeout,
                             give_up_s=max(5.0, 4 * reply_timeout),
                             on_fault=on_fault, busy_wait=busy_wait)
    summary = run_station(spec, controller=chosen, duration_s=duration, log_path=log_path,
                          station_config=config, progress=show_progress)
    if as_json:
        click.echo(json.dumps(summary))
    else:
        print_summary(summary)
    if summary["stopped_by"].startswith("fault"):
        raise click.ClickException(f"the board reported a fault ({summary['fault']['fault_flags']}): "
                                   "the run stopped")
    if summary["stopped_by"] == "interrupted":
        sys.exit(130)


commands = [drive]
