"""The paper's Fig. 12 over the HIL loop: emulator, plant and host station in separate
processes over a real pty — not a pure-simulation shortcut."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from rover_hil.reports.traction import estimates_against_truth
from tests.harness import CLI, read_log, run_drive

METRIC_KEYS = ("max_slip", "time_slip_above_0_9_s", "distance_m", "final_sinkage_m", "energy_J")


def run_demo(tmp_path, *args):
    out = tmp_path / "demo"
    result = subprocess.run([*CLI, "demo", "--out", str(out), "--json", *args], capture_output=True,
                            text=True, timeout=600, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary == json.loads((out / "summary.json").read_text())
    return out, summary


def test_fig12_slip_control_keeps_slip_below_0_9_and_travels_farther_than_speed_control(tmp_path):
    out, summary = run_demo(tmp_path)
    assert set(summary) == {"speed", "slip"}
    speed, slip = summary["speed"], summary["slip"]
    for run in (speed, slip):
        assert all(key in run for key in METRIC_KEYS)
        link = run["link"]
        assert link["crc_errors"] == link["seq_gaps"] == link["nacks"] == 0
        assert link["duration_s"] == pytest.approx(12.0)
    # As in the paper: speed control spins the wheels, slip control does not.
    assert speed["max_slip"] > 0.95 and speed["time_slip_above_0_9_s"] > 1.0
    assert slip["max_slip"] < 0.9 and slip["time_slip_above_0_9_s"] == 0.0
    assert slip["distance_m"] > speed["distance_m"] + 0.2
    assert speed["final_sinkage_m"] > slip["final_sinkage_m"]
    for name in ("fig12.png", "panels.png", "summary.md", "speed/link.csv", "slip/truth.csv"):
        assert (out / name).stat().st_size > 0
    rows = read_log(out / "slip" / "link.csv")
    assert sum(r["direction"] == "rx" for r in rows) == slip["link"]["frames_rx"]
    assert "| speed |" in (out / "summary.md").read_text()


def test_fig12_steep_both_stop_and_slip_control_does_not_spin(tmp_path):
    _, summary = run_demo(tmp_path, "--scenario", "fig12-steep")
    speed, slip = summary["speed"], summary["slip"]
    for run in (speed, slip):
        assert abs(run["final_velocity_m_s"]) < 0.01
    # Speed control keeps the wheels turning at s ≈ 1 for seconds; slip control brings them
    # to rest as the rover stalls (a brief crossing of 0.9 on the way is all it shows).
    assert speed["max_slip"] > 0.95 and speed["time_slip_above_0_9_s"] > 2.0
    assert slip["max_slip"] < 0.98 and slip["time_slip_above_0_9_s"] < 0.2


# Stated tolerance: RMS error of the slip estimate on flat ground over 8 s, per source.
ESTIMATE_TOLERANCE = {"external": 0.02, "imu": 0.06, "fused": 0.06}


@pytest.mark.parametrize("source", sorted(ESTIMATE_TOLERANCE))
def test_slip_estimate_tracks_true_slip_on_flat_ground(emulator, tmp_path, source):
    board = emulator(terrain="flat", seed=3)
    log = tmp_path / "link.csv"
    result = run_drive("--port", board.port, "--controller", "slip", "--velocity-source", source,
                       "--duration", "8", "--log", str(log), "--json")
    assert result.returncode == 0, result.stderr
    board.stop()
    pairs = estimates_against_truth(log, board.truth_log)
    estimate, true = pairs["slip_estimate"], pairs["slip_true"]
    assert len(estimate) > 600
    rms = float(np.sqrt(np.mean((estimate - true) ** 2)))
    assert rms < ESTIMATE_TOLERANCE[source], f"{source}: RMS slip error {rms:.3f}"


def test_drive_takes_a_scenario(tmp_path):
    ready = tmp_path / "ready.json"
    emulator = subprocess.Popen([sys.executable, "-m", "rover_hil", "emulate", "--lockstep", "--no-pace",
                                 "--scenario", "fig12", "--ready-file", str(ready)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        result = run_drive("--ready-file", str(ready), "--scenario", "fig12", "--controller", "slip",
                           "--duration", "3", "--json")
    finally:
        emulator.send_signal(signal.SIGTERM)
        emulator.wait(30)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["duration_s"] == pytest.approx(3.0)
