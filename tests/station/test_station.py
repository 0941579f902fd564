"""Station pieces that need no board: observations, board-time unwrapping, checks."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from protocol import MESSAGES, WHEELS, decode, encode
from rover_hil.host.control import ConstantDuty
from rover_hil.host.observation import observation_from
from rover_hil.host.recorder import Recorder
from rover_hil.host.station import Station, StationConfig, StationError
from rover_hil.transport import SerialTransport, Transport, TransportError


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


@pytest.fixture
def station():
    transport = SerialTransport("loop://")
    yield Station(transport, ConstantDuty(0.3), Recorder(None))
    transport.close()


def test_board_time_is_unwrapped_across_the_u32_tick_counter(station):
    wrap = 2**32 / 100_000
    times = [station._board_time(t) for t in (wrap - 0.02, wrap - 0.01, 0.0, 0.01)]
    assert times == pytest.approx([wrap - 0.02, wrap - 0.01, wrap, wrap + 0.01])


def test_a_controller_that_returns_nonsense_stops_the_run_with_a_sentence(station):
    with pytest.raises(StationError, match="four finite duties"):
        station._checked([0.1, math.nan, 0.2, 0.3])
    with pytest.raises(StationError, match="four finite duties"):
        station._checked([0.1, 0.2])
    assert station._checked(np.array([2.0, -3.0, 0.5, 0.0])) == [1.0, -1.0, 0.5, 0.0]


def test_nothing_answering_on_a_loopback_is_reported(station):
    # loop:// echoes what the station sends: frames arrive, but never an IDENTIFY_RESPONSE.
    station.config = StationConfig(connect_timeout_s=0.3)
    with pytest.raises(StationError, match="did not answer IDENTIFY_REQUEST"):
        station.connect()


def test_station_config_names_bad_values():
    with pytest.raises(ValueError, match="telemetry rate"):
        StationConfig(telemetry_rate_hz=-1)
    with pytest.raises(ValueError, match="on_fault"):
        StationConfig(on_fault="ignore")


def test_serial_transport_reads_what_is_available_and_names_problems(tmp_path):
    with SerialTransport("loop://") as loop:
        loop.write(b"abc\x00def")
        assert loop.read(4096, 0.5) == b"abc\x00def"
        assert loop.read(4096, 0.01) == b""
    with pytest.raises(TransportError, match="no such port"):
        SerialTransport(str(tmp_path / "ttyUSB9"))
    with pytest.raises(TransportError, match="unknown URL scheme"):
        SerialTransport("warp://nowhere")


class BoardsInProcess(Transport):
    """Emulated boards (lockstep) in this process, each answer readable ``delay_s`` after
    the command that asked for it; counts the station's polls (reads with timeout 0)."""

    name = "in-process boards"

    def __init__(self, delay_s: float):
        from firmware_sim.board import Board
        from firmware_sim.config import BoardConfig
        from firmware_sim.plant_link import InProcessPlant

        self.delay_s = delay_s
        self.pending: list[tuple[float, bytes]] = []
        self.polls = 0
        self.board = Board(BoardConfig(time_mode="lockstep"), InProcessPlant(), self._answer,
                           time.monotonic())

    def _answer(self, wire: bytes) -> None:
        self.pending.append((time.monotonic() + self.delay_s, wire))

    def write(self, data: bytes) -> None:
        self.board.receive(data, time.monotonic())

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        self.polls += timeout_s == 0.0
        end = time.monotonic() + timeout_s
        while True:
            now = time.monotonic()
            if self.pending and self.pending[0][0] <= now:
                return self.pending.pop(0)[1]
            if now >= end:
                return b""
            time.sleep(min(end, self.pending[0][0] if self.pending else end) - now)

    def close(self) -> None:
        pass


@pytest.mark.parametrize(("delay_s", "busy_wait", "cpus", "polled"), [
    (0.0, None, 2, "all"),    # emulated boards in unpaced lockstep: every reply polled for
    (0.005, None, 2, "first"),  # replies slower than the poll (a real line): sleep instead
    (0.0, None, 1, "none"),   # no CPU to spare for it
    (0.0, False, 2, "none"),
    (0.005, True, 2, "all"),
])
def test_the_station_polls_for_replies_only_while_they_come_that_fast(monkeypatch, delay_s,
                                                                      busy_wait, cpus, polled):
    from rover_hil.host import station as station_module

    monkeypatch.setattr(station_module, "usable_cpus", lambda: cpus)
    transport = BoardsInProcess(delay_s)
    station = Station(transport, ConstantDuty(0.3), Recorder(None),
                      StationConfig(busy_wait=busy_wait))
    summary = station.run(0.2)
    cycles = summary["control_cycles"]
    assert cycles == 20 and summary["reply_timeouts"] == 0
    expected = {"all": cycles + 1, "first": 1, "none": 0}[polled]  # + the run's first reply
    assert summary["reply_polls"] == expected
    assert (transport.polls > 0) == (expected > 0)
