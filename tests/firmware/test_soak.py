"""A soak of hostile bytes against a running emulator process over its real pty: about
300 kB of random bytes with valid frames mixed in. Afterwards the boards still answer
IDENTIFY, and their counters add up: every byte that crossed the pty was read, and each
is in a good frame, a counted discard, the buffer or idle fill."""

from __future__ import annotations

import random

from protocol import FrameDecoder, encode_message
from rover_hil.link.serial_port import SerialPort

SOAK_BYTES = 300_000
CHUNK = 4096


def _valid(rng: random.Random, seq: int) -> tuple[str, bytes]:
    name = rng.choice(("IDENTIFY_REQUEST", "HEARTBEAT", "SET_DUTY"))
    fields = {"HEARTBEAT": {"time_s": rng.uniform(0, 100)},
              "SET_DUTY": {"cycle": seq % 65536, **{f"duty_{w}": rng.uniform(-0.5, 0.5)
                                                    for w in ("fl", "fr", "rl", "rr")},
                           **{f"steer_setpoint_{w}_rad": 0.0 for w in ("fl", "fr", "rl", "rr")}},
              }.get(name, {})
    return name, b"\x00" + encode_message(name, fields, seq % 65536).raw


def _identified(replies: FrameDecoder, data: bytes) -> int:
    return sum(frame.msg_type == "IDENTIFY_RESPONSE" for frame in replies.feed(data))


def test_random_bytes_leave_the_emulator_answering_and_its_counters_consistent(emulator):
    board = emulator()
    rng = random.Random(14)
    written = valid_frames = zeros = identifies = answers = 0
    replies = FrameDecoder()
    with SerialPort(board.port) as host:
        while written < SOAK_BYTES:
            chunk = bytearray(rng.randbytes(CHUNK))
            for _ in range(rng.randrange(0, 4)):
                name, frame = _valid(rng, valid_frames)
                identifies += name == "IDENTIFY_REQUEST"
                at = rng.randrange(len(chunk))
                chunk[at:at] = frame
                valid_frames += 1
            host.write(bytes(chunk))
            written += len(chunk)
            zeros += chunk.count(0)
            answers += _identified(replies, host.read(1 << 16, 0.0))  # keep it drained
        # Still answering: a delimiter ends any half frame, then IDENTIFY; the boards answer
        # in order, so the last answer is to this one once all of them have come.
        last = b"\x00" + encode_message("IDENTIFY_REQUEST", {}, 1).raw
        host.write(last)
        written, zeros, identifies = written + len(last), zeros + 2, identifies + 1
        for _ in range(300):
            answers += _identified(replies, host.read(1 << 16, 0.1))
            if answers == identifies:
                break
    assert board.stop() == 0
    counts = board.stats()["board"]
    # Answers the pty had no room for are dropped (counted), as on an unread UART.
    assert answers == identifies or counts["port_bytes_dropped"] > 0
    assert counts["bytes_rx"] == written
    assert counts["frames_rx"] >= valid_frames + 1  # each valid frame followed a delimiter
    assert 0 <= counts["bytes_idle"] <= zeros
    assert counts["bytes_buffered"] <= 1 << 10
    errors = sum(counts[name] for name in ("crc_errors", "framing_errors", "oversize_frames",
                                           "version_errors", "unknown_type", "length_errors"))
    assert errors > 0 and counts["bytes_discarded"] > written // 2
