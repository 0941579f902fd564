"""Progress reaches the end: the station's last progress report is the run's end, and
the command line's status line (on a terminal) ends at 100 %."""

from __future__ import annotations

import os
import select
import subprocess
import time

import pytest

from firmware_sim.config import BoardConfig
from rover_hil.host.control import ConstantDuty
from rover_hil.host.recorder import Recorder
from rover_hil.host.station import Station
from rover_hil.link.serial import SerialLink
from tests.harness import DRIVE, boards_on_a_cable, flat_plant


class _Boards(SerialLink):
    """Lockstep boards in this process at the other end of an in-memory cable."""

    def __init__(self):
        host_end, self.board = boards_on_a_cable(BoardConfig(time_mode="lockstep"), flat_plant(),
                                                 time.monotonic())
        super().__init__(host_end)

    def poll(self, timeout_s: float):
        for arrived_at, item in self.board.link.poll(0.0):
            self.board.receive(item, arrived_at)
        return super().poll(timeout_s)


def test_the_last_progress_report_is_the_end_of_the_run():
    reports = []
    station = Station(_Boards(), ConstantDuty(0.3), Recorder(None),
                      progress=lambda done, total: reports.append((done, total)))
    summary = station.run(1.5)
    assert summary["stopped_by"] == "duration"
    assert reports[-1] == (pytest.approx(1.5), 1.5)
    assert [done for done, _ in reports] == sorted(done for done, _ in reports)


def test_drives_status_line_on_a_terminal_ends_at_100_percent(emulator):
    board = emulator()
    master, slave = os.openpty()
    try:
        result = subprocess.run([*DRIVE, "--port", board.port, "--duration", "0.5"],
                                stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL,
                                timeout=120)
        os.close(slave)
        slave = None
        seen = b""
        while select.select([master], [], [], 1.0)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the terminal's last writer is gone
                break
            if not chunk:
                break
            seen += chunk
    finally:
        os.close(master)
        if slave is not None:
            os.close(slave)
    assert result.returncode == 0
    last = seen.decode().replace("\r\n", "\n").rstrip("\n").split("\r")[-1]
    assert "0.50 / 0.5 s board time (100 %)" in last, seen
