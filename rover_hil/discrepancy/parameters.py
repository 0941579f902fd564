"""The free parameters a calibration fits, and how they read and write a wheel model.

Soil parameters are named in the unit users read (:data:`SOIL_PARAMETERS`: degrees,
pascals, metres), each with its physically plausible bounds; an effect's main parameter
is named by the effect (:func:`effect_parameter`, bounds from the effect's range). The
Bekker modulus is one parameter, kc/b + kφ at the wheel's width, because one width cannot
tell kc and kφ apart. Moduli spanning decades are fitted in log space.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from rover_hil.wheel.effects import LIBRARY, get_effect
from rover_hil.wheel.model import WheelModel
from rover_hil.wheel.options import COHESION_UNITS

from .errors import DiscrepancyError


@dataclass(frozen=True)
class FitParameter:
    """One free parameter, in the unit users read (degrees, Pa, ...), with its plausible
    bounds. ``log`` parameters are optimised as log(value)."""

    name: str
    unit: str
    lower: float
    upper: float
    log: bool = False
    effect: str | None = None
    description: str = ""

    def to_internal(self, value: float) -> float:
        return math.log(value) if self.log else float(value)

    def from_internal(self, u: float) -> float:
        return math.exp(u) if self.log else float(u)

    @property
    def internal_bounds(self) -> tuple[float, float]:
        return self.to_internal(self.lower), self.to_internal(self.upper)

    def clip(self, value: float) -> float:
        return min(max(value, self.lower), self.upper)


SOIL_PARAMETERS: dict[str, FitParameter] = {
    p.name: p
    for p in (
        FitParameter("friction_angle_deg", "deg", 20.0, 50.0,
                     description="internal friction angle φ"),
        FitParameter("shear_deformation_m", "m", 5e-4, 0.05, log=True,
                     description="shear deformation modulus k of eq. (2)"),
        FitParameter("cohesion_Pa", "Pa", 0.0, 3000.0, description="cohesion c"),
        FitParameter("bekker_modulus_N_m_n2", "N/m^(n+2)", 1e4, 1e8, log=True,
                     description="kc/b + kφ at this wheel's width (kc and kφ scaled "
                                 "together: one width cannot tell them apart)"),
        FitParameter("n", "1", 0.3, 2.0, description="Bekker sinkage exponent"),
        FitParameter("c1", "1", 0.0, 1.0, description="θm = c1·s·θf, eq. (7)"),
        FitParameter("c2_m", "m", 0.0, 0.1, description="kinetic sinkage hk = c2·|s|, eq. (12)"),
        FitParameter("c3", "1", 0.8, 1.6, description="exit angle ratio of eq. (14)"),
    )
}


def effect_parameter(name: str) -> FitParameter:
    effect = get_effect(name)
    lo, hi = effect.range
    return FitParameter(name, effect.unit, lo, hi, effect=name,
                        description=f"{effect.parameter} of effect {name}")


def effect_start_values(name: str) -> list[float]:
    """Where a fit with effect ``name`` added starts it: a little way into its range on
    each side of neutral that the range allows (data-independent, so that a
    cross-validation fold may start there too)."""
    effect = get_effect(name)
    lo, hi = effect.range
    neutral = effect.default
    values = [neutral + 0.1 * (hi - neutral)] if hi > neutral else []
    if lo < neutral:
        values.append(neutral + 0.1 * (lo - neutral))
    return [v for v in values if lo <= v <= hi]


def fit_parameter(name: str) -> FitParameter:
    if name in SOIL_PARAMETERS:
        return SOIL_PARAMETERS[name]
    if name in LIBRARY:
        return effect_parameter(name)
    raise DiscrepancyError(
        f"unknown parameter '{name}' to calibrate; soil parameters: "
        f"{', '.join(SOIL_PARAMETERS)}"
    )


def default_soil_parameters(channels: Sequence[str]) -> tuple[str, ...]:
    """What the measured channels can identify: shear strength and kinetic sinkage
    always; the pressure–sinkage law (modulus, exponent) only with a sinkage channel,
    since drawbar pull alone cannot separate it from the kinetic sinkage."""
    names = ["friction_angle_deg", "shear_deformation_m", "cohesion_Pa", "c2_m"]
    if "sinkage_m" in channels:
        names += ["bekker_modulus_N_m_n2", "n"]
    return tuple(names)


def get_value(model: WheelModel, name: str) -> float:
    soil, wheel = model.parameters.soil, model.parameters.wheel
    if name == "friction_angle_deg":
        return math.degrees(soil.friction_angle_rad)
    if name == "cohesion_Pa":
        return soil.cohesion * COHESION_UNITS[model.options.cohesion_unit]
    if name == "bekker_modulus_N_m_n2":
        return soil.bekker_modulus_N_m_n2(wheel.width_m)
    if name in ("shear_deformation_m", "n", "c1", "c2_m", "c3"):
        return getattr(soil, name)
    return model.effect_value(name)


def set_values(model: WheelModel, values: dict[str, float]) -> WheelModel:
    soil = model.parameters.soil
    width = model.parameters.wheel.width_m
    changes = {}
    effects = []
    for name, value in values.items():
        if name == "friction_angle_deg":
            changes["friction_angle_rad"] = math.radians(value)
        elif name == "cohesion_Pa":
            changes["cohesion"] = value / COHESION_UNITS[model.options.cohesion_unit]
        elif name == "bekker_modulus_N_m_n2":
            current = soil.bekker_modulus_N_m_n2(width)
            scale = value / current if current > 0 else 1.0
            changes["kc_N_m_n1"] = soil.kc_N_m_n1 * scale
            changes["kphi_N_m_n2"] = soil.kphi_N_m_n2 * scale if current > 0 else value
        elif name in SOIL_PARAMETERS:
            changes[name] = value
        else:
            effects.append((name, value))
    parameters = replace(model.parameters, soil=replace(soil, **changes))
    out = replace(model, parameters=parameters, calibration=None)
    for name, value in effects:
        out = out.with_effect(name, value)
    return out
