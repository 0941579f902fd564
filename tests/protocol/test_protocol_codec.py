"""Encoder/decoder of single messages: round trips, quantisation, and the encoder's refusals."""

from __future__ import annotations

import enum
import math

import numpy as np
import pytest
from cobs import cobs
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import (
    MAX_PAYLOAD_LEN,
    MESSAGES,
    SEQ_MODULUS,
    ErrorCode,
    Field,
    FrameDecoder,
    FrameError,
    Message,
    decode,
    encode,
)
from protocol.codec import MessageCodec
from protocol.framing import crc16, encode_frame, wire_len
from protocol.messages import MESSAGE_LIST

FAST = settings(max_examples=40, deadline=None)


def field_values(field: Field) -> st.SearchStrategy[float | int]:
    if field.values is not None:
        if issubclass(field.values, enum.IntFlag):
            mask = sum(field.values)
            return st.integers(0, 0xFF).map(lambda value: value & mask)
        return st.sampled_from([int(member) for member in field.values])
    low, high = field.range
    if field.scale is None:
        return st.integers(int(low), int(high))
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


def message_fields(name: str) -> st.SearchStrategy[dict[str, float | int]]:
    return st.fixed_dictionaries({f.name: field_values(f) for f in MESSAGES[name].fields})


def assert_quantised(name: str, sent: dict, received: dict) -> None:
    assert received.keys() == sent.keys()
    for f in MESSAGES[name].fields:
        value, decoded = sent[f.name], received[f.name]
        if f.scale is None:
            assert decoded == value and isinstance(decoded, int), f.name
        else:
            # scale/2 from rounding, plus float rounding in value*counts and raw/counts
            tolerance = float(f.scale) / 2 * (1 + 1e-9) + 1e-12 * abs(value)
            assert abs(decoded - value) <= tolerance, f.name


def test_crc_is_ccitt_false() -> None:
    assert crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize("name", [m.name for m in MESSAGE_LIST])
@FAST
@given(data=st.data(), seq=st.integers(0, SEQ_MODULUS - 1))
def test_round_trip_within_quantisation(name: str, data: st.DataObject, seq: int) -> None:
    fields = data.draw(message_fields(name))
    wire = encode(name, fields, seq)
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    assert len(wire) <= wire_len(MESSAGES[name].payload_size)
    frame = decode(wire)
    assert (frame.msg_type, frame.seq, frame.raw) == (name, seq, wire)
    assert_quantised(name, fields, frame.fields)
    # Decoded values are exactly representable: encoding them again is bit-identical.
    assert encode(name, frame.fields, seq) == wire
    [streamed] = FrameDecoder().feed(wire)
    assert streamed == frame


def test_decode_accepts_frame_without_delimiter() -> None:
    wire = encode("HEARTBEAT", {"time_s": 2.5}, 3)
    assert decode(wire[:-1]) == decode(wire)
    with pytest.raises(FrameError, match="framing_errors"):
        decode(wire + wire)


def telemetry_fields() -> dict[str, float | int]:
    return {f.name: 0 for f in MESSAGES["TELEMETRY"].fields}


SCALED_FIELDS = [(m.name, f) for m in MESSAGE_LIST for f in m.fields if f.scale is not None]


@pytest.mark.parametrize(("name", "field"), SCALED_FIELDS, ids=lambda x: getattr(x, "name", x))
def test_out_of_range_raises_naming_the_field(name: str, field: Field) -> None:
    base = {
        f.name: (0 if f.values is None else min(map(int, f.values))) for f in MESSAGES[name].fields
    }
    low, high = field.range
    for bad in (high + float(field.scale), low - float(field.scale), math.nan, math.inf):
        with pytest.raises(ValueError, match=rf"{name}\.{field.name}\b"):
            encode(name, {**base, field.name: bad}, 0)


