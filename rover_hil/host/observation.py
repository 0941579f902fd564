"""What the host knows after one TELEMETRY frame: an `Observation`, in SI units.

Controllers and estimators see only this: decoded telemetry, never the link, the plant
or the log.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np

from protocol import (
    ACCEL_FIELDS,
    CURRENT_FIELDS,
    DRIVER_STATUS_FIELDS,
    ENCODER_COUNT_FIELDS,
    GYRO_FIELDS,
    OMEGA_FIELDS,
    STEER_ANGLE_FIELDS,
    ExternalVelocityFlags,
)


@dataclass(frozen=True)
class Observation:
    """One TELEMETRY frame as the host station understands it. Wheel order: front-left,
    front-right, rear-left, rear-right (the paper's wheels 1–4)."""

    time_s: float
    cycle: int
    omega_rad_s: np.ndarray
    encoder_count: np.ndarray
    steer_rad: np.ndarray
    accel_m_s2: np.ndarray  # body x (forward), y (left), z (up): specific force
    gyro_rad_s: np.ndarray
    incline_pitch_rad: float
    incline_roll_rad: float
    current_A: np.ndarray
    driver_status: np.ndarray
    # The paper's external travel-velocity sensor; None when the board flags it invalid.
    external_velocity_m_s: float | None


# One array of floats and one of ints per frame, the vectors as slices of them: a few
# numpy calls instead of one per vector, between a TELEMETRY's arrival and its SET_DUTY.
_FLOAT_VALUES = operator.itemgetter(*OMEGA_FIELDS, *STEER_ANGLE_FIELDS, *ACCEL_FIELDS,
                                    *GYRO_FIELDS, *CURRENT_FIELDS)
_INT_VALUES = operator.itemgetter(*ENCODER_COUNT_FIELDS, *DRIVER_STATUS_FIELDS)
_VELOCITY_VALID = int(ExternalVelocityFlags.VALID)  # an int: IntFlag arithmetic is slow


def observation_from(fields: dict, time_s: float) -> Observation:
    """The host's view of one TELEMETRY frame (``time_s``: board time, unwrapped)."""
    f = fields
    valid = f["external_velocity_flags"] & _VELOCITY_VALID
    floats = np.array(_FLOAT_VALUES(f))
    ints = np.array(_INT_VALUES(f), dtype=np.int64)
    return Observation(
        time_s=time_s,
        cycle=f["cycle"],
        omega_rad_s=floats[0:4],
        encoder_count=ints[0:4],
        steer_rad=floats[4:8],
        accel_m_s2=floats[8:11],
        gyro_rad_s=floats[11:14],
        incline_pitch_rad=f["incline_pitch_rad"],
        incline_roll_rad=f["incline_roll_rad"],
        current_A=floats[14:18],
        driver_status=ints[4:8],
        external_velocity_m_s=f["external_velocity_m_s"] if valid else None,
    )


__all__ = ["Observation", "observation_from"]
