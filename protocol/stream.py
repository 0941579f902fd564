"""The serial link's byte-stream framer, `FrameDecoder`, and `SequenceTracker`, which counts
the frames a receiver missed."""

from __future__ import annotations

from .codec import Frame, FrameError, decode_stuffed
from .framing import MAX_STUFFED_LEN, SEQ_MODULUS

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
# The counters that are errors (one error row each in a host's log).
ERROR_COUNTERS = tuple(c for c in COUNTERS
                       if c not in ("frames_ok", "joined_mid_frame", "bytes_discarded"))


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

    def drain(self) -> FrameError | None:
        """The rest of an oversize run still open, as an error (its bytes are already
        counted as discarded), or None; the run's end no longer reports it."""
        run, self.discard_run = self.discard_run, 0
        if not run:
            return None
        return FrameError("discarded", "the rest of an oversize run", discarded=run)

    def _decode_chunk(self, chunk: bytes, joining: bool) -> Frame | FrameError:
        if len(chunk) > MAX_STUFFED_LEN:
            self.oversize_frames += 1
            self.bytes_discarded += len(chunk) + 1
            return FrameError("oversize_frames", f"{len(chunk)} stuffed bytes > {MAX_STUFFED_LEN}",
                              discarded=len(chunk) + 1)
        try:
            frame = decode_stuffed(chunk)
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
