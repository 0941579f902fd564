"""Per-wheel slip from encoder speed and an estimated travel velocity, eq. (1)."""

from __future__ import annotations

import numpy as np

from rover_hil.host.observation import Observation
from rover_hil.wheel.slip import STANDSTILL_SPEED_M_S, slip_ratio

from .velocity import VelocityEstimator, make_velocity_estimator


class SlipEstimator:
    def __init__(self, velocity: VelocityEstimator | str = "external",
                 wheel_radius_m: float = 0.09):
        self.velocity = (make_velocity_estimator(velocity, wheel_radius_m)
                         if isinstance(velocity, str) else velocity)
        self.wheel_radius_m = float(wheel_radius_m)
        self.slip = np.zeros(4)

    @property
    def source(self) -> str:
        return self.velocity.name

    def reset(self) -> None:
        self.velocity.reset()
        self.slip = np.zeros(4)

    def update(self, observation: Observation, dt_s: float) -> np.ndarray:
        v = self.velocity.update(observation, dt_s)
        omega = np.asarray(observation.omega_rad_s, dtype=float)
        self.slip = slip_ratio(omega, v, self.wheel_radius_m, STANDSTILL_SPEED_M_S)
        return self.slip
