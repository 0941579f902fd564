"""Speed control, the paper's baseline: each wheel held at one rotational velocity.

A PI law on ω per wheel with a feed-forward of the duty that would give the target
speed unloaded (duty ≈ ω·k_e·G / V), conditional-integration anti-windup (the integral
stops while the duty is saturated and the error would push it further) and a duty
rate limit. Gains are per unit duty: kp = 0.3 per rad/s, ki = 1.0 per rad — a 0.1 rad/s
error asks for 3 % more duty at once and 10 %/s more over time.
"""

from __future__ import annotations

import numpy as np

from rover_hil.units import WHEELS

from .base import Controller, Observation


class SpeedController(Controller):
    name = "speed"

    def __init__(self, target_omega_rad_s: float = 1.5, kp: float = 0.3, ki: float = 1.0,
                 feedforward_duty_per_rad_s: float = 0.02 * 200 / 12.0,
                 duty_rate_limit_per_s: float = 5.0, duty_limit: float = 1.0):
        self.target = float(target_omega_rad_s)
        self.kp, self.ki = float(kp), float(ki)
        self.feedforward = float(feedforward_duty_per_rad_s)
        self.rate_limit = float(duty_rate_limit_per_s)
        self.duty_limit = float(duty_limit)
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(4)
        self.duty = np.zeros(4)
        self.error = np.zeros(4)

    def update(self, observation: Observation, dt_s: float) -> np.ndarray:
        # Per wheel in Python floats: on four values numpy's per-call cost is most of the
        # work, and this runs between a TELEMETRY's arrival and its SET_DUTY.
        target, kp, ki, limit = self.target, self.kp, self.ki, self.duty_limit
        base = self.feedforward * target
        step = self.rate_limit * dt_s
        errors, integrals, duties = [], [], []
        for omega, integral, previous in zip(observation.omega_rad_s.tolist(),
                                             self.integral.tolist(), self.duty.tolist(),
                                             strict=True):
            error = target - omega
            wanted = base + kp * error + ki * integral
            winding_up = abs(wanted) >= limit and _sign(error) == _sign(wanted)
            if not winding_up:
                integral = integral + error * dt_s
            wanted = _clip(wanted, -limit, limit)
            errors.append(error)
            integrals.append(integral)
            duties.append(_clip(wanted, previous - step, previous + step))
        self.error, self.integral, self.duty = np.array(errors), np.array(integrals), np.array(duties)
        return self.duty.copy()

    def diagnostics(self) -> dict[str, float]:
        return {f"omega_error_{w}_rad_s": float(e) for w, e in zip(WHEELS, self.error, strict=True)}


def _sign(x: float) -> int:
    return (x > 0.0) - (x < 0.0)


def _clip(x: float, low: float, high: float) -> float:
    """``np.clip`` on one float, with its choice at ties (which keeps the sign of a zero)."""
    x = x if x > low else low
    return x if x < high else high
