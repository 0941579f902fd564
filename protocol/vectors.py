"""Generates `protocol/vectors.json`: encoded frames with their decoded values.

    python -m protocol.vectors            # (re)write protocol/vectors.json
    python -m protocol.vectors --stdout   # print it instead
    python -m protocol.vectors --check    # exit 1 if the committed file is out of date

For firmware authors: every ``valid`` entry gives the field values (SI, exactly as the
decoder returns them), the raw integers in payload order, the frame before stuffing
(``frame_hex``) and the wire bytes (``wire_hex``, delimiter included). Every ``invalid``
entry is wire bytes a receiver must drop, with the `FrameDecoder` counter it bumps. The output
is deterministic: no randomness, no timestamps.

CAN (`protocol.can`): every ``valid`` entry also has ``can_frames``, the CAN 2.0A frames of
the same message with the same seq for board node 1, keyed by the side that sends them:
``{"host": [...]}`` or ``{"board": [...]}``, and both for the messages that both sides send
(HEARTBEAT, ACK, NACK: the frames differ in their identifiers only). Each frame is
``{"id": 11-bit identifier, "data": hex}``, in the order they go on the bus.
"""

from __future__ import annotations

import enum
import json
from pathlib import Path
from typing import Any

from cobs import cobs

from .can import BOARD, DEFAULT_BOARD_NODE, HOST, encode_can
from .codec import decode, encode, encode_payload
from .framing import (
    DELIMITER,
    MAX_FRAME_LEN,
    MAX_STUFFED_LEN,
    MAX_WIRE_LEN,
    PROTOCOL_VERSION,
    SEQ_MODULUS,
    encode_frame,
    frame_bytes,
)
from .generated import generated_file_main
from .messages import (
    BOARD_TO_HOST,
    BOTH_WAYS,
    CURRENT_FIELDS,
    DRIVER_STATUS_FIELDS,
    DUTY_FIELDS,
    ENCODER_COUNT_FIELDS,
    HOST_TO_BOARD,
    MESSAGE_LIST,
    MESSAGES,
    OMEGA_FIELDS,
    STEER_ANGLE_FIELDS,
    STEER_SETPOINT_FIELDS,
    DriverStatus,
    ErrorCode,
    Field,
)

VECTORS_PATH = Path(__file__).with_name("vectors.json")
CAN_BOARD_NODE = DEFAULT_BOARD_NODE
SENDERS = {HOST_TO_BOARD: (HOST,), BOARD_TO_HOST: (BOARD,), BOTH_WAYS: (HOST, BOARD)}


def _wheels(names: tuple[str, ...], values: tuple[float | int, ...]) -> dict[str, float | int]:
    return dict(zip(names, values, strict=True))


# Plausible values for the paper's rover: 0.09 m wheels turning at ~1 rad/s while the body
# moves at 0.06 m/s (slip ~ 0.33), climbing a 10° slope.
TYPICAL: dict[str, dict[str, float | int]] = {
    "IDENTIFY_REQUEST": {},
    "IDENTIFY_RESPONSE": {
        "board_id": 2,
        "firmware_major": 1,
        "firmware_minor": 4,
        "firmware_patch": 0,
        "protocol_version": PROTOCOL_VERSION,
    },
    "HEARTBEAT": {"time_s": 12.34567},
    "CONFIGURE": {"telemetry_rate_hz": 0.0, "watchdog_timeout_s": 0.1},
    "ACK": {"acked_seq": 41, "acked_type_id": MESSAGES["CONFIGURE"].type_id},
    "NACK": {
        "rejected_seq": 42,
        "rejected_type_id": MESSAGES["SET_DUTY"].type_id,
        "error_code": ErrorCode.BAD_VALUE,
    },
    "SET_DUTY": {
        "cycle": 1000,
        **_wheels(DUTY_FIELDS, (0.45, -0.45, 0.5, -0.5)),
        **_wheels(STEER_SETPOINT_FIELDS, (0.1, 0.1, -0.1, -0.1)),
    },
    "TELEMETRY": {
        "cycle": 1000,
        "time_s": 10.00125,
        **_wheels(ENCODER_COUNT_FIELDS, (20480, -20470, 20510, -20495)),
        **_wheels(OMEGA_FIELDS, (1.0012, -0.9987, 1.0135, -1.0021)),
        **_wheels(STEER_ANGLE_FIELDS, (0.0998, 0.1003, -0.0995, -0.1001)),
        "accel_x_m_s2": -1.702,
        "accel_y_m_s2": 0.05,
        "accel_z_m_s2": 9.66,
        "gyro_x_rad_s": 0.0015,
        "gyro_y_rad_s": -0.002,
        "gyro_z_rad_s": 0.0005,
        "incline_pitch_rad": 0.1745,
        "incline_roll_rad": -0.0087,
        **_wheels(
            DRIVER_STATUS_FIELDS,
            (
                DriverStatus.ENABLED,
                DriverStatus.ENABLED,
                DriverStatus.ENABLED | DriverStatus.CURRENT_LIMITED,
                DriverStatus.ENABLED,
            ),
        ),
        **_wheels(CURRENT_FIELDS, (1.25, -1.231, 1.874, -1.302)),
        "external_velocity_m_s": 0.0603,
        "external_velocity_flags": 0x01,
    },
    "FAULT": {"time_s": 73.2, "cycle": 7320, "fault_flags": 0x02, "wheel_mask": 0x04},
}


