"""What a plant process is built from: a terrain spec, a suspension, a step and a model.

The wheel model (``--model``) is a ``model.json`` written by ``rover-hil discrepancy
--out`` (`rover_hil.wheel.model.load_model`). The plant runs that model's parameter set,
model options and physical effects; its sensor offsets are the instrument's, not the
soil's, and are left out (``WheelModel.physical()``). Without one, the paper's dry sand.
"""

from __future__ import annotations

from rover_hil.wheel.effects import kernel_terms
from rover_hil.wheel.errors import ModelFileError, WheelModelError
from rover_hil.wheel.model import WheelModel, load_model

from .rover import Rover, RoverGeometry
from .terrain import terrain_from_spec


def load_plant_model(path) -> WheelModel:
    """The physical part of the wheel model in ``path``, checked for the plant; raises
    ``ModelFileError`` (one sentence) for a file the plant cannot run."""
    model = load_model(path).physical()
    if model.options.vertical_balance:
        raise ModelFileError(f"{path}: the model solves the vertical balance "
                             f"(vertical_balance), which the rover plant cannot run: it "
                             f"integrates the kinetic sinkage as a lag (Fig. 5)")
    try:
        kernel_terms(model.parameters, model.options, model.effects)
    except WheelModelError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    return model


def model_rover_effects(path) -> tuple:
    """The rover effects a ``model.json`` carries (``"rover_effects"``: a run log's
    discrepancy workflow writes them), checked; `ModelFileError` for ones it cannot run."""
    import json
    from pathlib import Path

    from .effects import checked

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        pairs = data.get("rover_effects", []) if isinstance(data, dict) else []
        return checked((entry["name"], tuple(entry["values"])) for entry in pairs)
    except (OSError, ValueError, TypeError, KeyError, RecursionError) as exc:
        raise ModelFileError(f"{path}: its rover_effects cannot be run ({exc})") from None


def describe_model(model: WheelModel | None, path=None) -> str:
    """One line naming a plant's wheel model: file, parameter set, effects."""
    if model is None:
        return "built-in wheel model (paper dry sand, no effects)"
    effects = ", ".join(f"{name}={value:.6g}" for name, value in model.effects) or "no effects"
    where = f"{path}: " if path is not None else ""
    return f"wheel model {where}{model.parameters.name}, {effects}"


def build_rover(terrain: dict, suspension: str = "bogie", dt_s: float = 1e-3,
                model: WheelModel | None = None, rover_effects=()) -> Rover:
    """The plant's rover on the terrain spec ``terrain``; ``model``'s physical part runs
    (None: the paper's dry sand), and the ``rover_effects`` (`rover_hil.plant.effects`).
    Raises `TerrainError`, `RoverEffectError` or `ValueError` with one sentence."""
    extra = {"rover_effects": tuple(rover_effects)}
    if model is not None:
        physical = model.physical()
        extra.update(parameters=physical.parameters, options=physical.options,
                     effects=physical.effects)
    return Rover(geometry=RoverGeometry(suspension=suspension), terrain=terrain_from_spec(terrain),
                 dt_s=dt_s, **extra)


__all__ = ["build_rover", "describe_model", "load_plant_model", "model_rover_effects"]
