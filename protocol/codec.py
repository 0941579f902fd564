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
    checked_seq,
)
from .messages import MESSAGE_LIST, Field, Message


class FrameError(ValueError):
    """A frame that cannot be decoded: raised by `decode`, and what a decoder's `receive`
    returns in a frame's place.

    ``counter`` names the decoder counter it bumps (``"discarded"`` for the rest of an
    oversize run, which bumps none); ``discarded`` is the wire bytes it lost, delimiter
    included. When the CRC passed, the header can be trusted and ``type_id`` and ``seq``
    say what the sender meant to send (a receiver may NACK it); otherwise they are None.
    """

    def __init__(self, counter: str, detail: str = "", *, discarded: int = 0,
                 type_id: int | None = None, seq: int | None = None) -> None:
        super().__init__(f"{counter}: {detail}" if detail else counter)
        self.counter = counter
        self.discarded = discarded
        self.type_id = type_id
        self.seq = seq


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

    def values(self, raws) -> dict[str, float | int]:
        """The SI values of raw integers in field order."""
        return dict(zip(self.names, [raw if counts is None else raw / counts
                                     for raw, counts in zip(raws, self.counts, strict=True)],
                        strict=True))

    def decode_fields(self, frame: bytes) -> tuple[int, dict[str, float | int]]:
        _, _, seq, *raws = self.frame_struct.unpack_from(frame)
        return seq, self.values(raws)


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
    return _codec(name).values(raws)


def _stuffed(codec: _MessageCodec, raws: list[int], seq: int) -> bytes:
    seq = checked_seq(seq, codec.name)
    body = codec.frame_struct.pack(PROTOCOL_VERSION, codec.type_id, seq, *raws)
    return cobs.encode(body + CRC.pack(crc_hqx(body, CRC_INIT))) + DELIMITER


def encode(name: str, fields: Mapping[str, float | int], seq: int) -> bytes:
    """Wire bytes of one message: ``COBS(header + payload + CRC) + b"\\x00"``.

    ``fields`` maps every field name of the message to its SI value (ints for integer
    fields). ``seq`` is the sender's u16 sequence number; wrapping it is the caller's job.
    """
    codec = _codec(name)
    return _stuffed(codec, codec.raw_values(fields), seq)


def encode_message(name: str, fields: Mapping[str, float | int], seq: int) -> Frame:
    """`encode` as the receiver will see it: the wire bytes in ``raw`` and the fields as
    the wire carries them (quantised), exactly what `decode` of those bytes gives."""
    codec = _codec(name)
    raws = codec.raw_values(fields)
    return Frame(name, seq, codec.values(raws), _stuffed(codec, raws, seq))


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
    # The CRC passed: the header can be trusted, and a receiver may NACK by type and seq.
    type_id, seq = frame[1], int.from_bytes(frame[2:4], "little")
    if frame[0] != PROTOCOL_VERSION:
        raise FrameError("version_errors", f"protocol version {frame[0]}, not {PROTOCOL_VERSION}",
                         type_id=type_id, seq=seq)
    codec = _CODECS_BY_ID.get(type_id)
    if codec is None:
        raise FrameError("unknown_type", f"message type id 0x{type_id:02x}", type_id=type_id,
                         seq=seq)
    if len(frame) != codec.frame_len:
        raise FrameError(
            "length_errors", f"{codec.name} frame of {len(frame)} bytes, not {codec.frame_len}",
            type_id=type_id, seq=seq)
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
    """Splits a byte stream at 0x00 delimiters and decodes the frames in it: the one stream
    framer of the serial link.

    Bad frames are counted and skipped; decoding resumes at the next delimiter. At most
    ``MAX_STUFFED_LEN`` bytes are buffered: a longer run without a delimiter is counted as
    one oversize frame and dropped up to the next 0x00. ``bytes_discarded`` counts every
    wire byte (delimiter included) that did not end up in a good frame; bare delimiters
    between frames are idle fill, not discards.

    `receive` returns what the bytes completed, in order: each good `Frame`, and in place
    of each bad one a `FrameError` with the bytes it lost. An oversize run gives two: the
    ``oversize_frames`` error when the buffer would overflow, and a ``"discarded"`` one
    with the rest of the run when its delimiter comes (`discard_run` holds that rest until
    then). `feed` returns the good frames only.

    After `join_stream` (a receiver that starts listening to a stream in progress), a first
    piece that does not decode is the tail of a frame sent before it listened: it counts
    as ``joined_mid_frame``, not as an error, and its bytes as discarded.
    """

    def __init__(self) -> None:
        self._pending = bytearray()
        self._discarding = False
        self._joining = False
        self.discard_run = 0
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
        return [item for item in self.receive(data) if type(item) is Frame]

    def receive(self, data: bytes | bytearray | memoryview,
                ends: list[int] | None = None) -> list[Frame | FrameError]:
        """Consume received bytes; return the frames and errors they completed, in order.
        With ``ends``, append to it where in ``data`` each one ended (the offset just past
        its last byte), for a receiver that times each by its last byte's arrival."""
        if not isinstance(data, bytes):
            data = bytes(data)
        items: list[Frame | FrameError] = []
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
                run = self.discard_run + len(chunk) + 1
                self.discard_run = 0
                self.bytes_discarded += len(chunk) + 1
                items.append(FrameError("discarded", "the rest of an oversize run",
                                        discarded=run))
            elif chunk:
                items.append(self._decode_chunk(chunk, joining))
            else:
                continue
            if ends is not None:
                ends.append(start)
        tail = len(data) - start
        if tail:
            error = self._hold(data, start, tail)
            if error is not None:
                items.append(error)
                if ends is not None:
                    ends.append(len(data))
        return items

    def _decode_chunk(self, chunk: bytes, joining: bool) -> Frame | FrameError:
        if len(chunk) > MAX_STUFFED_LEN:
            self.oversize_frames += 1
            self.bytes_discarded += len(chunk) + 1
            return FrameError("oversize_frames", f"{len(chunk)} stuffed bytes > {MAX_STUFFED_LEN}",
                              discarded=len(chunk) + 1)
        try:
            frame = _decode_stuffed(chunk)
        except FrameError as caught:
            error = caught if not joining else FrameError(
                "joined_mid_frame", "the tail of a frame sent before this receiver listened")
            setattr(self, error.counter, getattr(self, error.counter) + 1)
            self.bytes_discarded += len(chunk) + 1
            error.discarded = len(chunk) + 1
            return error
        self.frames_ok += 1
        return frame

    def _hold(self, data: bytes, start: int, tail: int) -> FrameError | None:
        if self._discarding:
            self.bytes_discarded += tail
            self.discard_run += tail
        elif len(self._pending) + tail > MAX_STUFFED_LEN:
            # Drop now rather than at the delimiter: a stream that never sends 0x00 must
            # not grow the buffer.
            dropped = len(self._pending) + tail
            self.oversize_frames += 1
            self.bytes_discarded += dropped
            self._pending.clear()
            self._discarding = True
            return FrameError("oversize_frames", f"{dropped} bytes without a delimiter",
                              discarded=dropped)
        else:
            self._pending += data[start:]
        return None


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
