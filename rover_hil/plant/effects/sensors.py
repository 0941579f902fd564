"""Rover effects of the sensors: an external velocity sensor that lags, an accelerometer
with a bias. They change what is read, never the motion."""

from __future__ import annotations

from .base import ReadingFilter, RoverEffect, RoverParameter, first_order


class _Lag(ReadingFilter):
    def __init__(self, time_constant_s: float):
        self.time_constant_s = time_constant_s
        self.reset()

    def reset(self) -> None:
        self._reading = None
        self._time_s = 0.0

    def apply(self, time_s, velocity_m_s, accel_m_s2):
        if self._reading is None:
            self._reading = velocity_m_s
        else:
            self._reading = first_order(self._reading, velocity_m_s, time_s - self._time_s,
                                        self.time_constant_s)
        self._time_s = time_s
        return self._reading, accel_m_s2


class VelocitySensorLag(RoverEffect):
    """The external travel-velocity sensor reads v through a first-order lag of time
    constant τ (a filtered optical-flow or wheel-odometry unit), updated at every sample."""

    def sensor(self, values):
        (time_constant_s,) = values
        return _Lag(time_constant_s) if time_constant_s > 0.0 else None


VELOCITY_SENSOR_LAG = VelocitySensorLag(
    name="velocity_sensor_lag",
    parameters=(RoverParameter("time_constant_s", "s", 0.0, (0.0, 2.0)),),
    channels=("velocity_m_s",),
    description="The external velocity sensor reads v through a first-order lag τ.",
    source="Ljung 1999, System Identification, 2nd ed., Prentice Hall, §4 (sensor "
           "dynamics as an output filter)",
    scope="sensor",
)


class _Bias(ReadingFilter):
    def __init__(self, bias_m_s2: float):
        self.bias_m_s2 = bias_m_s2

    def apply(self, time_s, velocity_m_s, accel_m_s2):
        return velocity_m_s, accel_m_s2 + self.bias_m_s2


class ImuBias(RoverEffect):
    """The accelerometer's forward axis reads a constant bias b on top of the specific
    force (beyond the boards' own power-up bias model, which draws a small one per run)."""

    def sensor(self, values):
        (bias_m_s2,) = values
        return _Bias(bias_m_s2) if bias_m_s2 != 0.0 else None


IMU_BIAS = ImuBias(
    name="imu_bias",
    parameters=(RoverParameter("accel_x_bias_m_s2", "m/s²", 0.0, (-1.0, 1.0)),),
    channels=("accel_x_m_s2",),
    description="A constant bias b on the accelerometer's forward axis.",
    source="Titterton & Weston 2004, Strapdown Inertial Navigation Technology, 2nd ed., "
           "IET, §8 (accelerometer bias)",
    scope="sensor",
)

__all__ = ["IMU_BIAS", "VELOCITY_SENSOR_LAG"]
