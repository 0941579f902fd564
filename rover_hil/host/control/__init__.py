"""Host-side controllers: what the station runs each time telemetry arrives."""

from .base import Controller, Observation
from .constant import ConstantDuty
from .slip import SlipController
from .speed import SpeedController

CONTROLLERS = {
    "constant": ConstantDuty,
    "speed": SpeedController,
    "slip": SlipController,
}

__all__ = [
    "CONTROLLERS", "ConstantDuty", "Controller", "Observation", "SlipController", "SpeedController",
]
