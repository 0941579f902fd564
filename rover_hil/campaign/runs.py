"""A campaign's runs, each a pure function of its resolved parameters.

`plan` applies every point of a campaign (and each replicate) to its base scenario: the
terrain, duration, controller and its settings, the soil over the paper's dry sand, the
faults. What results is a `RunSpec`, whose ``key`` is a hash of those resolved
parameters and the package version (so a changed base file, or another release, is
another run) and whose ``seed`` (the boards' sensor noise and fault draws) derives from
the campaign seed and the key. The link is not part of the key: in lockstep a run gives
the same ground truth bit for bit in process, over a pty or over CAN.
"""

from __future__ import annotations

import hashlib
import json
import shlex
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from rover_hil import __version__
from rover_hil.fault_catalog import FaultError, check_link, parse_fault
from rover_hil.host.control import make_controller
from rover_hil.outputs import write_atomically
from rover_hil.plant.terrain import TerrainError, terrain_from_spec
from rover_hil.scenarios import ScenarioError, builtin_names, load_scenario
from rover_hil.scenarios.toml_text import toml_text
from rover_hil.wheel.errors import ParameterError
from rover_hil.wheel.model import WheelModel
from rover_hil.wheel.parameters import parameter_set_from_dict

from .axes import CampaignError, shown_value
from .spec import Campaign

KEY_CHARS = 16


@dataclass(frozen=True)
class RunSpec:
    key: str
    seed: int
    point: tuple[tuple[str, object], ...]  # axis → value as the table shows it
    replicate: int
    resolved: dict  # terrain, duration_s, controller, settings, soil, faults, replicate
    # (and effects, when the base scenario has rover effects)

    @property
    def controller(self) -> str:
        return self.resolved["controller"]

    @property
    def settings(self) -> dict:
        return self.resolved["settings"]

    def scenario_toml(self) -> str:
        """The run as a scenario file: terrain, duration, the base's rover effects and the
        faults (`load_scenario` reads it)."""
        return toml_text({"name": f"run-{self.key}", "duration_s": self.resolved["duration_s"],
                          "seed": self.seed, "terrain": self.resolved["terrain"],
                          **({"effects": self.resolved["effects"]}
                             if "effects" in self.resolved else {}),
                          "faults": self.resolved["faults"]})

    def model_json(self) -> str | None:
        """The plant's wheel model (``emulate --model``) when the run sets soil values."""
        soil = self.resolved["soil"]
        if not soil:
            return None
        parameters = parameter_set_from_dict({"soil": soil, "name": "campaign-soil",
                                              "description": "campaign soil"})
        return WheelModel(parameters=parameters).to_json() + "\n"

    def write_inputs(self, folder: Path) -> tuple[Path, Path | None]:
        """scenario.toml (and soil.json) in ``folder``: what both the harness and the
        replay command run."""
        scenario = write_atomically(folder / "scenario.toml", self.scenario_toml(), "scenario")
        model_text = self.model_json()
        model = None
        if model_text is not None:
            model = write_atomically(folder / "soil.json", model_text, "model file")
        return scenario, model

    def replay_command(self, folder: Path, link: str) -> str:
        """One shell line that runs this run alone over a pty (or CAN), with ``emulate``
        and ``drive``, from the inputs `write_inputs` left in ``folder``: its truth.csv is
        the campaign run's, bit for bit."""
        f = shlex.quote(str(folder))
        model = f" --model {f}/soil.json" if self.resolved["soil"] else ""
        where = "--link can" if link == "can" else "--pty"
        sets = "".join(f" --set {shlex.quote(f'{k}={_setting_text(v)}')}"
                       for k, v in sorted(self.settings.items()))
        return (f"rm -f {f}/ready.json; rover-hil emulate {where} --lockstep --no-pace "
                f"--scenario {f}/scenario.toml --seed {self.seed}{model} --truth-log "
                f"{f}/truth.csv --ready-file {f}/ready.json --force & rover-hil drive "
                f"--ready-file {f}/ready.json --scenario {f}/scenario.toml --controller "
                f"{self.controller}{sets} --log {f}/link.csv --force; kill $!; wait $!")


