"""The boards ↔ plant contract: fixed binary structs over the plant process's stdin/stdout.

The boards (``firmware_sim``) talk to the plant the way real boards talk to their motor
drivers and sensors: they set PWM duties and steering set-points and read back
sensor-level quantities. One request per control period: a board's PWM output changes
every PWM update while a duty slews (1 ms), so the request carries the period's duty
segments, each held for its number of plant steps, and the plant answers once, after the
last. Nothing else crosses: the host link never reaches the plant, and the plant's ground
truth goes to its truth log only.

All little-endian, fixed size per part, no framing needed on a pipe:

- On start-up, once the physics is compiled and ready, the plant writes one ``HELLO``:
  magic ``b"RHP2"``, plant step ``dt_s`` (f64), motor current limit (f64, A).
- A request is ``REQUEST`` (op u8, number of segments u16, steering set-point[4] f64, rad)
  followed by that many ``SEGMENT`` (n_steps u32, duty[4] f64 in [−1, 1]). ``OP_STEP``
  runs the segments in order (a lone segment of 0 steps samples without advancing) and is
  answered by one ``RESPONSE``; ``OP_QUIT`` (no segments), or end of file on stdin, ends
  the process cleanly.
- ``OP_FAULT`` tells the plant of an injected fault (`rover_hil.fault_catalog`), whatever
  its layer, so that its truth log holds it, at the plant time it happened: the
  ``REQUEST`` header's four f64 are the action (1 start, 0 end, 2 scheduled), a wheel
  mask (bit i: wheel i; 0 for a fault that is not the motors' physics), the motor mode
  and torque share to set on those wheels (`rover_hil.plant.step`), and its segment count
  is the length of the UTF-8 JSON record that follows (``kind``, ``layer``, ``spec``,
  optional ``counts``), at most ``MAX_FAULT_RECORD`` bytes. It is not answered.
- ``RESPONSE`` (`PlantSample`): plant time, total steps, per wheel the rotation angle,
  angular velocity, steering angle, motor current and a current-limited flag; the body's
  specific force and angular rate in body axes; pitch and roll; the true travel velocity
  (what the paper's external velocity sensor measures).

Body axes: x forward, y left, z up; rates right-handed about them. Pitch is positive nose
up, roll positive left side up, so a nose-up pitch rate is a negative rate about y. The
plant is planar (no yaw, no pitch dynamics beyond the terrain): the angular rates are the
change of pitch and roll over the request's last segment, the stretch of constant inputs
that ends at the sample.

This module is all the boards import of the plant: they start it as a child process
(``python -m rover_hil.plant``) and never load its physics.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Sequence

MAGIC = b"RHP2"
HELLO = struct.Struct("<4sdd")
REQUEST = struct.Struct("<BH4d")
SEGMENT = struct.Struct("<I4d")
OP_STEP = 1
OP_QUIT = 2
OP_FAULT = 3
FAULT_SCHEDULED, FAULT_START, FAULT_END = 2.0, 1.0, 0.0
FAULT_ACTIONS = {FAULT_SCHEDULED: "scheduled", FAULT_START: "start", FAULT_END: "end"}
MAX_FAULT_RECORD = 4096
# Motor modes of OP_FAULT (`rover_hil.plant.step`'s ``motor_faults``).
MOTOR_OK, MOTOR_OPEN_CIRCUIT, MOTOR_STALLED = 0.0, 1.0, 2.0
MOTOR_MODES = (MOTOR_OK, MOTOR_OPEN_CIRCUIT, MOTOR_STALLED)
MAX_SEGMENTS = 4096
MAX_STEPS_PER_REQUEST = 600_000  # ten minutes of 1 kHz steps: a catch-up, not a runaway

RESPONSE = struct.Struct("<dQ4d4d4d4d4B3d3dddd")
RESPONSE_SIZE = RESPONSE.size

# (n_steps, four duties): what a board's PWM output holds for that many plant steps.
Segment = tuple[int, Sequence[float]]


class PlantProtocolError(RuntimeError):
    """The other end of the channel sent something that is not a plant request."""


class PlantSample:
    """One RESPONSE, decoded: tuples of floats (wheel order fl, fr, rl, rr; axes x, y, z)."""

    __slots__ = ("time_s", "steps", "wheel_angle_rad", "omega_rad_s", "steering_rad",
                 "current_A", "current_limited", "specific_force_m_s2", "angular_rate_rad_s",
                 "pitch_rad", "roll_rad", "velocity_m_s")

    def __init__(self, data: bytes):
        v = RESPONSE.unpack(data)
        self.time_s, self.steps = v[0], v[1]
        self.wheel_angle_rad = v[2:6]
        self.omega_rad_s = v[6:10]
        self.steering_rad = v[10:14]
        self.current_A = v[14:18]
        self.current_limited = tuple(bool(flag) for flag in v[18:22])
        self.specific_force_m_s2 = v[22:25]
        self.angular_rate_rad_s = v[25:28]
        self.pitch_rad, self.roll_rad, self.velocity_m_s = v[28], v[29], v[30]


def pack_step(segments: Sequence[Segment], steering_rad: Sequence[float]) -> bytes:
    """One OP_STEP request."""
    s0, s1, s2, s3 = steering_rad
    parts = [REQUEST.pack(OP_STEP, len(segments), s0, s1, s2, s3)]
    for n_steps, (d0, d1, d2, d3) in segments:
        parts.append(SEGMENT.pack(n_steps, d0, d1, d2, d3))
    return b"".join(parts)


def pack_fault(action: float, record: dict, wheel_mask: int = 0, mode: float = 0.0,
               torque_share: float = 1.0) -> bytes:
    """One OP_FAULT request: a fault's ``record`` (kind, layer, spec, counts) and, for a
    fault of the motors' physics, what to set on the wheels of ``wheel_mask``."""
    text = json.dumps(record, separators=(",", ":")).encode()
    if len(text) > MAX_FAULT_RECORD:
        raise ValueError(f"fault record of {len(text)} bytes, more than {MAX_FAULT_RECORD}")
    return REQUEST.pack(OP_FAULT, len(text), action, float(wheel_mask), mode, torque_share) + text


