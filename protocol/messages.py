"""Message definitions: the single source of truth for the rover-hil wire protocol.

Every message is a fixed-size payload described by a table of `Field`s (name, wire type,
scale, SI unit, range, description). The codec, `SPEC.md`, `vectors.json` and (later) the CAN
mapping are all derived from `MESSAGES`; nothing else in the package may hard-code a field.

Conventions
- All multi-byte integers are little-endian.
- A scaled field carries ``raw = round(value / scale)`` (round half to even) and decodes to the
  float ``raw * scale`` (computed as ``raw / (1 / scale)`` so decimal scales decode exactly).
- A field without a scale is an integer quantity (count, id, enum, bit field) sent as-is.
- Per-wheel fields are suffixed with the wheel position, in the order of `WHEELS`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from fractions import Fraction

from rover_hil.units import WHEELS

# Wheel order on the wire and in bit masks (rover_hil.units: the paper's wheels 1..4 with
# diagonal pairs 1 & 4 and 2 & 3, i.e. 1 = fl, 2 = fr, 3 = rl, 4 = rr).


@dataclass(frozen=True)
class WireType:
    """A fixed-width little-endian integer as `struct` knows it."""

    name: str
    struct_code: str
    size: int
    minimum: int
    maximum: int


def _int_type(name: str, code: str, bits: int, signed: bool) -> WireType:
    if signed:
        return WireType(name, code, bits // 8, -(1 << (bits - 1)), (1 << (bits - 1)) - 1)
    return WireType(name, code, bits // 8, 0, (1 << bits) - 1)


WIRE_TYPES: dict[str, WireType] = {
    t.name: t
    for t in (
        _int_type("u8", "B", 8, signed=False),
        _int_type("i8", "b", 8, signed=True),
        _int_type("u16", "H", 16, signed=False),
        _int_type("i16", "h", 16, signed=True),
        _int_type("u32", "I", 32, signed=False),
        _int_type("i32", "i", 32, signed=True),
    )
}


class ErrorCode(enum.IntEnum):
    """NACK reasons. 0 is reserved so that a zeroed buffer is never a valid NACK."""

    BAD_LENGTH = 1
    BAD_VALUE = 2
    UNKNOWN_TYPE = 3
    BUSY = 4
    BAD_VERSION = 5
    BAD_STATE = 6
    INTERNAL = 255


class DriverStatus(enum.IntFlag):
    """Per-wheel motor-driver status bits (TELEMETRY ``driver_status_*``)."""

    ENABLED = 0x01
    CURRENT_LIMITED = 0x02
    OVER_CURRENT = 0x04
    WATCHDOG = 0x08
    DRIVER_FAULT = 0x10


class FaultFlags(enum.IntFlag):
    """What a FAULT report is about (``fault_flags``); several may be set at once."""

    WATCHDOG = 0x01
    OVER_CURRENT = 0x02
    DRIVER_FAULT = 0x04


class WheelMask(enum.IntFlag):
    """One bit per wheel, in `WHEELS` order."""

    FL = 0x01
    FR = 0x02
    RL = 0x04
    RR = 0x08


class ExternalVelocityFlags(enum.IntFlag):
    """Validity and source of ``external_velocity_m_s``.

    The paper's rover cannot measure its own travel velocity: the experiment used an external
    sensor, forwarded by the board. Control code meant to run on a real rover must not rely
    on it; it exists to measure true slip.
    """

    VALID = 0x01
    STALE = 0x02
    SIMULATED = 0x04


# What each enum / flag member means, by type and member name (IntEnum members of different
# types compare equal as ints, so they cannot share one dict). SPEC.md prints these.
MEMBER_DOCS: dict[type[enum.IntEnum] | type[enum.IntFlag], dict[str, str]] = {
    ErrorCode: {
        "BAD_LENGTH": "payload length does not match the message type",
        "BAD_VALUE": "a field outside its documented range, or an undefined enum value / bit",
        "UNKNOWN_TYPE": "the message type is not implemented by this board",
        "BUSY": "the board cannot act on the request now (e.g. applying a CONFIGURE); retry",
        "BAD_VERSION": "the frame's protocol version is not the board's",
        "BAD_STATE": "not valid in the current state, e.g. SET_DUTY while a fault is latched",
        "INTERNAL": "firmware internal error; the board's log has the details",
    },
    DriverStatus: {
        "ENABLED": "driver powered and following the commanded duty (normal state)",
        "CURRENT_LIMITED": "duty is being reduced by the current limiter this period",
        "OVER_CURRENT": "over-current trip: output off until the fault is cleared",
        "WATCHDOG": "output forced to 0: no SET_DUTY within the watchdog timeout",
        "DRIVER_FAULT": "the driver chip's own fault line (over-temperature, under-voltage)",
    },
    FaultFlags: {
        "WATCHDOG": "no SET_DUTY within `watchdog_timeout_s`; all duties were forced to 0",
        "OVER_CURRENT": "motor current above the trip level on the wheels in `wheel_mask`",
        "DRIVER_FAULT": "driver chip fault on the wheels in `wheel_mask`",
    },
    WheelMask: {
        "FL": "front left",
        "FR": "front right",
        "RL": "rear left",
        "RR": "rear right",
    },
    ExternalVelocityFlags: {
        "VALID": "a reading is present; if clear, the value is 0 and meaningless",
        "STALE": "the reading is older than one telemetry period (held over)",
        "SIMULATED": "the value comes from the HIL plant model, not a real sensor",
    },
}

# Enum / flag types a field's `values` may name, in the order SPEC.md lists them.
VALUE_TYPES: tuple[type[enum.IntEnum] | type[enum.IntFlag], ...] = (
    ErrorCode,
    DriverStatus,
    FaultFlags,
    WheelMask,
    ExternalVelocityFlags,
)


@dataclass(frozen=True)
class Field:
    """One payload field.

    ``scale`` is the SI value of one raw count; ``None`` means an integer sent as-is.
    ``minimum`` / ``maximum`` (SI) narrow the range the encoder accepts; by default it is
    everything the wire type can represent. ``values`` names the enum or flag type whose
    members are the only values the encoder accepts.
    """

    name: str
    wire: str
    description: str
    scale: Fraction | None = None
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    values: type[enum.IntEnum] | type[enum.IntFlag] | None = None

    @property
    def wire_type(self) -> WireType:
        return WIRE_TYPES[self.wire]

    @property
    def counts_per_unit(self) -> float | None:
        """Raw counts per SI unit (1 / scale), or None for an integer field."""
        return None if self.scale is None else float(1 / self.scale)

    @property
    def range(self) -> tuple[float, float]:
        """The inclusive SI (or integer) range the encoder accepts."""
        wire = self.wire_type
        if self.scale is None:
            low, high = wire.minimum, wire.maximum
        else:
            counts = float(1 / self.scale)
            low, high = wire.minimum / counts, wire.maximum / counts
        if self.minimum is not None:
            low = self.minimum
        if self.maximum is not None:
            high = self.maximum
        return low, high


@dataclass(frozen=True)
class Message:
    """A message type: its id, who sends it, and its payload layout."""

    name: str
    type_id: int
    direction: str
    description: str
    fields: tuple[Field, ...] = field(default=())

    @property
    def struct_format(self) -> str:
        return "<" + "".join(f.wire_type.struct_code for f in self.fields)

    @property
    def payload_size(self) -> int:
        return sum(f.wire_type.size for f in self.fields)

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def field_offsets(self) -> list[tuple[int, Field]]:
        """(payload offset, field) pairs."""
        offsets, offset = [], 0
        for f in self.fields:
            offsets.append((offset, f))
            offset += f.wire_type.size
        return offsets


HOST_TO_BOARD = "host → board"
BOARD_TO_HOST = "board → host"
BOTH_WAYS = "both"

# Scales. Ranges they give with their wire types are chosen for a 25 kg rover with 0.09 m
# wheels: wheel speeds to ±30 rad/s, accelerations to ±4 g, currents of a few A.
DUTY_SCALE = Fraction(1, 32767)  # i16: ±1 maps onto ±32767, symmetric
TIME_SCALE = Fraction(1, 100_000)  # u32: 10 µs ticks, wraps after 11.9 h of board uptime
OMEGA_SCALE = Fraction(1, 10_000)  # i32: 0.1 mrad/s, far beyond any wheel speed
ANGLE_SCALE = Fraction(1, 10_000)  # i16: 0.1 mrad, ±3.2767 rad covers ±π
ACCEL_SCALE = Fraction(1, 500)  # i16: 2 mm/s², ±65.5 m/s² (±6.7 g) leaves room for shocks
GYRO_SCALE = Fraction(1, 2_000)  # i16: 0.5 mrad/s, ±16.4 rad/s (±939 °/s)
CURRENT_SCALE = Fraction(1, 1_000)  # i16: 1 mA, ±32.8 A, signed with the duty
VELOCITY_SCALE = Fraction(1, 10_000)  # i16: 0.1 mm/s, ±3.28 m/s travel velocity
RATE_SCALE = Fraction(1, 10)  # u16: 0.1 Hz
TIMEOUT_SCALE = Fraction(1, 1_000)  # u16: 1 ms, up to 65.5 s


def wheel_field_names(template: str) -> tuple[str, ...]:
    """The field names of one per-wheel quantity, in wire order:
    ``wheel_field_names("duty_{wheel}")`` → ("duty_fl", "duty_fr", "duty_rl", "duty_rr")."""
    return tuple(template.format(wheel=wheel) for wheel in WHEELS)


# Per-wheel field names, in `WHEELS` order: the table below declares its fields with them,
# and the boards and the host station read and write the fields by them.
DUTY_FIELDS = wheel_field_names("duty_{wheel}")
STEER_SETPOINT_FIELDS = wheel_field_names("steer_setpoint_{wheel}_rad")
ENCODER_COUNT_FIELDS = wheel_field_names("encoder_count_{wheel}")
OMEGA_FIELDS = wheel_field_names("omega_{wheel}_rad_s")
STEER_ANGLE_FIELDS = wheel_field_names("steer_angle_{wheel}_rad")
DRIVER_STATUS_FIELDS = wheel_field_names("driver_status_{wheel}")
CURRENT_FIELDS = wheel_field_names("current_{wheel}_a")
# Per-axis IMU field names, x (forward), y (left), z (up).
ACCEL_FIELDS = tuple(f"accel_{axis}_m_s2" for axis in "xyz")
GYRO_FIELDS = tuple(f"gyro_{axis}_rad_s" for axis in "xyz")


def _per_wheel(
    names: tuple[str, ...],
    wire: str,
    description: str,
    scale: Fraction | None = None,
    unit: str = "",
    minimum: float | None = None,
    maximum: float | None = None,
    values: type[enum.IntFlag] | None = None,
) -> tuple[Field, ...]:
    return tuple(
        Field(name, wire, f"{description} ({wheel.upper()})", scale, unit, minimum, maximum, values)
        for name, wheel in zip(names, WHEELS, strict=True)
    )


_CYCLE_DOC = "control period number; TELEMETRY echoes the last applied SET_DUTY's cycle"

MESSAGE_LIST: tuple[Message, ...] = (
    Message(
        "IDENTIFY_REQUEST",
        0x01,
        HOST_TO_BOARD,
        "Ask a board who it is; answered by IDENTIFY_RESPONSE.",
    ),
    Message(
        "IDENTIFY_RESPONSE",
        0x02,
        BOARD_TO_HOST,
        "Board identity. Its layout is frozen across protocol versions so that a host can "
        "always learn which version a board speaks.",
        (
            Field("board_id", "u8", "board number on the bus"),
            Field("firmware_major", "u8", "firmware version, major"),
            Field("firmware_minor", "u8", "firmware version, minor"),
            Field("firmware_patch", "u8", "firmware version, patch"),
            Field("protocol_version", "u8", "protocol version the firmware implements"),
        ),
    ),
    Message(
        "HEARTBEAT",
        0x03,
        BOTH_WAYS,
        "Link liveness. It does NOT feed the motor watchdog: only SET_DUTY does, so a host "
        "whose control loop stalled cannot keep stale duties applied by heartbeating.",
        (Field("time_s", "u32", "sender's clock", TIME_SCALE, "s"),),
    ),
    Message(
        "CONFIGURE",
        0x04,
        HOST_TO_BOARD,
        "Set telemetry rate and watchdog; answered by ACK or NACK.",
        (
            Field(
                "telemetry_rate_hz",
                "u16",
                "periodic TELEMETRY rate; 0 = lockstep: one TELEMETRY per SET_DUTY",
                RATE_SCALE,
                "Hz",
                minimum=0.0,
                maximum=1000.0,
            ),
            Field(
                "watchdog_timeout_s",
                "u16",
                "duties forced to 0 if no SET_DUTY for this long; 0 disables (bench only)",
                TIMEOUT_SCALE,
                "s",
            ),
        ),
    ),
    Message(
        "ACK",
        0x05,
        BOTH_WAYS,
        "Positive acknowledgement of a request (CONFIGURE).",
        (
            Field("acked_seq", "u16", "seq of the acknowledged frame"),
            Field("acked_type_id", "u8", "message type id of the acknowledged frame"),
        ),
    ),
    Message(
        "NACK",
        0x06,
        BOTH_WAYS,
        "Rejection of a frame that arrived intact (good CRC) but could not be acted on.",
        (
            Field("rejected_seq", "u16", "seq of the rejected frame"),
            Field("rejected_type_id", "u8", "message type id of the rejected frame"),
            Field("error_code", "u8", "why the frame was rejected", values=ErrorCode),
        ),
    ),
    Message(
        "SET_DUTY",
        0x10,
        HOST_TO_BOARD,
        "Motor PWM duties and steering set-points for one control period. Feeds the watchdog.",
        (
            Field("cycle", "u32", _CYCLE_DOC),
            *_per_wheel(
                DUTY_FIELDS,
                "i16",
                "PWM duty, sign = direction",
                scale=DUTY_SCALE,
                unit="1",
                minimum=-1.0,
                maximum=1.0,
            ),
            *_per_wheel(
                STEER_SETPOINT_FIELDS,
                "i16",
                "steering angle set-point",
                scale=ANGLE_SCALE,
                unit="rad",
            ),
        ),
    ),
    Message(
        "TELEMETRY",
        0x20,
        BOARD_TO_HOST,
        "Sensor snapshot of one control period.",
        (
            Field("cycle", "u32", _CYCLE_DOC),
            Field(
                "time_s",
                "u32",
                "board time at sampling; wraps to 0 after 2^32 ticks",
                TIME_SCALE,
                "s",
            ),
            *_per_wheel(ENCODER_COUNT_FIELDS, "i32", "wheel encoder count, wraps"),
            *_per_wheel(
                OMEGA_FIELDS,
                "i32",
                "wheel angular velocity",
                scale=OMEGA_SCALE,
                unit="rad/s",
            ),
            *_per_wheel(
                STEER_ANGLE_FIELDS,
                "i16",
                "steering potentiometer angle",
                scale=ANGLE_SCALE,
                unit="rad",
            ),
            *(
                Field(name, "i16", f"body acceleration, {axis}", ACCEL_SCALE, "m/s²")
                for axis, name in zip("xyz", ACCEL_FIELDS, strict=True)
            ),
            *(
                Field(name, "i16", f"body rate, about {axis}", GYRO_SCALE, "rad/s")
                for axis, name in zip("xyz", GYRO_FIELDS, strict=True)
            ),
            Field("incline_pitch_rad", "i16", "inclinometer pitch", ANGLE_SCALE, "rad"),
            Field("incline_roll_rad", "i16", "inclinometer roll", ANGLE_SCALE, "rad"),
            *_per_wheel(
                DRIVER_STATUS_FIELDS,
                "u8",
                "motor-driver status bits",
                values=DriverStatus,
            ),
            *_per_wheel(
                CURRENT_FIELDS,
                "i16",
                "motor current",
                scale=CURRENT_SCALE,
                unit="A",
            ),
            Field(
                "external_velocity_m_s",
                "i16",
                "EXTERNAL travel-velocity sensor (not on board); see flags",
                VELOCITY_SCALE,
                "m/s",
            ),
            Field(
                "external_velocity_flags",
                "u8",
                "validity / source of external_velocity_m_s",
                values=ExternalVelocityFlags,
            ),
        ),
    ),
    Message(
        "FAULT",
        0x30,
        BOARD_TO_HOST,
        "A fault latched on the board; sent once when it happens.",
        (
            Field("time_s", "u32", "board time of the fault", TIME_SCALE, "s"),
            Field("cycle", "u32", "last SET_DUTY cycle applied before the fault"),
            Field("fault_flags", "u8", "what happened", values=FaultFlags),
            Field("wheel_mask", "u8", "wheels affected", values=WheelMask),
        ),
    ),
)

MESSAGES: dict[str, Message] = {m.name: m for m in MESSAGE_LIST}
MESSAGES_BY_ID: dict[int, Message] = {m.type_id: m for m in MESSAGE_LIST}


def _check_table() -> None:
    """Catch definition mistakes at import time rather than on the wire."""
    if len(MESSAGES) != len(MESSAGE_LIST) or len(MESSAGES_BY_ID) != len(MESSAGE_LIST):
        raise ValueError("duplicate message name or type id")
    for message in MESSAGE_LIST:
        if not 0 <= message.type_id <= 0xFF:
            raise ValueError(f"{message.name}: type id out of u8")
        if len(set(message.field_names)) != len(message.fields):
            raise ValueError(f"{message.name}: duplicate field name")
        for f in message.fields:
            wire = f.wire_type
            low, high = f.range
            if f.scale is None:
                wire_low, wire_high = wire.minimum, wire.maximum
            else:
                counts = float(1 / f.scale)
                wire_low, wire_high = wire.minimum / counts, wire.maximum / counts
            if not (wire_low <= low <= high <= wire_high) or not math.isfinite(high - low):
                raise ValueError(f"{message.name}.{f.name}: range outside its wire type")
            if f.values is not None and (f.scale is not None or f.values not in VALUE_TYPES):
                raise ValueError(f"{message.name}.{f.name}: bad enum / flag field")
    for member_type in VALUE_TYPES:
        if set(MEMBER_DOCS[member_type]) != {member.name for member in member_type}:
            raise ValueError(f"MEMBER_DOCS[{member_type.__name__}] does not match its members")


_check_table()
