"""The closed loop over real ptys: emulator and host in separate processes."""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import pytest

from protocol import MESSAGES
from rover_hil.host.recorder import log_columns
from tests.harness import read_log, run_drive


def _drive(port: str, log, *extra: str) -> dict:
    # Generous timeouts: a loaded machine must not trip the watchdog or cause resends,
    # which would (rightly) make two lockstep logs differ.
    result = run_drive("--port", port, "--log", str(log), "--json", "--watchdog", "5",
                       "--reply-timeout", "5", *extra)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_a_closed_loop_runs_and_its_log_accounts_for_every_frame(emulator, tmp_path):
    board = emulator(lockstep=True)
    log = tmp_path / "link.csv"
    summary = _drive(board.port, log, "--duration", "2", "--controller", "speed")
    board_stats = (board.stop(), board.stats())[1]["board"]
    rows = read_log(log)

    assert tuple(rows[0].keys()) == log_columns(("omega_error_fl_rad_s", "omega_error_fr_rad_s",
                                                  "omega_error_rl_rad_s", "omega_error_rr_rad_s"))
    frames = [r for r in rows if r["direction"] in ("tx", "rx") and r["msg_type"]]
    tx = Counter(r["msg_type"] for r in frames if r["direction"] == "tx")
    rx = Counter(r["msg_type"] for r in frames if r["direction"] == "rx")
    assert sum(tx.values()) == summary["frames_tx"] == board_stats["frames_rx"]
    assert sum(rx.values()) == summary["frames_rx"] == board_stats["frames_tx"]
    assert dict(tx) == summary["tx_by_type"] and dict(rx) == summary["rx_by_type"]
    assert summary["crc_errors"] == summary["framing_errors"] == summary["seq_gaps"] == 0
    assert summary["nacks"] == summary["faults"] == summary["reply_timeouts"] == 0
    assert summary["bytes_rx"] == sum(int(r["bytes"]) for r in frames if r["direction"] == "rx")
    # 200 control periods of 10 ms, plus the start and the final stop command.
    assert summary["control_cycles"] == 200
    assert tx["SET_DUTY"] == rx["TELEMETRY"] == 202
    assert summary["duration_s"] == pytest.approx(2.0)
    # Lockstep: every SET_DUTY is answered by the TELEMETRY that echoes its cycle, in order.
    exchange = [(r["direction"], r["msg_type"], r["cycle"]) for r in frames
                if r["msg_type"] in ("SET_DUTY", "TELEMETRY")]
    for sent, answer in zip(exchange[0::2], exchange[1::2], strict=True):
        assert sent[:2] == ("tx", "SET_DUTY") and answer[:2] == ("rx", "TELEMETRY")
        assert sent[2] == answer[2]
    telemetry = [r for r in frames if r["msg_type"] == "TELEMETRY"]
    assert float(telemetry[-2]["omega_fl_rad_s"]) == pytest.approx(1.5, abs=0.1)
    assert all(r["diag_omega_error_fl_rad_s"] for r in frames if r["msg_type"] == "SET_DUTY"
               and r["cycle"] not in ("1", telemetry[-1]["cycle"]))
    # The decoded SI values cover every field of the messages seen.
    for name in ("TELEMETRY", "SET_DUTY"):
        row = next(r for r in frames if r["msg_type"] == name)
        assert all(row[f] != "" for f in MESSAGES[name].field_names)


def test_a_lockstep_run_with_a_seed_gives_the_same_log_twice(emulator, tmp_path):
    logs, truths = [], []
    for run, seed in enumerate((7, 7, 8)):
        board = emulator(lockstep=True, seed=seed, terrain="slope:5:0.6", name=f"run{run}")
        log = tmp_path / f"run{run}.csv"
        _drive(board.port, log, "--duration", "3")
        board.stop()
        logs.append([{k: v for k, v in r.items() if k != "wall_time_s"} for r in read_log(log)])
        truths.append(board.truth_log.read_text())
    assert len(logs[0]) > 600
    assert logs[0] == logs[1]
    assert truths[0] == truths[1]
    # The seed is what makes them equal: another one changes the sensor noise.
    assert logs[0] != logs[2]
    accel = [[r["accel_x_m_s2"] for r in log if r["msg_type"] == "TELEMETRY"] for log in logs]
    assert accel[0] != accel[2]


