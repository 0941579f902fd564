"""The boards' process: a link, the board logic, the plant process behind it, and pacing.

`serve` is what ``rover-hil emulate`` runs. It opens the link (a new pty, or a given
port), starts the plant process (its start-up, the physics' compilation, is the slow
part), waits for it, writes the ready file and then loops until SIGINT or
SIGTERM, when it stops the plant and reaps it: the plant never outlives the boards (it
also ends by itself when its stdin closes, should the boards be killed outright).

On a pty the boards pace their own bytes at the baud rate (`firmware_sim.pacing`) and
mimic a baud-rate mismatch when the host configured another rate (`firmware_sim.uart`);
on a real serial port the UART does both.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

from rover_hil.plant.process import describe_model, load_plant_model
from rover_hil.transport import (
    PtyTransport,
    SerialTransport,
    Transport,
    TransportError,
    TransportTimeout,
)

from .board import Board, wire_telemetry_limit_hz
from .busy_wait import HostCommandPoll, default_busy_wait, keep_to_one_cpu
from .config import BoardConfig
from .pacing import RxPacer, TxPacer
from .plant_link import PlantError, PlantLink
from .uart import resample

READ_SIZE = 4096
IDLE_WAKEUP_S = 0.05  # longest the loop sleeps: how soon it notices a stop request
LINE_CHECK_PERIOD_S = 0.2
LINE_CHECK_AT_SEND_S = 0.005


class EmulatorError(RuntimeError):
    """Why the emulator could not start or had to stop, in one sentence."""


class _Shutdown(BaseException):
    """Raised by the signal handler while starting up, before the loop can poll a flag."""


class Emulator:
    def __init__(self, transport: Transport, config: BoardConfig, plant, *, baud: int,
                 paced: bool, clock=time.monotonic, busy_wait: bool = False):
        self.transport = transport
        self._host_link = HostCommandPoll(busy_wait, clock)
        self._clock = clock  # the wall clock; a test steps its own
        self.baud = baud
        self.paced = paced
        self.tx = TxPacer(baud) if paced else None
        self.rx = RxPacer(baud) if paced else None
        self.stop_requested = False
        self._line_baud_source = transport if isinstance(transport, PtyTransport) else None
        self.host_baud: int | None = None
        self._line_checked_at = -math.inf
        self.baud_mismatch_bytes = 0
        self.write_drops = 0
        self.response_time_s = config.response_time_s
        self._reply_at: float | None = None  # while a received frame is handled
        limit = wire_telemetry_limit_hz(baud) if paced else None
        self.board = Board(config, plant, self._send, clock(),
                           max_telemetry_rate_hz=limit)

    @property
    def _mismatched(self) -> bool:
        return self.host_baud is not None and self.host_baud != self.baud

    def _check_line(self, now: float, max_age_s: float = LINE_CHECK_PERIOD_S) -> None:
        """Look at the rate the host set on its line again if the last look is older than
        ``max_age_s``."""
        if self._line_baud_source is not None and now - self._line_checked_at >= max_age_s:
            self.host_baud = self._line_baud_source.line_baudrate()
            self._line_checked_at = now

    def _send(self, wire: bytes) -> None:
        # Each frame is sent at the rate the host's line had a moment ago, not up to a
        # check period ago: a host that has just opened the port at another rate gets
        # none through, even before its first bytes arrive.
        now = self._clock()
        self._check_line(now, LINE_CHECK_AT_SEND_S)
        if self._mismatched:
            self.baud_mismatch_bytes += len(wire)
            wire = resample(wire, self.baud, self.host_baud)
        if self.tx is not None:
            # An answer is timed from its command's arrival, a message of the boards' own
            # (telemetry, fault) from now.
            reply_at = self._reply_at
            self.tx.push(wire, now if reply_at is None else reply_at)
        else:
            self._write(wire)

    def _write(self, data: bytes) -> None:
        try:
            self.transport.write(data)
        except TransportTimeout:
            self.write_drops += 1  # nobody reading a real port: the bytes are gone, as on a wire
        self._host_link.answered()

    def run(self) -> None:
        board, tx, rx, transport = self.board, self.tx, self.rx, self.transport
        monotonic = self._clock
        while not self.stop_requested:
            now = monotonic()
            board.poll(now)
            if rx is not None:
                for arrived_at, data in rx.due(now):
                    self._reply_at = arrived_at + self.response_time_s
                    board.receive(data, arrived_at)
                self._reply_at = None
            if tx is not None:
                data = tx.due(monotonic())
                if data:
                    self._write(data)
            deadline = min(board.next_deadline(), now + IDLE_WAKEUP_S)
            if tx is not None:
                deadline = min(deadline, tx.next_deadline(), rx.next_deadline())
            timeout = max(0.0, deadline - monotonic())
            if rx is not None and not rx.has_room:
                time.sleep(timeout)
                data = b""
            else:
                data = self._host_link.read(transport.read, READ_SIZE, deadline)
            now = monotonic()
            # On every read with data: a host that just opened the port at another baud
            # rate must not get its first frame through.
            self._check_line(now, 0.0 if data else LINE_CHECK_PERIOD_S)
            if not data:
                continue
            if self._mismatched:
                self.baud_mismatch_bytes += len(data)
                data = resample(data, self.host_baud, self.baud)
            if rx is not None:
                rx.push(data, now)
            else:
                board.receive(data, now)

    def stats(self) -> dict:
        stats = {"board": self.board.counters.as_dict(), "baud": self.baud, "paced": self.paced,
                 "host_baud": self.host_baud, "baud_mismatch_bytes": self.baud_mismatch_bytes,
                 "plant_requests": self.board.plant.requests, "plant_steps": self.board.plant.steps,
                 "board_time_s": self.board.time_s, "write_drops": self.write_drops}
        if self.tx is not None:
            stats["tx_frames_dropped"] = self.tx.frames_dropped
        if isinstance(self.transport, PtyTransport):
            stats["pty_bytes_dropped"] = self.transport.dropped_bytes
        return stats


@dataclass(frozen=True)
class ServeOptions:
    port: str | None = None
    baud: int = 115_200
    pace: bool | None = None
    terrain: str = "flat"
    suspension: str = "bogie"
    plant_dt_s: float = 1e-3
    truth_log: str | None = None
    ready_file: str | None = None
    stats_file: str | None = None
    plant_start_timeout_s: float = 300.0
    busy_wait: bool | None = None  # None: firmware_sim.busy_wait.default_busy_wait
    link: str = "serial"  # or "can"
    can: object = None  # rover_hil.cli.can_options.CanSettings, for link "can"
    model: str | None = None  # wheel model.json for the plant (rover-hil discrepancy --out)


def reduce_timer_slack() -> bool:
    """Ask Linux to wake this process within 1 µs of its timers instead of 50 µs: the
    pacing sleeps until each frame's due time, twice per exchange. Best effort."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(29, 1000, 0, 0, 0) == 0  # PR_SET_TIMERSLACK, in ns
    except (OSError, AttributeError):
        return False


