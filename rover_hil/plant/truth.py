"""The plant's ground-truth log: what the plant knows and the host link never carries.

CSV, one header line, then one row at t = 0 and one per plant request that advanced the
plant (one per control period in lockstep), written after the plant has answered the
request, so that it costs the control loop nothing. Columns are `TRUTH_COLUMNS`: time,
total steps, travel distance and velocity, acceleration, attitude, and per wheel (the
names end in fl, fr, rl, rr) the duty and steering set-point the request held last, wheel
speed, slip, load, drawbar pull, soil and motor torque, motor current and whether it was
limited, sinkage (total, static, kinetic) and steering angle.
"""

from __future__ import annotations

from rover_hil.units import WHEELS

_TRUTH_WHEEL = ("duty", "steer_setpoint_rad", "omega_rad_s", "slip", "load_N", "drawbar_pull_N",
                "soil_torque_Nm", "motor_torque_Nm", "current_A", "current_limited",
                "sinkage_m", "sinkage_static_m", "sinkage_kinetic_m", "steering_rad")
TRUTH_COLUMNS = (
    "time_s", "steps", "x_m", "velocity_m_s", "accel_m_s2", "pitch_rad", "roll_rad",
    *(f"{name}_{wheel}" for name in _TRUTH_WHEEL for wheel in WHEELS),
)
# 17 significant digits give back the very double (and the same text for the same bits,
# so two identical runs give identical files), at about half the cost of repr, which
# searches for the shortest such text; counts and flags are integers.
_TRUTH_ROW = ",".join("%d" if name == "steps" or name.startswith("current_limited_") else "%.17g"
                      for name in TRUTH_COLUMNS) + "\n"


class TruthLog:
    """Rows of `TRUTH_COLUMNS` to ``stream`` (text, owned by the caller)."""

    def __init__(self, stream):
        self.stream = stream
        stream.write(",".join(TRUTH_COLUMNS) + "\n")

    def write(self, rover, steps: int, duty, steering) -> None:
        """One row: a `rover_hil.plant.rover.Rover` after ``steps`` plant steps, with the
        duties and steering set-points that were held last."""
        v = rover.truth_vector()  # time, x, v, accel, pitch, roll, then 4 per wheel quantity
        static, kinetic = v[34:38], v[38:42]
        self.stream.write(_TRUTH_ROW % (
            v[0], steps, *v[1:6], *duty, *steering, *v[6:34],
            *rover.motor.at_current_limit(v[30:34]), *[a + b for a, b in zip(static, kinetic, strict=True)],
            *v[34:46]))


__all__ = ["TRUTH_COLUMNS", "TruthLog"]
