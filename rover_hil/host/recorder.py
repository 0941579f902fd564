"""The recorder: every frame sent and received, and every discarded byte, in one CSV log.

Log format (CSV, one header line, then one row per event, in the order they happened):

- ``wall_time_s``: host monotonic time since the station started, s. The only column that
  differs between two runs of the same lockstep scenario (same emulator options and seed,
  a fresh emulator each time, the same drive options, no watchdog trip or resend):
  compare logs without it. Rows are in board-time order, keyed by ``cycle`` and ``time_s``.
- ``direction``: ``tx`` (host → board), ``rx`` (board → host), or ``event`` (a station
  event: ``reply_timeout``, ``late_reply``, ``stale_telemetry``, ``fault_stop``, ``reconfigure``).
- ``msg_type``: the message name (``TELEMETRY``, ``SET_DUTY``…); blank on error rows.
- ``seq``: the frame's sequence number.
- ``seq_gap``: rx frames only: frames missing before this one, by the board's seq.
- ``bytes``: bytes on the wire: the frame with its delimiter (over CAN: the data bytes of
  the message's CAN frames), or on an error row the bytes discarded (their sum over error
  rows is the decoder's ``bytes_discarded``).
- ``error``: on rx error rows, what was wrong: ``crc_errors``, ``framing_errors``,
  ``oversize_frames``, ``version_errors``, ``unknown_type``, ``length_errors`` (the
  `protocol.FrameDecoder` counters; ``joined_mid_frame``: the tail of a frame that was on
  the wire when the station connected), or ``discarded`` for the rest of an oversize run;
  over CAN ``length_errors``, ``incomplete_messages``, ``stray_segments`` (the
  `protocol.CanDecoder` counters); on event rows, the event.
- then every field of every message (protocol/SPEC.md), decoded to SI (the values the
  wire carries, quantised, also for tx rows), blank where the message has no such field;
  ``time_s`` is the sender's clock (the board's in TELEMETRY, FAULT and HEARTBEAT);
- ``diag_<name>``: on SET_DUTY rows the controller's ``diagnostics()`` of that cycle
  (the names it returned after ``reset()``); ``diagnostics_extra``: any further names, as JSON.

Nothing received is silently dropped: every byte read is in a good frame, on an error
row, idle fill (bare delimiters) or still buffered, and `Recorder.summary` adds them up.
Over CAN, frames for other nodes (a shared bus) are counted as ``foreign_frames``; the
python-can log (``drive --can-log``) has them all.
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections import Counter

from protocol import MESSAGES, SequenceTracker
from protocol.wire_format import SERIAL

ERROR_COUNTERS = SERIAL.error_counters

BASE_COLUMNS = ("wall_time_s", "direction", "msg_type", "seq", "seq_gap", "bytes", "error")


def _field_columns() -> tuple[str, ...]:
    seen: dict[str, None] = {}
    for message in MESSAGES.values():
        for name in message.field_names:
            seen.setdefault(name, None)
    return tuple(seen)


FIELD_COLUMNS = _field_columns()


def log_columns(diagnostic_names=()) -> tuple[str, ...]:
    return (*BASE_COLUMNS, *FIELD_COLUMNS, *(f"diag_{n}" for n in diagnostic_names),
            "diagnostics_extra")


class Recorder:
    """Decodes what the station reads, logs it and what it sends, and keeps the counts.

    Rows are queued by `receive`, `sent` and `event` and written by `flush`, so the
    station can send its command first and write the log while the boards work.
    """

    def __init__(self, stream: io.TextIOBase | None = None, diagnostic_names=(),
                 clock=time.monotonic, start_time: float | None = None, wire_format=SERIAL):
        self.columns = log_columns(diagnostic_names)
        self._index = {name: i for i, name in enumerate(self.columns)}
        self._diagnostic_names = tuple(diagnostic_names)
        self._diag_index = {n: self._index[f"diag_{n}"] for n in self._diagnostic_names}
        self._message_index = {
            name: [(field, self._index[field]) for field in message.field_names]
            for name, message in MESSAGES.items()
        }
        self._stream = stream
        self._writer = csv.writer(stream, lineterminator="\n") if stream is not None else None
        if self._writer is not None:
            self._writer.writerow(self.columns)
        self.clock = clock
        self.start_time = clock() if start_time is None else start_time
        self.wire_format = wire_format
        self.decoder = wire_format.decoder()
        self._error_names = wire_format.discard_counters
        self._error_counts = [0] * len(self._error_names)
        if wire_format.name == "can":
            self.receive = self._receive_can
        self.frames_tx_wire = 0  # serial frames or CAN frames
        self.sequence = SequenceTracker()
        self._pending: list[tuple] = []
        self._discard_carry = 0  # bytes of an oversize run not yet on an error row
        self.frames_tx = 0
        self.bytes_rx = 0
        self.bytes_tx = 0
        self.good_frame_bytes_rx = 0
        self.rx_by_type: Counter[str] = Counter()
        self.tx_by_type: Counter[str] = Counter()
        self.events: Counter[str] = Counter()
        self.error_rows = 0

    def now(self) -> float:
        return self.clock() - self.start_time

    def join_stream(self) -> None:
        """The station has just flushed its input: what comes next may begin mid-frame."""
        self.decoder.join_stream()

    # ---- input ---------------------------------------------------------------------------

    def receive(self, data: bytes, wall_time_s: float | None = None) -> list:
        """Decode received bytes; return the good frames (their rows are queued)."""
        if not data:
            return []
        if wall_time_s is None:
            wall_time_s = self.now()
        self.bytes_rx += len(data)
        decoder = self.decoder
        frames = []
        start = 0
        length = len(data)
        # One delimited piece at a time, so that every decoder error is its own row.
        while start < length:
            end = data.find(0, start)
            end = length if end < 0 else end + 1
            before = decoder.bytes_discarded
            got = decoder.feed(data[start:end])
            start = end
            discarded = decoder.bytes_discarded - before
            if discarded:  # every decoder error discards bytes: only then look for which
                changed = self._changed_error_counters()
                if changed:
                    self._error_row(wall_time_s, "+".join(changed), discarded)
                else:  # the rest of an oversize run: one row for it when its delimiter comes
                    self._discard_carry += discarded
                    if data[end - 1] == 0:
                        self._error_row(wall_time_s, "discarded", 0)
            for frame in got:
                self._received(frame, wall_time_s)
                frames.append(frame)
        return frames

    def _received(self, frame, wall_time_s: float) -> None:
        gap = self.sequence.update(frame.seq)
        self.rx_by_type[frame.msg_type] += 1
        self.good_frame_bytes_rx += len(frame.raw)
        self._pending.append((wall_time_s, "rx", frame, gap))

    def _changed_error_counters(self) -> list[str]:
        counts = [getattr(self.decoder, c) for c in self._error_names]
        changed = [c for c, now, old in zip(self._error_names, counts, self._error_counts,
                                            strict=True) if now != old]
        self._error_counts = counts
        return changed

    def _receive_can(self, messages, wall_time_s: float | None = None) -> list:
        """Decode received CAN frames (python-can Messages); return the completed messages."""
        if not messages:
            return []
        if wall_time_s is None:
            wall_time_s = self.now()
        decoder, frames = self.decoder, []
        for message in messages:
            self.bytes_rx += len(message.data)
            before = decoder.bytes_discarded
            frame = decoder.feed(message)
            discarded = decoder.bytes_discarded - before
            if discarded:
                self._error_row(wall_time_s, "+".join(self._changed_error_counters()), discarded)
            if frame is not None:
                self._received(frame, wall_time_s)
                frames.append(frame)
        return frames

    def _error_row(self, wall_time_s: float, error: str, discarded: int) -> None:
        discarded += self._discard_carry
        self._discard_carry = 0
        self._pending.append((wall_time_s, None, error, discarded))
        self.error_rows += 1

    # ---- output --------------------------------------------------------------------------

    def sent(self, wire: bytes, wall_time_s: float | None = None, diagnostics=None) -> None:
        """Log a frame the station wrote (its exact wire bytes)."""
        if wall_time_s is None:
            wall_time_s = self.now()
        self.frames_tx += 1
        self.frames_tx_wire += self.wire_format.wire_frames(wire)
        self.bytes_tx += self.wire_format.wire_bytes(wire)
        self._pending.append((wall_time_s, "tx", wire, diagnostics))

    def sent_idle(self, count: int) -> None:
        """Bare delimiters the station wrote to flush the board's receiver."""
        self.bytes_tx += count

    def event(self, name: str, wall_time_s: float | None = None, fields=None) -> None:
        if wall_time_s is None:
            wall_time_s = self.now()
        self.events[name] += 1
        self._pending.append((wall_time_s, "event", name, fields))

    def flush(self) -> None:
        """Write the queued rows."""
        pending, self._pending = self._pending, []
        writer = self._writer
        width = len(self.columns)
        decode_sent = self.wire_format.decode_sent
        for wall_time_s, direction, item, extra in pending:
            if direction == "tx":
                frame = item = decode_sent(item)
                self.tx_by_type[frame.msg_type] += 1
            if writer is None:
                continue
            row: list = [""] * width
            row[0] = wall_time_s
            if direction is None:  # decoder error
                row[1], row[5], row[6] = "rx", extra, item
            elif direction == "event":
                row[1], row[6] = "event", item
                if extra:
                    for name, value in extra.items():
                        row[self._index[name]] = value
            else:
                frame = item
                if direction == "rx":
                    row[4] = extra
                row[1], row[2], row[3], row[5] = direction, frame.msg_type, frame.seq, len(frame.raw)
                for name, column in self._message_index[frame.msg_type]:
                    row[column] = frame.fields[name]
                if direction == "tx" and extra:
                    extras = {}
                    for name, value in extra.items():
                        column = self._diag_index.get(name)
                        if column is None:
                            extras[name] = value
                        else:
                            row[column] = value
                    if extras:
                        row[-1] = json.dumps(extras, sort_keys=True)
            writer.writerow(row)

    def close(self) -> None:
        if self._discard_carry:
            self._error_row(self.now(), "discarded", 0)
        self.flush()
        if self._stream is not None:
            self._stream.flush()

    # ---- accounting ----------------------------------------------------------------------

    def summary(self) -> dict:
        d = self.decoder
        seq = self.sequence
        idle = (self.bytes_rx - self.good_frame_bytes_rx - d.bytes_discarded - d.buffered_bytes)
        summary = {
            "frames_rx": d.frames_ok,
            "frames_tx": self.frames_tx,
            "bytes_rx": self.bytes_rx,
            "bytes_tx": self.bytes_tx,
            # The serial counters stay in a CAN summary (as 0) so that both read alike.
            **{name: getattr(d, name, 0)
               for name in dict.fromkeys((*ERROR_COUNTERS, *self._error_names))},
            "bytes_discarded": d.bytes_discarded,
            "bytes_idle": idle,
            "bytes_buffered": d.buffered_bytes,
            "error_rows": self.error_rows,
            "seq_gaps": seq.gaps,
            "frames_lost": seq.lost,
            "seq_duplicates": seq.duplicates,
            "seq_restarts": seq.backward_jumps,
            "nacks": self.rx_by_type.get("NACK", 0),
            "faults": self.rx_by_type.get("FAULT", 0),
            "rx_by_type": dict(sorted(self.rx_by_type.items())),
            "tx_by_type": dict(sorted(self.tx_by_type.items())),
            "events": dict(sorted(self.events.items())),
        }
        if self.wire_format.name == "can":  # bytes_idle: frames for other nodes
            summary.update(can_frames_rx=d.can_frames, can_frames_tx=self.frames_tx_wire,
                           foreign_frames=d.foreign_frames,
                           duplicate_segments=d.duplicate_segments)
        return summary
