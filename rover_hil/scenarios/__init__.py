"""Scenarios: a terrain, a duration and the controllers' settings, in TOML.

The built-in ones (``fig12``, ``fig12-steep``, ``hump``) live beside this file and are
examples of the format; a user passes a path to their own. A scenario file::

    name = "my-run"
    duration_s = 12.0
    seed = 1                     # optional: the boards' sensor noise
    [terrain]
    kind = "slope"               # flat | slope | hump | piecewise
    angle_deg = 4.3              # slope: angle_deg, start_x_m
    start_x_m = 1.1              # hump: height_m, length_m, center_x_m, side
                                 # piecewise: x_m = [...], z_m = [...] (both tracks)
                                 #            or left_z_m / right_z_m
    [speed]                      # SpeedController keyword arguments
    target_omega_rad_s = 2.5
    [slip]                       # SlipController keyword arguments
    target_slip = 0.3
    [[faults]]                   # optional, repeatable: a fault the boards inject
    kind = "encoder_stuck"       # rover-hil faults lists the kinds and their parameters
    wheel = "fl"
    start_s = 4.0                # board time; optional, default 0
    duration_s = 2.0             # optional, default to the end of the run
    [effects]                    # optional: rover effects the plant runs (rover-hil effects)
    motor_friction = [0.2, 0.01] # NAME = VALUE or [VALUES], in the effect's parameter order
"""

from __future__ import annotations

import inspect
import sys
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

from rover_hil import checks
from rover_hil.fault_catalog import FaultError, fault_from_table
from rover_hil.plant import terrain as terrains
from rover_hil.plant.effects import RoverEffectError, checked

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class Scenario:
    name: str
    terrain: dict  # a terrain spec (rover_hil.plant.terrain)
    duration_s: float
    description: str = ""
    seed: int = 1
    speed: dict = field(default_factory=dict)
    slip: dict = field(default_factory=dict)
    source: str = ""
    # How another process names this scenario: the built-in name or an absolute path.
    source_arg: str = ""
    faults: tuple = ()  # rover_hil.fault_catalog.FaultSpec, from [[faults]]
    rover_effects: tuple = ()  # (name, values) from [effects] (rover_hil.plant.effects)


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir()
                  if p.name.endswith(".toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a TOML file."""
    builtin = resources.files(__name__).joinpath(f"{name_or_path}.toml")
    if builtin.is_file():
        scenario = scenario_from_toml(builtin.read_text(), f"built-in scenario {name_or_path}")
        return replace(scenario, source_arg=name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError(f"no scenario named {name_or_path!r} "
                            f"(built-in: {', '.join(builtin_names())}) and no such file")
    text = checks.read_text(path, ScenarioError, "scenario file")
    return replace(scenario_from_toml(text, str(path)), source_arg=str(path.resolve()))


def scenario_from_toml(text: str, where: str) -> Scenario:
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ScenarioError(f"{where}: not valid TOML ({exc})") from None
    unknown = sorted(set(data) - {"name", "description", "duration_s", "seed", "terrain",
                                  "speed", "slip", "faults", "effects"})
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {', '.join(unknown)}")
    duration, seed, name, description = _checked_header(data, where)
    spec = data.get("terrain", {"kind": "flat"})
    _check_controller_settings(where, data)
    return Scenario(
        name=name,
        description=description,
        terrain=_checked_terrain(spec, where),
        duration_s=float(duration),
        seed=seed,
        speed=dict(data.get("speed", {})),
        slip=dict(data.get("slip", {})),
        source=where,
        faults=_faults(data.get("faults", []), where),
        rover_effects=_effects(data.get("effects", {}), where),
    )


def resolve_terrain(text: str) -> dict:
    """The terrain spec of a command line's ``--terrain``: ``flat``, ``slope:…``, ``hump:…``,
    or the name or TOML file of a scenario, whose terrain it is. Raises ``TerrainError``."""
    try:
        return terrains.parse_terrain(text)
    except terrains.TerrainError as terrain_error:
        if text in builtin_names() or text.endswith(".toml"):
            try:
                return load_scenario(text).terrain
            except ScenarioError as exc:
                raise terrains.TerrainError(str(exc)) from None
        raise terrains.TerrainError(
            f"{terrain_error}, or a scenario ({', '.join(builtin_names())} or a .toml file)"
        ) from None


def _faults(tables, where: str) -> tuple:
    """The ``[[faults]]`` entries, each checked (`rover_hil.fault_catalog.fault_from_table`)."""
    if not isinstance(tables, list):
        raise ScenarioError(f"{where}: faults must be an array of tables ([[faults]])")
    try:
        return tuple(fault_from_table(table, f"{where}: [[faults]] entry {index + 1}")
                     for index, table in enumerate(tables))
    except FaultError as exc:
        raise ScenarioError(str(exc)) from None


def _effects(table, where: str) -> tuple:
    """The ``[effects]`` table: ``NAME = VALUE`` or ``NAME = [VALUES]``, each checked."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: effects must be a table ([effects])")
    try:
        return checked((name, value if isinstance(value, list) else (value,))
                       for name, value in table.items())
    except RoverEffectError as exc:
        raise ScenarioError(f"{where}: [effects]: {exc}") from None


def _checked_header(data: dict, where: str) -> tuple[float, int, str, str]:
    """duration_s, seed, name and description, each checked for type and range."""
    duration = checks.number(data.get("duration_s", 12.0), f"{where}: duration_s",
                             ScenarioError, low=0.0, low_open=True, high=3600.0, unit="s")
    seed = checks.integer(data.get("seed", 1), f"{where}: seed", ScenarioError, low=0,
                          high=2**63 - 1)
    name = checks.text(data.get("name", Path(where).stem), f"{where}: name", ScenarioError)
    description = checks.text(data.get("description", ""), f"{where}: description",
                              ScenarioError, max_chars=10_000)
    return duration, seed, name, description


def _checked_terrain(spec, where: str) -> dict:
    if not isinstance(spec, dict) or "kind" not in spec:
        raise ScenarioError(f"{where}: [terrain] needs a kind ({', '.join(terrains.KINDS)})")
    try:
        terrains.terrain_from_spec(spec)
    except terrains.TerrainError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    return dict(spec)


def _check_controller_settings(where: str, data: dict) -> None:
    from rover_hil.host.control import SlipController, SpeedController

    for section, cls in (("speed", SpeedController), ("slip", SlipController)):
        values = data.get(section, {})
        if not isinstance(values, dict):
            raise ScenarioError(f"{where}: [{section}] must be a table")
        allowed = set(inspect.signature(cls.__init__).parameters) - {"self", "estimator",
                                                                      "wheel_model", "motor"}
        extra = sorted(set(values) - allowed)
        if extra:
            raise ScenarioError(f"{where}: [{section}] does not take {', '.join(extra)}; "
                                f"it takes {', '.join(sorted(allowed))}")
        for key, value in values.items():
            checks.number(value, f"{where}: {section}.{key}", ScenarioError)
