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

import numpy as np

from rover_hil import checks
from rover_hil.outputs import write_atomically

from .effects import checked_effects, get_effect, kernel_terms
from .errors import EffectError, ModelFileError, ParameterError
from .evaluate import WheelSoilResult, evaluate_arrays
from .kernel import GL_STATIC_NODES, GL_STATIC_WEIGHTS, _static_load_and_slope
from .options import (
    COHESION_UNITS,
    EXIT_ANGLE_MODES,
    REAR_STRESS_MODES,
    STATIC_SINKAGE_MODES,
    ModelOptions,
)
from .parameters import PAPER_DRY_SAND, ParameterSet, parameter_set_from_dict

MODEL_FORMAT = "rover-hil-wheel-model"
MODEL_FORMAT_VERSION = 1
_OPTION_CHOICES = {"exit_angle": EXIT_ANGLE_MODES, "rear_stress": REAR_STRESS_MODES,
                   "cohesion_unit": tuple(COHESION_UNITS), "static_sinkage": STATIC_SINKAGE_MODES}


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
        return self.read(evaluate_arrays(self.options, slip=slip, load_N=load_N,
                                         sinkage_kinetic_m=sinkage_kinetic_m,
                                         **self.kernel_inputs()))

    def read(self, result: WheelSoilResult) -> WheelSoilResult:
        """The wheel's forces and sinkage as this model's instruments read them (its sensor
        effects applied)."""
        sensors = [(get_effect(n), v) for n, v in self.effects if get_effect(n).is_sensor]
        if not sensors:
            return result
        outputs = {f.name: getattr(result, f.name) for f in fields(WheelSoilResult)}
        for effect, value in sensors:
            outputs = effect.to_reading(value, outputs)
        return WheelSoilResult(**outputs)

    # -- validity ----------------------------------------------------------------

    def bearing_capacity_N(self) -> float:
        """The largest load eq. (10) carries: the load at which the static sinkage
        reaches the wheel radius (θs = 90°). Beyond it the model has no answer."""
        soil, wheel = self.parameters.soil, self.parameters.wheel
        load, _ = _static_load_and_slope(
            0.5 * math.pi, soil.bekker_modulus_N_m_n2(wheel.width_m), wheel.radius_m,
            wheel.width_m, soil.n, self.options.static_sinkage == "projected",
            GL_STATIC_NODES, GL_STATIC_WEIGHTS)
        return float(load)

    def outside_validity(self, result: WheelSoilResult) -> list[str]:
        """One sentence per way the points of ``result`` (from `evaluate`) lie outside
        what the rigid-wheel model describes; empty when every point is inside."""
        radius = self.parameters.wheel.radius_m
        problems = []
        loads = np.ravel(result.load_N)
        buried = np.ravel(result.theta_s_rad) >= 0.5 * math.pi * (1.0 - 1e-9)
        if buried.any():
            problems.append(
                f"{_points(buried)}, load {_span(loads[buried])} N is more than the soil "
                f"carries under this wheel (eq. 10 holds at most "
                f"{self.bearing_capacity_N():.4g} N, sinking it to its {radius * 1e3:g} mm "
                f"radius): the forces there are not the model's")
        deep = (np.ravel(result.theta_f_rad) >= 0.5 * math.pi * (1.0 - 1e-9)) & ~buried
        if deep.any():
            problems.append(
                f"{_points(deep)}, the sinkage hs + hk reaches the wheel's {radius * 1e3:g} mm "
                f"radius (entry angle ≥ 90°), beyond the rigid-wheel model's validity")
        return problems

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
        write_atomically(path, self.to_json() + "\n", "model file")


# "rover_effects" belongs to the rover, not the wheel: the plant's effects
# (rover_hil.plant.effects), which `rover_hil.plant.build.model_rover_effects` reads.
_MODEL_KEYS = ("format", "version", "parameters", "options", "effects", "calibration",
               "rover_effects")
_EFFECT_KEYS = ("name", "value", "parameter", "unit")
_PARAMETER_KEYS = ("name", "description", "soil", "wheel")


def _points(mask: np.ndarray) -> str:
    count = int(mask.sum())
    return f"at {count} of {mask.size} point{'s' if mask.size != 1 else ''}"


def _span(values: np.ndarray) -> str:
    low, high = float(np.min(values)), float(np.max(values))
    return f"{low:g}" if low == high else f"{low:g} to {high:g}"


def model_from_dict(data: dict, where: str = "model") -> WheelModel:
    """The model a ``model.json``'s content describes; every value is checked first
    (type, finite, range), and `ModelFileError` names the first one that is not."""
    if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{where}: not a rover-hil wheel model (no \"format\": "
                             f"\"{MODEL_FORMAT}\")")
    if type(data.get("version")) is not int or data["version"] != MODEL_FORMAT_VERSION:
        raise ModelFileError(f"{where}: model format version {checks.shown(data.get('version'))} "
                             f"is not supported (this rover-hil reads version "
                             f"{MODEL_FORMAT_VERSION})")
    _known_keys(data, _MODEL_KEYS, where)
    if "parameters" not in data:
        raise ModelFileError(f"{where}: malformed model file (no \"parameters\")")
    params = checks.table(data["parameters"], f"{where}: parameters", ModelFileError)
    _known_keys(params, _PARAMETER_KEYS, f"{where}: parameters")
    try:
        parameter_set = parameter_set_from_dict(params, where=where)
    except ParameterError as exc:
        raise ModelFileError(str(exc)) from None
    options = _checked_options(data.get("options", {}), where)
    effects = _checked_effects(data.get("effects", []), where)
    calibration = _checked_calibration(data.get("calibration"), f"{where}: calibration")
    try:
        return WheelModel(parameter_set, options, effects, calibration=calibration)
    except EffectError as exc:
        raise ModelFileError(f"{where}: {exc}") from None


