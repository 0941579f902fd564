"""Soil and wheel parameters, and the named sets users pick with ``--params``.

The paper's table (Yoshida et al. 2003, section 3) prints kc and kφ with the unit
N/m^(n+1) for both; Bekker's law p = (kc/b + kφ)·h^n needs kc in N/m^(n+1) and kφ in
N/m^(n+2), which is how they are used here. Cohesion is stored as the printed number
together with the unit it is read in (see ``ModelOptions.cohesion_unit``), because
"0.005 N/m²" is one of the paper's open points.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from rover_hil import checks

from .errors import ParameterError


@dataclass(frozen=True)
class SoilParameters:
    """Terramechanics soil parameters of equations (2)–(14).

    cohesion: c, in the unit given by ``ModelOptions.cohesion_unit`` (the paper prints
        0.005 "N/m²"; read as kPa it is 5 Pa).
    friction_angle_rad: φ, internal friction angle.
    shear_deformation_m: k of eq. (2), the shear deformation modulus.
    kc_N_m_n1: Bekker cohesive modulus kc, N/m^(n+1).
    kphi_N_m_n2: Bekker frictional modulus kφ, N/m^(n+2).
    n: Bekker sinkage exponent.
    c1: eq. (7), position of the peak normal stress θm = c1·s·θf.
    c2_m: eq. (12), steady kinetic sinkage hk = c2·s.
    c3: eq. (14), exit angle ratio θr = ±c3·θf.
    """

    cohesion: float
    friction_angle_rad: float
    shear_deformation_m: float
    kc_N_m_n1: float
    kphi_N_m_n2: float
    n: float
    c1: float
    c2_m: float
    c3: float

    def bekker_modulus_N_m_n2(self, width_m: float) -> float:
        """kc/b + kφ: the modulus of Bekker's pressure–sinkage law p = (kc/b + kφ)·zⁿ,
        eq. (9), for a contact ``width_m`` wide."""
        return self.kc_N_m_n1 / width_m + self.kphi_N_m_n2


@dataclass(frozen=True)
class WheelGeometry:
    """Rigid wheel. ``shear_radius_m`` is the radius at which soil is sheared in eq. (2);
    it equals the wheel radius for a smooth wheel and grows with grousers."""

    radius_m: float
    width_m: float
    shear_radius_m: float | None = None

    @property
    def effective_shear_radius_m(self) -> float:
        return self.radius_m if self.shear_radius_m is None else self.shear_radius_m


@dataclass(frozen=True)
class ParameterSet:
    name: str
    soil: SoilParameters
    wheel: WheelGeometry
    description: str = ""

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "soil": asdict(self.soil),
            "wheel": asdict(self.wheel),
        }


PAPER_DRY_SAND = ParameterSet(
    name="paper-dry-sand",
    description=(
        "Yoshida et al. 2003, identified on dry sand with the single-wheel test bed "
        "(r = 0.09 m, b = 0.1 m); c1 taken mid-range of the printed 0.4–0.6."
    ),
    soil=SoilParameters(
        cohesion=0.005,
        friction_angle_rad=math.radians(27.5),
        shear_deformation_m=0.012,
        kc_N_m_n1=84.2e3,
        kphi_N_m_n2=45.8e4,
        n=1.38,
        c1=0.5,
        c2_m=0.025,
        c3=1.1,
    ),
    wheel=WheelGeometry(radius_m=0.09, width_m=0.1),
)

PARAMETER_SETS: dict[str, ParameterSet] = {PAPER_DRY_SAND.name: PAPER_DRY_SAND}


# What a reader accepts for each value, as (low, high) in its unit: wide enough for any
# soil and wheel on record (Wong 2008, tables 2.3–2.5) and any fit the discrepancy
# workflow returns, narrow enough that the kernel's outputs stay finite.
SOIL_RANGES: dict[str, tuple[float, float]] = {
    "cohesion": (0.0, 1e6),                     # in ModelOptions.cohesion_unit
    "friction_angle_rad": (0.0, math.radians(80.0)),
    "shear_deformation_m": (1e-6, 1.0),
    "kc_N_m_n1": (-1e9, 1e9),                   # some clays fit a negative kc
    "kphi_N_m_n2": (0.0, 1e11),
    "n": (0.1, 3.0),
    "c1": (0.0, 1.0),
    "c2_m": (0.0, 1.0),
    "c3": (0.0, 3.0),
}
WHEEL_RANGES: dict[str, tuple[float, float]] = {
    "radius_m": (0.005, 5.0),
    "width_m": (0.005, 5.0),
    "shear_radius_m": (0.005, 5.0),
}
BEKKER_MODULUS_RANGE = (1.0, 1e11)  # kc/b + kφ, N/m^(n+2): positive, or no load is carried
_TOP_KEYS = ("base", "name", "description", "soil", "wheel")


def _checked_section(where: str, section: str, given, ranges: dict) -> dict:
    given = checks.table(given, f"{where}: [{section}]", ParameterError)
    unknown = sorted(set(given) - set(ranges))
    if unknown:
        raise ParameterError(f"{where}: unknown {section} key(s) {', '.join(unknown)}; "
                             f"known: {', '.join(sorted(ranges))}")
    out = {}
    for key, value in given.items():
        if value is None and key == "shear_radius_m":  # null in model.json: the radius
            out[key] = None
            continue
        low, high = ranges[key]
        out[key] = checks.number(value, f"{where}: {section}.{key}", ParameterError,
                                 low=low, high=high)
    return out


def parameter_set_from_dict(data: dict, where: str = "parameters") -> ParameterSet:
    """Build a set from ``{"soil": {...}, "wheel": {...}}``; missing keys fall back to
    ``base`` (a named set, default paper-dry-sand) so a file can override a few values.
    Every value is checked (type, finite, within `SOIL_RANGES` / `WHEEL_RANGES`):
    `ParameterError` names the first one that is not."""
    data = checks.table(data, where, ParameterError)
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise ParameterError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                             f"a parameter file has {', '.join(_TOP_KEYS)}")
    base_name = checks.text(data.get("base", PAPER_DRY_SAND.name), f"{where}: base",
                            ParameterError)
    if base_name not in PARAMETER_SETS:
        raise ParameterError(f"{where}: unknown base set {checks.shown(base_name)}; "
                             f"known: {', '.join(sorted(PARAMETER_SETS))}")
    base = PARAMETER_SETS[base_name]
    soil_in = dict(checks.table(data.get("soil", {}), f"{where}: [soil]", ParameterError))
    if "friction_angle_deg" in soil_in:
        if "friction_angle_rad" in soil_in:
            raise ParameterError(f"{where}: give soil.friction_angle_deg or "
                                 "soil.friction_angle_rad, not both")
        low, high = (math.degrees(x) for x in SOIL_RANGES["friction_angle_rad"])
        degrees = checks.number(soil_in.pop("friction_angle_deg"),
                                f"{where}: soil.friction_angle_deg", ParameterError,
                                low=low, high=high)
        soil_in["friction_angle_rad"] = math.radians(degrees)
    soil = replace(base.soil, **_checked_section(where, "soil", soil_in, SOIL_RANGES))
    wheel = replace(base.wheel, **_checked_section(where, "wheel", data.get("wheel", {}),
                                                    WHEEL_RANGES))
    checks.number(soil.bekker_modulus_N_m_n2(wheel.width_m),
                  f"{where}: the Bekker modulus kc/b + kφ", ParameterError,
                  low=BEKKER_MODULUS_RANGE[0], high=BEKKER_MODULUS_RANGE[1], unit="N/m^(n+2)")
    return ParameterSet(
        name=checks.text(data.get("name", where), f"{where}: name", ParameterError),
        description=checks.text(data.get("description", f"{base_name} with overrides from "
                                                        f"{where}"),
                                f"{where}: description", ParameterError, max_chars=10_000),
        soil=soil,
        wheel=wheel,
    )


def load_parameter_set(name_or_path: str) -> ParameterSet:
    """A named set, or a TOML file with [soil] and [wheel] tables (and optional base)."""
    if name_or_path in PARAMETER_SETS:
        return PARAMETER_SETS[name_or_path]
    path = Path(name_or_path)
    if not path.exists():
        raise ParameterError(
            f"no parameter set or file named '{name_or_path}' "
            f"(known sets: {', '.join(sorted(PARAMETER_SETS))})"
        )
    return parameter_set_from_dict(checks.read_toml(path, ParameterError, "parameter file"),
                                   where=str(path))