def _setting_text(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def run_key(resolved: dict) -> str:
    text = json.dumps({"run": resolved, "version": __version__}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_CHARS]


def run_seed(campaign_seed: int, key: str) -> int:
    """The boards' seed of run ``key``: 31 bits of a hash of the campaign seed and the key."""
    digest = hashlib.sha256(f"{campaign_seed}:{key}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFF_FFFF


def plan(campaign: Campaign, link: str) -> list[RunSpec]:
    """Every distinct run of ``campaign`` (two points that resolve alike are one run), in
    the campaign's order; `CampaignError` for a point that cannot run on ``link``."""
    link_kind = "can" if link == "can" else "serial"
    runs: dict[str, RunSpec] = {}
    for index, point in enumerate(campaign.points()):
        where = f"{campaign.where}: run {index + 1} ({_describe(point)})"
        base = _resolved_point(campaign, point, link_kind, where)
        for replicate in range(campaign.replicates):
            resolved = {**base, "replicate": replicate}
            key = run_key(resolved)
            if key not in runs:
                shown = tuple((name, shown_value(name, value)) for name, value in point.items())
                runs[key] = RunSpec(key, run_seed(campaign.seed, key), shown, replicate, resolved)
    return list(runs.values())


def _describe(point: dict) -> str:
    return ", ".join(f"{k} = {shown_value(k, v)}" for k, v in point.items()) or "the base"


def _resolved_point(campaign: Campaign, point: dict, link_kind: str, where: str) -> dict:
    scenario = _scenario(point.get("scenario", campaign.base), str(campaign.folder))
    terrain = dict(scenario.terrain)
    if "slope_deg" in point:
        terrain = terrain if terrain["kind"] == "slope" else {"kind": "slope"}
        terrain["angle_deg"] = point["slope_deg"]
    for name, value in point.items():
        if name.startswith("terrain."):
            terrain[name.partition(".")[2]] = value
    _check_terrain(tuple(sorted(terrain.items(), key=str)), where)
    controller = point.get("controller", campaign.controller)
    settings = dict(getattr(scenario, controller, {}) or {}) if controller in ("speed", "slip") \
        else {}
    settings.update({name.partition(".")[2]: value for name, value in point.items()
                     if name.partition(".")[0] == controller})
    _check_controller(controller, tuple(sorted(settings.items())), where)
    soil = {name.partition(".")[2]: value for name, value in point.items()
            if name.startswith("soil.")}
    if soil:
        try:
            parameter_set_from_dict({"soil": soil}, where)
        except ParameterError as exc:
            raise CampaignError(str(exc)) from None
    faults = [*scenario.faults, *(_fault(text) for text in point.get("fault", ()))]
    for spec in faults:
        try:
            check_link(spec, link_kind)
        except FaultError as exc:
            raise CampaignError(f"{where}: {exc}") from None
    duration = point.get("duration_s", campaign.duration_s or scenario.duration_s)
    resolved = {"terrain": terrain, "duration_s": float(duration), "controller": controller,
                "settings": settings, "soil": soil, "faults": [_fault_table(s) for s in faults]}
    effects = {name: list(values) for name, values in getattr(scenario, "rover_effects", ())}
    if effects:  # the base scenario's [effects] (rover effects the plant runs)
        resolved["effects"] = effects
    return resolved


@cache
def _scenario(name: str, folder: str):
    """A base scenario: a built-in name, or a file relative to the campaign's folder."""
    path = name if name in builtin_names() or Path(name).is_absolute() else str(Path(folder) / name)
    try:
        return load_scenario(path)
    except ScenarioError as exc:
        raise CampaignError(f"base scenario {name!r}: {exc}") from None


def _check_terrain(items: tuple, where: str) -> None:
    if (problem := _terrain_problem(items)) is not None:
        raise CampaignError(f"{where}: {problem}")


def _check_controller(name: str, settings: tuple, where: str) -> None:
    if (problem := _controller_problem(name, settings)) is not None:
        raise CampaignError(f"{where}: {problem}")


@cache
def _terrain_problem(items: tuple) -> str | None:
    try:
        terrain_from_spec(dict(items))
    except (TerrainError, TypeError) as exc:
        return str(exc)
    return None


@cache
def _controller_problem(name: str, settings: tuple) -> str | None:
    try:
        make_controller(name, dict(settings))
    except ValueError as exc:
        return str(exc)
    return None


@cache
def _fault(text: str):
    return parse_fault(text)  # checked with the campaign file already


def _fault_table(spec) -> dict:
    """A `FaultSpec` as a scenario's ``[[faults]]`` entry, every number exact."""
    table = {"kind": spec.kind, **dict(spec.params), "start_s": spec.start_s}
    if spec.duration_s is not None:
        table["duration_s"] = spec.duration_s
    return table


__all__ = ["KEY_CHARS", "RunSpec", "plan", "run_key", "run_seed"]
