"""`CanFaultTransport`: seeded CAN bus faults, frame by frame, in either direction.

CAN's CRC-15 and retransmission mean a receiver never sees a frame with flipped bits; what
it does see, and what a host and firmware must survive, is

- a frame lost (a receiver's FIFO overrun, frames sent while the controller recovered from
  bus-off),
- a frame received twice (an error in the last bit of the end of frame makes the sender
  retransmit a frame the receiver already took),
- two frames swapped (a controller sending its pending mailboxes by priority rather than
  in order),
- a frame with a shorter data length than the layout's (a firmware bug).

Wraps a `CanTransport` (or anything carrying the same frames) and counts what it did, so a
test can check that the receiver counted, skipped and recovered from exactly that.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can
import numpy as np

from .base import TransportWrapper
from .faults import check_probabilities, direction_generators


@dataclass(frozen=True)
class CanFaults:
    """Probabilities per CAN frame; at most one of drop and truncate, then duplicate, swap."""

    drop: float = 0.0
    truncate: float = 0.0
    duplicate: float = 0.0
    swap: float = 0.0

    def __post_init__(self):
        check_probabilities(self, ("drop", "truncate", "duplicate", "swap"),
                            exclusive=("drop", "truncate"))


@dataclass
class CanFaultCounts:
    frames_seen: int = 0
    drops: int = 0
    truncations: int = 0
    duplicates: int = 0
    swaps: int = 0
    short_frames_sent_on: int = 0  # copies of truncated frames passed on (a repeat counts twice)


@dataclass
class FrameFaulter:
    """Applies `CanFaults` to a stream of frames (python-can Messages or (id, data) tuples)."""

    faults: CanFaults
    rng: np.random.Generator
    skip_frames: int = 0
    counts: CanFaultCounts = field(default_factory=CanFaultCounts)

    def __post_init__(self):
        self._held = None  # a frame waiting to go out after the next one

    def process(self, frames) -> list:
        out = []
        for frame in frames:
            self.counts.frames_seen += 1
            if self.counts.frames_seen <= self.skip_frames:
                out.append(frame)
                continue
            faults, rng = self.faults, self.rng
            action = rng.random()
            if action < faults.drop:
                self.counts.drops += 1
                continue
            short = action < faults.drop + faults.truncate and len(_data(frame)) > 0
            if short:
                self.counts.truncations += 1
                frame = _with_data(frame, _data(frame)[:-1])
            copies = [frame]
            if rng.random() < faults.duplicate:
                self.counts.duplicates += 1
                copies.append(frame)
            if short:
                self.counts.short_frames_sent_on += len(copies)
            if self._held is not None:
                copies.append(self._held)  # the held frame goes out after this one
                self._held = None
            elif rng.random() < faults.swap:
                self.counts.swaps += 1
                self._held = copies.pop(0)
            out.extend(copies)
        return out

    def release(self) -> list:
        """A frame still held for a swap, when no next one came."""
        held, self._held = self._held, None
        return [] if held is None else [held]


def _data(frame) -> bytes:
    return bytes(frame.data) if isinstance(frame, can.Message) else frame[1]


def _with_data(frame, data: bytes):
    if isinstance(frame, can.Message):
        return can.Message(arbitration_id=frame.arbitration_id, data=data,
                           is_extended_id=frame.is_extended_id, timestamp=frame.timestamp,
                           channel=frame.channel, is_rx=frame.is_rx)
    return (frame[0], data)


class CanFaultTransport(TransportWrapper):
    """Faults on what is read (board → host) and/or written (host → board). ``skip_frames``
    lets the first frames of each direction through (the start-up handshake).
    Deterministic for a given ``seed`` and frame sequence."""

    def __init__(self, inner, *, read: CanFaults = CanFaults(), write: CanFaults = CanFaults(),
                 seed: int = 0, skip_frames: int = 0):
        super().__init__(inner)
        rng_read, rng_write = direction_generators(seed)
        self.reading = FrameFaulter(read, rng_read, skip_frames)
        self.writing = FrameFaulter(write, rng_write, skip_frames)

    def set_faults(self, *, read: CanFaults | None = None, write: CanFaults | None = None) -> None:
        """Change what is injected from now on (``CanFaults()`` switches a direction off)."""
        if read is not None:
            self.reading.faults = read
        if write is not None:
            self.writing.faults = write

    def read(self, max_bytes: int, timeout_s: float) -> list:
        frames = self.inner.read(max_bytes, timeout_s)
        return self.reading.process(frames) if frames else self.reading.release()

    def write(self, data) -> None:
        frames = self.writing.process(data) + self.writing.release()
        if frames:
            self.inner.write(frames)

    def bus_load(self, **kwargs) -> dict:
        return self.inner.bus_load(**kwargs)