def _write_json_atomically(path: str, payload: dict) -> None:
    target = Path(path)
    temporary = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    temporary.write_text(json.dumps(payload) + "\n")
    os.replace(temporary, target)


def serve(config: BoardConfig, options: ServeOptions, announce=print) -> dict:
    """Run the boards until SIGINT/SIGTERM; return the final statistics."""
    from rover_hil.plant.terrain import TerrainError
    from rover_hil.scenarios import resolve_terrain

    try:
        resolve_terrain(options.terrain)
    except TerrainError as exc:
        raise EmulatorError(str(exc)) from None
    if options.truth_log:
        folder = Path(options.truth_log).resolve().parent
        if not folder.is_dir():
            raise EmulatorError(f"cannot write the truth log: folder {folder} does not exist")
    model_line = describe_model(None)
    if options.model is not None:
        # Checked here, before the slow plant start, with the loader the plant uses.
        from rover_hil.wheel.errors import ModelFileError

        try:
            model_line = describe_model(load_plant_model(options.model), options.model)
        except ModelFileError as exc:
            raise EmulatorError(str(exc)) from None
    emulator: Emulator | None = None
    phase = "starting"  # then "running", then "stopping"

    def on_signal(signum, _frame):
        if phase == "running" and emulator is not None:
            emulator.stop_requested = True
        elif phase == "starting":
            raise _Shutdown(signum)
        # stopping: already on the way out; a second signal must not cut the clean-up short

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    reduce_timer_slack()
    plant = transport = None
    stats: dict = {}
    try:
        # The port first: it fails fast (missing, busy), the plant's start-up is slow.
        reach: dict = {}
        if options.link == "can":
            from .can_emulator import open_board_bus

            transport, reach = open_board_bus(options.can, options.can.log)
            paced = config.time_mode == "realtime" if options.pace is None else options.pace
        elif options.port is None:
            transport = PtyTransport(options.baud)
            paced = True if options.pace is None else options.pace
        else:
            transport = SerialTransport(options.port, options.baud, write_timeout_s=0.5)
            paced = False if options.pace is None else options.pace
        busy_wait = (default_busy_wait(config.time_mode == "lockstep", paced)
                     if options.busy_wait is None else options.busy_wait)
        # Before the plant starts, so that it shares the boards' CPU (busy_wait explains).
        cpu = keep_to_one_cpu() if busy_wait else None
        plant = PlantLink(terrain=options.terrain, suspension=options.suspension,
                          dt_s=options.plant_dt_s, truth_log=options.truth_log,
                          model=options.model, busy_wait=busy_wait)
        plant.wait_ready(options.plant_start_timeout_s)
        if options.link == "can":
            from .can_emulator import CanEmulator

            emulator = CanEmulator(transport, config, plant, bitrate=transport.bitrate,
                                   paced=paced, busy_wait=busy_wait)
            port = reach["port"]
            where = f"CAN node {reach['can_node']} via {reach['can_interface']} on {reach['can_channel']}"
            rate = f"{transport.bitrate} bit/s"
        else:
            emulator = Emulator(transport, config, plant, baud=options.baud, paced=paced,
                                busy_wait=busy_wait)
            port = transport.slave_path if isinstance(transport, PtyTransport) else options.port
            where, rate = port, f"{options.baud} baud"
        info = {"port": port, "link": options.link, "pid": os.getpid(), "plant_pid": plant.pid,
                "baud": options.baud, "paced": paced, "busy_wait": busy_wait, "cpu": cpu,
                "time_mode": config.time_mode,
                "seed": config.seed, "terrain": options.terrain, "truth_log": options.truth_log,
                "model": options.model, "wheel_model": model_line, **reach}
        waiting = "" if not busy_wait else ", busy-wait" + ("" if cpu is None else f" on CPU {cpu}")
        announce(f"rover-hil boards listening on {where} ({config.time_mode}, {rate}, "
                 f"{'paced' if paced else 'unpaced'}{waiting}, terrain {options.terrain}, "
                 f"seed {config.seed}; plant pid {plant.pid}, {model_line})")
        # Running before the ready file exists: whoever reads it may signal at once, and
        # the loop then stops cleanly on its first turn (and the line above is out).
        phase = "running"
        if options.ready_file:
            _write_json_atomically(options.ready_file, info)
        emulator.run()
    except _Shutdown:
        pass
    except TransportError as exc:
        raise EmulatorError(str(exc)) from None
    except PlantError as exc:
        raise EmulatorError(str(exc)) from None
    finally:
        phase = "stopping"
        if emulator is not None:
            stats = emulator.stats()
        if plant is not None:
            plant.close()
            stats["plant_exit_code"] = plant.process.returncode
        if transport is not None:
            transport.close()
        if options.ready_file:
            with contextlib.suppress(FileNotFoundError):
                Path(options.ready_file).unlink()
        if options.stats_file and stats:
            _write_json_atomically(options.stats_file, stats)
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return stats


__all__ = ["Emulator", "EmulatorError", "ServeOptions", "serve"]
