"""The CAN decoder under hypothesis: a repeated frame, wherever it falls (the first, a middle
or the last segment of a message, or a whole single-frame message), is ignored and counted
as a duplicate; and on any frames at all it never crashes, holds bounded state, and
accounts for every data byte it is given."""

from __future__ import annotations

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import MESSAGES
from protocol.can import BOARD, HOST, SEGMENTS, CanDecoder, encode_can

# Messages the boards send, one of each kind of segmentation: 13 segments, 2, and 1.
_KINDS = ("TELEMETRY", "FAULT", "ACK", "HEARTBEAT", "IDENTIFY_RESPONSE")


def _fields(name: str, seq: int) -> dict:
    fields = {f.name: (0 if f.values is None else min(map(int, f.values)))
              for f in MESSAGES[name].fields}
    for key in ("cycle", "acked_seq"):
        if key in fields:
            fields[key] = seq % 256
    if "time_s" in fields:
        fields["time_s"] = seq / 100
    return fields


def _stream(kinds: list[str], first_seq: int) -> tuple[list[can.Message], list[tuple[str, int]]]:
    frames, sent = [], []
    for i, name in enumerate(kinds):
        seq = (first_seq + i) % 65536
        frames += [can.Message(arbitration_id=ident, data=data, is_extended_id=False)
                   for ident, data in encode_can(name, _fields(name, seq), seq, BOARD)]
        sent.append((name, seq))
    return frames, sent


def _accounted(decoder: CanDecoder) -> bool:
    return decoder.bytes_rx == (decoder.bytes_ok + decoder.bytes_discarded + decoder.buffered_bytes
                                + decoder.bytes_duplicate + decoder.bytes_foreign)


@settings(max_examples=100, deadline=None)
@given(kinds=st.lists(st.sampled_from(_KINDS), min_size=1, max_size=8),
       first_seq=st.integers(0, 65535),
       repeats=st.lists(st.tuples(st.integers(0, 10_000), st.integers(1, 3)), max_size=6))
def test_repeated_frames_anywhere_are_ignored_and_counted(kinds, first_seq, repeats):
    frames, sent = _stream(kinds, first_seq)
    originals = len(frames)
    repeated = 0
    for position, times in repeats:  # repeat a frame right after itself, 1–3 times
        i = position % len(frames)
        frames[i + 1:i + 1] = [frames[i]] * times
        repeated += times
    decoder = CanDecoder(HOST)
    got = [(m.msg_type, m.seq) for m in decoder.feed_all(frames)]
    assert got == sent  # each message once, in order, none lost
    assert decoder.duplicate_segments == repeated
    assert decoder.stray_segments == decoder.incomplete_messages == decoder.length_errors == 0
    assert decoder.can_frames == originals + repeated
    assert decoder.bytes_discarded == 0 and decoder.open_messages == 0
    assert decoder.bytes_duplicate == sum(len(f.data) for f in frames) - decoder.bytes_ok
    assert _accounted(decoder)


_OWN_IDS = [s.can_id(1) for s in SEGMENTS]
_FRAME = st.builds(
    lambda ident, data, extended, remote: can.Message(
        arbitration_id=ident, data=b"" if remote else data, is_extended_id=extended,
        is_remote_frame=remote, dlc=len(data)),
    st.one_of(st.sampled_from(_OWN_IDS), st.integers(0, 0x7FF)),
    st.binary(max_size=8), st.booleans() | st.just(False), st.just(False) | st.booleans())


@settings(max_examples=150, deadline=None)
@given(stream=st.lists(_FRAME, max_size=60), receiver=st.sampled_from((HOST, BOARD)))
def test_any_frames_are_survived_with_bounded_state_and_every_byte_accounted_for(stream, receiver):
    decoder = CanDecoder(receiver)
    partial_kinds = {s.message for s in SEGMENTS if s.count > 1}
    for message in stream:
        item = decoder.receive(message)
        assert item is None or hasattr(item, "msg_type") or hasattr(item, "counter")
        assert decoder.open_messages <= len(partial_kinds)
        assert decoder.buffered_bytes <= 8 * max(s.count for s in SEGMENTS) * len(partial_kinds)
        assert _accounted(decoder)
    assert decoder.bytes_rx == sum(len(m.data) for m in stream)
    # Whatever came before, the next intact message decodes.
    frames, sent = _stream(["TELEMETRY"], 7) if receiver == HOST else (None, None)
    if frames is not None:
        assert [(m.msg_type, m.seq) for m in decoder.feed_all(frames)] == sent
