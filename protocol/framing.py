"""Byte-stream framing: header, CRC-16/CCITT-FALSE and COBS with a 0x00 delimiter.

Frame before stuffing (all multi-byte integers little-endian)::

    offset  size  field
    0       1     protocol version (PROTOCOL_VERSION)
    1       1     message type id
    2       2     sequence number, u16, wraps 65535 -> 0; one counter per sender
    4       N     payload (fixed size per message type)
    4+N     2     CRC-16/CCITT-FALSE over bytes 0 .. 4+N-1

On the wire: ``COBS(frame) + b"\\x00"``. The encoder sends the delimiter at the end only, so
``Frame.raw == encode(...)``; receivers ignore empty frames, which lets a sender put an extra
0x00 in front after power-up or an idle gap to flush a receiver's half-received garbage.

u16 rather than u8 sequence numbers: at 100 Hz a u8 wraps every 2.56 s, so a one-second link
dropout would be invisible to gap counting; u16 wraps after 11 minutes.
"""

from __future__ import annotations

import operator
import struct
from binascii import crc_hqx

from cobs import cobs

PROTOCOL_VERSION = 1

HEADER = struct.Struct("<BBH")
CRC = struct.Struct("<H")
HEADER_SIZE = HEADER.size
CRC_SIZE = CRC.size
CRC_INIT = 0xFFFF  # with crc_hqx's polynomial 0x1021, no reflection, no xor-out: CCITT-FALSE
SEQ_MODULUS = 1 << 16
DELIMITER = b"\x00"

# Largest frame before stuffing (header + payload + CRC). Twice TELEMETRY leaves room to grow
# while bounding the receiver's buffer to a few hundred bytes.
MAX_FRAME_LEN = 128
MAX_PAYLOAD_LEN = MAX_FRAME_LEN - HEADER_SIZE - CRC_SIZE
MIN_FRAME_LEN = HEADER_SIZE + CRC_SIZE


def cobs_max_len(length: int) -> int:
    """Worst-case COBS-encoded length of ``length`` bytes (one code byte per 254 data bytes)."""
    return length + 1 + max(length - 1, 0) // 254


MAX_STUFFED_LEN = cobs_max_len(MAX_FRAME_LEN)
MAX_WIRE_LEN = MAX_STUFFED_LEN + len(DELIMITER)


def wire_len(payload_size: int) -> int:
    """Worst-case bytes on the wire, delimiter included, of a frame with this payload."""
    return cobs_max_len(HEADER_SIZE + payload_size + CRC_SIZE) + len(DELIMITER)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0; check 0x29B1)."""
    return crc_hqx(data, CRC_INIT)


def checked_seq(seq, what: str = "") -> int:
    """``seq`` as a sender's u16 sequence number; ValueError (naming ``what``) if it is not one."""
    seq = operator.index(seq)
    if not 0 <= seq < SEQ_MODULUS:
        prefix = f"{what}: " if what else ""
        raise ValueError(f"{prefix}seq={seq!r} outside [0, {SEQ_MODULUS - 1}]")
    return seq


def frame_bytes(type_id: int, seq: int, payload: bytes, version: int = PROTOCOL_VERSION) -> bytes:
    """Header + payload + CRC: the frame before stuffing."""
    if len(payload) > MAX_PAYLOAD_LEN:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_LEN}")
    seq = checked_seq(seq)
    body = HEADER.pack(version, type_id, seq) + payload
    return body + CRC.pack(crc_hqx(body, CRC_INIT))


def stuff(frame: bytes) -> bytes:
    """COBS-encode a frame and append the delimiter."""
    return cobs.encode(frame) + DELIMITER


def encode_frame(type_id: int, seq: int, payload: bytes, version: int = PROTOCOL_VERSION) -> bytes:
    """Wire bytes for an arbitrary payload; the message-level API is `protocol.encode`."""
    return stuff(frame_bytes(type_id, seq, payload, version))
