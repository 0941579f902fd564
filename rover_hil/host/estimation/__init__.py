"""Travel-velocity and slip estimation on the host, from telemetry only."""

from .slip import SlipEstimator
from .velocity import (
    VELOCITY_SOURCES,
    ExternalVelocity,
    FusedVelocity,
    ImuVelocity,
    VelocityEstimator,
    make_velocity_estimator,
)

__all__ = [
    "VELOCITY_SOURCES",
    "ExternalVelocity",
    "FusedVelocity",
    "ImuVelocity",
    "SlipEstimator",
    "VelocityEstimator",
    "make_velocity_estimator",
]
