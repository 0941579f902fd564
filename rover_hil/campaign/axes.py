"""The axes a campaign varies, each value checked on its own (a point is applied to its
base scenario by `rover_hil.campaign.runs`).

- ``controller``: a controller name (`rover_hil.host.control.CONTROLLERS`).
- ``CONTROLLER.SETTING`` (``slip.target_slip``, ``speed.target_omega_rad_s``): a keyword of
  that controller, applied when it runs.
- ``scenario``: a base scenario, built-in or a TOML file relative to the campaign file.
- ``slope_deg``: the slope's angle (a non-slope base becomes a slope from x = 0);
  ``terrain.KEY``: any key of the base's terrain spec.
- ``duration_s``: seconds of simulated time.
- ``soil.KEY``: a soil parameter of the plant's wheel model (`rover_hil.wheel.parameters`,
  ``friction_angle_deg`` too), over the paper's dry sand.
- ``fault``: a fault spec of `rover_hil.fault_catalog` (``"none"``: no fault; a list: all of
  them), added to the scenario's own.
"""

from __future__ import annotations

import inspect

from rover_hil import checks
from rover_hil.fault_catalog import FaultError, parse_fault
from rover_hil.host.control import CONTROLLERS
from rover_hil.wheel.parameters import SOIL_RANGES

PLAIN_AXES = ("controller", "scenario", "slope_deg", "duration_s", "fault")
PREFIXED = ("terrain", "soil", *CONTROLLERS)
NO_FAULT = "none"


class CampaignError(ValueError):
    """A campaign that cannot run; one sentence naming the file and the problem."""


def controller_settings(name: str) -> tuple[str, ...]:
    """The keywords a campaign may set on controller ``name``."""
    taken = set(inspect.signature(CONTROLLERS[name].__init__).parameters)
    return tuple(sorted(taken - {"self", "wheel_model", "motor"}))


def check_axis_name(name: str, where: str) -> str:
    prefix, dot, key = name.partition(".")
    if not dot and name in PLAIN_AXES:
        return name
    if dot and prefix == "soil" and key in (*SOIL_RANGES, "friction_angle_deg"):
        return name
    if dot and prefix == "terrain" and key and key != "kind":
        return name
    if dot and prefix in CONTROLLERS and key in controller_settings(prefix):
        return name
    if dot and prefix in CONTROLLERS:
        raise CampaignError(f"{where}: unknown axis {name!r}: controller {prefix} takes "
                            f"{', '.join(controller_settings(prefix))}")
    if dot and prefix == "soil":
        raise CampaignError(f"{where}: unknown axis {name!r}: the soil keys are "
                            f"{', '.join((*SOIL_RANGES, 'friction_angle_deg'))}")
    raise CampaignError(f"{where}: unknown axis {name!r}; the axes are "
                        f"{', '.join(PLAIN_AXES)} and {', '.join(p + '.KEY' for p in PREFIXED)}")


def check_axis_value(name: str, value, where: str):
    """``value`` for axis ``name``, checked alone: a number as a float, a fault as its
    specs (a tuple of texts), a name as text."""
    prefix, _, key = name.partition(".")
    if name == "controller":
        return checks.text(value, where, CampaignError, choices=tuple(CONTROLLERS))
    if name == "scenario":
        return checks.text(value, where, CampaignError)
    if name == "fault":
        return _faults(value, where)
    if name == "duration_s":
        return checks.number(value, where, CampaignError, low=0.0, low_open=True, high=3600.0,
                             unit="s")
    if prefix == "soil" and key in SOIL_RANGES:
        low, high = SOIL_RANGES[key]
        return checks.number(value, where, CampaignError, low=low, high=high)
    if prefix in CONTROLLERS and isinstance(value, str):
        return value  # a text setting (slip.estimator); the controller checks it
    return checks.number(value, where, CampaignError)


def _faults(value, where: str) -> tuple[str, ...]:
    texts = value if isinstance(value, list) else [value]
    if not texts or not all(isinstance(t, str) for t in texts):
        raise CampaignError(f"{where}: a fault is a spec text (\"none\" for none) or a list "
                            "of them")
    if texts == [NO_FAULT]:
        return ()
    try:
        for text in texts:
            parse_fault(text)
    except FaultError as exc:
        raise CampaignError(f"{where}: {exc}") from None
    return tuple(text.strip() for text in texts)


def shown_value(name: str, value):
    """How the table stores an axis value: a number, or text (faults joined by "; ")."""
    if name == "fault":
        return "; ".join(value) if value else NO_FAULT
    return value


__all__ = ["NO_FAULT", "PLAIN_AXES", "PREFIXED", "CampaignError", "check_axis_name",
           "check_axis_value", "controller_settings", "shown_value"]
