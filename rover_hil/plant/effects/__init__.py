"""The library of rover effects the plant runs and the run-log discrepancy workflow fits.

``rover_effects`` everywhere is a tuple of ``(name, values)``, values one per parameter
of the effect (`RoverEffect.values` fills and checks them). `RoverEffects` is what the
rover holds: the effects applied in order to its step parameters, its terrain, its duty
and its sensor readings.
"""

from __future__ import annotations

import difflib

import numpy as np

from rover_hil.wheel.sinkage import DEFAULT_TIME_CONSTANT_S

from .base import SCOPES, ReadingFilter, RoverEffect, RoverEffectError, RoverParameter
from .drive import MOTOR_FRICTION, PWM_DEADBAND, WHEEL_RADIUS_ERROR
from .ground import UNMODELLED_SLOPE, sinkage_lag
from .sensors import IMU_BIAS, VELOCITY_SENSOR_LAG

LIBRARY: dict[str, RoverEffect] = {
    effect.name: effect
    for effect in (MOTOR_FRICTION, PWM_DEADBAND, WHEEL_RADIUS_ERROR, VELOCITY_SENSOR_LAG,
                   IMU_BIAS, UNMODELLED_SLOPE, sinkage_lag(DEFAULT_TIME_CONSTANT_S))
}


def get_rover_effect(name: str) -> RoverEffect:
    try:
        return LIBRARY[name]
    except KeyError:
        close = difflib.get_close_matches(str(name), LIBRARY, n=1, cutoff=0.5)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise RoverEffectError(f"unknown rover effect {name!r}{hint}; known: "
                               f"{', '.join(LIBRARY)}") from None


def checked(rover_effects) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """``(name, values)`` pairs checked, each values tuple complete; `RoverEffectError`
    for an unknown name, a refused value or a name given twice."""
    out, seen = [], set()
    for name, values in rover_effects:
        effect = get_rover_effect(name)
        if name in seen:
            raise RoverEffectError(f"effect {name} is given more than once")
        seen.add(name)
        out.append((name, effect.values(values)))
    return tuple(out)


def parse_effect(text: str) -> tuple[str, tuple[float, ...]]:
    """``NAME=V1[,V2…]`` (``--effect``, a scenario's ``[effects]``) as ``(name, values)``."""
    name, sep, rest = str(text).partition("=")
    name = name.strip()
    if not sep or not rest.strip():
        raise RoverEffectError(f"effect {text!r} is not NAME=VALUE (e.g. motor_friction=0.2)")
    effect = get_rover_effect(name)
    try:
        values = tuple(float(v) for v in rest.split(","))
    except ValueError:
        raise RoverEffectError(f"effect {name}: {rest!r} is not a number "
                               f"(NAME=VALUE or NAME=V1,V2)") from None
    return name, effect.values(values)


class RoverEffects:
    """Checked rover effects, applied where each acts."""

    def __init__(self, rover_effects=()):
        self.items = checked(rover_effects)
        self._effects = [(LIBRARY[name], values) for name, values in self.items
                         if not LIBRARY[name].is_neutral(values)]
        duty_effects = [(e, v) for e, v in self._effects if type(e).duty is not RoverEffect.duty]
        self.changes_duty = bool(duty_effects)
        self._duty_effects = duty_effects
        self.filters = [f for f in (e.sensor(v) for e, v in self._effects) if f is not None]

    def plant_parameters(self, p: dict) -> None:
        for effect, values in self._effects:
            effect.plant_parameters(values, p)

    def terrain(self, x_m, left_z_m, right_z_m):
        x_m = np.asarray(x_m, dtype=float)
        for effect, values in self._effects:
            left_z_m, right_z_m = effect.terrain(values, x_m, left_z_m, right_z_m)
        return np.ascontiguousarray(left_z_m, dtype=float), np.ascontiguousarray(right_z_m, dtype=float)

    def duty(self, duty) -> list[float]:
        for effect, values in self._duty_effects:
            duty = [effect.duty(values, d) for d in duty]
        return duty

    def read(self, time_s: float, velocity_m_s: float, accel_m_s2: float) -> tuple[float, float]:
        for f in self.filters:
            velocity_m_s, accel_m_s2 = f.apply(time_s, velocity_m_s, accel_m_s2)
        return velocity_m_s, accel_m_s2

    def reset(self) -> None:
        for f in self.filters:
            f.reset()


__all__ = ["LIBRARY", "SCOPES", "ReadingFilter", "RoverEffect", "RoverEffectError",
           "RoverEffects", "RoverParameter", "checked", "get_rover_effect", "parse_effect"]
