"""The emulated SLCAN adapter's parser under hypothesis, through its real pty: any bytes
a host writes, in any chunks, never crash it or grow its line buffer or frame queue past
their bounds; every line (up to each \\r) gets exactly one answer; and every frame it took
is delivered to the boards."""

from __future__ import annotations

import os
import select

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.slcan import MAX_LINE_BYTES, SlcanAdapterBus

_COMMANDS = st.sampled_from([b"O\r", b"L\r", b"C\r", b"S6\r", b"S4\r", b"s011C\r", b"V\r", b"N\r",
                             b"F\r", b"\r", b"t1232AABB\r", b"T1234567880001020304050607\r",
                             b"r1230\r", b"R123456783\r", b"t12", b"\a"])
_INPUT = st.lists(st.one_of(_COMMANDS, st.binary(max_size=40),
                            st.binary(min_size=MAX_LINE_BYTES, max_size=MAX_LINE_BYTES + 30)),
                  max_size=25)


def _pump(adapter: SlcanAdapterBus, host: int, delivered: list) -> bytes:
    """Let the adapter work until it is quiet; what it answered."""
    answered = b""
    while True:
        message = adapter.recv(0.0)
        if message is not None:
            delivered.append(message)
            continue
        if not select.select([host], [], [], 0.02)[0]:
            return answered
        answered += os.read(host, 65536)


@settings(max_examples=40, deadline=None)
@given(pieces=_INPUT)
def test_every_line_is_answered_once_and_nothing_grows(pieces):
    adapter = SlcanAdapterBus(max_queued_frames=8)
    host = os.open(adapter.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    delivered: list = []
    answered = b""
    try:
        for piece in pieces:
            os.write(host, piece)
            answered += _pump(adapter, host, delivered)
            assert adapter.pending_input_bytes <= MAX_LINE_BYTES
        answered += _pump(adapter, host, delivered)
    finally:
        os.close(host)
        adapter.shutdown()
    sent = b"".join(pieces)
    # Each answer (\r, \a, z\r, Z\r, V1013\r, NA123\r, F00\r) ends in exactly one \r or \a.
    assert answered.count(b"\r") + answered.count(b"\a") == sent.count(b"\r")
    counters = adapter.counters
    assert counters.frames_rx == len(delivered)
    assert counters.overlong_lines <= counters.malformed_lines
