"""The boards' command handling under hypothesis, through the messages: any mix of valid
messages of every type (host's and board's, any field values and seq numbers) and random
bytes never crashes the boards or grows their buffers; their link accounts for every byte;
and afterwards they still answer IDENTIFY."""

from __future__ import annotations

import time

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.config import BoardConfig
from protocol import FrameDecoder, encode_message
from protocol.framing import MAX_STUFFED_LEN
from protocol.messages import MESSAGE_LIST
from rover_hil.link.serial import SerialLink
from tests.harness import boards_on_a_cable
from tests.protocol.test_protocol_codec import message_fields


@st.composite
def messages(draw) -> bytes:
    message = draw(st.sampled_from(MESSAGE_LIST))
    fields = draw(message_fields(message.name))
    return encode_message(message.name, fields, draw(st.integers(0, 65535))).raw


_INPUT = st.lists(st.one_of(messages(), st.binary(max_size=48), st.just(b"\x00")), max_size=30)


def _deliver(host_end, board, data: bytes) -> None:
    host_end.write(data)
    for arrived_at, item in board.link.poll(0.0):
        board.receive(item, arrived_at)


@settings(max_examples=60, deadline=None)
@given(pieces=_INPUT, lockstep=st.booleans())
def test_any_input_leaves_the_boards_answering_with_every_byte_accounted_for(pieces, lockstep):
    # Board time starts now, on the link's clock (a realtime board follows it).
    host_end, board = boards_on_a_cable(BoardConfig(time_mode="lockstep" if lockstep else "realtime"),
                                        now=time.monotonic())
    sent = 0
    for piece in pieces:
        _deliver(host_end, board, piece)
        sent += len(piece)
        assert board.link.decoder.buffered_bytes <= MAX_STUFFED_LEN
    counts = board.link.counters()
    assert counts["bytes_rx"] == sent
    assert 0 <= counts["bytes_idle"] <= b"".join(pieces).count(0)
    assert counts["bytes_rx"] == (board.link.good_bytes_rx + counts["bytes_discarded"]
                                  + counts["bytes_buffered"] + counts["bytes_idle"])
    # Still answering: a delimiter flushes any half frame, then IDENTIFY.
    host_end.read(1 << 20, 0.0)  # what it said so far
    _deliver(host_end, board, b"\x00" + encode_message("IDENTIFY_REQUEST", {}, 1).raw)
    replies = FrameDecoder().feed(host_end.read(1 << 20, 0.0))
    assert any(frame.msg_type == "IDENTIFY_RESPONSE" for frame in replies)
    assert isinstance(board.link, SerialLink)
