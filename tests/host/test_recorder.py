"""The recorder on a link: every byte read accounted for, every error its own row."""

from __future__ import annotations

import csv
import io
import json

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import WHEELS, decode, encode
from rover_hil.host.recorder import Recorder, log_columns
from rover_hil.link.memory import memory_ports
from rover_hil.link.serial import ERROR_COUNTERS, SerialLink


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def _receive(stream: bytes, chunk_sizes) -> tuple[list, dict, list[dict[str, str]]]:
    """``stream`` written into a host link in chunks of ``chunk_sizes`` (cycled), each chunk
    read by the link and logged; returns the frames, the counts and the log's rows."""
    wire, host_end = memory_ports(capacity_bytes=1 << 20)
    link = SerialLink(host_end)
    text = io.StringIO()
    recorder = Recorder(text)
    frames, start, i = [], 0, 0
    while start < len(stream):
        size = chunk_sizes[i % len(chunk_sizes)]
        wire.write(stream[start:start + size])
        frames += recorder.received(link.poll(0.0))
        start, i = start + size, i + 1
    recorder.received(link.drain())
    recorder.close()
    return frames, {**link.counters(), **recorder.summary()}, _rows(text.getvalue())


def test_each_decoder_error_is_its_own_row_and_the_bytes_add_up():
    good = encode("HEARTBEAT", {"time_s": 1.0}, 5)
    bad_crc = bytearray(good)
    bad_crc[3] ^= 0x01
    stream = (b"\x01\x02\x03\x00" + good + bytes(bad_crc) + b"\x7f" * 200 + b"\x00"
              + good[:6] + b"\x00" + encode("HEARTBEAT", {"time_s": 2.0}, 9))
    frames, summary, rows = _receive(stream, [7])  # odd chunking: frames split across reads
    assert [f.seq for f in frames] == [5, 9]
    errors = [r["error"] for r in rows if r["error"]]
    assert errors == ["framing_errors", "crc_errors", "oversize_frames", "discarded", "framing_errors"]
    assert [r["seq_gap"] for r in rows if r["msg_type"] == "HEARTBEAT"] == ["0", "3"]
    assert summary["bytes_rx"] == len(stream) and summary["frames_lost"] == 3
    assert sum(int(r["bytes"]) for r in rows if r["error"]) == summary["bytes_discarded"]
    assert summary["bytes_rx"] == 2 * len(good) + summary["bytes_discarded"] + summary["bytes_idle"]


def test_sent_frames_are_logged_as_the_wire_carries_them_with_diagnostics():
    wire, host_end = memory_ports()
    link = SerialLink(host_end)
    text = io.StringIO()
    recorder = Recorder(text, diagnostic_names=("error_rad_s",))
    fields = {"cycle": 3, **{f"duty_{w}": 0.123456789 for w in WHEELS},
              **{f"steer_setpoint_{w}_rad": 0.0 for w in WHEELS}}
    recorder.sent(link.send("SET_DUTY", fields), diagnostics={"error_rad_s": 0.25, "late_idea": 1.5})
    recorder.close()
    sent = wire.read(1000, 0.0)
    (row,) = _rows(text.getvalue())
    assert tuple(row) == log_columns(("error_rad_s",))
    assert row["direction"] == "tx" and row["msg_type"] == "SET_DUTY" and row["seq"] == "0"
    assert float(row["duty_fl"]) == decode(sent).fields["duty_fl"] != 0.123456789  # quantised
    assert row["diag_error_rad_s"] == "0.25"
    assert json.loads(row["diagnostics_extra"]) == {"late_idea": 1.5}
    assert row["bytes"] == str(len(sent)) and recorder.summary()["tx_by_type"] == {"SET_DUTY": 1}


_frames = st.lists(st.builds(lambda t, s: encode("HEARTBEAT", {"time_s": t}, s),
                             st.floats(0, 40000, allow_nan=False), st.integers(0, 65535)),
                   max_size=12)
# Junk always ends in a delimiter, so it never swallows the frame after it.
_junk = st.binary(max_size=300).map(lambda b: b + b"\x00")


@settings(max_examples=150, deadline=None)
@given(pieces=st.lists(st.tuples(_frames, st.lists(_junk, max_size=2)), max_size=8),
       cuts=st.lists(st.integers(1, 64), min_size=1, max_size=30))
def test_every_byte_read_is_a_frame_an_error_idle_fill_or_still_buffered(pieces, cuts):
    sent, stream = [], b""
    for frames, junk in pieces:
        sent += frames
        stream += b"".join(frames) + b"".join(junk)
    received, summary, rows = _receive(stream, cuts)
    good = [r for r in rows if r["msg_type"]]
    # Junk may decode as a frame by chance (its CRC matching); every real frame is recovered.
    raws = [f.raw for f in received]
    position = 0
    for frame in sent:
        position = raws.index(frame, position) + 1
    assert len(good) == len(received) == summary["frames_rx"]
    assert summary["bytes_rx"] == len(stream)
    assert summary["bytes_rx"] == (sum(int(r["bytes"]) for r in good) + summary["bytes_discarded"]
                                   + summary["bytes_idle"] + summary["bytes_buffered"])
    errors = [r for r in rows if r["error"]]
    assert sum(int(r["bytes"]) for r in errors) == summary["bytes_discarded"]
    assert sum(r["error"] != "discarded" for r in errors) == sum(summary[c] for c in ERROR_COUNTERS)
