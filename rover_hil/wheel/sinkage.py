"""Kinetic sinkage dynamics: the first-order lag of the paper's Fig. 5.

The steady kinetic sinkage is hk = c2·|s| (eq. 12); the paper models its time history
as a first-order delay but prints no time constant. Fig. 5 shows both measured
histories (s = 0.561 and 0.763) rising from zero and levelling off well inside the
25 s window. ``DEFAULT_TIME_CONSTANT_S`` = 4 s reproduces that shape: 63 % at 4 s, 95 %
at 12 s, settled by 20 s. It is a reading of the figure, not a measured value, which is
why it is a parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_TIME_CONSTANT_S = 4.0


@dataclass(frozen=True)
class KineticSinkageLag:
    c2_m: float
    time_constant_s: float = DEFAULT_TIME_CONSTANT_S

    def __post_init__(self):
        if not self.time_constant_s > 0:
            raise ValueError("kinetic sinkage time constant must be positive")

    def steady_state_m(self, slip) -> np.ndarray:
        return self.c2_m * np.abs(slip)

    def step(self, sinkage_m, slip, dt_s: float):
        """Exact discretisation for a slip held over the step: stable for any dt."""
        target = self.steady_state_m(slip)
        decay = math.exp(-dt_s / self.time_constant_s)
        return target + (np.asarray(sinkage_m) - target) * decay

    def history(self, slip: float, times_s, initial_m: float = 0.0) -> np.ndarray:
        """Closed-form response to a slip step at t = 0."""
        target = float(self.steady_state_m(slip))
        t = np.asarray(times_s, dtype=float)
        return target + (initial_m - target) * np.exp(-t / self.time_constant_s)
