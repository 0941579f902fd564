"""The serial stream decoder under hypothesis: on any bytes, in any chunks, it never
crashes, never holds more than one frame's worth, and accounts for every byte: each is in
a good frame, in an error it returned (``discarded``), still buffered, or an idle
delimiter; and whatever came before, the next intact frame after a delimiter decodes."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from test_protocol_codec import message_fields

from protocol import Frame, FrameDecoder, FrameError, encode_message
from protocol.framing import MAX_STUFFED_LEN
from protocol.messages import MESSAGE_LIST


@st.composite
def valid_frames(draw) -> bytes:
    message = draw(st.sampled_from(MESSAGE_LIST))
    fields = draw(message_fields(message.name))
    return encode_message(message.name, fields, draw(st.integers(0, 65535))).raw


# Random bytes, bare delimiters, good frames, and long runs without a delimiter.
_PIECES = st.lists(st.one_of(st.binary(max_size=64), st.just(b"\x00"), valid_frames(),
                             st.binary(min_size=MAX_STUFFED_LEN - 8, max_size=MAX_STUFFED_LEN + 40)
                             .map(lambda b: b.replace(b"\x00", b"\x01"))),
                   max_size=20)


@settings(max_examples=150, deadline=None)
@given(pieces=_PIECES, cuts=st.lists(st.integers(0, 4096), max_size=8), join=st.booleans())
def test_every_byte_is_accounted_for_in_any_chunking(pieces, cuts, join):
    stream = b"".join(pieces)
    decoder = FrameDecoder()
    if join:
        decoder.join_stream()
    bounds = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    good = reported = 0
    for start, end in zip(bounds, bounds[1:], strict=False):
        for item in decoder.receive(stream[start:end]):
            if type(item) is Frame:
                good += len(item.raw)
            else:
                assert isinstance(item, FrameError)
                reported += item.discarded
        assert decoder.buffered_bytes <= MAX_STUFFED_LEN
    tail = decoder.drain()
    if tail is not None:
        reported += tail.discarded
    assert reported == decoder.bytes_discarded
    idle = len(stream) - good - decoder.bytes_discarded - decoder.buffered_bytes
    assert 0 <= idle <= stream.count(0)  # idle fill is bare delimiters, nothing else
    # Whatever came before, a delimiter and an intact frame decode.
    after = encode_message("IDENTIFY_REQUEST", {}, 9).raw
    items = decoder.receive(b"\x00" + after)
    assert items and type(items[-1]) is Frame and items[-1].raw == after
