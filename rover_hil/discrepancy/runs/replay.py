"""Open-loop replay of a run log through the plant: the same duties at the same board
times, through the boards' output stage and the plant.

Everything on the way is the harness's own code, so that what the replay predicts is what
the emulated rover would have measured: the duty clamp and slew
(`firmware_sim.actuators.period_segments`), and the plant with its wheel model and rover
effects (`rover_hil.plant.build.build_rover`) answering each period's request as the
plant process does (`rover_hil.plant.server.PlantServer`, its response decoded by
`rover_hil.plant.channel.PlantSample`). What is predicted is each sensor's expected
reading: the boards' sensor models add zero-mean noise and a power-up bias to the
sample's currents, velocity, specific force and pitch (`firmware_sim.sensors`); the noise
is what the comparison weighs by, the accelerometer's bias a nuisance offset of the fit
(`rover_hil.discrepancy.runs.fit`).

A wheel speed is predicted as what the encoder's count difference measures on average,
the wheel's rotation over the period divided by it, not floored to whole counts: the
counts' quantisation is measurement noise (one count per period, uniform), and a
prediction floored like the measurement would make the fit's objective jump at every
count a parameter change moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_sim.actuators import DutyOutput, period_segments
from firmware_sim.config import BoardConfig
from rover_hil.plant.build import build_rover
from rover_hil.plant.channel import PlantSample, requests
from rover_hil.plant.server import PlantServer
from rover_hil.wheel.model import WheelModel

from .log import CHANNELS, RunLog


@dataclass(frozen=True)
class Replay:
    """A log on its terrain: ``run(model, rover_effects)`` predicts every channel."""

    log: RunLog
    terrain: dict
    suspension: str = "bogie"
    dt_s: float = 1e-3
    board: BoardConfig = BoardConfig()

    def run(self, model: WheelModel | None, rover_effects=(),
            rows: int | None = None) -> dict[str, np.ndarray]:
        """Every channel at every telemetry row, or at the first ``rows`` of them (the rest
        NaN): the replay runs forward in time, so its first rows are those of the whole
        replay, to the bit, and a fit that sees only the start of a log need not replay
        the rest."""
        server = PlantServer(build_rover(self.terrain, self.suspension, self.dt_s, model,
                                         rover_effects))

        def step(segments, steering):
            for request in requests(segments):
                sample = PlantSample(server.step(request, steering))
            return sample

        b = self.board
        output = DutyOutput(b.duty_limit, b.duty_slew_rate_per_s, b.pwm_update_period_s)
        pwm_steps = max(1, round(b.pwm_update_period_s / self.dt_s))
        log, limit = self.log, b.steering_limit_rad
        n = log.time_s.size if rows is None else min(rows, log.time_s.size)
        times, duties, steers = (log.time_s[:n].tolist(), log.duty[:n].tolist(),
                                 log.steer[:n].tolist())
        steps, previous = 0, times[0]
        sample = step([(0, (0.0,) * 4)], (0.0,) * 4)
        start_steps = round(previous / self.dt_s)
        if start_steps > 0:  # the boards ran before the first telemetry logged
            segments, steps = period_segments(output, steps, start_steps, pwm_steps)
            sample = step(segments, (0.0,) * 4)
        angles, omega = sample.wheel_angle_rad, (0.0,) * 4
        table_rows = []
        for time_s, duty, steer in zip(times, duties, steers, strict=True):
            n_steps = round((time_s - previous) / self.dt_s)
            if n_steps > 0:
                output.set_target(duty)
                segments, steps = period_segments(output, steps, n_steps, pwm_steps)
                sample = step(segments, [min(limit, max(-limit, s)) for s in steer])
                now, elapsed = sample.wheel_angle_rad, time_s - previous
                omega = [(a - b) / elapsed for a, b in zip(now, angles, strict=True)]
                angles = now
            previous = time_s
            table_rows.append((*omega, *sample.current_A, sample.velocity_m_s,
                               *sample.specific_force_m_s2, sample.pitch_rad))
        table = np.full((log.time_s.size, len(CHANNELS)), np.nan)
        table[:n] = table_rows
        return {column: table[:, k] for k, column in enumerate(CHANNELS)}


__all__ = ["Replay"]
