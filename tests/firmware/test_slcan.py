"""The emulated SLCAN adapter, driven by python-can's own slcan driver as a host would."""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import signal
import struct
import subprocess
import sys
import termios
import time
from concurrent.futures import ThreadPoolExecutor

import can
import pytest

from firmware_sim.slcan import MAX_LINE_BYTES, SlcanAdapterBus

FRAMES = (
    [can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(range(n))) for n in range(9)]
    + [can.Message(arbitration_id=0x1ABC_DE0F, data=bytes(range(0xF0, 0xF0 + n))) for n in (0, 3, 8)]
    + [
        can.Message(arbitration_id=0x000, is_extended_id=False, data=b"\x00"),
        can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\xff" * 8),
        can.Message(arbitration_id=0x1FFF_FFFF, data=b"\xaa\x55"),
        can.Message(arbitration_id=0x456, is_extended_id=False, is_remote_frame=True, dlc=3),
        can.Message(arbitration_id=0x0012_3456, is_remote_frame=True, dlc=8),
    ]
)


def key(msg: can.Message) -> tuple:
    return msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.dlc, bytes(msg.data)


@pytest.fixture
def adapter():
    bus = SlcanAdapterBus()
    yield bus
    bus.shutdown()


@pytest.fixture
def raw_host(adapter):
    """The slave end opened as a bare file descriptor: bytes in, bytes out, no driver."""
    fd = os.open(adapter.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    yield fd
    os.close(fd)


def pump_until(adapter: SlcanAdapterBus, condition, timeout_s: float = 5.0) -> None:
    """Let the adapter answer the host (it does so inside recv) until ``condition()``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "the adapter never got there"
        assert adapter.recv(0.01) is None


def open_host(adapter: SlcanAdapterBus, **kwargs) -> can.BusABC:
    host = can.Bus(interface="slcan", channel=adapter.port, sleep_after_open=0, **kwargs)
    pump_until(adapter, lambda: adapter.is_open)
    return host


def read_reply(adapter: SlcanAdapterBus, fd: int, size: int, timeout_s: float = 2.0) -> bytes:
    """Up to ``size`` bytes the adapter answers on ``fd``, letting it work meanwhile."""
    reply = b""
    deadline = time.monotonic() + timeout_s
    while len(reply) < size and time.monotonic() < deadline:
        assert adapter.recv(0.005) is None
        if select.select([fd], [], [], 0.005)[0]:
            reply += os.read(fd, size - len(reply))
    return reply


def test_frames_cross_both_ways_intact_and_in_order(adapter):
    host = open_host(adapter, bitrate=500_000)
    try:
        for msg in FRAMES:
            host.send(msg)
        assert select.select([adapter.fileno()], [], [], 2.0)[0]  # callers may select on it
        before = time.time()
        received = [adapter.recv(2.0) for _ in FRAMES]
        assert None not in received
        assert [key(m) for m in received] == [key(m) for m in FRAMES]
        stamps = [m.timestamp for m in received]
        assert stamps == sorted(stamps) and before - 5 < stamps[0] <= time.time()
        assert adapter.recv(0.05) is None  # the host's commands are not frames

        for msg in FRAMES:
            adapter.send(msg)
        echoed = [host.recv(2.0) for _ in FRAMES]
        assert None not in echoed
        assert [key(m) for m in echoed] == [key(m) for m in FRAMES]
        assert host.recv(0.05) is None  # and the adapter's z / Z answers are not frames either
    finally:
        host.shutdown()
    pump_until(adapter, lambda: not adapter.is_open)
    assert adapter.counters.frames_rx == adapter.counters.frames_tx == len(FRAMES)
    assert adapter.counters.malformed_lines == 0


@pytest.mark.parametrize("bitrate", [250_000, 1_000_000, 83_300])
def test_the_bitrate_the_host_asks_for_is_recorded(adapter, bitrate):
    assert adapter.bitrate is None
    host = open_host(adapter, bitrate=bitrate)
    host.shutdown()
    pump_until(adapter, lambda: not adapter.is_open)
    assert adapter.bitrate == bitrate and adapter.btr is None


def test_btr_registers_are_kept_and_their_bitrate_computed(adapter):
    timing = can.BitTiming(f_clock=8_000_000, brp=2, tseg1=5, tseg2=2, sjw=1)
    host = open_host(adapter, timing=timing)
    host.shutdown()
    pump_until(adapter, lambda: not adapter.is_open)
    assert adapter.btr == "0114" and adapter.bitrate == 500_000


def test_hosts_come_and_go_and_each_new_one_can_open_the_channel(adapter):
    first = open_host(adapter, bitrate=500_000)
    first.send(FRAMES[3])
    assert key(adapter.recv(2.0)) == key(FRAMES[3])
    first.shutdown()
    pump_until(adapter, lambda: not adapter.is_open)
    adapter.send(FRAMES[4])  # nobody to hear it: the channel is closed
    assert adapter.counters.dropped_closed == 1

    # A host that opened the channel and vanished without closing it (killed, say).
    crashed = os.open(adapter.port, os.O_RDWR | os.O_NOCTTY)
    os.write(crashed, b"O\r")
    os.close(crashed)
    pump_until(adapter, lambda: adapter.is_open)

    second = open_host(adapter, bitrate=250_000)
    try:
        second.send(FRAMES[5])
        assert key(adapter.recv(2.0)) == key(FRAMES[5])
        assert adapter.bitrate == 250_000 and adapter.is_open
        adapter.send(FRAMES[6])
        assert key(second.recv(2.0)) == key(FRAMES[6])
    finally:
        second.shutdown()
    pump_until(adapter, lambda: not adapter.is_open)
    assert adapter.counters.malformed_lines == adapter.counters.rejected_while_open == 0


def test_version_and_serial_number_queries_are_answered(adapter):
    host = open_host(adapter)
    try:
        with ThreadPoolExecutor(1) as pool:
            for query, expected in ((host.get_version, (10, 13)), (host.get_serial_number, "A123")):
                answer = pool.submit(query, 2.0)
                while not answer.done():
                    assert adapter.recv(0.01) is None
                assert answer.result() == expected
    finally:
        host.shutdown()


def test_malformed_lines_are_answered_with_bell_counted_and_skipped(adapter, raw_host):
    os.write(raw_host, b"O\rV\rN\rF\r\r")
    pump_until(adapter, lambda: adapter.is_open)
    assert read_reply(adapter, raw_host, 18) == b"\rV1013\rNA123\rF00\r\r"
    bad = [
        b"t12G0",  # not hex
        b"t1231",  # dlc 1 without its data byte
        b"t12310011",  # two data bytes for dlc 1
        b"t12390011223344556677",  # dlc 9
        b"t8000",  # a standard id is 11 bits
        b"T200000000",  # an extended id is 29 bits
        b"t12 1AB",  # spaces are not hex
        b"r1239",  # remote frame with dlc 9
        b"t12",  # too short to hold a dlc
        b"Q",  # no such command
        b"S10",  # no such bitrate
        b"s01",  # BTR needs two registers
        b"d1231AB",  # CAN FD: this is a classic adapter
        b"\xff\xfe",  # not even ASCII
    ]
    os.write(raw_host, b"\r".join(bad) + b"\rt7FF2ABCD\r")
    msg = adapter.recv(2.0)
    assert key(msg) == (0x7FF, False, False, 2, b"\xab\xcd")
    assert read_reply(adapter, raw_host, len(bad) + 2) == b"\a" * len(bad) + b"z\r"
    assert adapter.counters.malformed_lines == len(bad)
    assert adapter.counters.frames_rx == 1
    assert adapter.recv(0.05) is None


def test_an_over_long_line_is_discarded_without_growing_the_buffer(adapter, raw_host):
    os.write(raw_host, b"O\r")
    pump_until(adapter, lambda: adapter.is_open)
    remaining = 40_000
    deadline = time.monotonic() + 5
    while remaining:
        assert time.monotonic() < deadline
        with contextlib.suppress(BlockingIOError):
            remaining -= os.write(raw_host, b"A" * min(remaining, 1000))
        assert adapter.recv(0.001) is None
        assert adapter.pending_input_bytes <= MAX_LINE_BYTES
    os.write(raw_host, b"\rt1230\r")
    assert key(adapter.recv(2.0)) == (0x123, False, False, 0, b"")
    assert read_reply(adapter, raw_host, 4) == b"\r\az\r"
    assert adapter.counters.overlong_lines == adapter.counters.malformed_lines == 1


def test_frames_are_refused_while_the_channel_is_closed(adapter, raw_host):
    os.write(raw_host, b"t1230\r")
    assert adapter.recv(0.1) is None
    assert read_reply(adapter, raw_host, 1) == b"\a"
    adapter.send(FRAMES[2])  # the boards' frame does not reach a closed channel
    assert read_reply(adapter, raw_host, 1, timeout_s=0.05) == b""
    assert adapter.counters.rejected_closed == adapter.counters.dropped_closed == 1

    os.write(raw_host, b"S9\rO\rS4\rt1230\r")
    assert key(adapter.recv(2.0)) == (0x123, False, False, 0, b"")
    assert read_reply(adapter, raw_host, 5) == b"\r\r\az\r"  # the bitrate cannot change while open
    assert adapter.bitrate == 83_300 and adapter.counters.rejected_while_open == 1


def test_a_listen_only_host_hears_the_bus_but_cannot_transmit(adapter):
    host = open_host(adapter, listen_only=True)
    try:
        assert adapter.listen_only
        host.send(FRAMES[1])
        assert adapter.recv(0.1) is None
        assert adapter.counters.rejected_listen_only == 1
        adapter.send(FRAMES[7])
        assert key(host.recv(2.0)) == key(FRAMES[7])
    finally:
        host.shutdown()


def test_frames_beyond_the_queue_bound_are_refused():
    adapter = SlcanAdapterBus(max_queued_frames=3)
    host = os.open(adapter.port, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(host, b"O\r")
        pump_until(adapter, lambda: adapter.is_open)
        lines = b"".join(b"t10%d0\r" % n for n in range(5))
        os.write(host, lines)
        deadline = time.monotonic() + 2  # let all five lines reach the adapter at once
        while struct.unpack("i", fcntl.ioctl(adapter.fileno(), termios.FIONREAD, b"\0" * 4))[0] < len(lines):
            assert time.monotonic() < deadline
            time.sleep(0.001)
        assert [adapter.recv(1.0).arbitration_id for _ in range(3)] == [0x100, 0x101, 0x102]
        assert adapter.recv(0.05) is None
        assert read_reply(adapter, host, 9) == b"\rz\rz\rz\r\a\a"
        assert adapter.counters.rejected_queue_full == 2
    finally:
        os.close(host)
        adapter.shutdown()


def test_recv_with_nothing_pending_returns_none(adapter):
    assert adapter.recv(0.05) is None
    assert adapter.recv(0) is None


def test_only_classic_frames_can_be_sent(adapter):
    for msg in (
        can.Message(arbitration_id=1, is_fd=True, data=bytes(12)),
        can.Message(arbitration_id=1, is_error_frame=True),
        can.Message(arbitration_id=1, data=bytes(9)),
        can.Message(arbitration_id=0x800, is_extended_id=False),
    ):
        with pytest.raises(ValueError):
            adapter.send(msg)


def test_shutdown_removes_the_port_and_may_be_repeated():
    adapter = SlcanAdapterBus()
    port = adapter.port
    assert port.startswith("/dev/pts/") and port in adapter.channel_info
    adapter.shutdown()
    adapter.shutdown()
    assert not os.path.exists(port)
    with pytest.raises(can.CanOperationError):
        adapter.recv(0)


def test_python_can_logger_records_what_the_adapter_puts_on_the_bus(adapter, tmp_path):
    log = tmp_path / "out.log"
    logger = subprocess.Popen(
        [sys.executable, "-m", "can.logger", "-i", "slcan", "-c", adapter.port, "-b", "500000",
         "-f", str(log), "--bus-kwargs", "sleep_after_open=0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        # Ctrl-C as in a terminal: a test run started in the background (`cmd &` in a
        # script) ignores SIGINT, and a Python child would inherit that and never stop.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        pump_until(adapter, lambda: adapter.is_open, timeout_s=30)
        assert adapter.bitrate == 500_000
        for msg in FRAMES:
            adapter.send(msg)
        # python-can reads a byte at a time and logs each frame before reading on, so once
        # nothing is left unread (and the pty has had a moment to deliver) all are logged.
        quiet_since = time.monotonic()
        while time.monotonic() - quiet_since < 0.3:
            if adapter.unread_bytes:
                quiet_since = time.monotonic()
            assert adapter.recv(0.01) is None
        logger.send_signal(signal.SIGINT)
        # The adapter goes on reading while the logger shuts down, as a real one does:
        # python-can's close writes "C" and drains the line.
        deadline = time.monotonic() + 30
        while logger.poll() is None and time.monotonic() < deadline:
            adapter.recv(0.05)
        out, err = logger.communicate(timeout=10)
    finally:
        if logger.poll() is None:
            logger.kill()
            logger.wait()
    assert logger.returncode == 0, err.decode()
    pump_until(adapter, lambda: not adapter.is_open)  # its shutdown closed the channel

    logged = list(can.LogReader(log))
    # The log format keeps no dlc for remote frames.
    assert [key(m)[:3] + key(m)[4:] for m in logged] == [key(m)[:3] + key(m)[4:] for m in FRAMES]
    assert adapter.counters.frames_tx == len(FRAMES)


def test_a_host_that_stops_reading_loses_whole_frames_never_half_of_one(adapter, raw_host):
    os.write(raw_host, b"O\r")
    pump_until(adapter, lambda: adapter.is_open)
    assert read_reply(adapter, raw_host, 1) == b"\r"
    frame = can.Message(arbitration_id=0x1234_5678, data=bytes(range(8)))
    for _ in range(2000):  # 54 kB: far more than the pty holds
        adapter.send(frame)
    assert adapter.counters.dropped_unread > 0
    assert adapter.counters.frames_tx + adapter.counters.dropped_unread == 2000
    backlog = read_reply(adapter, raw_host, 100_000, timeout_s=0.3)
    assert backlog == b"T1234567880001020304050607\r" * adapter.counters.frames_tx


def test_an_adapter_on_a_bus_at_another_bitrate_passes_nothing_either_way():
    adapter = SlcanAdapterBus(bitrate=500_000)
    try:
        wrong = open_host(adapter, bitrate=250_000)
        try:
            wrong.send(FRAMES[0])
            assert adapter.recv(0.2) is None  # the host's frame never reached the bus
            adapter.send(FRAMES[1])
            assert wrong.recv(0.2) is None  # nor the bus's frame the host
            assert adapter.counters.bitrate_mismatch_frames == 2 and adapter.mismatched
        finally:
            wrong.shutdown()
        pump_until(adapter, lambda: not adapter.is_open)
        right = open_host(adapter, bitrate=500_000)
        try:
            right.send(FRAMES[2])
            assert key(adapter.recv(2.0)) == key(FRAMES[2])
            assert not adapter.mismatched
        finally:
            right.shutdown()
    finally:
        adapter.shutdown()
