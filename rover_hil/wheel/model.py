"""The wheel model: a parameter set, model options and effects; what ``model.json`` holds.

A :class:`WheelModel` is a parameter set (soil and wheel), the model options that say how
the printed equations are read, and an ordered list of named effects with their values.
Without effects it is the paper's model as this project reads it; whatever runs it
(``wheel``, ``paper``, the plant, the slip controller's soil limit, the discrepancy
workflow) runs a fitted one the same way.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from .effects import checked_effects, get_effect, kernel_terms
from .errors import EffectError, ModelFileError, ParameterError
from .evaluate import WheelSoilResult, evaluate_arrays
from .options import COHESION_UNITS, ModelOptions
from .parameters import PAPER_DRY_SAND, ParameterSet, parameter_set_from_dict

MODEL_FORMAT = "rover-hil-wheel-model"
MODEL_FORMAT_VERSION = 1


@dataclass(frozen=True)
class WheelModel:
    parameters: ParameterSet = PAPER_DRY_SAND
    options: ModelOptions = field(default_factory=ModelOptions)
    effects: tuple[tuple[str, float], ...] = ()
    # What the calibration that produced this model learnt about its own parameters
    # (names, internal values, covariance); a later calibration can use it as a prior.
    calibration: dict | None = field(default=None, compare=False)

    def __post_init__(self):
        for _ in checked_effects(self.effects):  # refuses unknown, invalid, repeated ones
            pass

    # -- composition -------------------------------------------------------------

    def with_effect(self, name: str, value: float) -> WheelModel:
        """This model with ``name`` set to ``value`` (added, or replacing its value)."""
        effects = [(n, v) for n, v in self.effects if n != name]
        if any(n == name for n, _ in self.effects):
            effects = [(n, float(value) if n == name else v) for n, v in self.effects]
        else:
            effects.append((name, float(value)))
        return replace(self, effects=tuple(effects), calibration=None)

    def physical(self) -> WheelModel:
        """The model without sensor offsets: the wheel and soil, not the instrument."""
        return replace(
            self, effects=tuple((n, v) for n, v in self.effects if not get_effect(n).is_sensor)
        )

    def effect_value(self, name: str) -> float:
        for n, v in self.effects:
            if n == name:
                return v
        return get_effect(name).default

    # -- evaluation --------------------------------------------------------------

    def kernel_inputs(self) -> dict[str, float]:
        """The kernel's parameter inputs (`rover_hil.wheel.evaluate.KERNEL_INPUTS` but slip,
        load and kinetic sinkage), physical effects included."""
        soil, wheel = self.parameters.soil, self.parameters.wheel
        terms = kernel_terms(self.parameters, self.options, self.physical().effects)
        return {
            "radius_m": wheel.radius_m,
            "width_m": wheel.width_m,
            "shear_radius_m": terms.shear_radius_m,
            "cohesion_Pa": soil.cohesion * COHESION_UNITS[self.options.cohesion_unit],
            "friction_angle_rad": soil.friction_angle_rad,
            "shear_deformation_m": soil.shear_deformation_m,
            "kc_N_m_n1": soil.kc_N_m_n1,
            "kphi_N_m_n2": soil.kphi_N_m_n2,
            "n": soil.n,
            "c1": soil.c1,
            "c2_m": soil.c2_m,
            "c3": terms.c3,
            "shear_gain": terms.shear_gain,
            "bulldozing_N_m3": terms.bulldozing_N_m3,
            "n1": terms.n1,
        }

    def evaluate(self, slip, load_N, sinkage_kinetic_m=None) -> WheelSoilResult:
        """Steady state at each (slip, load) point (``sinkage_kinetic_m`` None: c2·|s|),
        as the model's instruments would read it."""
        result = evaluate_arrays(self.options, slip=slip, load_N=load_N,
                                 sinkage_kinetic_m=sinkage_kinetic_m, **self.kernel_inputs())
        effects = [(get_effect(n), v) for n, v in self.effects]
        sensors = [(effect, v) for effect, v in effects if effect.is_sensor]
        if not sensors:
            return result
        outputs = {f.name: getattr(result, f.name) for f in fields(WheelSoilResult)}
        for effect, value in sensors:
            outputs = effect.to_reading(value, outputs)
        return WheelSoilResult(**outputs)

    # -- files -------------------------------------------------------------------

    def to_dict(self) -> dict:
        params = self.parameters.to_dict()
        params["soil"]["friction_angle_deg"] = math.degrees(params["soil"]["friction_angle_rad"])
        del params["soil"]["friction_angle_rad"]
        data = {
            "format": MODEL_FORMAT,
            "version": MODEL_FORMAT_VERSION,
            "parameters": params,
            "options": asdict(self.options),
            "effects": [
                {"name": n, "value": v, "parameter": get_effect(n).parameter,
                 "unit": get_effect(n).unit}
                for n, v in self.effects
            ],
        }
        if self.calibration is not None:
            data["calibration"] = self.calibration
        return data

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    def save(self, path) -> None:
        Path(path).write_text(self.to_json() + "\n")


def model_from_dict(data: dict, where: str = "model") -> WheelModel:
    if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{where}: not a rover-hil wheel model (no \"format\": "
                             f"\"{MODEL_FORMAT}\")")
    if data.get("version") != MODEL_FORMAT_VERSION:
        raise ModelFileError(f"{where}: model format version {data.get('version')!r} is not "
                             f"supported (this rover-hil reads version {MODEL_FORMAT_VERSION})")
    try:
        params = data["parameters"]
        options = ModelOptions(**data.get("options", {}))
        effects = tuple((str(e["name"]), float(e["value"])) for e in data.get("effects", []))
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{where}: malformed model file ({exc})") from None
    try:
        parameter_set = parameter_set_from_dict(
            {k: params[k] for k in ("name", "description", "soil", "wheel") if k in params},
            where=where,
        )
    except ParameterError as exc:
        raise ModelFileError(str(exc)) from None
    except (TypeError, AttributeError) as exc:
        raise ModelFileError(f"{where}: malformed parameters ({exc})") from None
    try:
        return WheelModel(parameter_set, options, effects, calibration=data.get("calibration"))
    except EffectError as exc:
        raise ModelFileError(f"{where}: {exc}") from None


def load_model(path) -> WheelModel:
    """Read a ``model.json``; raises :class:`ModelFileError` with one clear sentence."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read the model file ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return model_from_dict(data, where=str(path))
