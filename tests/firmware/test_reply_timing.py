"""A paced emulator answers a command a firmware's response time after its last byte is in,
however long the plant process takes for it: the emulator loop on a stepped clock."""

from __future__ import annotations

import pytest

from firmware_sim.config import BoardConfig
from firmware_sim.emulator import Emulator
from protocol import DUTY_FIELDS, STEER_SETPOINT_FIELDS, FrameDecoder, encode
from rover_hil.link.base import Port
from rover_hil.link.pacing import LinePacer
from rover_hil.link.serial import SerialLink
from rover_hil.plant.build import build_rover
from rover_hil.plant.server import InProcessPlant

BAUD = 115_200
BYTE_S = 10 / BAUD
START_S = 100.0


class SteppedClock:
    def __init__(self) -> None:
        self.now_s = START_S

    def __call__(self) -> float:
        return self.now_s


class ScriptedLink(Port):
    """Hands the emulator one command at ``START_S``; a read that would wait, waits on the
    stepped clock. Keeps what the emulator writes, with the time, until its answer is out."""

    name = "scripted"

    def __init__(self, clock: SteppedClock, command: bytes, answer_size: int):
        self.clock, self.command, self.answer_size = clock, command, answer_size
        self.writes: list[tuple[float, bytes]] = []
        self.emulator: Emulator | None = None

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        if self.command:
            command, self.command = self.command, b""
            return command
        self.clock.now_s += timeout_s
        if sum(len(data) for _, data in self.writes) >= self.answer_size or \
                self.clock.now_s > START_S + 1.0:
            self.emulator.stop_requested = True
        return b""

    def write(self, data: bytes) -> None:
        self.writes.append((self.clock.now_s, data))

    def close(self) -> None:
        pass


class SlowPlant(InProcessPlant):
    """The physics, taking ``step_wall_s`` of the stepped clock per request."""

    def __init__(self, clock: SteppedClock, step_wall_s: float):
        self.clock, self.step_wall_s = clock, 0.0
        super().__init__(build_rover({"kind": "flat"}))
        self.step_wall_s = step_wall_s

    def step(self, segments, steering_rad):
        self.clock.now_s += self.step_wall_s
        return super().step(segments, steering_rad)


def answer_times(plant_wall_s: float, response_time_s: float = 1e-4):
    """(when SET_DUTY's last byte was in, when TELEMETRY's last byte went out, the frames)."""
    clock = SteppedClock()
    fields = {"cycle": 1, **dict.fromkeys(DUTY_FIELDS, 0.005),
              **dict.fromkeys(STEER_SETPOINT_FIELDS, 0.0)}
    command = encode("SET_DUTY", fields, 0)
    telemetry_size = 87
    link = ScriptedLink(clock, command, telemetry_size)
    paced = SerialLink(link, pacer=LinePacer(BAUD), clock=clock)
    emulator = Emulator(paced, BoardConfig(time_mode="lockstep", response_time_s=response_time_s),
                        SlowPlant(clock, plant_wall_s), clock=clock)
    link.emulator = emulator
    emulator.run()
    frames = FrameDecoder().feed(b"".join(data for _, data in link.writes))
    return START_S + len(command) * BYTE_S, link.writes[-1][0], frames


@pytest.mark.parametrize("plant_wall_s", [0.0, 0.003])
def test_the_answer_leaves_a_response_time_after_the_command_whatever_the_plant_takes(plant_wall_s):
    command_in, answer_out, frames = answer_times(plant_wall_s)
    assert [f.msg_type for f in frames] == ["TELEMETRY"] and frames[0].fields["cycle"] == 1
    assert answer_out - command_in == pytest.approx(1e-4 + len(frames[0].raw) * BYTE_S, abs=1e-9)


def test_the_response_time_is_the_boards_setting():
    command_in, answer_out, frames = answer_times(0.0, response_time_s=2e-3)
    assert answer_out - command_in == pytest.approx(2e-3 + len(frames[0].raw) * BYTE_S, abs=1e-9)


def test_an_answer_cannot_leave_before_the_plant_has_produced_it():
    # A plant slower than the whole answer's wire time: the bytes go once they exist.
    command_in, answer_out, _ = answer_times(0.02)
    assert answer_out == pytest.approx(command_in + 0.02, abs=1e-9)


def test_the_response_time_is_checked():
    with pytest.raises(ValueError, match="response time"):
        BoardConfig(response_time_s=-1e-3)
