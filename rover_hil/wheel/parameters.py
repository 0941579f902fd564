"""Soil and wheel parameters, and the named sets users pick with ``--params``.

The paper's table (Yoshida et al. 2003, section 3) prints kc and kφ with the unit
N/m^(n+1) for both; Bekker's law p = (kc/b + kφ)·h^n needs kc in N/m^(n+1) and kφ in
N/m^(n+2), which is how they are used here. Cohesion is stored as the printed number
together with the unit it is read in (see ``ModelOptions.cohesion_unit``), because
"0.005 N/m²" is one of the paper's open points.
"""

from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from .errors import ParameterError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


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


def _check_positive(where: str, values: dict, names: tuple[str, ...]) -> None:
    for name in names:
        value = values.get(name)
        if value is not None and not (isinstance(value, (int, float)) and value > 0):
            raise ParameterError(f"{where}: '{name}' must be a positive number, got {value!r}")


def parameter_set_from_dict(data: dict, where: str = "parameters") -> ParameterSet:
    """Build a set from ``{"soil": {...}, "wheel": {...}}``; missing keys fall back to
    ``base`` (a named set, default paper-dry-sand) so a file can override a few values."""
    base_name = data.get("base", PAPER_DRY_SAND.name)
    if base_name not in PARAMETER_SETS:
        raise ParameterError(f"{where}: unknown base set '{base_name}'")
    base = PARAMETER_SETS[base_name]
    soil_keys = {f.name for f in fields(SoilParameters)}
    wheel_keys = {f.name for f in fields(WheelGeometry)}
    soil_in = dict(data.get("soil", {}))
    wheel_in = dict(data.get("wheel", {}))
    if "friction_angle_deg" in soil_in:
        soil_in["friction_angle_rad"] = math.radians(soil_in.pop("friction_angle_deg"))
    for section, given, allowed in (("soil", soil_in, soil_keys), ("wheel", wheel_in, wheel_keys)):
        unknown = sorted(set(given) - allowed)
        if unknown:
            raise ParameterError(
                f"{where}: unknown {section} key(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(allowed))}"
            )
        for key, value in given.items():
            if value is not None and not isinstance(value, (int, float)):
                raise ParameterError(f"{where}: {section}.{key} must be a number, got {value!r}")
    _check_positive(where, soil_in, ("shear_deformation_m", "n"))
    _check_positive(where, wheel_in, ("radius_m", "width_m", "shear_radius_m"))
    return ParameterSet(
        name=str(data.get("name", where)),
        description=str(data.get("description", f"{base_name} with overrides from {where}")),
        soil=replace(base.soil, **{k: float(v) for k, v in soil_in.items()}),
        wheel=replace(
            base.wheel, **{k: (None if v is None else float(v)) for k, v in wheel_in.items()}
        ),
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
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"{path}: not a readable TOML parameter file ({exc})") from None
    return parameter_set_from_dict(data, where=str(path))
