"""Message codec: `encode`, `decode`, the streaming `FrameDecoder` and `SequenceTracker`.

Everything here is compiled once from `protocol.messages` at import: one `struct.Struct`
per message (header and payload together) and a flat per-field table of range checks and
scale factors, because encode/decode of TELEMETRY sits in the control loop's hot path.

The encoder is strict (out-of-range, missing, unknown or undefined-enum values raise
ValueError naming the field: clamping is the firmware's job), the decoder is lenient about
values (it never rejects a frame for its contents) so that an out-of-spec board is still
observable.
"""

from __future__ import annotations

import enum
import operator
import struct
from binascii import crc_hqx
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from cobs import cobs

from .framing import (
    CRC,
    CRC_INIT,
    CRC_SIZE,
    DELIMITER,
    HEADER,
    MAX_FRAME_LEN,
    MAX_STUFFED_LEN,
    MIN_FRAME_LEN,
    PROTOCOL_VERSION,
    SEQ_MODULUS,
)
from .messages import MESSAGE_LIST, Field, Message


class FrameError(ValueError):
    """A frame that cannot be decoded; ``counter`` names the `FrameDecoder` counter it bumps."""

    def __init__(self, counter: str, detail: str) -> None:
        super().__init__(f"{counter}: {detail}")
        self.counter = counter


@dataclass(slots=True)
class Frame:
    """A decoded frame. ``fields`` holds SI floats (scaled fields) and ints (all others)."""

    msg_type: str
    seq: int
    fields: dict[str, float | int]
    raw: bytes


def _value_check(field: Field) -> Callable[[int], bool] | None:
    if field.values is None:
        return None
    if issubclass(field.values, enum.IntFlag):
        undefined = ~sum(field.values)
        return lambda value: not value & undefined
    return frozenset(field.values).__contains__


class _MessageCodec:
    """A message's layout compiled for speed."""

    def __init__(self, message: Message) -> None:
        self.message = message
        self.name = message.name
        self.type_id = message.type_id
        self.frame_struct = struct.Struct(HEADER.format + message.struct_format.lstrip("<"))
        self.frame_len = self.frame_struct.size + CRC_SIZE
        if self.frame_len > MAX_FRAME_LEN:
            raise ValueError(f"{message.name}: {self.frame_len}-byte frame > {MAX_FRAME_LEN}")
        self.names = message.field_names
        self.name_set = frozenset(self.names)
        # (name, counts per unit or None for integers, low, high, enum/flag check or None)
        self.checks = [
            (f.name, f.counts_per_unit, *f.range, _value_check(f)) for f in message.fields
        ]
        self.counts = [f.counts_per_unit for f in message.fields]

    def raw_values(self, fields: Mapping[str, float | int]) -> list[int]:
        if fields.keys() != self.name_set:
            missing = sorted(self.name_set - fields.keys())
            unknown = sorted(fields.keys() - self.name_set)
            problems = []
            if missing:
                problems.append(f"missing fields {missing}")
            if unknown:
                problems.append(f"unknown fields {unknown}")
            raise ValueError(f"{self.name}: {'; '.join(problems)}")
        raws = []
        append = raws.append
        name = ""
        try:
            for name, counts, low, high, value_ok in self.checks:
                value = fields[name]
                if counts is None:
                    value = operator.index(value)  # a float count is a caller bug: no rounding
                    if not low <= value <= high:
                        raise ValueError(f"{self.name}.{name}={value!r} outside [{low}, {high}]")
                    if value_ok is not None and not value_ok(value):
                        raise ValueError(f"{self.name}.{name}={value!r} has undefined bits/value")
                    append(value)
                else:
                    if not low <= value <= high:  # also rejects NaN
                        raise ValueError(f"{self.name}.{name}={value!r} outside [{low}, {high}]")
                    append(round(value * counts))
        except TypeError as error:
            raise TypeError(f"{self.name}.{name}: {error}") from None
        return raws

    def decode_fields(self, frame: bytes) -> tuple[int, dict[str, float | int]]:
        _, _, seq, *raws = self.frame_struct.unpack_from(frame)
        values = [
            raw if counts is None else raw / counts
            for raw, counts in zip(raws, self.counts, strict=True)
        ]
        return seq, dict(zip(self.names, values, strict=True))


