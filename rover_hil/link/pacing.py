"""Pacing at the line rate, both ways: a pty or a virtual CAN bus delivers at once, a UART
or a real bus does not.

The emulated boards' link paces itself so that the host sees the timing of real boards.

- `LinePacer` (serial, 8N1 at ``baud``: a byte takes ``10 / baud`` s): the boards'
  outgoing bytes are released no earlier than the moment the last of them would have
  arrived over the wire, in chunks of ``chunk_bytes`` (64 by default: the bulk packets in
  which a USB–serial adapter delivers them); a received message is handed on only once
  its last byte would have been in, with that time, from which the firmware times its
  answer.
- `BusPacer` (CAN at ``bitrate``): one shared bus both ways; a frame occupies it for its
  bits (`protocol.budget.FRAME_BITS`, interframe space included; bit stuffing, which adds up
  to a fifth, is not modelled), so the boards' frames wait for the host's and for each
  other's, and neither side gets more through than the bus carries. A frame is due when
  its last bit is on the bus.

Times are absolute, so a late wake-up never slows the line down. Both are bounded: a
full transmit queue drops whole messages (counted: a firmware TX ring, or a CAN
controller's transmit buffer, that overflows), and the link stops reading while the
receive side holds its capacity, so the sender sees the back-pressure a real line gives.
"""

from __future__ import annotations

import math
from collections import deque

from protocol.budget import FRAME_BITS, UART_8N1_BITS_PER_BYTE


class LinePacer:
    def __init__(self, baud: int, *, tx_capacity_bytes: int = 4096,
                 rx_capacity_bytes: int = 1024, chunk_bytes: int = 64):
        self.byte_time_s = UART_8N1_BITS_PER_BYTE / baud
        self.tx_capacity_bytes = tx_capacity_bytes
        self.rx_capacity_bytes = rx_capacity_bytes
        self.chunk_bytes = chunk_bytes
        self._tx: deque[list] = deque()  # [data, start time, bytes already released]
        self._tx_queued = 0
        self._tx_free_at = -math.inf
        self._rx: deque[tuple[float, object, int]] = deque()  # (last byte in, item, bytes)
        self._rx_held = 0
        self._rx_free_at = -math.inf
        self.frames_dropped = 0

    # ---- out ------------------------------------------------------------------------------

    @property
    def queued_bytes(self) -> int:
        return self._tx_queued

    def push_tx(self, data: bytes, at: float) -> bool:
        """Queue one frame's bytes to start no earlier than ``at``; False (and counted) if
        the queue has no room for all of them."""
        if self._tx_queued + len(data) > self.tx_capacity_bytes:
            self.frames_dropped += 1
            return False
        start = max(at, self._tx_free_at)
        self._tx_free_at = start + len(data) * self.byte_time_s
        self._tx.append([data, start, 0])
        self._tx_queued += len(data)
        return True

    def due_tx(self, now: float) -> bytes:
        """The bytes whose time has come, whole chunks (and the end of a frame) at a time."""
        out = bytearray()
        frames, tau = self._tx, self.byte_time_s
        while frames:
            data, start, released = head = frames[0]
            arrived = min(len(data), int((now - start) / tau + 1e-9))
            if arrived <= released:
                break
            if arrived < len(data) and arrived - released < self.chunk_bytes:
                break
            out += data[released:arrived]
            self._tx_queued -= arrived - released
            if arrived < len(data):
                head[2] = arrived
                break
            frames.popleft()
        return bytes(out)

    # ---- in -------------------------------------------------------------------------------

    @property
    def has_room(self) -> bool:
        return self._rx_held < self.rx_capacity_bytes

    def push_rx(self, items, ends, size: int, now: float) -> None:
        """What ``size`` bytes read at ``now`` completed: ``items`` ending at ``ends``
        (offsets into those bytes). They were sent no earlier than ``now``."""
        start = max(now, self._rx_free_at)
        tau = self.byte_time_s
        previous = 0
        for item, end in zip(items, ends, strict=True):
            self._rx.append((start + end * tau, item, end - previous))
            self._rx_held += end - previous
            previous = end
        self._rx_free_at = start + size * tau

    def due_rx(self, now: float) -> list[tuple[float, object]]:
        """The items whose last byte is in by ``now``, with that time."""
        out = []
        queue = self._rx
        while queue and queue[0][0] <= now:
            when, item, size = queue.popleft()
            self._rx_held -= size
            out.append((when, item))
        return out

    def next_deadline(self) -> float:
        tx = math.inf
        if self._tx:
            data, start, released = self._tx[0]
            tx = start + min(len(data), released + self.chunk_bytes) * self.byte_time_s
        return min(tx, self._rx[0][0] if self._rx else math.inf)


class BusPacer:
    def __init__(self, bitrate: int, capacity_frames: int = 256):
        self._bit_time_s = 1.0 / bitrate
        self.capacity_frames = capacity_frames
        self._bus_free_at = -math.inf
        self._tx: deque[tuple[float, tuple[int, bytes]]] = deque()
        self._rx: deque[tuple[float, object]] = deque()
        self._rx_pending: deque[float] = deque()
        self.frames_dropped = 0

    def _occupy(self, dlc: int, now: float) -> float:
        start = max(now, self._bus_free_at)
        self._bus_free_at = start + FRAME_BITS[min(dlc, 8)] * self._bit_time_s
        return self._bus_free_at

    @property
    def has_room(self) -> bool:
        return len(self._rx_pending) < self.capacity_frames

    def push_tx(self, frames, at: float) -> bool:
        """The boards' (identifier, data) frames of one message; all or none are queued."""
        if len(self._tx) + len(frames) > self.capacity_frames:
            self.frames_dropped += len(frames)
            return False
        for frame in frames:
            self._tx.append((self._occupy(len(frame[1]), at), frame))
        return True

    def due_tx(self, now: float) -> list:
        out = []
        queue = self._tx
        while queue and queue[0][0] <= now:
            out.append(queue.popleft()[1])
        return out

    def occupy_rx(self, dlc: int, now: float) -> float:
        """A frame just read from the host went onto the bus no earlier than ``now``: the
        time its last bit is in."""
        when = self._occupy(dlc, now)
        self._rx_pending.append(when)
        return when

    def push_rx(self, when: float, item) -> None:
        """What the frame whose last bit is in at ``when`` completed."""
        self._rx.append((when, item))

    def due_rx(self, now: float) -> list[tuple[float, object]]:
        pending = self._rx_pending
        while pending and pending[0] <= now:
            pending.popleft()
        out = []
        queue = self._rx
        while queue and queue[0][0] <= now:
            out.append(queue.popleft())
        return out

    def next_deadline(self) -> float:
        return min(self._tx[0][0] if self._tx else math.inf,
                   self._rx_pending[0] if self._rx_pending else math.inf)


__all__ = ["BusPacer", "LinePacer"]
