"""The boards' process: a link, the board logic, the plant process behind it.

`serve` is what ``rover-hil emulate`` runs. It opens the boards' link (`open_boards_link`:
a new pty, a given serial port, or a CAN bus), starts the plant process (its start-up,
the physics' compilation, is the slow part), waits for it, writes the ready file and then
runs `Emulator` until SIGINT, SIGTERM or SIGHUP, when it stops the plant and reaps it:
the plant never outlives the boards (it also ends by itself when its stdin closes, and
gets SIGTERM when the boards die, should they be killed outright). A signal works at any
moment, also while the boards wait for a stalled plant (`firmware_sim.plant_link`: the
boards report it as a DRIVER_FAULT) or start one. In lockstep a new host session starts
the scenario again (`firmware_sim.sessions`).

On a pty the link paces the boards' bytes at the baud rate and mimics a host at another
baud rate (`rover_hil.link.pacing`, `rover_hil.link.uart`); on a real serial port the UART
does both. Over CAN without an interface the bus is an emulated USB–CAN adapter speaking
SLCAN on a pty (`firmware_sim.slcan`); paced, each frame gets its bit time on one shared
bus (the default in realtime; in lockstep simulated time does not depend on it).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from protocol import FaultFlags
from protocol.budget import can_budget
from protocol.can import BOARD, DEFAULT_BITRATE
from rover_hil.link.base import LinkError
from rover_hil.link.can_config import CanConfig
from rover_hil.link.lifeline import process_start_ticks
from rover_hil.link.pacing import LinePacer
from rover_hil.link.pty import PtyPort
from rover_hil.link.serial import SerialLink
from rover_hil.link.serial_port import SerialPort
from rover_hil.link.uart import BaudMismatch
from rover_hil.outputs import OutputError, check_stream_target, check_target, write_atomically

from .board import Board, wire_telemetry_limit_hz
from .config import BoardConfig
from .faults import BoardFaults
from .plant_link import PlantError, PlantLink
from .sessions import needs_plant, session_truth_log, starts_new_session

IDLE_WAKEUP_S = 0.05  # longest the loop sleeps: how soon it notices a stop request


class EmulatorError(RuntimeError):
    """Why the emulator could not start or had to stop, in one sentence."""


class _Shutdown(BaseException):
    """Raised by the signal handler while starting up, before the loop can poll a flag."""


class Emulator:
    """The boards' loop, the same for any link: timers, then what the link received."""

    def __init__(self, link, config: BoardConfig, plant, *, max_telemetry_rate_hz=None,
                 clock=time.monotonic, faults: BoardFaults | None = None, new_plant=None,
                 plant_ready=None):
        self.link = link
        self._clock = clock  # the wall clock; a test steps its own
        self.stop_requested = False
        self.config = config
        self.max_telemetry_rate_hz = max_telemetry_rate_hz
        self.new_plant = new_plant  # lockstep: a fresh plant for a new host session,
        self.plant_ready = plant_ready  # started at once and waited for when needed
        self._past: Counter[str] = Counter()  # the counters of earlier sessions' boards
        self.board = self._boards(plant, faults)

    def _boards(self, plant, faults: BoardFaults | None) -> Board:
        board = Board(self.config, plant, self.link, self._clock(),
                      max_telemetry_rate_hz=self.max_telemetry_rate_hz, faults=faults)
        if hasattr(plant, "on_stall"):  # a plant process that stops answering is a fault
            plant.on_stall = lambda: board.watchdog.latched or board.report_fault(
                FaultFlags.DRIVER_FAULT)
        return board

    def run(self) -> None:
        board, link, clock = self.board, self.link, self._clock
        while not self.stop_requested:
            now = clock()
            board.poll(now)
            deadline = min(board.next_deadline(), now + IDLE_WAKEUP_S)
            for arrived_at, item in link.poll(max(0.0, deadline - clock())):
                if self.new_plant is not None and starts_new_session(board, item):
                    self._past.update(board.counters.as_dict())
                    faults = board.faults
                    if faults is not None:  # the scenario's faults start again with it
                        faults.finish(now)
                        faults = faults.restarted()
                    self.board = board = self._boards(self.new_plant(), faults)
                if not getattr(board.plant, "ready", True) and needs_plant(item):
                    self.plant_ready()  # the new session's plant is still starting
                    arrived_at = clock()  # the command is taken now: the watchdog too
                board.receive(item, arrived_at)

    def stats(self) -> dict:
        board = self.board
        counters = Counter(board.counters.as_dict())
        counters.update(self._past)  # the boards' counts over every session
        sample = board.plant.sample
        return {"link": self.link.kind,
                "board": {**self.link.counters(), **counters},
                "plant_requests": board.plant.requests, "plant_steps": board.plant.steps,
                "board_time_s": sample.time_s if sample is not None else 0.0}


