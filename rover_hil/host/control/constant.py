"""Open loop: the same duty on every wheel, the simplest way to close the link."""

from __future__ import annotations

import numpy as np

from .base import Controller, Observation


class ConstantDuty(Controller):
    name = "constant"

    def __init__(self, duty: float = 0.5):
        if not -1.0 <= duty <= 1.0:
            raise ValueError(f"duty {duty} is outside [-1, 1]")
        self.duty = float(duty)

    def update(self, observation: Observation, dt_s: float) -> np.ndarray:
        return np.full(4, self.duty)
