"""Ports under the links: the pty end the boards hold, pyserial devices and URLs, memory,
and the seeded fault injector."""

from __future__ import annotations

import pytest

from protocol import FrameDecoder, encode
from rover_hil.link.base import LinkError
from rover_hil.link.faults import Corruption, FaultyPort, NoisyLine
from rover_hil.link.memory import memory_ports
from rover_hil.link.pty import PtyPort
from rover_hil.link.serial import SerialLink
from rover_hil.link.serial_port import SerialPort


def test_a_pty_carries_bytes_both_ways_and_drops_what_nobody_reads():
    device = PtyPort(115_200)
    try:
        with SerialPort(device.slave_path, 57_600) as host:
            assert device.line_baudrate() == 57_600  # what the host configured, seen by the boards
            host.write(b"ping\x00")
            assert device.read(100, 1.0) == b"ping\x00"
            device.write(b"pong\x00")
            assert host.read(100, 1.0) == b"pong\x00"
        # Nobody on the other end now: writes never block, the overflow is counted.
        for _ in range(200):
            device.write(bytes(1000))
        assert device.dropped_bytes > 0
    finally:
        device.close()


def test_a_serial_device_reads_what_is_there_and_says_when_its_other_end_went_away():
    device = PtyPort(115_200)
    with SerialPort(device.slave_path) as host:
        assert host.read(100, 0.01) == b""  # nothing yet: the timeout, not an error
        device.write(b"a" * 300)
        assert host.read(100, 1.0) == b"a" * 100  # at most what was asked for
        assert host.read(4096, 1.0) == b"a" * 200
        host.write(b"b" * 5000)  # more than one write call of the pty takes
        got = b""
        while len(got) < 5000:
            got += device.read(4096, 1.0)
        assert got == b"b" * 5000
        device.close()
        with pytest.raises(LinkError, match="went away"):
            host.read(100, 1.0)


def test_a_spy_url_still_sees_every_byte(tmp_path):
    device = PtyPort(115_200)
    spy = tmp_path / "spy.txt"
    try:
        with SerialPort(f"spy://{device.slave_path}?file={spy}") as host:
            host.write(b"ping\x00")
            assert device.read(100, 1.0) == b"ping\x00"
            device.write(b"pong\x00")
            assert host.read(100, 1.0) == b"pong\x00"
        shown = spy.read_text()
        assert "TX" in shown and "RX" in shown and "pong" in shown, shown
    finally:
        device.close()


def test_the_corruptor_is_deterministic_and_counts_what_it_did():
    frames = b"".join(encode("HEARTBEAT", {"time_s": i * 0.01}, i) for i in range(400))
    results = []
    for _ in range(2):
        with NoisyLine(SerialPort("loop://"), seed=9,
                       write=Corruption(bit_flip=0.1, truncate=0.1, drop=0.05,
                                        garbage=0.1, oversize=0.05)) as noisy:
            received = b""
            for start in range(0, len(frames), 100):  # frames split across writes
                noisy.write(frames[start:start + 100])
                while chunk := noisy.inner.read(1 << 16, 0.001):  # loop:// holds 4 KiB at most
                    received += chunk
            results.append((received, noisy.writing.counts))
    (first, counts), (second, _) = results
    assert first == second
    decoder = FrameDecoder()
    good = decoder.feed(first)
    assert len(good) == 400 - counts.frames_destroyed
    assert decoder.oversize_frames == counts.oversize_bursts > 0
    assert decoder.crc_errors + decoder.framing_errors + decoder.length_errors > counts.bit_flips > 0


def test_corruption_probabilities_are_checked():
    with pytest.raises(ValueError, match="outside"):
        Corruption(bit_flip=1.5)
    with pytest.raises(ValueError, match="must not exceed 1"):
        Corruption(bit_flip=0.6, truncate=0.6)


def test_a_fault_injector_forwards_everything_it_does_not_change():
    device = PtyPort(115_200)
    with NoisyLine(device) as wrapped, SerialPort(device.slave_path, 9_600):
        wrapped.write(b"x\x00")
        assert wrapped.name == device.slave_path
        assert wrapped.line_baudrate() == 9_600  # the pty's own, through the wrapper
    with FaultyPort(SerialPort("loop://"), _Same(), _Same()) as same:
        same.write(b"y")
        assert same.read(10, 0.5) == b"y"


class _Same:
    """An injector that changes nothing."""

    faults = None

    def process(self, units):
        return units

    def release(self):
        return b""


def test_memory_ports_are_a_cable_that_drops_what_its_buffer_cannot_hold():
    host, boards = memory_ports(capacity_bytes=100)
    host.write(b"a" * 150)
    assert boards.read(1000, 0.0) == b"a" * 100 and host.dropped_bytes == 50
    assert boards.read(1000, 0.01) == b""  # nothing more: the timeout, not an error
    with SerialLink(boards) as link:
        frame = link.send("HEARTBEAT", {"time_s": 1.0})
        assert host.read(1000, 0.0) == frame.raw
    with pytest.raises(LinkError, match="closed"):
        host.write(b"b")
