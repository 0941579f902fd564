"""Link budgets: how fast a SET_DUTY / TELEMETRY exchange can run at a given baud rate or
CAN bitrate.

Serial frame sizes are worst case (COBS overhead of one code byte per 254 bytes, plus the
delimiter); CAN frames are counted in bits on the bus, interframe space included, nominal
and with worst-case bit stuffing. Both are computed from the message table, so the
numbers follow any layout change. Processing time and bus turnaround are not included:
they are board-specific, so treat the rates as upper bounds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .can import BOARD, CAN_MAX_DLC, DEFAULT_BITRATE, HOST, message_segments
from .framing import wire_len
from .messages import MESSAGES

UART_8N1_BITS_PER_BYTE = 10  # start + 8 data + stop


@dataclass(frozen=True)
class LinkBudget:
    baud: int
    bits_per_byte: int
    telemetry_wire_bytes: int
    set_duty_wire_bytes: int
    telemetry_time_s: float
    set_duty_time_s: float
    exchange_time_s: float
    """SET_DUTY then TELEMETRY, back to back: one lockstep control period at the least."""
    lockstep_exchanges_per_s: float
    """Exchanges per second when each TELEMETRY waits for its SET_DUTY (lockstep)."""
    full_duplex_exchanges_per_s: float
    """Exchanges per second when both directions stream at once (limited by TELEMETRY)."""
    max_control_rate_hz: float
    """Highest lockstep control rate the link allows: one exchange per control period."""

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def link_budget(baud: int = 115_200, bits_per_byte: int = UART_8N1_BITS_PER_BYTE) -> LinkBudget:
    """Frame sizes, times and exchange rates of TELEMETRY + SET_DUTY at ``baud``."""
    if baud <= 0 or bits_per_byte <= 0:
        raise ValueError("baud and bits_per_byte must be positive")
    bytes_per_s = baud / bits_per_byte
    telemetry = wire_len(MESSAGES["TELEMETRY"].payload_size)
    set_duty = wire_len(MESSAGES["SET_DUTY"].payload_size)
    exchange_time = (telemetry + set_duty) / bytes_per_s
    return LinkBudget(
        baud=baud,
        bits_per_byte=bits_per_byte,
        telemetry_wire_bytes=telemetry,
        set_duty_wire_bytes=set_duty,
        telemetry_time_s=telemetry / bytes_per_s,
        set_duty_time_s=set_duty / bytes_per_s,
        exchange_time_s=exchange_time,
        lockstep_exchanges_per_s=1 / exchange_time,
        full_duplex_exchanges_per_s=bytes_per_s / max(telemetry, set_duty),
        max_control_rate_hz=1 / exchange_time,
    )


def frame_bits(dlc: int, worst_case_stuffing: bool = False) -> int:
    """Bits a standard-identifier data frame occupies on the bus, interframe space included.

    44 + 8·dlc bits of frame and 3 of interframe space; bit stuffing (a complement bit after
    five equal ones, over SOF … CRC: 34 + 8·dlc bits) adds up to (33 + 8·dlc) // 4 more.
    """
    if not 0 <= dlc <= CAN_MAX_DLC:
        raise ValueError(f"dlc {dlc} outside [0, {CAN_MAX_DLC}]")
    bits = 47 + 8 * dlc
    return bits + (33 + 8 * dlc) // 4 if worst_case_stuffing else bits


# By DLC 0 … 8, for the per-frame accounting in hot loops.
FRAME_BITS: tuple[int, ...] = tuple(frame_bits(dlc) for dlc in range(CAN_MAX_DLC + 1))
FRAME_BITS_WORST: tuple[int, ...] = tuple(frame_bits(dlc, True) for dlc in range(CAN_MAX_DLC + 1))


def message_bits(name: str, sender: str, worst_case_stuffing: bool = False) -> int:
    return sum(frame_bits(s.dlc, worst_case_stuffing) for s in message_segments(name, sender))


@dataclass(frozen=True)
class CanBudget:
    bitrate: int
    set_duty_frames: int
    telemetry_frames: int
    exchange_bits: int
    exchange_bits_worst: int
    exchange_time_s: float
    exchange_time_worst_s: float
    max_control_rate_hz: float
    """Highest lockstep control rate with worst-case stuffing: one exchange per period."""


def can_budget(bitrate: int = DEFAULT_BITRATE) -> CanBudget:
    """Frames, bits and time of one SET_DUTY + TELEMETRY exchange on a bus at ``bitrate``."""
    if bitrate <= 0:
        raise ValueError("bitrate must be positive")
    nominal = message_bits("SET_DUTY", HOST) + message_bits("TELEMETRY", BOARD)
    worst = message_bits("SET_DUTY", HOST, True) + message_bits("TELEMETRY", BOARD, True)
    return CanBudget(bitrate, len(message_segments("SET_DUTY", HOST)),
                     len(message_segments("TELEMETRY", BOARD)), nominal, worst,
                     nominal / bitrate, worst / bitrate, bitrate / worst)