def _known_keys(table: dict, known: tuple[str, ...], where: str) -> None:
    unknown = sorted(key if key.isidentifier() else checks.shown(key)
                     for key in map(str, set(table) - set(known)))
    if unknown:
        raise ModelFileError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                             f"known: {', '.join(known)}")


def _checked_options(given, where: str) -> ModelOptions:
    given = checks.table(given, f"{where}: options", ModelFileError)
    names = [f.name for f in fields(ModelOptions)]
    _known_keys(given, tuple(names), f"{where}: options")
    values = {}
    for name in names:
        if name not in given:
            continue
        label = f"{where}: options.{name}"
        if name == "vertical_balance":
            values[name] = checks.flag(given[name], label, ModelFileError)
        else:
            values[name] = checks.text(given[name], label, ModelFileError,
                                       choices=_OPTION_CHOICES[name])
    return ModelOptions(**values)


def _checked_effects(given, where: str) -> tuple[tuple[str, float], ...]:
    if not isinstance(given, list):
        raise ModelFileError(f"{where}: effects must be a list, got {checks.shown(given)}")
    effects = []
    for i, entry in enumerate(given):
        label = f"{where}: effects[{i}]"
        entry = checks.table(entry, label, ModelFileError)
        _known_keys(entry, _EFFECT_KEYS, label)
        if "name" not in entry or "value" not in entry:
            raise ModelFileError(f"{label} needs a name and a value")
        name = checks.text(entry["name"], f"{label}.name", ModelFileError)
        effects.append((name, checks.number(entry["value"], f"{label}.value", ModelFileError)))
    return tuple(effects)


def _checked_calibration(record, where: str) -> dict | None:
    """A calibration record (``calibration_record`` of the discrepancy workflow) with its
    prior's names, values and covariance consistent and finite; None stays None."""
    if record is None:
        return None
    record = checks.table(record, where, ModelFileError)
    if "parameters" in record:
        names = record["parameters"]
        if not isinstance(names, list):
            raise ModelFileError(f"{where}: parameters must be a list of names")
        for name in names:
            checks.text(name, f"{where}: a parameter name", ModelFileError)
        size = len(names)
        values = checks.numbers(record.get("internal_values"), f"{where}: internal_values",
                                ModelFileError, max_items=size)
        covariance = record.get("internal_covariance")
        if not isinstance(covariance, list) or len(covariance) != size:
            raise ModelFileError(f"{where}: internal_covariance must be {size} rows of "
                                 f"{size} numbers")
        for i, row in enumerate(covariance):
            row = checks.numbers(row, f"{where}: internal_covariance[{i}]", ModelFileError,
                                 max_items=size)
            if len(row) != size:
                raise ModelFileError(f"{where}: internal_covariance must be {size} rows of "
                                     f"{size} numbers")
        if len(values) != size:
            raise ModelFileError(f"{where}: internal_values must hold {size} numbers, one per "
                                 "parameter")
    estimates = record.get("effect_estimates", {})
    for name, joint in checks.table(estimates, f"{where}: effect_estimates",
                                    ModelFileError).items():
        _checked_calibration(checks.table(joint, f"{where}: effect_estimates.{name}",
                                          ModelFileError),
                             f"{where}: effect_estimates.{name}")
    return record


def load_model(path) -> WheelModel:
    """Read a ``model.json``; raises :class:`ModelFileError` with one clear sentence."""
    text = checks.read_text(path, ModelFileError, "model file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise ModelFileError(f"{path}: not a model file (its JSON nests too deeply)") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise ModelFileError(f"{path}: not a model file ({exc})") from None
    return model_from_dict(data, where=str(path))


def evaluate_many(models: list[WheelModel], slip, load_N) -> list[WheelSoilResult]:
    """``model.evaluate(slip, load_N)`` for each of ``models`` (one set of options), in one
    kernel call: a finite-difference Jacobian evaluates a model and its few perturbed
    copies on the same points, and the kernel call's fixed cost then counts once."""
    if len({m.options for m in models}) > 1:
        raise ValueError("evaluate_many: the models' options differ")
    slip, load_N = np.asarray(slip, dtype=float), np.asarray(load_N, dtype=float)
    points = np.broadcast_shapes(slip.shape, load_N.shape)
    per_model = (len(models),) + (1,) * len(points)
    inputs = [m.kernel_inputs() for m in models]
    columns = {k: np.reshape([i[k] for i in inputs], per_model) for k in inputs[0]}
    result = evaluate_arrays(models[0].options, slip=slip[None], load_N=load_N[None], **columns)
    names = [f.name for f in fields(WheelSoilResult)]
    return [m.read(WheelSoilResult(**{n: getattr(result, n)[i] for n in names}))
            for i, m in enumerate(models)]
