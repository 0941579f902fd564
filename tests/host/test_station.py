"""The station on links in this process: observations, board time, what it refuses, what
it says when nothing answers."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from firmware_sim.config import BoardConfig
from protocol import MESSAGES, WHEELS, Frame, decode, encode
from rover_hil.host.control import ConstantDuty
from rover_hil.host.observation import observation_from
from rover_hil.host.recorder import Recorder
from rover_hil.host.station import Station, StationConfig, StationError
from rover_hil.link.base import LinkError
from rover_hil.link.serial import SerialLink, open_serial
from rover_hil.link.serial_port import SerialPort
from tests.harness import boards_on_a_cable, flat_plant


def _telemetry(**overrides) -> dict:
    fields = {f.name: 0 for f in MESSAGES["TELEMETRY"].fields}
    fields.update({f"omega_{w}_rad_s": 1.0 + i for i, w in enumerate(WHEELS)})
    fields.update(accel_x_m_s2=0.5, accel_z_m_s2=9.8, gyro_y_rad_s=-0.01, incline_pitch_rad=0.07,
                  current_rr_a=1.25, driver_status_fl=1, external_velocity_m_s=0.12,
                  external_velocity_flags=5, cycle=42)
    fields.update(overrides)
    return decode(encode("TELEMETRY", fields, 0)).fields


def test_an_observation_is_the_telemetry_in_si_units():
    obs = observation_from(_telemetry(), time_s=3.5)
    assert obs.time_s == 3.5 and obs.cycle == 42
    assert obs.omega_rad_s.tolist() == [1.0, 2.0, 3.0, 4.0]
    assert obs.accel_m_s2.tolist() == [0.5, 0.0, 9.8]
    assert obs.gyro_rad_s.tolist() == [0.0, -0.01, 0.0]
    assert obs.incline_pitch_rad == pytest.approx(0.07) and obs.current_A[3] == 1.25
    assert obs.driver_status.tolist() == [1, 0, 0, 0]
    assert obs.external_velocity_m_s == pytest.approx(0.12)


def test_an_invalid_external_velocity_is_none():
    assert observation_from(_telemetry(external_velocity_flags=4), 0.0).external_velocity_m_s is None


class BoardsInProcess(SerialLink):
    """A host link to emulated lockstep boards in this process, over an in-memory cable:
    each poll first lets the boards handle what the station sent."""

    def __init__(self, board_config: BoardConfig | None = None, truth_stream=None):
        host_end, self.board = boards_on_a_cable(board_config or BoardConfig(time_mode="lockstep"),
                                                 flat_plant(truth_stream), time.monotonic())
        super().__init__(host_end)
        self.boards = self.board.link

    def poll(self, timeout_s: float):
        for arrived_at, item in self.boards.poll(0.0):
            self.board.receive(item, arrived_at)
        return super().poll(timeout_s)


class WrappingBoards(BoardsInProcess):
    """In-process boards whose clock starts just short of the TELEMETRY time's u32 wrap."""

    WRAP_S = 2**32 / 100_000

    def poll(self, timeout_s: float):
        received = []
        for arrived_at, item in super().poll(timeout_s):
            if type(item) is Frame and item.msg_type == "TELEMETRY":
                raw = (item.fields["time_s"] + self.WRAP_S - 0.05) % self.WRAP_S
                item = Frame(item.msg_type, item.seq, {**item.fields, "time_s": raw}, item.raw)
            received.append((arrived_at, item))
        return received


def test_board_time_goes_on_across_the_wrap_of_the_u32_tick_counter():
    station = Station(WrappingBoards(), ConstantDuty(0.3), Recorder(None))
    summary = station.run(0.2)
    assert summary["control_cycles"] == 20 and summary["stopped_by"] == "duration"
    assert summary["duration_s"] == pytest.approx(0.2)  # not −11.9 hours


class Nonsense(ConstantDuty):
    name = "nonsense"

    def __init__(self, duties):
        super().__init__(0.0)
        self.duties = duties

    def update(self, observation, dt_s):
        return self.duties


@pytest.mark.parametrize("duties", [
    [0.1, math.nan, 0.2, 0.3],
    [0.1, 0.2],
    np.array([2.0, -3.0, 0.5, 0.0]),  # the wire carries [-1, 1]; the boards own the clamp
    "full ahead",
])
def test_a_controller_that_returns_nonsense_stops_the_run_with_a_sentence(duties):
    station = Station(BoardsInProcess(), Nonsense(duties), Recorder(None))
    with pytest.raises(StationError, match="four finite duties in \\[-1, 1\\]"):
        station.run(0.2)


def test_the_boards_clamp_the_duties_to_their_limit_not_the_host():
    import csv
    import io

    truth, log = io.StringIO(), io.StringIO()
    boards = BoardsInProcess(BoardConfig(time_mode="lockstep", duty_limit=0.5,
                                         duty_slew_rate_per_s=1e6), truth)
    Station(boards, ConstantDuty(0.9), Recorder(log)).run(0.1)
    sent = [float(r["duty_fl"]) for r in csv.DictReader(io.StringIO(log.getvalue()))
            if r["msg_type"] == "SET_DUTY"]
    applied = [float(r["duty_fl"]) for r in csv.DictReader(io.StringIO(truth.getvalue()))]
    assert max(sent) == pytest.approx(0.9, abs=1e-4)  # the host sends what its controller says
    assert max(applied) == 0.5  # the boards' output stage applies at most its limit


def test_nothing_answering_on_a_loopback_is_reported():
    # loop:// echoes what the station sends: frames arrive, but never an IDENTIFY_RESPONSE.
    with open_serial("loop://") as link:
        station = Station(link, ConstantDuty(0.3), Recorder(None), StationConfig(connect_timeout_s=0.3))
        with pytest.raises(StationError, match="did not answer IDENTIFY_REQUEST"):
            station.connect()


def test_station_config_names_bad_values():
    with pytest.raises(ValueError, match="telemetry rate"):
        StationConfig(telemetry_rate_hz=-1)
    with pytest.raises(ValueError, match="on_fault"):
        StationConfig(on_fault="ignore")


def test_a_serial_port_reads_what_is_available_and_names_problems(tmp_path):
    with SerialPort("loop://") as loop:
        loop.write(b"abc\x00def")
        assert loop.read(4096, 0.5) == b"abc\x00def"
        assert loop.read(4096, 0.01) == b""
    with pytest.raises(LinkError, match="no such port"):
        SerialPort(str(tmp_path / "ttyUSB9"))
    with pytest.raises(LinkError, match="unknown URL scheme"):
        SerialPort("warp://nowhere")
