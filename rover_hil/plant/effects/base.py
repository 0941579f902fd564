"""What every rover effect is: named parameters with units, a neutral value at which the
effect is absent, a physically plausible range, and the one place in the plant it acts.

A rover effect belongs to the whole rover, not to one wheel's contact with the soil
(those are `rover_hil.wheel.effects`): its motors, its wheels' rolling radius, the ground
under it, its sensors. The plant runs each one (`rover_hil.plant.rover.Rover` takes them
as ``rover_effects``) and the discrepancy workflow on run logs fits the same code, so an
effect is written once. Where it acts:

- ``plant_parameters``: the compiled step's packed parameters (`rover_hil.plant.step`);
- ``terrain``: the ground profile;
- ``duty``: the duty the motor driver turns into a voltage;
- ``sensor``: what the rover's sensors read of the motion (a stateful reading filter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rover_hil import checks

SCOPES = ("drive", "ground", "sensor")
_RANGE_SLACK = 1e-9  # of the range's width


class RoverEffectError(ValueError):
    """A rover effect that does not exist or a value it refuses; one sentence."""


@dataclass(frozen=True)
class RoverParameter:
    name: str
    unit: str
    default: float
    range: tuple[float, float]

    def check(self, effect: str, value) -> float:
        value = checks.number(value, f"effect {effect} {self.name}", RoverEffectError)
        low, high = self.range
        slack = _RANGE_SLACK * (high - low)
        if not low - slack <= value <= high + slack:
            raise RoverEffectError(f"effect {effect}: {self.name} = {value:g} {self.unit} is "
                                   f"outside its range [{low:g}, {high:g}] {self.unit}")
        return value


@dataclass(frozen=True)
class RoverEffect:
    """A named effect of the rover with one or more parameters; the first is its main one
    (``--effect NAME=VALUE`` sets it, the others stay at their defaults unless given after
    it, ``NAME=V1,V2``). The effect is absent when every parameter is at its default."""

    name: str
    parameters: tuple[RoverParameter, ...]
    channels: tuple[str, ...]
    description: str
    source: str
    scope: str

    def __post_init__(self):
        if self.scope not in SCOPES:
            raise ValueError(f"effect {self.name}: scope {self.scope!r} is not one of {SCOPES}")

    @property
    def defaults(self) -> tuple[float, ...]:
        return tuple(p.default for p in self.parameters)

    def values(self, given) -> tuple[float, ...]:
        """``given`` (a number or a sequence of at most one per parameter, in order) filled
        up with the defaults and checked against the ranges."""
        if isinstance(given, (int, float)) and not isinstance(given, bool):
            given = (given,)
        given = tuple(given)
        if not 1 <= len(given) <= len(self.parameters):
            names = ", ".join(p.name for p in self.parameters)
            count = ("1 value" if len(self.parameters) == 1
                     else f"1 to {len(self.parameters)} values")
            raise RoverEffectError(f"effect {self.name} takes {count} ({names}), "
                                   f"got {len(given)}")
        values = [p.check(self.name, v) for p, v in zip(self.parameters, given, strict=False)]
        return (*values, *self.defaults[len(values):])

    def is_neutral(self, values) -> bool:
        return all(v == d for v, d in zip(values, self.defaults, strict=True))

    # The places an effect acts; each effect overrides the ones it uses.
    def plant_parameters(self, values, p: dict) -> None:
        """Change the step's parameters ``p`` (`rover_hil.plant.step.PARAMETER_NAMES`)."""

    def terrain(self, values, x_m, left_z_m, right_z_m):
        """The ground profile with the effect (arrays of the terrain's points)."""
        return left_z_m, right_z_m

    def duty(self, values, duty: float) -> float:
        """The duty the motor sees for a commanded ``duty`` in [−1, 1]."""
        return duty

    def sensor(self, values):
        """A fresh reading filter (`ReadingFilter`), or None if the sensors are unaffected."""
        return None

    def describe(self) -> dict:
        main = self.parameters[0]
        return {
            "name": self.name,
            "parameter": main.name,
            "unit": main.unit,
            "default": main.default,
            "range": list(main.range),
            "channels": list(self.channels),
            "scope": self.scope,
            "description": self.description,
            "source": self.source,
            "parameters": [{"name": p.name, "unit": p.unit, "default": p.default,
                            "range": list(p.range)} for p in self.parameters],
            "acts_on": "rover",
        }


class ReadingFilter:
    """Changes what the rover's sensors read: ``apply(time_s, velocity_m_s, accel_m_s2)``
    returns the two readings at plant time ``time_s``; `reset` forgets its state."""

    def reset(self) -> None:
        """Back to power-up."""

    def apply(self, time_s: float, velocity_m_s: float, accel_m_s2: float) -> tuple[float, float]:
        raise NotImplementedError


def first_order(previous: float, target: float, elapsed_s: float, time_constant_s: float) -> float:
    """A first-order lag's exact step towards a ``target`` held over ``elapsed_s``."""
    if time_constant_s <= 0.0:
        return target
    return target + (previous - target) * math.exp(-elapsed_s / time_constant_s)


__all__ = ["SCOPES", "ReadingFilter", "RoverEffect", "RoverEffectError", "RoverParameter",
           "first_order"]
