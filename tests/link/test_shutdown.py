"""Signals and crashes across real processes: drive, the emulator and its plant, demo."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from rover_hil.link.lifeline import process_gone
from tests.harness import CLI, DRIVE, gone_within, read_log, run_drive, wait_until


def _drive(board, tmp_path, *extra, name="run.csv"):
    log = tmp_path / name
    process = subprocess.Popen([*DRIVE, "--port", board.port, "--controller", "constant",
                                "--set", "duty=0.3", "--log", str(log), *extra],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               stdin=subprocess.DEVNULL)
    return process, log


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_drive_like_ctrl_c(emulator, tmp_path, sig):
    board = emulator()
    process, log = _drive(board, tmp_path, "--duration", "600")
    wait_until(lambda: log.exists() and log.stat().st_size > 50_000, 60, "the run to go")
    process.send_signal(sig)
    out, _ = process.communicate(timeout=30)
    assert process.returncode == 128 + sig
    assert f"interrupted by {signal.Signals(sig).name}" in out and "control cycles" in out
    rows = read_log(log)
    duties = [r for r in rows if r["msg_type"] == "SET_DUTY"]
    assert float(duties[-1]["duty_fl"]) == 0.0  # the last command is zero duties
    # ... and its reply is in the log: nothing of the last second is lost.
    assert rows[-1]["msg_type"] == "TELEMETRY" and rows[-1]["cycle"] == duties[-1]["cycle"]


def test_kill_9_of_drive_leaves_a_log_that_ends_with_a_whole_row(emulator, tmp_path):
    board = emulator()
    process, log = _drive(board, tmp_path, "--duration", "600")
    wait_until(lambda: log.exists() and log.stat().st_size > 50_000, 60, "the run to go")
    process.kill()
    process.wait()
    text = log.read_text()
    assert text.endswith("\n")
    rows = read_log(log)
    columns = len(rows[0])
    assert all(len(r) == columns and None not in r for r in rows)


def test_kill_9_of_the_plant_leaves_its_truth_to_the_last_period_and_stops_drive(emulator,
                                                                                  tmp_path):
    board = emulator()
    process, log = _drive(board, tmp_path, "--duration", "600")
    wait_until(lambda: log.exists() and log.stat().st_size > 50_000, 60, "the run to go")
    os.kill(board.plant_pid, signal.SIGKILL)
    out, _ = process.communicate(timeout=60)
    assert process.returncode == 1 and "Traceback" not in out
    truth = (board.folder / "truth.csv").read_text()
    assert truth.endswith("\n")
    lines = truth.splitlines()
    assert len({line.count(",") for line in lines}) == 1  # every row whole
    # Flushed each control period: the truth goes up to the last telemetry the host got
    # (buffered, it would lag by the rows of a 64 KB buffer, about a second).
    last_truth_s = float(lines[-1].split(",")[0])
    told = [float(r["time_s"]) for r in read_log(log) if r["msg_type"] == "TELEMETRY"]
    assert last_truth_s >= told[-1] - 0.015


def test_a_second_drive_on_a_lockstep_emulator_starts_the_scenario_again(emulator, tmp_path):
    board = emulator()
    runs = []
    for i in (1, 2):
        result = run_drive("--port", board.port, "--controller", "constant", "--set",
                           "duty=0.3", "--duration", "0.5", "--json",
                           "--log", str(tmp_path / f"run{i}.csv"))
        assert result.returncode == 0, result.stderr
        runs.append(read_log(tmp_path / f"run{i}.csv"))
    # The handshake may differ (the host retries IDENTIFY while the old plant stops).
    first, second = ([{k: v for k, v in r.items() if k not in ("wall_time_s", "seq")}
                      for r in rows if r["msg_type"] in ("TELEMETRY", "SET_DUTY")]
                     for rows in runs)
    assert next(r for r in second if r["msg_type"] == "TELEMETRY")["time_s"] == "0.01"
    assert second == first  # board time from 0, the same plant and sensor noise
    assert "new host session 2" in board.output()
    assert (board.folder / "truth.2.csv").exists()


def test_a_frozen_plant_is_a_board_fault_and_sigterm_still_stops_the_boards(emulator, tmp_path):
    board = emulator()
    process, log = _drive(board, tmp_path, "--duration", "600")
    wait_until(lambda: log.exists() and log.stat().st_size > 20_000, 60, "the run to go")
    os.kill(board.plant_pid, signal.SIGSTOP)
    try:
        out, _ = process.communicate(timeout=60)
        assert process.returncode == 1 and "DRIVER_FAULT" in out
        faults = [r for r in read_log(log) if r["msg_type"] == "FAULT"]
        assert faults and int(faults[0]["fault_flags"]) == 4  # DRIVER_FAULT
        assert board.stop(signal.SIGTERM, timeout_s=20) == 0  # not stuck waiting for the plant
    finally:
        if not process_gone(board.plant_pid):
            os.kill(board.plant_pid, signal.SIGCONT)
    assert gone_within(board.plant_pid, 15)


def test_a_stale_ready_file_is_refused(emulator, tmp_path):
    board = emulator()
    info = dict(board.info)
    board.process.kill()  # -9: the ready file stays behind
    board.process.wait()
    stale = tmp_path / "stale.json"
    stale.write_text(json.dumps(info))
    result = run_drive("--ready-file", str(stale), "--duration", "0.1", timeout_s=30)
    assert result.returncode == 1
    assert "is stale" in result.stderr and "Traceback" not in result.stderr
    assert gone_within(info["plant_pid"], 15)  # the plant went with its boards


def test_sigterm_during_emulator_start_up_is_a_clean_stop(tmp_path):
    ready = tmp_path / "ready.json"
    process = subprocess.Popen([sys.executable, "-m", "rover_hil", "emulate", "--pty",
                                "--lockstep", "--ready-file", str(ready)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    children = Path(f"/proc/{process.pid}/task/{process.pid}/children")
    # The plant started: the boards are in their start-up (ready comes seconds later).
    wait_until(lambda: children.read_text().strip() != "", 120, "the plant to start")
    assert not ready.exists()
    process.send_signal(signal.SIGTERM)
    out, _ = process.communicate(timeout=60)
    assert "Traceback" not in out and process.returncode == 0, out


def test_kill_9_of_demo_takes_the_emulator_and_its_plant(tmp_path):
    out = tmp_path / "demo"
    process = subprocess.Popen([*CLI, "demo", "--pace", "--out", str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ready = out / "speed" / "emulator-ready.json"
    try:
        wait_until(ready.exists, 240, "the demo's emulator")
        info = json.loads(ready.read_text())
    finally:
        process.kill()
        process.wait()
    assert gone_within(info["pid"], 20) and gone_within(info["plant_pid"], 20)


def test_ctrl_c_stops_the_demo_without_results(tmp_path):
    out = tmp_path / "demo"
    process = subprocess.Popen([*CLI, "demo", "--pace", "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: (out / "speed" / "link.csv").exists()
               and (out / "speed" / "link.csv").stat().st_size > 20_000, 240, "the speed run")
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130
    assert "interrupted by SIGINT during the speed run" in err
    assert not (out / "slip").exists() and not (out / "summary.md").exists()
    assert not (out / "fig12.png").exists()


@pytest.mark.parametrize("option", [["--velocity-source", "imu"], ["--slip-target", "0.2"]])
def test_demo_slip_options_are_not_refused(option, tmp_path):
    # Only the argument handling: a bad scenario stops the demo right after it.
    result = subprocess.run([*CLI, "demo", *option, "--scenario", str(tmp_path / "none.toml")],
                            capture_output=True, text=True, timeout=60)
    assert "apply to --controller slip" not in result.stderr
    assert "none.toml" in result.stderr
