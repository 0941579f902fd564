"""The emulated SLCAN adapter's pty serves one host at a time: a second program that opens
it while a host runs is refused ("Device or resource busy") and the host's run goes on; once
the host has closed it, the next one gets in. And a host whose driver reads a line it cannot
parse (what sharing an adapter's tty does) stops with one sentence, not a traceback."""

from __future__ import annotations

import ctypes
import subprocess
import sys

import can
import pytest

from rover_hil.link.base import LinkError
from rover_hil.link.can import BusPort, CanLink, open_can
from rover_hil.link.can_config import CanConfig
from rover_hil.link.pty import PtyPort
from tests.harness import DRIVE, wait_until

_PR_CAPBSET_DROP, _CAP_SYS_ADMIN = 24, 21


def _as_an_ordinary_user() -> None:
    """In the child before exec: without CAP_SYS_ADMIN, which lets root open an exclusive
    terminal anyway (a no-op for a user who never had it)."""
    ctypes.CDLL(None, use_errno=True).prctl(_PR_CAPBSET_DROP, _CAP_SYS_ADMIN, 0, 0, 0)


def _opens(path: str) -> bool:
    probe = subprocess.run(
        [sys.executable, "-c", "import os, sys; os.close(os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY))",
         path], capture_output=True, text=True, preexec_fn=_as_an_ordinary_user, timeout=60)
    if probe.returncode != 0:
        assert "Device or resource busy" in probe.stderr, probe.stderr
    return probe.returncode == 0


def _identify(link: CanLink) -> bool:
    link.send("IDENTIFY_REQUEST", {})
    for _ in range(50):
        for _, item in link.poll(0.1):
            if getattr(item, "msg_type", None) == "IDENTIFY_RESPONSE":
                return True
    return False


def test_a_second_program_on_the_adapter_is_refused_and_the_host_runs_on(emulator):
    board = emulator("--link", "can", pty=False)
    port = board.info["can_channel"]
    host = open_can(CanConfig(interface="slcan", channel=port, bitrate=board.info["can_bitrate"],
                              options={"sleep_after_open": 0}))
    try:
        assert _identify(host)
        logger = subprocess.run(
            [sys.executable, "-m", "can.logger", "-i", "slcan", "-c", port, "-b", "500000",
             "--bus-kwargs", "sleep_after_open=0"],
            capture_output=True, text=True, preexec_fn=_as_an_ordinary_user, timeout=60)
        assert logger.returncode != 0
        assert "Device or resource busy" in logger.stderr, logger.stderr
        assert _identify(host)  # untouched by the attempt
        assert host.counters()["stray_segments"] == 0
    finally:
        host.close()
    # The host is gone: the next one opens the port and runs.
    wait_until(lambda: _opens(port), 30.0, "the adapter to take the next host")
    result = subprocess.run([*DRIVE, "--ready-file", str(board.ready_file), "--duration", "0.2"],
                            capture_output=True, text=True, stdin=subprocess.DEVNULL,
                            preexec_fn=_as_an_ordinary_user, timeout=120)
    assert result.returncode == 0, result.stderr


def test_a_line_the_driver_cannot_parse_stops_the_host_with_one_sentence():
    adapter_side = PtyPort()
    try:
        bus = can.Bus(interface="slcan", channel=adapter_side.slave_path, sleep_after_open=0)
        with BusPort(bus) as port:
            adapter_side.write(b"t1232zz\r")  # half a frame line, as when two readers share it
            with pytest.raises(LinkError, match="could not parse .* another program"):
                for _ in range(100):
                    port.read(8, 0.05)
    finally:
        adapter_side.close()
