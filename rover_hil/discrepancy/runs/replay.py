"""Open-loop replay of a run log through the plant: the same duties at the same board
times, through the boards' output stage and the plant, read by the boards' sensor models.

Everything on the way is the harness's own code, so that what the replay predicts is what
the emulated rover would have measured: the duty clamp and slew
(`firmware_sim.actuators.period_segments`), the plant with its wheel model and rover
effects (`rover_hil.plant.build.build_rover`, served in this process through the same
request and response bytes, `rover_hil.plant.server.InProcessPlant`), and the sensor
models (`firmware_sim.sensors.SensorModels`) without their noise and power-up biases —
the measurement's noise is what the comparison weighs by, the biases are nuisance
offsets of the workflow (`rover_hil.discrepancy.runs.fit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_sim.actuators import DutyOutput, period_segments
from firmware_sim.config import BoardConfig, SensorConfig
from firmware_sim.sensors import SensorModels
from rover_hil.plant.build import build_rover
from rover_hil.plant.server import InProcessPlant
from rover_hil.wheel.model import WheelModel

from .log import CHANNELS, RunLog

NOISELESS = SensorConfig(steering_adc_noise_lsb=0.0, accel_noise_m_s2=0.0, accel_bias_m_s2=0.0,
                         gyro_noise_rad_s=0.0, gyro_bias_rad_s=0.0, incline_noise_rad=0.0,
                         current_noise_A=0.0, external_velocity_noise_m_s=0.0)


@dataclass(frozen=True)
class Replay:
    """A log on its terrain: ``run(model, rover_effects)`` predicts every channel."""

    log: RunLog
    terrain: dict
    suspension: str = "bogie"
    dt_s: float = 1e-3
    board: BoardConfig = BoardConfig()

    def run(self, model: WheelModel | None, rover_effects=()) -> dict[str, np.ndarray]:
        rover = build_rover(self.terrain, self.suspension, self.dt_s, model, rover_effects)
        plant = InProcessPlant(rover)
        sensors = SensorModels(NOISELESS, seed=0)
        b = self.board
        output = DutyOutput(b.duty_limit, b.duty_slew_rate_per_s, b.pwm_update_period_s)
        pwm_steps = max(1, round(b.pwm_update_period_s / self.dt_s))
        log = self.log
        times, duties, steers = log.time_s.tolist(), log.duty.tolist(), log.steer.tolist()
        rows = []
        sample = plant.sample
        steps, previous = 0, times[0]
        limit = b.steering_limit_rad
        start_steps = round(previous / self.dt_s)
        if start_steps > 0:  # the boards ran before the first telemetry logged
            segments, steps = period_segments(output, steps, start_steps, pwm_steps)
            sample = plant.step(segments, [0.0] * 4)
        for time_s, duty, steer in zip(times, duties, steers, strict=True):
            n_steps = round((time_s - previous) / self.dt_s)
            if n_steps > 0:
                output.set_target(duty)
                segments, steps = period_segments(output, steps, n_steps, pwm_steps)
                sample = plant.step(segments, [min(limit, max(-limit, s)) for s in steer])
            previous = time_s
            m = sensors.sample(sample)
            rows.append((*m["omega_rad_s"], *m["current_A"], m["velocity_m_s"],
                         m["accel_m_s2"][0], m["incline_rad"][0]))
        table = np.array(rows)
        return {column: table[:, k] for k, column in enumerate(CHANNELS)}


__all__ = ["NOISELESS", "Replay"]
