"""Fixtures for every test folder."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.harness import START_TIMEOUT_S, EmulatorProcess, gone_within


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
        if handle.info and not gone_within(handle.plant_pid, 15.0):
            failures.append(handle.plant_pid)
            with contextlib.suppress(ProcessLookupError):
                os.kill(handle.plant_pid, signal.SIGKILL)
    assert not failures, f"plant processes outlived their emulators: {failures}"
