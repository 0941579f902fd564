"""Emulators (``python -m rover_hil emulate``) and host CLIs as real separate processes."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from rover_hil.scenarios.run import process_gone

# The first start on a machine compiles the plant (numba, ~10 s); a loaded CI machine
# may take several times that.
START_TIMEOUT_S = 240.0
CLI = [sys.executable, "-c", "from rover_hil.cli import main; main()"]
# The same drive command without importing the whole command line (and its start-up).
DRIVE = [sys.executable, "-m", "rover_hil", "drive"]


def _gone_within(pid: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not process_gone(pid):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def wait_until(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


@dataclass
class EmulatorProcess:
    process: subprocess.Popen
    folder: Path
    info: dict

    @property
    def port(self) -> str:
        return self.info["port"]

    @property
    def plant_pid(self) -> int:
        return self.info["plant_pid"]

    @property
    def truth_log(self) -> Path:
        return self.folder / "truth.csv"

    @property
    def ready_file(self) -> Path:
        return self.folder / "ready.json"

    def output(self) -> str:
        return (self.folder / "emulator.log").read_text()

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 30.0) -> int:
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
                raise AssertionError(f"emulator ignored signal {sig}:\n{self.output()}") from None
        return self.process.returncode

    def stats(self) -> dict:
        return json.loads((self.folder / "stats.json").read_text())


@pytest.fixture
def emulator(tmp_path):
    """Start emulators: ``emulator(*extra_args, lockstep=True, pace=False, name=...)``.
    Every one is stopped at teardown, and its plant must be gone afterwards."""
    started: list[EmulatorProcess] = []

    def start(*extra: str, lockstep: bool = True, pace: bool = False, seed: int = 0,
              terrain: str = "flat", name: str | None = None, pty: bool = True) -> EmulatorProcess:
        folder = tmp_path / (name or f"emulator{len(started)}")
        folder.mkdir()
        ready = folder / "ready.json"
        command = [sys.executable, "-m", "rover_hil", "emulate", *(["--pty"] if pty else []),
                   "--lockstep" if lockstep else "--realtime", "--pace" if pace else "--no-pace",
                   "--seed", str(seed), "--terrain", terrain,
                   "--truth-log", str(folder / "truth.csv"), "--ready-file", str(ready),
                   "--stats-file", str(folder / "stats.json"), *extra]
        with open(folder / "emulator.log", "w") as console:
            process = subprocess.Popen(command, stdout=console, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL)
        handle = EmulatorProcess(process, folder, {})
        started.append(handle)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not ready.exists():
            if process.poll() is not None:
                raise AssertionError(f"emulator exited during start-up:\n{handle.output()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"emulator not ready in {START_TIMEOUT_S} s:\n{handle.output()}")
            time.sleep(0.01)
        handle.info = json.loads(ready.read_text())
        return handle

    yield start
    failures = []
    for handle in started:
        with contextlib.suppress(AssertionError):
            handle.stop()
        if handle.info and not _gone_within(handle.plant_pid, 15.0):
            failures.append(handle.plant_pid)
            with contextlib.suppress(ProcessLookupError):
                os.kill(handle.plant_pid, signal.SIGKILL)
    assert not failures, f"plant processes outlived their emulators: {failures}"


def run_cli(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout_s,
                          stdin=subprocess.DEVNULL)


def run_drive(*args: str, timeout_s: float = 120.0, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([*DRIVE, *args], capture_output=True, text=True, timeout=timeout_s,
                          stdin=subprocess.DEVNULL, env=env)


def read_log(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as stream:
        return list(csv.DictReader(stream))


def clean_identify_exchange(link, recorder, timeout_s: float = 30.0) -> None:
    """One more IDENTIFY exchange once the injected faults are off, so that a frame lost at
    the very end of a run shows as a sequence gap too. Waits for the second response."""
    link.wake()  # flush the board's receiver of a half-received frame
    recorder.sent(link.send("IDENTIFY_REQUEST", {}))
    deadline = time.monotonic() + timeout_s
    while recorder.rx_by_type.get("IDENTIFY_RESPONSE", 0) < 2 and time.monotonic() < deadline:
        recorder.received(link.poll(0.5))
