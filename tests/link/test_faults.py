"""Line noise on a real pty: counted, skipped, and the link recovers."""

from __future__ import annotations

import pytest

from rover_hil.host.control import SpeedController
from rover_hil.host.recorder import Recorder
from rover_hil.host.station import Station, StationConfig
from rover_hil.link.faults import Corruption, NoisyLine
from rover_hil.link.serial import ERROR_COUNTERS, SerialLink
from rover_hil.link.serial_port import SerialPort
from tests.harness import clean_identify_exchange, read_log


@pytest.mark.parametrize("seed", [1, 2])
def test_garbage_truncated_frames_bad_crcs_and_oversize_frames_are_counted_and_skipped(
        emulator, tmp_path, seed):
    board = emulator(lockstep=True)
    noisy = NoisyLine(
        SerialPort(board.port),
        read=Corruption(bit_flip=0.03, truncate=0.03, garbage=0.05, oversize=0.03),
        write=Corruption(bit_flip=0.02, truncate=0.02, drop=0.01, garbage=0.05, oversize=0.03),
        seed=seed, skip_frames=2)  # let the handshake through untouched
    link = SerialLink(noisy)
    log_path = tmp_path / "noisy.csv"
    controller = SpeedController()
    with open(log_path, "w", newline="") as log:
        recorder = Recorder(log, tuple(controller.diagnostics()))
        station = Station(link, controller, recorder,
                          StationConfig(watchdog_timeout_s=10.0, reply_timeout_s=0.1))
        station.connect()
        run = station.run(3.0)
        # Noise off, then one more exchange: a frame lost at the very end shows as a gap too.
        noisy.set_faults(read=Corruption(), write=Corruption())
        clean_identify_exchange(link, recorder)
        recorder.received(link.drain())
        recorder.close()
        summary = station.summary()
        link.close()
    board.stop()
    board_counters = board.stats()["board"]
    reading, writing = noisy.reading.counts, noisy.writing.counts

    # The link recovered: the run went the whole way. (A resent command whose first copy
    # did arrive advances the lockstep plant too, so some periods had no control update.)
    assert run["stopped_by"] == "duration"
    assert run["duration_s"] == pytest.approx(3.0)
    assert 300 - run["reply_timeouts"] <= run["control_cycles"] < 300
    assert reading.frames_destroyed > 3 and writing.frames_destroyed > 3
    assert reading.garbage_bursts and reading.oversize_bursts and writing.oversize_bursts
    # Host side: every destroyed frame is a sequence gap, every injected run an error.
    assert summary["frames_lost"] == reading.frames_destroyed
    assert summary["oversize_frames"] == reading.oversize_bursts
    assert summary["crc_errors"] > 0 and summary["framing_errors"] + summary["length_errors"] > 0
    errors = sum(summary[c] for c in ERROR_COUNTERS)
    assert errors == (reading.bit_flips + reading.truncations + reading.garbage_bursts
                      + reading.oversize_bursts)
    # Every byte read is in a good frame, on an error row, or idle fill.
    rows = read_log(log_path)
    error_rows = [r for r in rows if r["direction"] == "rx" and r["error"]]
    assert sum(int(r["bytes"]) for r in error_rows) == summary["bytes_discarded"]
    good = sum(int(r["bytes"]) for r in rows if r["direction"] == "rx" and r["msg_type"])
    assert summary["bytes_rx"] == good + summary["bytes_discarded"] + summary["bytes_idle"]
    assert summary["bytes_buffered"] == 0
    # Board side: the same for what the host sent.
    assert board_counters["oversize_frames"] == writing.oversize_bursts
    board_errors = sum(board_counters[c] for c in ERROR_COUNTERS)
    assert board_errors == (writing.bit_flips + writing.truncations + writing.garbage_bursts
                            + writing.oversize_bursts)
    # Lockstep: each lost command or lost reply cost one resend after the reply timeout.
    assert run["reply_timeouts"] >= reading.frames_destroyed + writing.frames_destroyed - 2