def test_realtime_streaming_loop_runs_with_pacing(emulator, tmp_path):
    board = emulator(lockstep=False, pace=True)
    log = tmp_path / "stream.csv"
    summary = _drive(board.port, log, "--duration", "1.5", "--rate", "50")
    rows = read_log(log)
    telemetry = [r for r in rows if r["msg_type"] == "TELEMETRY"]
    assert summary["telemetry_rate_hz"] == 50.0
    assert summary["control_cycles"] >= 50
    assert summary["crc_errors"] == summary["framing_errors"] == summary["frames_lost"] == 0
    times = [float(r["time_s"]) for r in telemetry]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    # Streaming: each TELEMETRY names the last SET_DUTY applied, never a future one.
    sent = 0
    for row in rows:
        if row["msg_type"] == "SET_DUTY":
            sent = int(row["cycle"])
        elif row["msg_type"] == "TELEMETRY":
            assert int(row["cycle"]) <= sent


def test_the_host_can_disconnect_and_reconnect(emulator, tmp_path):
    import signal
    import subprocess
    import time

    from tests.harness import DRIVE, wait_until

    board = emulator(lockstep=True)
    first = _drive(board.port, tmp_path / "first.csv", "--duration", "1")
    second = _drive(board.port, tmp_path / "second.csv", "--duration", "1")
    first_times = [float(r["time_s"]) for r in read_log(tmp_path / "first.csv")
                   if r["msg_type"] == "TELEMETRY"]
    second_times = [float(r["time_s"]) for r in read_log(tmp_path / "second.csv")
                    if r["msg_type"] == "TELEMETRY"]
    # A new host on lockstep boards starts the scenario again (firmware_sim.sessions).
    assert second_times[0] == first_times[0] < first_times[-1]
    assert first["control_cycles"] == second["control_cycles"] == 100

    # A host killed in the middle of its run, its command half-sent or not.
    log = tmp_path / "killed.csv"
    victim = subprocess.Popen([*DRIVE, "--port", board.port, "--duration", "1000",
                               "--log", str(log)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: log.exists() and log.stat().st_size > 200_000, 60, "the victim's log")
    finally:
        victim.send_signal(signal.SIGKILL)
        victim.wait()
    time.sleep(1.5)  # past the board's 1 s watchdog: it trips and latches; the next host clears it
    third = _drive(board.port, tmp_path / "third.csv", "--duration", "1")
    assert third["control_cycles"] == 100 and third["faults"] == 0
    stats = (board.stop(), board.stats())[1]["board"]
    assert stats["watchdog_trips"] == 1 and stats["faults_tx"] == 1


def test_a_second_host_on_the_same_port_is_told_it_is_busy(emulator, tmp_path):
    from rover_hil.link.serial_port import SerialPort

    board = emulator(lockstep=True)
    with SerialPort(board.port):
        result = run_drive("--port", board.port, "--duration", "1")
    assert result.returncode != 0
    assert "busy" in result.stderr and "Traceback" not in result.stderr


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux: /proc/PID/stat fields 14, 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="needs Linux /proc")
@pytest.mark.parametrize("lockstep", [True, False])
def test_boards_and_plant_wait_in_the_kernel_and_keep_to_no_cpu(emulator, lockstep):
    """Nothing spins or pins a CPU: many harnesses may share a machine. Boards nobody
    talks to, and their plant, use next to no CPU, and may run on any CPU."""
    import time

    board = emulator(lockstep=lockstep, pace=not lockstep)
    pids = (board.info["pid"], board.info["plant_pid"])
    if hasattr(os, "sched_getaffinity"):
        for pid in pids:
            assert os.sched_getaffinity(pid) == os.sched_getaffinity(0)
    before = [_cpu_seconds(pid) for pid in pids]
    time.sleep(2.0)
    used = [_cpu_seconds(pid) - start for pid, start in zip(pids, before, strict=True)]
    assert all(cpu < 0.2 for cpu in used), used  # a spinning process would use ~2 s each