_CODECS: dict[str, _MessageCodec] = {m.name: _MessageCodec(m) for m in MESSAGE_LIST}
_CODECS_BY_ID: dict[int, _MessageCodec] = {c.type_id: c for c in _CODECS.values()}


def _codec(name: str) -> _MessageCodec:
    try:
        return _CODECS[name]
    except KeyError:
        raise ValueError(f"unknown message {name!r}; known: {sorted(_CODECS)}") from None


def encode_payload(name: str, fields: Mapping[str, float | int]) -> list[int]:
    """The raw integers that `encode` would put on the wire, in field order (validated)."""
    return _codec(name).raw_values(fields)


def decode_raw_values(name: str, raws: Iterable[int]) -> dict[str, float | int]:
    """The SI field values of raw integers in field order (the inverse of `encode_payload`)."""
    codec = _codec(name)
    return {field: raw if counts is None else raw / counts
            for field, raw, counts in zip(codec.names, raws, codec.counts, strict=True)}


def encode(name: str, fields: Mapping[str, float | int], seq: int) -> bytes:
    """Wire bytes of one message: ``COBS(header + payload + CRC) + b"\\x00"``.

    ``fields`` maps every field name of the message to its SI value (ints for integer
    fields). ``seq`` is the sender's u16 sequence number; wrapping it is the caller's job.
    """
    codec = _codec(name)
    raws = codec.raw_values(fields)
    seq = operator.index(seq)
    if not 0 <= seq < SEQ_MODULUS:
        raise ValueError(f"{name}: seq={seq!r} outside [0, {SEQ_MODULUS - 1}]")
    body = codec.frame_struct.pack(PROTOCOL_VERSION, codec.type_id, seq, *raws)
    return cobs.encode(body + CRC.pack(crc_hqx(body, CRC_INIT))) + DELIMITER


def _decode_stuffed(stuffed: bytes) -> Frame:
    """Decode one delimiter-free COBS chunk or raise FrameError."""
    try:
        frame = cobs.decode(stuffed)
    except cobs.DecodeError as error:
        raise FrameError("framing_errors", f"COBS: {error}") from None
    if len(frame) < MIN_FRAME_LEN:
        raise FrameError("framing_errors", f"{len(frame)} bytes is shorter than a header + CRC")
    if crc_hqx(frame[:-CRC_SIZE], CRC_INIT) != int.from_bytes(frame[-CRC_SIZE:], "little"):
        raise FrameError("crc_errors", "CRC mismatch")
    if frame[0] != PROTOCOL_VERSION:
        raise FrameError("version_errors", f"protocol version {frame[0]}, not {PROTOCOL_VERSION}")
    codec = _CODECS_BY_ID.get(frame[1])
    if codec is None:
        raise FrameError("unknown_type", f"message type id 0x{frame[1]:02x}")
    if len(frame) != codec.frame_len:
        raise FrameError(
            "length_errors", f"{codec.name} frame of {len(frame)} bytes, not {codec.frame_len}"
        )
    seq, fields = codec.decode_fields(frame)
    return Frame(codec.name, seq, fields, stuffed + DELIMITER)


def decode(wire: bytes) -> Frame:
    """Decode exactly one frame, as `encode` returns it (the trailing 0x00 is optional)."""
    wire = bytes(wire)
    stuffed = wire[:-1] if wire.endswith(DELIMITER) else wire
    if DELIMITER in stuffed:
        raise FrameError("framing_errors", "more than one frame (0x00 inside)")
    if len(stuffed) > MAX_STUFFED_LEN:
        raise FrameError("oversize_frames", f"{len(stuffed)} stuffed bytes > {MAX_STUFFED_LEN}")
    return _decode_stuffed(stuffed)


COUNTERS = (
    "frames_ok",
    "crc_errors",
    "framing_errors",
    "oversize_frames",
    "version_errors",
    "unknown_type",
    "length_errors",
    "joined_mid_frame",
    "bytes_discarded",
)