def _extreme(field: Field, highest: bool) -> float | int:
    if field.values is not None:
        members = [int(m) for m in field.values]
        if issubclass(field.values, enum.IntFlag):
            return sum(members) if highest else 0
        return max(members) if highest else min(members)
    low, high = field.range
    return high if highest else low


def _valid_vector(case: str, name: str, fields: dict[str, float | int], seq: int) -> dict:
    wire = encode(name, fields, seq)
    decoded = decode(wire)
    message = MESSAGES[name]
    return {
        "name": f"{name}/{case}",
        "msg_type": name,
        "type_id": message.type_id,
        "seq": seq,
        # Decoded (quantised) values, so that encoding them reproduces wire_hex exactly.
        "fields": decoded.fields,
        "raw": dict(zip(message.field_names, encode_payload(name, fields), strict=True)),
        "frame_hex": cobs.decode(wire[:-1]).hex(),
        "wire_hex": wire.hex(),
        "can_frames": {
            sender: [{"id": can_id, "data": data.hex()}
                     for can_id, data in encode_can(name, fields, seq, sender, CAN_BOARD_NODE)]
            for sender in SENDERS[message.direction]
        },
    }


def _invalid_vectors() -> list[dict[str, str]]:
    heartbeat = MESSAGES["HEARTBEAT"]
    good_heartbeat = frame_bytes(heartbeat.type_id, 7, b"\x10\x27\x00\x00")
    flipped = bytearray(good_heartbeat)
    flipped[4] ^= 0x01  # one payload bit: the CRC must catch it
    unused_type_id = next(
        i for i in range(0xFF, 0, -1) if i not in {m.type_id for m in MESSAGE_LIST}
    )
    cases = [
        ("bad CRC (payload bit flipped)", cobs.encode(bytes(flipped)) + DELIMITER, "crc_errors"),
        (
            f"protocol version {PROTOCOL_VERSION + 1}",
            encode_frame(heartbeat.type_id, 7, good_heartbeat[4:-2], PROTOCOL_VERSION + 1),
            "version_errors",
        ),
        (
            f"unknown type id 0x{unused_type_id:02X}",
            encode_frame(unused_type_id, 7, b""),
            "unknown_type",
        ),
        (
            "HEARTBEAT with a 3-byte payload",
            encode_frame(heartbeat.type_id, 7, b"\x10\x27\x00"),
            "length_errors",
        ),
        ("COBS code byte runs past the frame", b"\x05\x01\x02" + DELIMITER, "framing_errors"),
        (
            "shorter than header + CRC",
            cobs.encode(good_heartbeat[:5]) + DELIMITER,
            "framing_errors",
        ),
        (
            f"{MAX_STUFFED_LEN + 1} bytes without a delimiter",
            b"\x01" * (MAX_STUFFED_LEN + 1) + DELIMITER,
            "oversize_frames",
        ),
    ]
    return [{"name": n, "wire_hex": w.hex(), "counter": c} for n, w, c in cases]


def generate() -> dict[str, Any]:
    """The vectors as a JSON-ready dict."""
    valid = []
    seq = 0
    for message in MESSAGE_LIST:
        cases = [("typical", TYPICAL[message.name])]
        if message.fields:
            cases += [
                ("minimum", {f.name: _extreme(f, highest=False) for f in message.fields}),
                ("maximum", {f.name: _extreme(f, highest=True) for f in message.fields}),
            ]
        for case, fields in cases:
            valid.append(_valid_vector(case, message.name, fields, seq))
            seq = (seq + 1) % SEQ_MODULUS
    # The last sequence number before the wrap, to catch signed or u8 seq handling.
    valid.append(_valid_vector("seq-wrap", "HEARTBEAT", TYPICAL["HEARTBEAT"], SEQ_MODULUS - 1))
    return {
        "generator": "python -m protocol.vectors",
        "protocol_version": PROTOCOL_VERSION,
        "crc": "CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), little-endian after payload",
        "max_frame_len": MAX_FRAME_LEN,
        "max_wire_len": MAX_WIRE_LEN,
        "can": {
            "board_node": CAN_BOARD_NODE,
            "frames": "valid[].can_frames: the message as CAN 2.0A frames (11-bit id, data hex) "
            "with the vector's seq for this board node, keyed by the sending side ('host', "
            "'board'); messages that both sides send have both; see protocol/SPEC.md, "
            "CAN variant, and protocol/rover.dbc",
        },
        "valid": valid,
        "invalid": _invalid_vectors(),
    }


def render() -> str:
    return json.dumps(generate(), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    return generated_file_main("python -m protocol.vectors", __doc__, VECTORS_PATH, render, argv)


if __name__ == "__main__":
    raise SystemExit(main())