def test_duty_range_is_narrower_than_its_wire_type() -> None:
    fields = {f.name: 0.0 for f in MESSAGES["SET_DUTY"].fields} | {"cycle": 1}
    encode("SET_DUTY", fields | {"duty_fl": -1.0}, 0)
    with pytest.raises(ValueError, match="duty_fl"):
        encode("SET_DUTY", fields | {"duty_fl": 1.00001}, 0)


def test_integer_fields_reject_out_of_range_and_floats() -> None:
    fields = telemetry_fields()
    with pytest.raises(ValueError, match="encoder_count_rr"):
        encode("TELEMETRY", fields | {"encoder_count_rr": 2**31}, 0)
    with pytest.raises(ValueError, match="cycle"):
        encode("TELEMETRY", fields | {"cycle": -1}, 0)
    with pytest.raises(TypeError, match="encoder_count_fl"):
        encode("TELEMETRY", fields | {"encoder_count_fl": 3.7}, 0)
    with pytest.raises(TypeError, match="omega_fl_rad_s"):
        encode("TELEMETRY", fields | {"omega_fl_rad_s": "fast"}, 0)


def test_undefined_enum_values_and_bits_raise() -> None:
    nack = {"rejected_seq": 1, "rejected_type_id": 0x10, "error_code": ErrorCode.BUSY}
    encode("NACK", nack, 0)
    for code in (0, 7):
        with pytest.raises(ValueError, match="error_code"):
            encode("NACK", nack | {"error_code": code}, 0)
    with pytest.raises(ValueError, match="driver_status_rl"):
        encode("TELEMETRY", telemetry_fields() | {"driver_status_rl": 0x20}, 0)
    with pytest.raises(ValueError, match="wheel_mask"):
        encode("FAULT", {"time_s": 1.0, "cycle": 2, "fault_flags": 1, "wheel_mask": 0x10}, 0)


def test_missing_and_unknown_fields_raise_naming_them() -> None:
    fields = telemetry_fields()
    del fields["gyro_z_rad_s"]
    with pytest.raises(ValueError, match="missing fields.*gyro_z_rad_s"):
        encode("TELEMETRY", fields, 0)
    with pytest.raises(ValueError, match="unknown fields.*omega_rad_s"):
        encode("HEARTBEAT", {"time_s": 1.0, "omega_rad_s": 2.0}, 0)


def test_unknown_message_and_bad_seq_raise() -> None:
    with pytest.raises(ValueError, match="SET_SPEED"):
        encode("SET_SPEED", {}, 0)
    for seq in (-1, SEQ_MODULUS):
        with pytest.raises(ValueError, match="seq"):
            encode("IDENTIFY_REQUEST", {}, seq)


def test_numpy_scalars_are_accepted() -> None:
    fields = {f.name: np.float64(0.25) for f in MESSAGES["SET_DUTY"].fields}
    fields["cycle"] = np.uint32(9)
    frame = decode(encode("SET_DUTY", fields, np.int64(5)))
    assert frame.seq == 5 and frame.fields["cycle"] == 9
    assert abs(frame.fields["duty_rr"] - 0.25) <= 0.5 / 32767


def test_framing_refuses_oversize_payload() -> None:
    encode_frame(0xEE, 0, bytes(MAX_PAYLOAD_LEN))
    with pytest.raises(ValueError, match="exceeds"):
        encode_frame(0xEE, 0, bytes(MAX_PAYLOAD_LEN + 1))


def test_a_message_too_long_for_a_frame_is_refused() -> None:
    fields = tuple(Field(f"word_{i}", "u32", "filler") for i in range(MAX_PAYLOAD_LEN // 4 + 1))
    with pytest.raises(ValueError, match="BIG"):
        MessageCodec(Message("BIG", 0x7E, "both", "too long", fields))


def test_every_message_fits_and_cobs_overhead_is_one_byte() -> None:
    for message in MESSAGE_LIST:
        fields = {f.name: 0 for f in message.fields}
        if message.name == "NACK":
            fields["error_code"] = ErrorCode.BAD_LENGTH
        wire = encode(message.name, fields, 0)
        assert len(wire) == wire_len(message.payload_size) == len(cobs.decode(wire[:-1])) + 2