def unpack_fault(fields, text: bytes) -> tuple[str, dict, int, float, float]:
    """(action name, record, wheel mask, mode, torque share) of an OP_FAULT request;
    `PlantProtocolError` for one no board sends."""
    action, mask, mode, share = fields
    if (action not in FAULT_ACTIONS or mask not in range(16) or mode not in MOTOR_MODES
            or not 0.0 <= share <= 1.0):
        raise PlantProtocolError(f"fault request {tuple(fields)} out of range")
    try:
        record = json.loads(text.decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise PlantProtocolError("fault record is not UTF-8 JSON") from None
    if not isinstance(record, dict):
        raise PlantProtocolError("fault record is not a JSON object")
    return FAULT_ACTIONS[action], record, int(mask), mode, share


def pack_quit() -> bytes:
    return REQUEST.pack(OP_QUIT, 0, 0.0, 0.0, 0.0, 0.0)


def check_step(segments: Sequence[Segment], steering_rad: Sequence[float]) -> int:
    """The request's total steps; `PlantProtocolError` for one no board can send."""
    if not 1 <= len(segments) <= MAX_SEGMENTS:
        raise PlantProtocolError(f"{len(segments)} segments outside [1, {MAX_SEGMENTS}]")
    if not all(map(math.isfinite, steering_rad)):
        raise PlantProtocolError("non-finite steering set-point")
    total = 0
    for n_steps, duty in segments:
        if not all(-1.0 <= d <= 1.0 for d in duty):  # also refuses NaN
            raise PlantProtocolError(f"duty {tuple(duty)} outside [-1, 1]")
        total += n_steps
    if total > MAX_STEPS_PER_REQUEST:
        raise PlantProtocolError(f"{total} steps in one request, more than "
                                 f"{MAX_STEPS_PER_REQUEST}")
    return total


def requests(segments: Sequence[Segment]) -> list[list[Segment]]:
    """``segments`` cut into requests the plant takes: at most MAX_SEGMENTS segments and
    MAX_STEPS_PER_REQUEST steps each (a long segment is split)."""
    out: list[list[Segment]] = [[]]
    steps = 0
    for n_steps, duty in segments:
        while True:
            room = MAX_STEPS_PER_REQUEST - steps
            if len(out[-1]) == MAX_SEGMENTS or (room == 0 and n_steps > 0):
                out.append([])
                steps, room = 0, MAX_STEPS_PER_REQUEST
            take = min(n_steps, room)
            out[-1].append((take, duty))
            steps += take
            n_steps -= take
            if n_steps == 0:
                break
    return out


__all__ = ["FAULT_END", "FAULT_SCHEDULED", "FAULT_START", "HELLO", "MAGIC", "MAX_FAULT_RECORD",
           "MAX_SEGMENTS", "MAX_STEPS_PER_REQUEST", "MOTOR_MODES", "MOTOR_OK", "MOTOR_OPEN_CIRCUIT",
           "MOTOR_STALLED", "OP_FAULT", "OP_QUIT", "OP_STEP", "REQUEST",
           "RESPONSE", "RESPONSE_SIZE", "SEGMENT", "PlantProtocolError", "PlantSample",
           "Segment", "check_step", "pack_fault", "pack_quit", "pack_step", "requests",
           "unpack_fault"]
