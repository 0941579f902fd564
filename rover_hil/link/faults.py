"""`CorruptingTransport`: seeded line noise at frame granularity, in either direction.

Wraps any `Transport` and, per delimited frame, may flip one bit (a CRC error), cut the
frame short (a truncated frame), drop it, or put a burst of garbage or an oversize run
of non-zero bytes in front of it. It counts what it did, so a test can check that the
receiver counted, skipped and recovered from exactly that. Bytes of an unfinished frame
are held until its delimiter comes (at most ``HOLD_LIMIT`` bytes; beyond that they pass
through untouched).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from protocol import MAX_STUFFED_LEN, MAX_WIRE_LEN

from .base import Transport, TransportWrapper

HOLD_LIMIT = 2 * MAX_WIRE_LEN


def check_probabilities(settings, names: tuple[str, ...], exclusive: tuple[str, ...]) -> None:
    """Each of ``names`` a probability; those in ``exclusive`` (one action per frame) sum to ≤ 1."""
    for name in names:
        if not 0.0 <= getattr(settings, name) <= 1.0:
            raise ValueError(f"{name} probability {getattr(settings, name)} outside [0, 1]")
    if sum(getattr(settings, name) for name in exclusive) > 1.0:
        raise ValueError(f"{' + '.join(exclusive)} must not exceed 1")


def direction_generators(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators for the read and the write direction of one seed."""
    read, write = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(read), np.random.default_rng(write)


@dataclass(frozen=True)
class Corruption:
    """Probabilities per frame; at most one destructive action (flip, truncate, drop)."""

    bit_flip: float = 0.0
    truncate: float = 0.0
    drop: float = 0.0
    garbage: float = 0.0
    oversize: float = 0.0

    def __post_init__(self):
        check_probabilities(self, ("bit_flip", "truncate", "drop", "garbage", "oversize"),
                            exclusive=("bit_flip", "truncate", "drop"))

    @property
    def active(self) -> bool:
        return any((self.bit_flip, self.truncate, self.drop, self.garbage, self.oversize))


@dataclass
class CorruptionCounts:
    frames_seen: int = 0
    bit_flips: int = 0
    truncations: int = 0
    drops: int = 0
    garbage_bursts: int = 0
    oversize_bursts: int = 0
    bytes_injected: int = 0

    @property
    def frames_destroyed(self) -> int:
        return self.bit_flips + self.truncations + self.drops


@dataclass
class FrameCorruptor:
    """Applies a `Corruption` to a byte stream, one delimited frame at a time."""

    corruption: Corruption
    rng: np.random.Generator
    skip_frames: int = 0
    counts: CorruptionCounts = field(default_factory=CorruptionCounts)

    def __post_init__(self):
        self._held = bytearray()

    def process(self, data: bytes) -> bytes:
        if not self.corruption.active:  # switched off: release what was held, then pass through
            if self._held:
                data = bytes(self._held) + data
                self._held.clear()
            return data
        self._held += data
        out = bytearray()
        start = 0
        while (end := self._held.find(0, start)) >= 0:
            out += self._frame(bytes(self._held[start:end]))
            start = end + 1
        del self._held[:start]
        if len(self._held) > HOLD_LIMIT:
            out += self._held
            self._held.clear()
        return bytes(out)

    def _frame(self, body: bytes) -> bytes:
        if not body:
            return b"\x00"
        self.counts.frames_seen += 1
        if self.counts.frames_seen <= self.skip_frames:
            return body + b"\x00"
        c, rng = self.corruption, self.rng
        prefix = b""
        if rng.random() < c.garbage:
            burst = rng.integers(1, 256, size=int(rng.integers(1, 33)), dtype=np.uint8).tobytes()
            prefix += burst + b"\x00"
            self.counts.garbage_bursts += 1
        if rng.random() < c.oversize:
            length = MAX_STUFFED_LEN + 1 + int(rng.integers(0, 64))
            prefix += rng.integers(1, 256, size=length, dtype=np.uint8).tobytes() + b"\x00"
            self.counts.oversize_bursts += 1
        self.counts.bytes_injected += len(prefix)
        action = rng.random()
        if action < c.bit_flip:
            self.counts.bit_flips += 1
            body = self._flip(body)
        elif action < c.bit_flip + c.truncate and len(body) > 1:
            self.counts.truncations += 1
            body = body[:int(rng.integers(1, len(body)))]
        elif action < c.bit_flip + c.truncate + c.drop:
            self.counts.drops += 1
            return prefix
        return prefix + body + b"\x00"

    def _flip(self, body: bytes) -> bytes:
        index = int(self.rng.integers(0, len(body)))
        value = body[index]
        bit = int(self.rng.integers(0, 8))
        if value ^ (1 << bit) == 0:  # a new 0x00 would split the frame in two: flip another bit
            bit = (bit + 1) % 8
        flipped = bytearray(body)
        flipped[index] = value ^ (1 << bit)
        return bytes(flipped)


class CorruptingTransport(TransportWrapper):
    """Corrupts what is read (board → host noise) and/or written (host → board noise).

    ``skip_frames`` lets the first frames of each direction through untouched (e.g. the
    start-up handshake). Deterministic for a given ``seed`` and byte stream.
    """

    def __init__(self, inner: Transport, *, read: Corruption = Corruption(),
                 write: Corruption = Corruption(), seed: int = 0, skip_frames: int = 0):
        super().__init__(inner)
        rng_read, rng_write = direction_generators(seed)
        self.reading = FrameCorruptor(read, rng_read, skip_frames)
        self.writing = FrameCorruptor(write, rng_write, skip_frames)

    def set_corruption(self, *, read: Corruption | None = None, write: Corruption | None = None) -> None:
        """Change what is injected from now on (``Corruption()`` switches a direction off)."""
        if read is not None:
            self.reading.corruption = read
        if write is not None:
            self.writing.corruption = write

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        return self.reading.process(self.inner.read(max_bytes, timeout_s))

    def write(self, data: bytes) -> None:
        corrupted = self.writing.process(data)
        if corrupted:
            self.inner.write(corrupted)
