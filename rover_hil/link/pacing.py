"""Byte pacing at the line rate, both ways: a pty delivers bytes instantly, a UART does not.

At ``baud`` with 8N1 framing a byte takes ``10 / baud`` seconds. `TxPacer` releases the
boards' outgoing bytes no earlier than the moment the last of them would have arrived
over the wire (in chunks of ``chunk_bytes``, 64 by default: the bulk packets in which a
USB–serial adapter delivers them); `RxPacer` hands incoming bytes to the firmware only
once each frame would have been fully received, with that time, from which the firmware's
answer is timed. Times are absolute, so a late wake-up never slows the line down.

Both are bounded: a full `TxPacer` drops whole frames (counted: a firmware TX ring that
overflows), and the emulator stops reading from the link while `RxPacer` holds
``capacity_bytes``, so the sender sees the back-pressure a real UART gives it.
"""

from __future__ import annotations

import math
from collections import deque

from protocol.budget import UART_8N1_BITS_PER_BYTE
from protocol.can import FRAME_BITS


class TxPacer:
    def __init__(self, baud: int, capacity_bytes: int = 4096, chunk_bytes: int = 64):
        self.byte_time_s = UART_8N1_BITS_PER_BYTE / baud
        self.capacity_bytes = capacity_bytes
        self.chunk_bytes = chunk_bytes
        self._frames: deque[list] = deque()  # [data, start time, bytes already released]
        self._queued = 0
        self._wire_free_at = -math.inf
        self.frames_dropped = 0
        self.bytes_sent = 0

    @property
    def queued_bytes(self) -> int:
        return self._queued

    def push(self, data: bytes, now: float) -> bool:
        if self._queued + len(data) > self.capacity_bytes:
            self.frames_dropped += 1
            return False
        start = max(now, self._wire_free_at)
        self._wire_free_at = start + len(data) * self.byte_time_s
        self._frames.append([data, start, 0])
        self._queued += len(data)
        return True

    def due(self, now: float) -> bytes:
        out = bytearray()
        frames, tau = self._frames, self.byte_time_s
        while frames:
            data, start, released = head = frames[0]
            arrived = min(len(data), int((now - start) / tau + 1e-9))
            if arrived <= released:
                break
            if arrived < len(data) and arrived - released < self.chunk_bytes:
                break
            out += data[released:arrived]
            self._queued -= arrived - released
            if arrived < len(data):
                head[2] = arrived
                break
            frames.popleft()
        self.bytes_sent += len(out)
        return bytes(out)

    def next_deadline(self) -> float:
        if not self._frames:
            return math.inf
        data, start, released = self._frames[0]
        return start + min(len(data), released + self.chunk_bytes) * self.byte_time_s


class RxPacer:
    def __init__(self, baud: int, capacity_bytes: int = 1024):
        self.byte_time_s = UART_8N1_BITS_PER_BYTE / baud
        self.capacity_bytes = capacity_bytes
        self._pieces: deque[tuple[float, bytes]] = deque()  # (time the last byte is in, bytes)
        self._held = 0
        self._wire_free_at = -math.inf

    @property
    def has_room(self) -> bool:
        return self._held < self.capacity_bytes

    def push(self, data: bytes, now: float) -> None:
        """Bytes just read; they were sent no earlier than ``now``."""
        start = max(now, self._wire_free_at)
        tau = self.byte_time_s
        begin = 0
        while begin < len(data):
            end = data.find(0, begin)
            end = len(data) if end < 0 else end + 1
            self._pieces.append((start + end * tau, data[begin:end]))
            begin = end
        self._wire_free_at = start + len(data) * tau
        self._held += len(data)

    def due(self, now: float) -> list[tuple[float, bytes]]:
        """The pieces received by ``now`` (each a frame, or a run without a delimiter),
        with the time its last byte was in."""
        out = []
        pieces = self._pieces
        while pieces and pieces[0][0] <= now:
            piece = pieces.popleft()
            self._held -= len(piece[1])
            out.append(piece)
        return out

    def next_deadline(self) -> float:
        return self._pieces[0][0] if self._pieces else math.inf


class CanBusPacer:
    """One CAN bus, both directions: a frame occupies the bus for its bits at ``bitrate``
    (`protocol.can.frame_bits`, interframe space included; bit stuffing, which adds up to
    a fifth, is not modelled), so the boards' frames wait for the host's and for each
    other's, and neither side gets more through than the bus carries.

    A frame becomes due when its last bit is on the bus: the boards' frames are then
    written to the link, the host's handed to the firmware. At most ``capacity_frames``
    wait in each direction; beyond that the boards' frames are dropped (counted: a CAN
    controller's full transmit buffer) and the emulator stops reading the host's.
    """

    def __init__(self, bitrate: int, capacity_frames: int = 256):
        self._bit_time_s = 1.0 / bitrate
        self.capacity_frames = capacity_frames
        self._bus_free_at = -math.inf
        self._tx: deque[tuple[float, tuple[int, bytes]]] = deque()
        self._rx: deque[tuple[float, object]] = deque()
        self.frames_dropped = 0

    def _occupy(self, dlc: int, now: float) -> float:
        start = max(now, self._bus_free_at)
        self._bus_free_at = start + FRAME_BITS[min(dlc, 8)] * self._bit_time_s
        return self._bus_free_at

    @property
    def has_room(self) -> bool:
        return len(self._rx) < self.capacity_frames

    def push_tx(self, frames, now: float) -> bool:
        """The boards' (identifier, data) frames of one message; all or none are queued."""
        if len(self._tx) + len(frames) > self.capacity_frames:
            self.frames_dropped += len(frames)
            return False
        for frame in frames:
            self._tx.append((self._occupy(len(frame[1]), now), frame))
        return True

    def push_rx(self, messages, now: float) -> None:
        """Frames just read from the host; they went onto the bus no earlier than ``now``."""
        for message in messages:
            self._rx.append((self._occupy(len(message.data), now), message))

    @staticmethod
    def _due(queue: deque, now: float) -> list:
        out = []
        while queue and queue[0][0] <= now:
            out.append(queue.popleft())
        return out

    def due_tx(self, now: float) -> list:
        return [frame for _, frame in self._due(self._tx, now)]

    def due_rx(self, now: float) -> list:
        """The host's frames whose last bit is in by ``now``, as (that time, message)."""
        return self._due(self._rx, now)

    def next_deadline(self) -> float:
        return min(self._tx[0][0] if self._tx else math.inf,
                   self._rx[0][0] if self._rx else math.inf)
