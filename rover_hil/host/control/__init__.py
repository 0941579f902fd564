"""Host-side controllers: what the station runs each time telemetry arrives."""

from .base import Controller
from .constant import ConstantDuty
from .slip import SlipController
from .speed import SpeedController

CONTROLLERS = {
    "constant": ConstantDuty,
    "speed": SpeedController,
    "slip": SlipController,
}


def make_controller(name: str, settings: dict | None = None) -> Controller:
    """The controller ``name`` of `CONTROLLERS` with keyword ``settings``; `ValueError`
    with one sentence for an unknown name or setting, or a value it refuses."""
    settings = dict(settings or {})
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    try:
        return CONTROLLERS[name](**settings)
    except TypeError as exc:
        raise ValueError(f"controller {name!r} does not take {sorted(settings)}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"controller {name!r}: {exc}") from None


__all__ = ["CONTROLLERS", "ConstantDuty", "Controller", "SlipController", "SpeedController",
           "make_controller"]
