"""`CanTransport`: any python-can bus behind the `Transport` interface.

The station and the boards keep their code; what changes is the unit a read or write
carries: CAN frames instead of bytes (`wire_format` says which, see
`protocol.wire_format`). ``read`` returns python-can ``Message`` objects, ``write`` takes
the (identifier, data) frames of one message.

`open_can_bus` turns the command line's ``--can-interface``, ``--can-channel``,
``--can-bitrate``, ``--can-config`` and ``--can-option`` into a python-can bus, with
python-can's own configuration (``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE``, ``~/.canrc``,
``can.ini``) filling what the command line leaves open: ``socketcan`` on ``vcan0`` or ``can0``,
``slcan`` on a USB adapter's tty, ``socketcand``, ``pcan``, ``kvaser``, ...

Every frame sent and received can also go to a python-can log writer chosen by the file's
suffix (candump ``.log``, ``.asc``, ``.blf``, ``.csv``, ``.trc``, ...), which python-can's
``can.player`` replays and `protocol.CanDecoder` (or the DBC file) decodes.
"""

from __future__ import annotations

import contextlib
import time

import can

from protocol.can import DEFAULT_BITRATE, DEFAULT_BOARD_NODE, FRAME_BITS, FRAME_BITS_WORST, HOST
from protocol.wire_format import CanFormat

from .base import Transport, TransportError, TransportTimeout

SEND_TIMEOUT_S = 0.5


def resolve_can_config(interface: str | None = None, channel: str | None = None,
                       bitrate: int | None = None, config_file: str | None = None,
                       options: dict | None = None) -> dict:
    """The python-can bus configuration: explicit values first, then python-can's own
    sources (environment, config files); raises `TransportError` if no interface is named."""
    given = dict(options or {})
    for key, value in (("interface", interface), ("channel", channel), ("bitrate", bitrate)):
        if value is not None:
            given[key] = value
    missing = TransportError("no CAN interface given: use --can-interface (socketcan, slcan, "
                             "socketcand, pcan, kvaser, ...) or set CAN_INTERFACE")
    try:
        config = dict(can.util.load_config(path=config_file, config=given))
    except can.CanInterfaceNotImplementedError as exc:
        if '"None"' in str(exc):  # nothing named it: not the command line, nor python-can's config
            raise missing from None
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise TransportError(f"unknown CAN interface {given.get('interface')!r} (python-can knows "
                             f"{known})") from None
    except ValueError as exc:
        raise TransportError(f"CAN configuration: {exc}") from None
    if not config.get("interface"):
        raise missing
    if config.get("channel") in (None, ""):
        raise TransportError(f"no CAN channel given for interface {config['interface']!r}: "
                             "use --can-channel (vcan0, can0, /dev/ttyACM0, ...) or set CAN_CHANNEL")
    config.setdefault("bitrate", DEFAULT_BITRATE)
    return config


def open_can_bus(config: dict) -> can.BusABC:
    """A python-can bus for a resolved configuration; one clear sentence if it fails."""
    name = f"{config['interface']} channel {config['channel']}"
    try:
        return can.Bus(ignore_config=True, **config)
    except can.CanInterfaceNotImplementedError as exc:
        raise TransportError(f"CAN interface {config['interface']!r} is not available here: {exc}") from None
    except (can.CanError, OSError, ValueError, TypeError) as exc:
        text = str(exc).strip() or type(exc).__name__
        if "Address family not supported" in text:
            text = ("this kernel has no CAN support (SocketCAN): use a USB-CAN adapter through "
                    "--can-interface slcan, or a machine with the can and vcan modules")
        elif "No such device" in text or "ENODEV" in text:
            text = f"no CAN device {config['channel']!r} (for a virtual bus: sudo ip link add " \
                   f"dev {config['channel']} type vcan && sudo ip link set up {config['channel']})"
        raise TransportError(f"cannot open CAN {name}: {text}") from None


