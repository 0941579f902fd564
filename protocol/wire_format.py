"""What a link puts on the wire for one message: serial frames or CAN frames.

The host station and the boards handle messages; a `WireFormat` turns a message into what
its link carries and back, so that the code above it is the same over RS-232C and CAN:

- `SERIAL`: one COBS frame, ``bytes`` (`protocol.codec`); received bytes go through a
  `FrameDecoder`.
- `CanFormat(side, board_node)`: the message's CAN frames, a tuple of (identifier, data)
  (`protocol.can`); received frames go through a `CanDecoder`.
"""

from __future__ import annotations

from .can import BOARD, DEFAULT_BOARD_NODE, HOST, SIDES, CanDecoder, encode_can
from .codec import COUNTERS, Frame, FrameDecoder, decode, encode


class SerialFormat:
    name = "serial"
    # A bare delimiter flushes a receiver's half-received garbage (see protocol/SPEC.md).
    idle = b"\x00"
    error_counters = tuple(c for c in COUNTERS
                           if c not in ("frames_ok", "joined_mid_frame", "bytes_discarded"))
    # What discarded bytes can be: an error, or the tail of a frame joined mid-way.
    discard_counters = (*error_counters, "joined_mid_frame")

    def encode(self, name: str, fields, seq: int) -> bytes:
        return encode(name, fields, seq)

    def decode_sent(self, wire: bytes) -> Frame:
        return decode(wire)

    def decoder(self) -> FrameDecoder:
        return FrameDecoder()

    @staticmethod
    def wire_bytes(wire: bytes) -> int:
        return len(wire)

    @staticmethod
    def wire_frames(wire: bytes) -> int:
        return 1

    def __repr__(self) -> str:
        return "SerialFormat()"


SERIAL = SerialFormat()


class _SentFrame:
    """A frame this side sent, shaped like python-can's Message for the decoder."""

    __slots__ = ("arbitration_id", "data")
    is_extended_id = is_remote_frame = is_error_frame = False

    def __init__(self, arbitration_id: int, data: bytes):
        self.arbitration_id = arbitration_id
        self.data = data


class CanFormat:
    name = "can"
    idle = None  # a CAN controller's receiver resynchronises on every frame by itself
    error_counters = ("length_errors", "incomplete_messages", "stray_segments")
    discard_counters = error_counters

    def __init__(self, side: str = HOST, board_node: int = DEFAULT_BOARD_NODE):
        if side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}")
        self.side = side
        self.board_node = board_node
        self._peer = BOARD if side == HOST else HOST
        self._sent_decoder = CanDecoder(self._peer, board_node)  # validates board_node

    def encode(self, name: str, fields, seq: int) -> tuple[tuple[int, bytes], ...]:
        return encode_can(name, fields, seq, self.side, self.board_node)

    def decode_sent(self, wire) -> Frame:
        frame = None
        for can_id, data in wire:
            frame = self._sent_decoder.feed(_SentFrame(can_id, data))
        if frame is None:
            raise ValueError("not the complete CAN frames of one message")
        return frame

    def decoder(self) -> CanDecoder:
        return CanDecoder(self.side, self.board_node)

    @staticmethod
    def wire_bytes(wire) -> int:
        return sum(len(data) for _, data in wire)

    @staticmethod
    def wire_frames(wire) -> int:
        return len(wire)

    def __repr__(self) -> str:
        return f"CanFormat(side={self.side!r}, board_node={self.board_node})"


__all__ = ["SERIAL", "CanFormat", "SerialFormat"]
