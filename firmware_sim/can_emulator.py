"""The boards on a CAN bus: the same `Board`, its messages as CAN frames (`protocol.can`).

The bus is any python-can bus (``socketcan`` on ``vcan0`` or ``can0``, ...) or, where the
kernel has no CAN, an emulated USB–CAN adapter speaking SLCAN on a pty
(`firmware_sim.slcan`), which a host opens with python-can's stock ``slcan`` driver.

A real adapter set to another bitrate than the bus's sees only error frames; the emulated
adapter does the same: while the host's ``S`` command asked for another bitrate than the
emulated bus runs at, no frame passes either way (``bitrate_mismatch_frames``).
A virtual bus carries frames as fast as the processes run. Paced (the default in
realtime), the emulator gives every frame its bit time at the configured bitrate on one
shared bus (`firmware_sim.pacing.CanBusPacer`), so that a realtime run cannot carry more
than a real bus would; in lockstep, pacing is off unless asked for, since simulated time
does not depend on it.
"""

from __future__ import annotations

import time

from protocol.can import BOARD, can_budget
from rover_hil.transport import TransportTimeout
from rover_hil.transport.can_bus import CanTransport

from .board import Board
from .busy_wait import HostCommandPoll
from .pacing import CanBusPacer
from .slcan import SlcanAdapterBus

READ_FRAMES = 256
IDLE_WAKEUP_S = 0.05  # longest the loop sleeps: how soon it notices a stop request


class CanEmulator:
    def __init__(self, transport: CanTransport, config, plant, *, bitrate: int, paced: bool = False,
                 busy_wait: bool = False):
        self.transport = transport
        self._host_link = HostCommandPoll(busy_wait)
        self.bitrate = bitrate
        self.pacer = CanBusPacer(bitrate) if paced else None
        self.stop_requested = False
        self.write_drops = 0
        self.bitrate_mismatch_frames = 0
        self.response_time_s = config.response_time_s
        self._reply_at: float | None = None  # while a received frame is handled
        bus = transport.bus
        self._adapter = bus if isinstance(bus, SlcanAdapterBus) else None
        wire_format = transport.wire_format
        self.decoder = wire_format.decoder()
        # Streaming telemetry beyond what the bus carries would only queue up.
        self.board = Board(config, plant, self._send, time.monotonic(),
                           max_telemetry_rate_hz=can_budget(bitrate).max_control_rate_hz,
                           wire_format=wire_format)

    def _mismatched(self) -> bool:
        adapter = self._adapter
        return adapter is not None and adapter.bitrate is not None and adapter.bitrate != self.bitrate

    def _send(self, frames) -> None:
        if self._mismatched():
            self.bitrate_mismatch_frames += len(frames)
            return
        if self.pacer is not None:
            # An answer is timed from its command's last frame, as on the serial link.
            reply_at = self._reply_at
            self.pacer.push_tx(frames, time.monotonic() if reply_at is None else reply_at)
        else:
            self._write(frames)

    def _write(self, frames) -> None:
        try:
            self.transport.write(frames)
        except TransportTimeout:
            self.write_drops += 1  # nobody acknowledges on the bus: the frames are gone
        self._host_link.answered()

    def run(self) -> None:
        board, transport, decoder, pacer = self.board, self.transport, self.decoder, self.pacer
        monotonic = time.monotonic
        while not self.stop_requested:
            now = monotonic()
            board.poll(now)
            if pacer is not None:
                for arrived_at, message in pacer.due_rx(now):
                    self._reply_at = arrived_at + self.response_time_s
                    board.receive_can(decoder, (message,), arrived_at)
                self._reply_at = None
                due = pacer.due_tx(monotonic())
                if due:
                    self._write(due)
            deadline = min(board.next_deadline(), now + IDLE_WAKEUP_S)
            if pacer is not None:
                deadline = min(deadline, pacer.next_deadline())
            timeout = max(0.0, deadline - monotonic())
            if pacer is not None and not pacer.has_room:
                time.sleep(timeout)
                continue
            frames = self._host_link.read(transport.read, READ_FRAMES, deadline)
            if not frames:
                continue
            if self._mismatched():
                self.bitrate_mismatch_frames += len(frames)
                continue
            if pacer is not None:
                pacer.push_rx(frames, monotonic())
            else:
                board.receive_can(decoder, frames, monotonic())

    def stats(self) -> dict:
        board = self.board
        stats = {"board": board.counters.as_dict(), "link": "can", "bitrate": self.bitrate,
                 "can": self.decoder.counters, "can_frames_tx": self.transport.frames_tx,
                 "can_frames_rx": self.transport.frames_rx, "write_drops": self.write_drops,
                 "bitrate_mismatch_frames": self.bitrate_mismatch_frames,
                 "paced": self.pacer is not None,
                 "tx_frames_dropped": self.pacer.frames_dropped if self.pacer is not None else 0,
                 "plant_requests": board.plant.requests, "plant_steps": board.plant.steps,
                 "board_time_s": board.time_s}
        if self._adapter is not None:
            stats["slcan"] = vars(self._adapter.counters).copy()
            stats["host_bitrate"] = self._adapter.bitrate
        return stats


def open_board_bus(settings, log_path=None) -> tuple[CanTransport, dict]:
    """The boards' side of the bus, and what a host needs to reach it (for the ready file).

    Without an interface or channel: an emulated SLCAN adapter on a new pty."""
    node = settings.node
    if not settings.given:
        adapter = SlcanAdapterBus()
        bitrate = settings.bitrate or 500_000
        transport = CanTransport(adapter, side=BOARD, board_node=node, bitrate=bitrate,
                                 name=adapter.channel_info, channel="can0", log_path=log_path)
        reach = {"can_interface": "slcan", "can_channel": adapter.port, "can_bitrate": bitrate,
                 "can_options": {"sleep_after_open": 0}, "port": adapter.port}
    else:
        config = settings.resolved()
        transport = CanTransport.open(config, side=BOARD, board_node=node, log_path=log_path)
        extra = {k: v for k, v in config.items() if k not in ("interface", "channel", "bitrate")}
        reach = {"can_interface": config["interface"], "can_channel": str(config["channel"]),
                 "can_bitrate": config["bitrate"], "can_options": extra,
                 "port": str(config["channel"])}
    reach.update(link="can", can_node=node)
    return transport, reach


__all__ = ["CanEmulator", "open_board_bus"]