class CanTransport(Transport):
    """A python-can bus carrying the protocol's CAN frames for one side ("host" or "board").

    Takes ownership of ``bus`` (shut down on `close`). ``bitrate`` is the bus's configured
    rate, used for the bus-load figures only.
    """

    def __init__(self, bus: can.BusABC, *, side: str = HOST, board_node: int = DEFAULT_BOARD_NODE,
                 bitrate: int = DEFAULT_BITRATE, name: str | None = None,
                 channel: str | None = None, log_path=None):
        self.bus = bus
        # Log lines name the channel; candump's format needs one without spaces.
        self.channel = str(channel or getattr(bus, "channel", None) or "can0")
        self.wire_format = CanFormat(side, board_node)
        self.bitrate = int(bitrate)
        self.name = name or bus.channel_info
        self.frames_rx = self.frames_tx = 0
        self.bits_rx = self.bits_tx = 0  # nominal: no stuffing
        self.bits_rx_worst = self.bits_tx_worst = 0  # worst-case stuffing
        self.send_failures = 0
        self._logger = None
        if log_path is not None:
            try:
                self._logger = can.Logger(str(log_path))
            except (OSError, ValueError) as exc:
                raise TransportError(f"cannot write the CAN log {log_path}: {exc}") from None

    @classmethod
    def open(cls, config: dict, *, side: str = HOST, board_node: int = DEFAULT_BOARD_NODE,
             log_path=None) -> CanTransport:
        bus = open_can_bus(config)
        try:
            return cls(bus, side=side, board_node=board_node, bitrate=config["bitrate"],
                       name=f"{config['interface']}:{config['channel']}",
                       channel=config["channel"], log_path=log_path)
        except BaseException:
            bus.shutdown()
            raise

    def fileno(self) -> int:
        return self.bus.fileno()

    def read(self, max_bytes: int, timeout_s: float) -> list:
        """Received frames: waits up to ``timeout_s`` for the first, then takes what is
        already there, at most ``max_bytes`` frames."""
        bus = self.bus
        try:
            message = bus.recv(max(timeout_s, 0.0))
            if message is None:
                return []
            frames = [message]
            while len(frames) < max_bytes and (message := bus.recv(0.0)) is not None:
                frames.append(message)
        except (can.CanError, OSError) as exc:
            raise TransportError(f"CAN {self.name}: {exc}") from None
        for message in frames:
            self.frames_rx += 1
            dlc = min(len(message.data), 8)
            self.bits_rx += FRAME_BITS[dlc]
            self.bits_rx_worst += FRAME_BITS_WORST[dlc]
            # python-can's socketcan marks every frame sent from this machine as not received
            # (MSG_DONTROUTE), and on vcan that is all of them; what reaches here was received.
            message.is_rx = True
            if message.channel is None:
                message.channel = self.channel
        if self._logger is not None:
            for message in frames:
                self._logger.on_message_received(message)
        return frames

    def write(self, frames) -> None:
        """Send the (identifier, data) frames of one message, in order."""
        bus, logger = self.bus, self._logger
        for can_id, data in frames:
            message = can.Message(arbitration_id=can_id, data=data, is_extended_id=False,
                                  is_rx=False, channel=self.channel, timestamp=time.time())
            try:
                bus.send(message, timeout=SEND_TIMEOUT_S)
            except can.CanOperationError as exc:
                self.send_failures += 1
                raise TransportTimeout(f"CAN {self.name}: cannot send ({exc}): is the bus "
                                       "connected, terminated and at the right bitrate?") from None
            except (can.CanError, OSError) as exc:
                raise TransportError(f"CAN {self.name}: {exc}") from None
            self.frames_tx += 1
            self.bits_tx += FRAME_BITS[len(data)]
            self.bits_tx_worst += FRAME_BITS_WORST[len(data)]
            if logger is not None:
                logger.on_message_received(message)

    def bus_load(self, *, board_time_s: float, wall_time_s: float) -> dict:
        """Frames per second and the share of the bitrate they take, per second of board
        time (what a real bus at this control rate carries) and per wall second."""
        frames = self.frames_rx + self.frames_tx
        bits = self.bits_rx + self.bits_tx
        worst = self.bits_rx_worst + self.bits_tx_worst

        def rate(count: int, seconds: float) -> float:
            return count / seconds if seconds > 0 else 0.0

        return {
            "bitrate": self.bitrate,
            "can_frames": frames,
            "frames_per_s": rate(frames, board_time_s),
            "load_percent": 100 * rate(bits, board_time_s) / self.bitrate,
            "load_percent_worst_stuffing": 100 * rate(worst, board_time_s) / self.bitrate,
            "wall_frames_per_s": rate(frames, wall_time_s),
            "wall_load_percent": 100 * rate(bits, wall_time_s) / self.bitrate,
            "send_failures": self.send_failures,
        }

    def close(self) -> None:
        if self._logger is not None:
            with contextlib.suppress(Exception):
                self._logger.stop()
            self._logger = None
        if self.bus is not None:
            with contextlib.suppress(Exception):
                self.bus.shutdown()
            self.bus = None