@dataclass(frozen=True)
class ServeOptions:
    port: str | None = None  # a serial port to serve on instead of a new pty
    pty_link: str | None = None  # a stable symbolic link to the pty (serial or SLCAN adapter)
    baud: int = 115_200
    pace: bool | None = None  # None: on for a pty, off for a port; CAN: on in realtime
    terrain: dict = field(default_factory=lambda: {"kind": "flat"})  # a terrain spec
    terrain_name: str = "flat"  # how the user named it (for messages and the ready file)
    suspension: str = "bogie"
    plant_dt_s: float = 1e-3
    truth_log: str | None = None
    ready_file: str | None = None
    stats_file: str | None = None
    plant_start_timeout_s: float = 300.0
    link: str = "serial"  # or "can"
    can: CanConfig = field(default_factory=CanConfig)
    model: str | None = None  # wheel model.json for the plant (rover-hil discrepancy --out)
    model_description: str = "built-in wheel model (paper dry sand, no effects)"
    faults: tuple = ()  # rover_hil.fault_catalog.FaultSpec, checked for this link
    rover_effects: tuple = ()  # (name, values) the plant runs (rover_hil.plant.effects)
    new_host: str = "restart"  # lockstep: a new host session restarts the scenario, or "continue"
    force: bool = False  # overwrite an existing truth log


@dataclass
class BoardsLink:
    """The boards' end of the host link, what a host needs to reach it, and its limits."""

    link: object
    reach: dict
    paced: bool
    where: str
    rate: str
    max_telemetry_rate_hz: float | None
    extra_stats: object = None  # a callable adding the link's own figures to the stats
    device: object = None  # what a `disconnect` unplugs (a pty, the SLCAN adapter), or None


def open_boards_link(options: ServeOptions, lockstep: bool) -> BoardsLink:
    """The link the boards serve on; raises `LinkError` (one sentence) if it cannot open."""
    if options.link == "can":
        # Only here: boards on a serial link never load python-can.
        from rover_hil.link.can import BusPort, CanLink, open_bus_port

        from .slcan import SlcanAdapterBus

        config = options.can
        if not config.names_a_bus:
            bitrate = config.bitrate or DEFAULT_BITRATE
            import can

            try:
                adapter = SlcanAdapterBus(bitrate=bitrate, link_path=options.pty_link)
            except can.CanInitializationError as exc:
                raise LinkError(str(exc)) from None
            device = adapter
            port = BusPort(adapter, name=adapter.channel_info, channel="can0", log_path=config.log)
            reach = {"can_interface": "slcan", "can_channel": adapter.path, "can_bitrate": bitrate,
                     "can_options": {"sleep_after_open": 0}, "port": adapter.path}

            def extra(stats):
                stats.update(slcan=vars(adapter.counters).copy(), host_bitrate=adapter.bitrate,
                             bitrate_mismatch_frames=adapter.counters.bitrate_mismatch_frames)
        else:
            port, resolved = open_bus_port(config)
            bitrate = resolved["bitrate"]
            options_given = {k: v for k, v in resolved.items()
                             if k not in ("interface", "channel", "bitrate")}
            reach = {"can_interface": resolved["interface"], "can_channel": str(resolved["channel"]),
                     "can_bitrate": bitrate, "can_options": options_given,
                     "port": str(resolved["channel"])}
            extra = device = None
        reach.update(link="can", can_node=config.node)
        paced = (not lockstep) if options.pace is None else options.pace
        link = CanLink(port, side=BOARD, node=config.node, bitrate=bitrate, paced=paced,
                       drop_on_timeout=True)
        where = (f"CAN node {config.node} via {reach['can_interface']} on "
                 f"{reach['can_channel']}")
        # Streaming telemetry beyond what the bus carries would only queue up.
        return BoardsLink(link, reach, paced, where, f"{bitrate} bit/s",
                          can_budget(bitrate).max_control_rate_hz, extra, device)
    if options.port is None:
        port = device = PtyPort(options.baud, link_path=options.pty_link)
        paced = True if options.pace is None else options.pace
        line = BaudMismatch(port, options.baud)
        where = port.path
    else:
        port = SerialPort(options.port, options.baud, write_timeout_s=0.5)
        device = None  # a real device: a `disconnect` only silences it
        paced = False if options.pace is None else options.pace
        line = None
        where = options.port
    pacer = LinePacer(options.baud) if paced else None
    link = SerialLink(port, pacer=pacer, line=line, drop_on_timeout=True)
    limit = wire_telemetry_limit_hz(options.baud) if paced else None
    return BoardsLink(link, {"port": where, "link": "serial", "baud": options.baud}, paced, where,
                      f"{options.baud} baud", limit, device=device)


