"""Rover effects of the ground: a slope nobody surveyed, and a kinetic sinkage that
settles faster or slower than the model's lag."""

from __future__ import annotations

import math

from .base import RoverEffect, RoverParameter


class UnmodelledSlope(RoverEffect):
    """The whole ground tilted by a further angle α along the direction of travel (uphill
    for α > 0): every profile height gains x·tan α."""

    def terrain(self, values, x_m, left_z_m, right_z_m):
        (angle_deg,) = values
        rise = x_m * math.tan(math.radians(angle_deg))
        return left_z_m + rise, right_z_m + rise


UNMODELLED_SLOPE = UnmodelledSlope(
    name="unmodelled_slope",
    parameters=(RoverParameter("angle_deg", "°", 0.0, (-10.0, 10.0)),),
    channels=("velocity_m_s", "accel_x_m_s2", "pitch_rad", "current_A"),
    description="The ground tilted by a further α along the travel direction: grade "
                "resistance m·g·sin α and a pitch the terrain map does not have.",
    source="Wong 2008, Theory of Ground Vehicles, 4th ed., Wiley, §3 (grade resistance); "
           "Yoshida et al. 2003, Fig. 12 (the slope that defeats speed control)",
    scope="ground",
)


class SinkageLag(RoverEffect):
    """The kinetic sinkage approaches c₂·|s| with a time constant τ other than the model's
    (`rover_hil.wheel.sinkage`, Fig. 5)."""

    def plant_parameters(self, values, p):
        (time_constant_s,) = values
        p["sink_tau"] = time_constant_s


def sinkage_lag(default_time_constant_s: float) -> SinkageLag:
    return SinkageLag(
        name="sinkage_lag",
        parameters=(RoverParameter("time_constant_s", "s", default_time_constant_s, (0.2, 20.0)),),
        channels=("velocity_m_s", "omega_rad_s", "current_A"),
        description="The kinetic sinkage reaches c₂·|s| with a time constant τ other than "
                    "the model's (Fig. 5's lag, faster or slower soil).",
        source="Yoshida et al. 2003, Fig. 5 (kinetic sinkage grows with slip over seconds)",
        scope="ground",
    )


__all__ = ["UNMODELLED_SLOPE", "sinkage_lag"]
