"""The boards' watchdog over a real pty: a silent host's wheels stop."""

from __future__ import annotations

import io
import time

import numpy as np

from protocol import WHEELS, DriverStatus, ErrorCode, FaultFlags, Frame
from rover_hil.host.control import ConstantDuty, SpeedController
from rover_hil.host.recorder import Recorder
from rover_hil.host.station import Station, StationConfig
from rover_hil.link.serial import open_serial
from tests.harness import read_log

DUTY = {f"duty_{w}": 0.8 for w in WHEELS} | {f"steer_setpoint_{w}_rad": 0.0 for w in WHEELS}


class Link:
    """The host side at message level, for exchanges the station would never make."""

    def __init__(self, port: str):
        self.link = open_serial(port)

    def send(self, name: str, fields: dict) -> int:
        return self.link.send(name, fields).seq

    def frames(self, seconds: float) -> list:
        deadline = time.monotonic() + seconds
        frames = []
        while (left := deadline - time.monotonic()) > 0:
            frames += [item for _, item in self.link.poll(min(left, 0.05)) if type(item) is Frame]
        return frames

    def first(self, kind: str, seconds: float = 10.0):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            for frame in self.frames(0.05):
                if frame.msg_type == kind:
                    return frame
        raise AssertionError(f"no {kind} within {seconds} s")


def _omega(frame) -> float:
    return float(np.mean([frame.fields[f"omega_{w}_rad_s"] for w in WHEELS]))


def test_the_watchdog_trips_when_the_host_goes_silent_and_the_wheels_stop(emulator):
    board = emulator(lockstep=False)
    link = Link(board.port)
    link.send("IDENTIFY_REQUEST", {})
    link.first("IDENTIFY_RESPONSE")
    # Generous: a loaded machine must not trip it while the host is still talking.
    link.send("CONFIGURE", {"telemetry_rate_hz": 50.0, "watchdog_timeout_s": 0.6})
    link.first("ACK")
    # Drive for about a second, answering every telemetry frame.
    driving = None
    cycle = 0
    deadline = time.monotonic() + 1.5
    while time.monotonic() < deadline:
        for frame in link.frames(0.01):
            if frame.msg_type == "TELEMETRY":
                cycle += 1
                link.send("SET_DUTY", {"cycle": cycle, **DUTY})
                driving = frame
    assert _omega(driving) > 1.5
    assert all(driving.fields[f"driver_status_{w}"] & DriverStatus.ENABLED for w in WHEELS)

    silent = link.frames(3.0)  # the host says nothing now
    faults = [f for f in silent if f.msg_type == "FAULT"]
    assert len(faults) == 1
    fault = faults[0].fields
    assert fault["fault_flags"] == FaultFlags.WATCHDOG and fault["wheel_mask"] == 0b1111
    assert fault["cycle"] == cycle
    after = [f for f in silent[silent.index(faults[0]):] if f.msg_type == "TELEMETRY"]
    assert len(after) > 50  # telemetry goes on: the boards are alive, only the motors are off
    for frame in after:
        assert all(frame.fields[f"driver_status_{w}"] & DriverStatus.WATCHDOG for w in WHEELS)
        assert not any(frame.fields[f"driver_status_{w}"] & DriverStatus.ENABLED for w in WHEELS)
    assert abs(_omega(after[-1])) < 0.05  # the wheels stopped

    # Latched: commands are refused until the host configures again.
    rejected = link.send("SET_DUTY", {"cycle": cycle + 1, **DUTY})
    nack = link.first("NACK")
    assert nack.fields["rejected_seq"] == rejected
    assert nack.fields["error_code"] == ErrorCode.BAD_STATE
    link.send("CONFIGURE", {"telemetry_rate_hz": 50.0, "watchdog_timeout_s": 5.0})
    link.first("ACK")
    link.send("SET_DUTY", {"cycle": cycle + 2, **DUTY})
    resumed = [f for f in link.frames(1.0) if f.msg_type == "TELEMETRY"]
    assert all(resumed[-1].fields[f"driver_status_{w}"] & DriverStatus.ENABLED for w in WHEELS)
    assert _omega(resumed[-1]) > 1.0
    link.link.close()
    board.stop()
    # Ground truth: the duties the plant got dropped to 0 at the trip and came back after.
    truth = read_log(board.truth_log)
    duties = np.array([float(r["duty_fl"]) for r in truth])
    on = np.flatnonzero(np.abs(duties - 0.8) < 1e-4)  # 0.8 as the wire quantises it
    assert on.size and on[-1] == duties.size - 1
    assert np.any(duties[on[0]:] == 0.0)


class StallsOnce(SpeedController):
    """A controller whose host stalls once, longer than the watchdog timeout."""

    name = "stalls-once"

    def __init__(self, stall_at_s: float, stall_s: float):
        super().__init__()
        self.stall_at_s, self.stall_s = stall_at_s, stall_s
        self.stalled = False

    def update(self, observation, dt_s):
        if not self.stalled and observation.time_s >= self.stall_at_s:
            self.stalled = True
            time.sleep(self.stall_s)
        return super().update(observation, dt_s)


def _station(port: str, controller, on_fault: str) -> tuple[Station, io.StringIO]:
    log = io.StringIO()
    recorder = Recorder(log, tuple(controller.diagnostics()))
    station = Station(open_serial(port), controller, recorder,
                      StationConfig(watchdog_timeout_s=0.5, on_fault=on_fault))
    station.connect()
    return station, log


def test_in_lockstep_a_stalled_host_gets_a_fault_and_the_station_stops(emulator):
    board = emulator(lockstep=True)
    station, log = _station(board.port, StallsOnce(0.5, 1.2), "stop")
    summary = station.run(2.0)
    station.link.close()
    assert summary["stopped_by"] == "fault: WATCHDOG"
    assert summary["faults"] == 1 and summary["fault"]["wheel_mask"] == 0b1111
    # Simulated time stood still while the host was silent: the fault came at 0.5 s.
    assert abs(summary["fault"]["time_s"] - 0.5) < 0.02
    assert "fault_stop" in log.getvalue()


def test_with_on_fault_reconfigure_the_station_clears_the_fault_and_goes_on(emulator):
    board = emulator(lockstep=True)
    station, _ = _station(board.port, StallsOnce(0.5, 1.2), "reconfigure")
    summary = station.run(2.0)
    station.link.close()
    assert summary["stopped_by"] == "duration"
    assert summary["faults"] == 1 and summary["reconfigurations"] == 1
    assert summary["duration_s"] >= 2.0 - 1e-9


def test_a_constant_duty_host_runs_to_the_end_without_faults(emulator):
    board = emulator(lockstep=True)
    station, _ = _station(board.port, ConstantDuty(0.5), "stop")
    summary = station.run(1.0)
    station.link.close()
    assert summary["stopped_by"] == "duration" and summary["faults"] == 0