def reduce_timer_slack() -> bool:
    """Ask Linux to wake this process within 1 µs of its timers instead of 50 µs: a paced
    link sleeps until each frame's due time, twice per exchange. Best effort."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(29, 1000, 0, 0, 0) == 0  # PR_SET_TIMERSLACK, in ns
    except (OSError, AttributeError):
        return False


def _write_json_atomically(path: str, payload: dict) -> None:
    write_atomically(path, json.dumps(payload) + "\n")


def serve(config: BoardConfig, options: ServeOptions, announce=print) -> dict:
    """Run the boards until SIGINT/SIGTERM/SIGHUP; return the final statistics."""
    if options.ready_file:  # one left by an emulator killed outright names a dead pty
        with contextlib.suppress(FileNotFoundError):
            Path(options.ready_file).unlink()
    try:  # before the plant's slow start
        if options.truth_log:  # the plant opens it, truncating: asked here
            check_stream_target(options.truth_log, "truth log", force=options.force)
        for path, what in ((options.ready_file, "ready file"), (options.stats_file, "stats file")):
            if path:  # written whole, replacing any earlier one
                check_target(path, what)
    except OutputError as exc:
        raise EmulatorError(str(exc)) from None
    emulator: Emulator | None = None
    info: dict = {}  # the ready file's content, once the boards run
    phase = "starting"  # then "running", then "stopping"

    def on_signal(signum, _frame):
        if phase == "running" and emulator is not None:
            emulator.stop_requested = True
            if plant is not None and plant.busy:  # waiting for a stalled plant: do not
                raise _Shutdown(signum)
        elif phase == "starting":
            raise _Shutdown(signum)
        # stopping: already on the way out; a second signal must not cut the clean-up short

    previous = {s: signal.signal(s, on_signal)
                for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    reduce_timer_slack()
    plant = boards = None
    retired: list[PlantLink] = []  # earlier sessions' plants, told to stop
    stats: dict = {}
    try:
        # The link first: it fails fast (missing, busy), the plant's start-up is slow.
        boards = open_boards_link(options, config.time_mode == "lockstep")
        faults = BoardFaults(options.faults, seed=config.seed)
        boards.link.port = faults.wrap_port(boards.link.port, boards.link.kind, options.baud)
        if faults.port is not None:
            faults.port.device = boards.device  # a disconnect closes it and opens a new one
        if boards.device is not None:
            boards.device.on_plug = lambda path: plugged(path)
        session = 1

        def plugged(path: str | None) -> None:
            """The pty unplugged (None) or plugged in again: a ready file naming the pty
            itself names no port meanwhile (``"unplugged": true``: the old /dev/pts/N may
            be another program's by now), then the new one; a --pty-link path stays."""
            if options.pty_link is None:
                if path is None:
                    info.update(port=None, unplugged=True)
                else:
                    info.pop("unplugged", None)
                    info["port"] = path
                if boards.link.kind == "can":
                    info["can_channel"] = info["port"]
                if options.ready_file:
                    _write_json_atomically(options.ready_file, info)
            if path is not None:
                announce(f"plugged in again on {path}"
                         + (f" (linked from {options.pty_link})" if options.pty_link else ""))

        def new_session() -> PlantLink:
            """The next session's plant, started (its HELLO is waited for by `ready`); the
            last one told to stop, and reaped by `ready`, so the IDENTIFY is answered now."""
            nonlocal session, plant
            plant.quit()
            retired.append(plant)
            plant = None
            session += 1
            truth = session_truth_log(options.truth_log, session)
            plant = PlantLink(terrain=options.terrain, suspension=options.suspension,
                              dt_s=options.plant_dt_s, model=options.model, truth_log=truth,
                              rover_effects=options.rover_effects)
            info.update(plant_pid=plant.pid, session=session, truth_log=truth)
            if options.ready_file:
                _write_json_atomically(options.ready_file, info)
            announce(f"new host session {session}: the scenario starts again (plant pid "
                     f"{plant.pid}, truth log {truth})")
            return plant

        def ready() -> None:
            nonlocal phase
            phase = "starting"  # a signal now ends the emulator at once
            plant.wait_ready(options.plant_start_timeout_s)
            while retired:  # the last session's plant has had the time to finish
                retired.pop().close()
            phase = "running"

        plant = PlantLink(terrain=options.terrain, suspension=options.suspension,
                          dt_s=options.plant_dt_s, truth_log=options.truth_log,
                          model=options.model, rover_effects=options.rover_effects)
        ready()
        phase = "starting"
        emulator = Emulator(boards.link, config, plant,
                            max_telemetry_rate_hz=boards.max_telemetry_rate_hz, faults=faults,
                            new_plant=(new_session if config.time_mode == "lockstep"
                                       and options.new_host == "restart" else None),
                            plant_ready=ready)
        info = {**boards.reach, "pid": os.getpid(), "pid_start": process_start_ticks(os.getpid()),
                "session": session, "plant_pid": plant.pid,
                "paced": boards.paced, "time_mode": config.time_mode, "seed": config.seed,
                "terrain": options.terrain_name, "truth_log": options.truth_log,
                "model": options.model, "wheel_model": options.model_description,
                "rover_effects": [[name, list(values)] for name, values in options.rover_effects],
                "faults": [spec.text() for spec in options.faults]}
        announce(f"rover-hil boards listening on {boards.where} ({config.time_mode}, "
                 f"{boards.rate}, {'paced' if boards.paced else 'unpaced'}, terrain "
                 f"{options.terrain_name}, seed {config.seed}; plant pid {plant.pid}, "
                 f"{options.model_description})")
        # Running before the ready file exists: whoever reads it may signal at once, and
        # the loop then stops cleanly on its first turn (and the line above is out).
        phase = "running"
        if options.ready_file:
            _write_json_atomically(options.ready_file, info)
        emulator.run()
    except _Shutdown:
        pass
    except (LinkError, PlantError, OutputError) as exc:
        raise EmulatorError(str(exc)) from None
    finally:
        phase = "stopping"
        if emulator is not None:
            faults = emulator.board.faults  # this session's
            if faults:
                with contextlib.suppress(PlantError):  # a plant that died has nothing to log
                    faults.finish(time.monotonic())
            stats = emulator.stats()
            if faults:
                stats["faults"] = faults.stats()
            stats["paced"] = boards.paced
            if boards.extra_stats is not None:
                boards.extra_stats(stats)
        for old in retired:
            old.close()
        if plant is not None:
            plant.close()
            stats["plant_exit_code"] = plant.process.returncode
            stats["plant_stalls"] = plant.stalls
        if boards is not None:
            boards.link.close()
        if options.ready_file:
            with contextlib.suppress(FileNotFoundError):
                Path(options.ready_file).unlink()
        if options.stats_file and stats:
            _write_json_atomically(options.stats_file, stats)
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return stats


__all__ = ["Emulator", "EmulatorError", "ServeOptions", "open_boards_link", "serve"]
