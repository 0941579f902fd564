"""What sensors on the rover's body read of its motion: the plant's sensor kinematics.

The specific force is what an accelerometer at the body's centre reads:
``(a + g·sin p, g·cos p·sin r, g·cos p·cos r)`` with ``a`` the acceleration along the
heading, p the pitch (nose up positive) and r the roll (left side up positive). The
gyro's body rates follow from the Euler-angle rates; the plant is planar, so there is
no yaw. Body axes: x forward, y left, z up.
"""

from __future__ import annotations

import math

from rover_hil.units import GRAVITY_M_S2


def specific_force(accel_m_s2: float, pitch_rad: float, roll_rad: float) -> tuple[float, float, float]:
    """Accelerometer reading in body axes for acceleration ``accel`` along the heading."""
    cos_p = math.cos(pitch_rad)
    return (accel_m_s2 + GRAVITY_M_S2 * math.sin(pitch_rad),
            GRAVITY_M_S2 * cos_p * math.sin(roll_rad),
            GRAVITY_M_S2 * cos_p * math.cos(roll_rad))


def body_rates(pitch_rate: float, roll_rate: float, roll_rad: float) -> tuple[float, float, float]:
    """Gyro reading in body axes from Euler-angle rates (no yaw: the plant is planar).

    With the body's y axis to the left a nose-up pitch is a negative rotation about y;
    for the Z-Y-X sequence the body rates are (φ̇, θ̇·cos φ, −θ̇·sin φ) with θ = −pitch.
    """
    return (roll_rate, -pitch_rate * math.cos(roll_rad), pitch_rate * math.sin(roll_rad))


__all__ = ["body_rates", "specific_force"]
