"""Coverage-guided fuzzing of the wire decoders with atheris (optional; not in the test suite).

    pip install -e '.[fuzz]'
    python tools/fuzz/decoders.py stream -atheris_runs=200000
    python tools/fuzz/decoders.py can -max_total_time=60
    python tools/fuzz/decoders.py slcan -atheris_runs=20000

Each target checks the properties the hypothesis tests check (tests/protocol/test_fuzz_*.py,
tests/firmware/test_fuzz_*.py) on whatever bytes libFuzzer generates, and fails (a crash
file, as libFuzzer writes one) on any exception or broken invariant:

- ``stream``: `protocol.FrameDecoder` on the input, split at a point the input chooses;
  every byte is in a good frame, an error's ``discarded``, the buffer or idle delimiters,
  the buffer never holds more than one frame's worth, and a delimiter and an intact frame
  decode afterwards.
- ``can``: `protocol.CanDecoder` (host and board side) on frames cut from the input (an
  identifier byte pair, a length, the data); every data byte is accounted for and the
  state stays bounded.
- ``slcan``: the emulated SLCAN adapter's line parser (`firmware_sim.slcan`) fed the input
  directly (no pty: in-process, so that libFuzzer's speed is the parser's); every line is
  answered once, the line buffer stays bounded.

Any further arguments go to libFuzzer (``-help=1`` lists them).
"""

from __future__ import annotations

import sys
from pathlib import Path

import atheris

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

with atheris.instrument_imports():
    import can

    from firmware_sim.slcan import MAX_LINE_BYTES, SlcanAdapterBus
    from protocol import Frame, FrameDecoder, encode_message
    from protocol.can import BOARD, HOST, SEGMENTS, CanDecoder
    from protocol.framing import MAX_STUFFED_LEN

_AFTER = encode_message("IDENTIFY_REQUEST", {}, 9).raw


def fuzz_stream(data: bytes) -> None:
    decoder = FrameDecoder()
    cut = data[0] * len(data) // 256 if data else 0
    good = reported = 0
    for piece in (data[:cut], data[cut:]):
        for item in decoder.receive(piece):
            if type(item) is Frame:
                good += len(item.raw)
            else:
                reported += item.discarded
        assert decoder.buffered_bytes <= MAX_STUFFED_LEN
    tail = decoder.drain()
    reported += tail.discarded if tail is not None else 0
    assert reported == decoder.bytes_discarded
    idle = len(data) - good - decoder.bytes_discarded - decoder.buffered_bytes
    assert 0 <= idle <= data.count(0)
    items = decoder.receive(b"\x00" + _AFTER)
    assert items and type(items[-1]) is Frame and items[-1].raw == _AFTER


_OWN = [s.can_id(1) for s in SEGMENTS]
_LONGEST = 8 * max(s.count for s in SEGMENTS) * len({s.message for s in SEGMENTS})


def fuzz_can(data: bytes) -> None:
    for receiver in (HOST, BOARD):
        decoder = CanDecoder(receiver)
        given, i = 0, 0
        while i + 3 <= len(data):
            head, low, length = data[i], data[i + 1], data[i + 2] % 9
            ident = _OWN[low % len(_OWN)] if head & 0x80 else ((head & 0x07) << 8 | low)
            payload = data[i + 3:i + 3 + length]
            i += 3 + length
            decoder.receive(can.Message(arbitration_id=ident, data=payload, is_extended_id=False))
            given += len(payload)
            assert decoder.buffered_bytes <= _LONGEST
        assert decoder.bytes_rx == given == (decoder.bytes_ok + decoder.bytes_discarded
                                             + decoder.buffered_bytes + decoder.bytes_duplicate
                                             + decoder.bytes_foreign)


class _Parser(SlcanAdapterBus):
    """The adapter's parser without its pty: what it would write is collected."""

    def __init__(self):
        super().__init__()
        self.answers = bytearray()

    def _write(self, line: bytes) -> bool:
        self.answers += line
        return True


_ADAPTER = None


def fuzz_slcan(data: bytes) -> None:
    global _ADAPTER
    if _ADAPTER is None:
        _ADAPTER = _Parser()
    adapter = _ADAPTER
    adapter.answers.clear()
    adapter._line.clear()  # noqa: SLF001 - a fresh parser state per input, one pty for all
    adapter._discarding = False  # noqa: SLF001
    adapter._frames.clear()  # noqa: SLF001
    adapter._feed(data)  # noqa: SLF001 - the parser itself, without the pty's latency
    assert adapter.pending_input_bytes <= MAX_LINE_BYTES
    assert adapter.answers.count(b"\r") + adapter.answers.count(b"\a") == data.count(b"\r")


TARGETS = {"stream": fuzz_stream, "can": fuzz_can, "slcan": fuzz_slcan}


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in TARGETS:
        sys.exit(f"usage: {sys.argv[0]} {{{','.join(TARGETS)}}} [libFuzzer options]")
    target = TARGETS[sys.argv.pop(1)]
    atheris.Setup(sys.argv, target)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
