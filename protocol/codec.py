"""Message codec: `encode`, `encode_message`, `decode`, and the `Frame` and `FrameError` they
deal in (the byte-stream framer is `protocol.stream`).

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


def _compiled(source: str, name: str, namespace: dict):
    """A function from generated source (`MessageCodec` writes one per message)."""
    exec(compile(source, f"<codec {name}>", "exec"), namespace)  # noqa: S102 - our own source
    return namespace["compiled"]


class MessageCodec:
    """A message's layout compiled for speed: besides the table-driven checks and
    conversions, each message gets two functions generated from its table at import, one
    that checks and converts a field mapping into raw integers, one that turns a frame's
    bytes back into fields. They do the same arithmetic in the same order as the
    table-driven code, unrolled: a TELEMETRY has 60 fields and goes through both every
    control period. An input they do not accept goes to the table-driven path, which
    names what is wrong."""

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
        self._fast_raws = self._compile_raws()
        self.decode_fields = self._compile_decode()

    def _compile_raws(self):
        """``f -> raw integers`` for a valid field mapping, else None."""
        names, lines, checks, outs = self.names, [], [], []
        namespace: dict = {"_index": operator.index, "_round": round}
        for i, (name, counts, low, high, value_ok) in enumerate(self.checks):
            if counts is None:
                lines.append(f"    v{i} = _index(f[{name!r}])")
                outs.append(f"v{i}")
            else:
                lines.append(f"    v{i} = f[{name!r}]")
                outs.append(f"_round(v{i} * {counts!r})")
            checks.append(f"{low!r} <= v{i} <= {high!r}")
            if value_ok is not None:
                namespace[f"ok{i}"] = value_ok
                checks.append(f"ok{i}(v{i})")
        source = "\n".join([
            "def compiled(f):",
            f"    if len(f) != {len(names)}:",
            "        return None",
            "    try:",
            *("    " + line for line in lines),
            f"        if {' and '.join(checks) or 'True'}:",
            f"            return [{', '.join(outs)}]",
            "    except (KeyError, TypeError, ValueError, OverflowError):",
            "        pass",
            "    return None",
        ])
        return _compiled(source, self.name, namespace)

    def _compile_decode(self):
        """``frame bytes -> (seq, fields)``."""
        cells = [f"{name!r}: u[{i + 3}]" + ("" if counts is None else f" / {counts!r}")
                 for i, (name, counts) in enumerate(zip(self.names, self.counts, strict=True))]
        source = "\n".join([
            "def compiled(frame):",
            "    u = unpack_from(frame)",
            f"    return u[2], {{{', '.join(cells)}}}",
        ])
        return _compiled(source, self.name, {"unpack_from": self.frame_struct.unpack_from})

    def raw_values(self, fields: Mapping[str, float | int]) -> list[int]:
        raws = self._fast_raws(fields)
        if raws is not None:
            return raws
        return self._checked_raw_values(fields)

    def _checked_raw_values(self, fields: Mapping[str, float | int]) -> list[int]:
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


_CODECS: dict[str, MessageCodec] = {m.name: MessageCodec(m) for m in MESSAGE_LIST}
_CODECS_BY_ID: dict[int, MessageCodec] = {c.type_id: c for c in _CODECS.values()}


def _codec(name: str) -> MessageCodec:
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


def _stuffed(codec: MessageCodec, raws: list[int], seq: int) -> bytes:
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


def encode_message(name: str, fields: Mapping[str, float | int], seq: int,
                   quantised: bool = True) -> Frame:
    """`encode` as the receiver will see it: the wire bytes in ``raw`` and the fields as
    the wire carries them (quantised), exactly what `decode` of those bytes gives; with
    ``quantised`` False, the fields as given (for a sender that never looks at them)."""
    codec = _codec(name)
    raws = codec.raw_values(fields)
    return Frame(name, seq, codec.values(raws) if quantised else fields,
                 _stuffed(codec, raws, seq))


def decode_stuffed(stuffed: bytes) -> Frame:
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
    return decode_stuffed(stuffed)
