"""What every named effect is: one parameter, a neutral value, a plausible range, and the
one place it acts.

A physical effect changes the wheel–soil kernel's arguments (`KernelTerms`): a longer
shearing radius, a bulldozing resistance, a sinkage exponent that grows with slip. The
rover's compiled step and the array evaluation both take those arguments, so each physical
effect is written once, in `Effect.to_kernel`, and both run it. An instrument effect
changes what a test bed reads, not the physics (`Effect.to_reading`); the plant never runs
it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_hil.wheel.errors import EffectError
from rover_hil.wheel.options import ModelOptions
from rover_hil.wheel.parameters import ParameterSet

SCOPES = ("soil", "wheel", "instrument")
_RANGE_SLACK = 1e-9  # of the range's width


@dataclass(frozen=True)
class KernelTerms:
    """The kernel arguments that effects change (`rover_hil.wheel.kernel.wheel_point`).

    With no effects every field is the parameter set's own value or the kernel's neutral
    default: ``shear_radius_m`` and ``c3`` of the set, ``shear_gain`` 1 (τ unscaled in
    eqs. 3–5), ``bulldozing_N_m3`` 0 (no frontal resistance), ``n1`` 0 (n independent of
    slip)."""

    shear_radius_m: float
    c3: float
    shear_gain: float = 1.0
    bulldozing_N_m3: float = 0.0
    n1: float = 0.0

    @classmethod
    def neutral(cls, parameters: ParameterSet) -> KernelTerms:
        return cls(parameters.wheel.effective_shear_radius_m, parameters.soil.c3)


@dataclass(frozen=True)
class Effect:
    """A named, physically grounded model effect with one main parameter.

    ``default`` is the parameter value at which the effect is absent: the model with the
    effect at its default is the model without it, which is the null hypothesis the
    discrepancy workflow tests against. ``range`` is the physically plausible interval; a
    fit that wants a value outside it is not accepted as an explanation. ``scope`` says
    what the effect belongs to: "soil" (the same on every wheel on that soil), "wheel" (a
    property of this wheel) or "instrument" (of the test bed's sensors).
    ``conflicts_with`` names calibrated soil parameters that would make it unidentifiable.
    """

    name: str
    parameter: str
    unit: str
    default: float
    range: tuple[float, float]
    channels: tuple[str, ...]
    description: str
    source: str
    scope: str = "soil"
    conflicts_with: tuple[str, ...] = ()

    def __post_init__(self):
        if self.scope not in SCOPES:
            raise ValueError(f"effect {self.name}: scope {self.scope!r} is not one of {SCOPES}")

    @property
    def is_sensor(self) -> bool:
        return self.scope == "instrument"

    def to_kernel(self, value: float, terms: KernelTerms, parameters: ParameterSet,
                  options: ModelOptions) -> KernelTerms:
        """The kernel arguments with this effect at ``value`` (physical effects)."""
        raise EffectError(f"effect {self.name} is an instrument effect, not physics: the plant "
                          f"runs the model's physical part (WheelModel.physical())")

    def to_reading(self, value: float, outputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """What the instrument reads (instrument effects); the physics as it is otherwise."""
        return outputs

    def check_value(self, value: float) -> None:
        """`EffectError` unless ``value`` is finite and within ``range`` (the values at
        which the effect's model form is physically plausible, ``rover-hil effects``)."""
        if not math.isfinite(value):
            raise EffectError(f"effect {self.name}: value must be a finite number, got {value!r}")
        low, high = self.range
        slack = _RANGE_SLACK * (high - low)  # a fit at its bound may land an ulp beyond it
        if not low - slack <= value <= high + slack:
            raise EffectError(f"effect {self.name}: {self.parameter} = {value:g} {self.unit} is "
                              f"outside its range [{low:g}, {high:g}] {self.unit}")

    def describe(self) -> dict:
        return {
            "name": self.name,
            "parameter": self.parameter,
            "unit": self.unit,
            "default": self.default,
            "range": list(self.range),
            "channels": list(self.channels),
            "scope": self.scope,
            "description": self.description,
            "source": self.source,
        }


__all__ = ["SCOPES", "Effect", "KernelTerms"]
