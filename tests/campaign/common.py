"""What the campaign tests share: a campaign file, the command as a process, its table."""

from __future__ import annotations

import contextlib
import subprocess
import time
from pathlib import Path

import psutil

from rover_hil.campaign.table import read_rows
from tests.harness import CLI

# Eight runs: two slopes × two controllers × no fault or a stuck encoder; a criterion
# that the speed controller's spinning wheels fail on the steeper slope.
SMALL = """
[campaign]
name = "small"
base = "fig12"
seed = 11
duration_s = {duration}
criteria = ["max_slip < {max_slip}", "distance_m > 0.05", "watchdog_trips == 0"]
[axes]
slope_deg = [2.0, 8.0]
controller = ["speed", "slip"]
fault = ["none", "encoder_stuck:wheel=fl@0.3"]
{more}
"""


def campaign_file(folder: Path, *, duration: float = 1.0, max_slip: float = 0.5,
                  more: str = "", name: str = "campaign.toml") -> Path:
    path = folder / name
    path.write_text(SMALL.format(duration=duration, max_slip=max_slip, more=more))
    return path


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([*CLI, "campaign", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)


def finish(process: subprocess.Popen, timeout_s: float = 240.0) -> tuple[int, str, str]:
    try:
        out, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        raise AssertionError(f"the campaign did not finish in {timeout_s} s:\n{err}") from None
    return process.returncode, out, err


def run(*args: str) -> tuple[int, str, str]:
    return finish(start(*args))


def wait_for_rows(out: Path, process: subprocess.Popen, timeout_s: float = 120.0) -> list[dict]:
    """The table's rows once it has any (while the campaign still runs)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(FileNotFoundError, OSError):
            rows = read_rows(out)
            if rows:
                return rows
        assert process.poll() is None, process.communicate()
        time.sleep(0.05)
    raise AssertionError("no run finished in time")


def descendants(pid: int) -> list[int]:
    with contextlib.suppress(psutil.NoSuchProcess):
        return [child.pid for child in psutil.Process(pid).children(recursive=True)]
    return []


def all_gone(pids, timeout_s: float = 20.0) -> list[int]:
    """The pids among ``pids`` still running after ``timeout_s`` (zombies count as gone)."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = [p for p in pids if psutil.pid_exists(p)
                and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.1)
