"""A campaign file: a base scenario, the axes to vary, how to sample them, the criteria.

::

    [campaign]
    name = "slope-soil"
    base = "fig12"                 # a built-in scenario or a TOML file (relative to this one)
    seed = 7                       # the campaign seed: every run's seed derives from it
    sampling = "grid"              # grid (every combination) | random (samples draws) | list
    samples = 100                  # random only
    replicates = 2                 # each point this many times, each with its own seed
    controller = "slip"            # when no controller axis
    duration_s = 6.0               # optional: overrides the base scenario's
    criteria = ["max_slip < 0.9", "distance_m > 1.5", "watchdog_trips == 0"]

    [axes]                         # grid and random
    slope_deg = {start = 0.0, stop = 8.0, step = 2.0}   # grid: stop included
    "soil.kphi_N_m_n2" = [2.0e5, 4.58e5]               # a list: those values
    controller = ["speed", "slip"]
    fault = ["none", "encoder_stuck:wheel=fl@1"]

    [[runs]]                       # list: one table per point
    slope_deg = 3.0

In random sampling a ``{low = A, high = B}`` table draws uniformly from [A, B] and a list
draws one of its values. The axes are `rover_hil.campaign.axes.AXES`; every value is
checked here, so that a bad one is one sentence before any run starts.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rover_hil import checks

from .axes import CampaignError, check_axis_name, check_axis_value
from .criteria import Criterion, parse_criterion

SAMPLINGS = ("grid", "random", "list")
MAX_RUNS = 10_000_000
_CAMPAIGN_KEYS = ("name", "base", "seed", "sampling", "samples", "replicates", "controller",
                  "duration_s", "criteria", "description")


@dataclass(frozen=True)
class Axis:
    name: str
    values: tuple = ()  # a list, or a grid range's values
    low: float | None = None  # random: a uniform range
    high: float | None = None


@dataclass(frozen=True)
class Campaign:
    name: str
    where: str  # the file, for messages
    folder: Path  # relative scenario paths start here
    base: str
    seed: int
    sampling: str
    axes: tuple[Axis, ...]
    points_given: tuple[dict, ...]  # list sampling
    samples: int
    replicates: int
    controller: str
    duration_s: float | None
    criteria: tuple[Criterion, ...]
    description: str = ""

    @property
    def axis_names(self) -> tuple[str, ...]:
        if self.sampling == "list":
            return tuple(dict.fromkeys(k for point in self.points_given for k in point))
        return tuple(axis.name for axis in self.axes)

    def points(self) -> list[dict]:
        """Every point (axis name → value), before replicates, in a fixed order."""
        if self.sampling == "list":
            return [dict(point) for point in self.points_given]
        if self.sampling == "grid":
            names = [axis.name for axis in self.axes]
            return [dict(zip(names, combo, strict=True))
                    for combo in itertools.product(*(axis.values for axis in self.axes))]
        generator = np.random.default_rng(np.random.SeedSequence([self.seed, 0xCA4]))
        points = []
        for _ in range(self.samples):
            point = {}
            for axis in self.axes:
                if axis.values:
                    point[axis.name] = axis.values[int(generator.integers(len(axis.values)))]
                else:
                    point[axis.name] = float(generator.uniform(axis.low, axis.high))
            points.append(point)
        return points


def load_campaign(path) -> Campaign:
    """The campaign file at ``path``, every value checked; `CampaignError` otherwise."""
    path = Path(path)
    data = checks.read_toml(path, CampaignError, "campaign file")
    return campaign_from_dict(data, str(path), path.resolve().parent)


def campaign_from_dict(data: dict, where: str, folder: Path) -> Campaign:
    unknown = sorted(set(data) - {"campaign", "axes", "runs"})
    if unknown:
        raise CampaignError(f"{where}: unknown table(s) {', '.join(unknown)}; a campaign file "
                            "has [campaign], [axes] and [[runs]]")
    head = checks.table(data.get("campaign", {}), f"{where}: [campaign]", CampaignError)
    extra = sorted(set(head) - set(_CAMPAIGN_KEYS))
    if extra:
        raise CampaignError(f"{where}: [campaign] does not take {', '.join(extra)}; it takes "
                            f"{', '.join(_CAMPAIGN_KEYS)}")
    sampling = checks.text(head.get("sampling", "grid"), f"{where}: campaign.sampling",
                           CampaignError, choices=SAMPLINGS)
    criteria = head.get("criteria", [])
    if not isinstance(criteria, list) or not all(isinstance(c, str) for c in criteria):
        raise CampaignError(f"{where}: campaign.criteria must be a list of texts such as "
                            "\"max_slip < 0.9\"")
    duration = head.get("duration_s")
    campaign = Campaign(
        name=checks.text(head.get("name", Path(where).stem), f"{where}: campaign.name",
                         CampaignError),
        description=checks.text(head.get("description", ""), f"{where}: campaign.description",
                                CampaignError, max_chars=10_000),
        where=where, folder=folder,
        base=checks.text(head.get("base", "fig12"), f"{where}: campaign.base", CampaignError),
        seed=checks.integer(head.get("seed", 0), f"{where}: campaign.seed", CampaignError,
                            low=0, high=2**63 - 1),
        sampling=sampling,
        axes=_axes(data.get("axes", {}), sampling, where),
        points_given=_points(data.get("runs"), sampling, where),
        samples=_samples(head, sampling, where),
        replicates=checks.integer(head.get("replicates", 1), f"{where}: campaign.replicates",
                                  CampaignError, low=1, high=100_000),
        controller=check_axis_value("controller", head.get("controller", "slip"),
                                    f"{where}: campaign.controller"),
        duration_s=None if duration is None else check_axis_value(
            "duration_s", duration, f"{where}: campaign.duration_s"),
        criteria=tuple(parse_criterion(text, f"{where}: criterion") for text in criteria),
    )
    count = campaign.replicates * (len(campaign.points_given) if sampling == "list" else
                                   campaign.samples if sampling == "random" else
                                   math.prod(len(axis.values) for axis in campaign.axes))
    if count > MAX_RUNS:
        raise CampaignError(f"{where}: {count} runs, more than {MAX_RUNS}")
    return campaign


def _samples(head: dict, sampling: str, where: str) -> int:
    if sampling != "random":
        if "samples" in head:
            raise CampaignError(f"{where}: campaign.samples is for sampling = \"random\"")
        return 0
    if "samples" not in head:
        raise CampaignError(f"{where}: sampling = \"random\" needs campaign.samples (how many draws)")
    return checks.integer(head["samples"], f"{where}: campaign.samples", CampaignError,
                          low=1, high=MAX_RUNS)


def _points(runs, sampling: str, where: str) -> tuple[dict, ...]:
    if sampling != "list":
        if runs is not None:
            raise CampaignError(f"{where}: [[runs]] tables are for sampling = \"list\"")
        return ()
    if not isinstance(runs, list) or not runs:
        raise CampaignError(f"{where}: sampling = \"list\" needs at least one [[runs]] table")
    points = []
    for index, point in enumerate(runs):
        name = f"{where}: [[runs]] entry {index + 1}"
        checks.table(point, name, CampaignError)
        points.append({check_axis_name(key, name): check_axis_value(key, value, f"{name}: {key}")
                       for key, value in point.items()})
    return tuple(points)


def _axes(table, sampling: str, where: str) -> tuple[Axis, ...]:
    table = checks.table(table, f"{where}: [axes]", CampaignError)
    if sampling == "list":
        if table:
            raise CampaignError(f"{where}: sampling = \"list\" takes [[runs]] tables, not [axes]")
        return ()
    axes = []
    for name, given in table.items():
        check_axis_name(name, f"{where}: [axes]")
        axes.append(_axis(name, given, sampling, f"{where}: axis {name}"))
    return tuple(axes)


def _axis(name: str, given, sampling: str, where: str) -> Axis:
    if isinstance(given, list):
        if not given:
            raise CampaignError(f"{where}: the list of values is empty")
        return Axis(name, tuple(check_axis_value(name, v, f"{where}[{i}]")
                                for i, v in enumerate(given)))
    if not isinstance(given, dict):
        raise CampaignError(f"{where}: give a list of values or a range table, not "
                            f"{checks.shown(given)}")
    keys = set(given)
    if sampling == "random":
        if keys != {"low", "high"}:
            raise CampaignError(f"{where}: a random range is {{low = A, high = B}}")
        low = checks.number(given["low"], f"{where}: low", CampaignError)
        high = checks.number(given["high"], f"{where}: high", CampaignError)
        if not low < high:
            raise CampaignError(f"{where}: the range low = {low:g}, high = {high:g} is empty "
                                "(low must be below high)")
        for end in (low, high):
            check_axis_value(name, end, where)
        return Axis(name, low=low, high=high)
    if keys != {"start", "stop", "step"}:
        raise CampaignError(f"{where}: a grid range is {{start = A, stop = B, step = C}} "
                            "(stop included)")
    start, stop, step = (checks.number(given[k], f"{where}: {k}", CampaignError)
                         for k in ("start", "stop", "step"))
    if step == 0 or (stop - start) / step < 0:
        raise CampaignError(f"{where}: the range start = {start:g}, stop = {stop:g}, step = "
                            f"{step:g} holds no value (step must be non-zero and point from "
                            "start to stop)")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_RUNS:
        raise CampaignError(f"{where}: the range holds {count} values (at most {MAX_RUNS})")
    values = tuple(round(start + step * i, 12) for i in range(count))
    return Axis(name, tuple(check_axis_value(name, v, where) for v in values))


__all__ = ["SAMPLINGS", "Axis", "Campaign", "load_campaign"]
