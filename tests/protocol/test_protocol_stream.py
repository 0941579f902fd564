"""FrameDecoder on hostile streams: garbage, truncation, bad CRCs, oversize runs, and arbitrary
read boundaries. Each bad frame must be counted and skipped, and the next good one decoded."""

from __future__ import annotations

from cobs import cobs
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import COUNTERS, MAX_PAYLOAD_LEN, MAX_STUFFED_LEN, FrameDecoder, encode
from protocol.framing import PROTOCOL_VERSION, encode_frame, frame_bytes

FAST = settings(max_examples=60, deadline=None)
ERROR_COUNTERS = [c for c in COUNTERS if c not in ("frames_ok", "joined_mid_frame", "bytes_discarded")]

GOOD_FRAMES = [
    encode("HEARTBEAT", {"time_s": 0.5}, 1),
    encode(
        "SET_DUTY",
        {"cycle": 4, "duty_fl": 0.5, "duty_fr": -0.25, "duty_rl": 0.0, "duty_rr": 1.0}
        | {f"steer_setpoint_{w}_rad": 0.0 for w in ("fl", "fr", "rl", "rr")},
        2,
    ),
    encode("IDENTIFY_REQUEST", {}, 65535),
    encode("FAULT", {"time_s": 3.0, "cycle": 0, "fault_flags": 1, "wheel_mask": 15}, 0),
]
NEXT = encode("HEARTBEAT", {"time_s": 9.0}, 77)


def errors(decoder: FrameDecoder) -> int:
    return sum(getattr(decoder, name) for name in ERROR_COUNTERS)


def feed_in_pieces(decoder: FrameDecoder, stream: bytes, cuts: list[int]) -> list:
    frames, start = [], 0
    for cut in sorted(cuts) + [len(stream)]:
        frames += decoder.feed(stream[start:cut])
        start = cut
    return frames


segments = st.lists(
    st.one_of(
        st.sampled_from(GOOD_FRAMES).map(lambda wire: ("frame", wire)),
        st.binary(max_size=300).map(lambda junk: ("garbage", junk)),
    ),
    max_size=12,
)


@FAST
@given(segments=segments, data=st.data())
def test_garbage_is_counted_and_frames_survive_any_chunking(segments, data) -> None:
    # Garbage is always followed by a delimiter (a sender's resync 0x00): then it costs no
    # good frame. Garbage without one is covered by the next test.
    stream = b"".join(b if kind == "frame" else b + b"\x00" for kind, b in segments)
    cuts = data.draw(st.lists(st.integers(0, len(stream)), max_size=8))
    decoder = FrameDecoder()
    frames = feed_in_pieces(decoder, stream, cuts)
    assert [f.raw for f in frames] == [b for kind, b in segments if kind == "frame"]
    junk_chunks = [
        chunk
        for kind, junk in segments
        if kind == "garbage"
        for chunk in junk.split(b"\x00")
        if chunk
    ]
    assert decoder.frames_ok == len(frames)
    assert errors(decoder) == len(junk_chunks)
    assert decoder.bytes_discarded == sum(len(chunk) + 1 for chunk in junk_chunks)
    assert decoder.buffered_bytes == 0


@FAST
@given(junk=st.binary(min_size=1, max_size=200).filter(lambda b: b"\x00" not in b))
def test_garbage_without_delimiter_costs_only_the_frame_it_merges_with(junk: bytes) -> None:
    decoder = FrameDecoder()
    assert [f.raw for f in decoder.feed(junk + GOOD_FRAMES[1] + NEXT)] == [NEXT]
    assert errors(decoder) == 1 and decoder.frames_ok == 1


def test_every_truncation_is_counted_and_the_next_frame_decodes() -> None:
    wire = GOOD_FRAMES[1]
    for cut in range(1, len(wire) - 1):
        decoder = FrameDecoder()
        [frame] = decoder.feed(wire[:cut] + b"\x00" + NEXT)
        assert frame.raw == NEXT
        assert errors(decoder) == 1, cut
        assert decoder.framing_errors + decoder.crc_errors == 1