class FrameDecoder:
    """Splits a byte stream at 0x00 delimiters and decodes the frames in it.

    Bad frames are counted and skipped; decoding resumes at the next delimiter. At most
    ``MAX_STUFFED_LEN`` bytes are buffered: a longer run without a delimiter is counted as
    one oversize frame and dropped up to the next 0x00. ``bytes_discarded`` counts every
    wire byte (delimiter included) that did not end up in a good frame; bare delimiters
    between frames are idle fill, not discards.

    After `join_stream` (a receiver that starts listening to a stream in progress), a first
    piece that does not decode is the tail of a frame sent before it listened: it counts
    as ``joined_mid_frame``, not as an error, and its bytes as discarded.
    """

    def __init__(self) -> None:
        self._pending = bytearray()
        self._discarding = False
        self._joining = False
        self.joined_mid_frame = 0
        self.frames_ok = 0
        self.crc_errors = 0
        self.framing_errors = 0
        self.oversize_frames = 0
        self.version_errors = 0
        self.unknown_type = 0
        self.length_errors = 0
        self.bytes_discarded = 0

    @property
    def counters(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in COUNTERS}

    def join_stream(self) -> None:
        """The next bytes come from a stream already under way (a port just opened or
        flushed): up to the first delimiter they may be the rest of a frame."""
        self._joining = True

    @property
    def buffered_bytes(self) -> int:
        """Bytes of an unfinished frame held until its delimiter arrives."""
        return len(self._pending)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Consume received bytes; return the frames they completed, in order."""
        if not isinstance(data, bytes):
            data = bytes(data)
        frames = []
        start = 0
        while (end := data.find(0, start)) >= 0:
            if self._pending:
                chunk = bytes(self._pending) + data[start:end]
                self._pending.clear()
            else:
                chunk = data[start:end]
            start = end + 1
            joining, self._joining = self._joining, False
            if self._discarding:
                self._discarding = False
                self.bytes_discarded += len(chunk) + 1
            elif chunk:
                self._decode_chunk(chunk, frames, joining)
        self._hold(data[start:])
        return frames

    def _decode_chunk(self, chunk: bytes, frames: list[Frame], joining: bool = False) -> None:
        if len(chunk) > MAX_STUFFED_LEN:
            self.oversize_frames += 1
            self.bytes_discarded += len(chunk) + 1
            return
        try:
            frames.append(_decode_stuffed(chunk))
        except FrameError as error:
            counter = "joined_mid_frame" if joining else error.counter
            setattr(self, counter, getattr(self, counter) + 1)
            self.bytes_discarded += len(chunk) + 1
        else:
            self.frames_ok += 1

    def _hold(self, tail: bytes) -> None:
        if not tail:
            return
        if self._discarding:
            self.bytes_discarded += len(tail)
        elif len(self._pending) + len(tail) > MAX_STUFFED_LEN:
            # Drop now rather than at the delimiter: a stream that never sends 0x00 must
            # not grow the buffer.
            self.oversize_frames += 1
            self.bytes_discarded += len(self._pending) + len(tail)
            self._pending.clear()
            self._discarding = True
        else:
            self._pending += tail

    def decode_all(self, chunks: Iterable[bytes]) -> list[Frame]:
        """Feed several chunks; convenience for tests and log replay."""
        frames = []
        for chunk in chunks:
            frames.extend(self.feed(chunk))
        return frames


class SequenceTracker:
    """Counts frames lost between successive sequence numbers of one sender, across wraps.

    A step of more than half the modulus backwards is taken as a sender restart (or replay),
    not as ~65 000 lost frames: the tracker resynchronises to it and counts a
    ``backward_jumps``. A restart that lands less than half the modulus ahead looks like a
    gap; no receiver can tell the two apart from the numbers alone.
    """

    def __init__(self, modulus: int = SEQ_MODULUS) -> None:
        self.modulus = modulus
        self.last: int | None = None
        self.received = 0
        self.lost = 0
        self.gaps = 0
        self.duplicates = 0
        self.backward_jumps = 0

    def update(self, seq: int) -> int:
        """Record a received seq; return how many frames were missed right before it."""
        if not 0 <= seq < self.modulus:
            raise ValueError(f"seq={seq!r} outside [0, {self.modulus - 1}]")
        self.received += 1
        last, self.last = self.last, seq
        if last is None:
            return 0
        step = (seq - last) % self.modulus
        if step == 0:
            self.duplicates += 1
            return 0
        if step > self.modulus // 2:
            self.backward_jumps += 1
            return 0
        missed = step - 1
        if missed:
            self.gaps += 1
            self.lost += missed
        return missed
