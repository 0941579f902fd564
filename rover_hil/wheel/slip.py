"""Eq. (1), the slip ratio: numpy only, so that the host station can estimate slip without
loading the compiled wheel–soil model."""

from __future__ import annotations

import numpy as np

# Eq. (1) is singular at standstill; host and plant floor its denominator at this speed
STANDSTILL_SPEED_M_S = 0.002


def slip_ratio(omega_rad_s, velocity_m_s, radius_m, standstill_speed_m_s: float = 0.0):
    """Eq. (1): s = (rω − v)/(rω) when accelerating, (rω − v)/v when braking.

    Both zero gives s = 0. ``standstill_speed_m_s`` > 0 floors the denominator, so that a
    wheel creeping at rim speed u on a rover at rest reads s = u / floor instead of 1:
    eq. (1) is singular at standstill and the floor keeps the slip continuous there. The
    result is clipped to [−1, 1] (a wheel turning against the travel is at most locked)."""
    rw = np.asarray(omega_rad_s, dtype=float) * radius_m
    v = np.asarray(velocity_m_s, dtype=float)
    denominator = np.maximum(np.maximum(np.abs(rw), np.abs(v)), standstill_speed_m_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denominator > 0.0, (rw - v) / denominator, 0.0)
    return np.clip(s, -1.0, 1.0)