@FAST
@given(bit=st.integers(0, 8 * len(cobs.decode(GOOD_FRAMES[1][:-1])) - 1))
def test_any_single_bit_error_is_a_crc_error(bit: int) -> None:
    frame = bytearray(cobs.decode(GOOD_FRAMES[1][:-1]))
    frame[bit // 8] ^= 1 << (bit % 8)
    decoder = FrameDecoder()
    [good] = decoder.feed(cobs.encode(bytes(frame)) + b"\x00" + NEXT)
    assert good.raw == NEXT
    assert decoder.crc_errors == 1 and errors(decoder) == 1


@FAST
@given(data=st.data())
def test_endless_stream_without_delimiter_keeps_the_buffer_bounded(data) -> None:
    junk = bytes((i % 255) + 1 for i in range(10_000))
    decoder = FrameDecoder()
    start = 0
    for size in data.draw(st.lists(st.integers(1, 3000), min_size=1, max_size=20)):
        assert decoder.feed(junk[start : start + size]) == []
        assert decoder.buffered_bytes <= MAX_STUFFED_LEN
        start += size
    decoder.feed(junk[start:])
    assert decoder.oversize_frames == 1 and decoder.buffered_bytes == 0
    [frame] = decoder.feed(b"\x00" + NEXT)
    assert frame.raw == NEXT
    assert decoder.bytes_discarded == len(junk) + 1
    assert errors(decoder) == 1


def test_max_length_frame_is_not_oversize_but_one_more_byte_is() -> None:
    longest = encode_frame(0xEE, 0, bytes(range(1, MAX_PAYLOAD_LEN + 1)))
    assert len(longest) == MAX_STUFFED_LEN + 1
    decoder = FrameDecoder()
    assert decoder.feed(longest + (b"\x01" * (MAX_STUFFED_LEN + 1)) + b"\x00" + NEXT)[0].raw == NEXT
    assert decoder.unknown_type == 1 and decoder.oversize_frames == 1


def test_frame_completes_only_when_its_delimiter_arrives() -> None:
    decoder = FrameDecoder()
    assert decoder.feed(NEXT[:-1]) == []
    assert decoder.buffered_bytes == len(NEXT) - 1
    [frame] = decoder.feed(b"\x00")
    assert frame.raw == NEXT and decoder.buffered_bytes == 0


def test_byte_at_a_time_and_buffer_types() -> None:
    stream = b"".join(GOOD_FRAMES)
    decoder = FrameDecoder()
    frames = [f for i in range(len(stream)) for f in decoder.feed(memoryview(stream)[i : i + 1])]
    frames += decoder.feed(bytearray(NEXT))
    assert [f.raw for f in frames] == [*GOOD_FRAMES, NEXT]


def test_idle_delimiters_are_not_errors() -> None:
    decoder = FrameDecoder()
    assert [f.raw for f in decoder.feed(b"\x00\x00" + NEXT + b"\x00\x00\x00")] == [NEXT]
    assert errors(decoder) == 0 and decoder.bytes_discarded == 0


def test_wrong_version_unknown_type_and_wrong_length_are_counted() -> None:
    payload = b"\x10\x27\x00\x00"
    cases = {
        "version_errors": encode_frame(0x03, 1, payload, version=PROTOCOL_VERSION + 1),
        "unknown_type": encode_frame(0x7F, 1, payload),
        "length_errors": encode_frame(0x03, 1, payload + b"\x00"),
        "framing_errors": cobs.encode(frame_bytes(0x03, 1, payload)[:4]) + b"\x00",
    }
    for counter, wire in cases.items():
        decoder = FrameDecoder()
        assert [f.raw for f in decoder.feed(wire + NEXT)] == [NEXT]
        assert getattr(decoder, counter) == 1 and errors(decoder) == 1, counter
        assert decoder.bytes_discarded == len(wire)
    assert [f.fields for f in FrameDecoder().feed(encode_frame(0x03, 1, payload))] == [
        {"time_s": 0.1}
    ]


@given(cut=st.integers(1, len(GOOD_FRAMES[1]) - 2), chunk=st.integers(1, 64))
def test_a_receiver_that_joins_mid_frame_counts_the_tail_apart_from_errors(cut, chunk) -> None:
    tail = GOOD_FRAMES[1][cut:]  # the rest of a frame that was on the wire before
    decoder = FrameDecoder()
    decoder.join_stream()
    frames = feed_in_pieces(decoder, tail + GOOD_FRAMES[0] + NEXT,
                            list(range(chunk, len(tail) + 60, chunk)))
    assert errors(decoder) == 0 and decoder.joined_mid_frame == 1
    assert decoder.bytes_discarded == len(tail)
    assert [f.seq for f in frames] == [1, 77]


def test_only_the_first_piece_after_joining_is_forgiven() -> None:
    good = encode("HEARTBEAT", {"time_s": 1.0}, 1)
    decoder = FrameDecoder()
    decoder.join_stream()
    decoder.feed(good[5:] + good[5:] + good)
    assert (decoder.joined_mid_frame, decoder.framing_errors + decoder.crc_errors) == (1, 1)
    assert decoder.frames_ok == 1
