"""Plausibility checks on measurements, before anything is fitted.

Each check either refuses the data (`DataError`, one sentence naming the problem and the
fix) or returns a warning that the workflow carries into ``summary.json`` and the report
(``messages``). Which is which, and why, is in ``docs/data-checks.md``; the thresholds are
named here, each with where it comes from.

`check_loaded` runs when a file is read (it needs the file's own columns);
`check_against_model` when the workflow starts (it needs the wheel and the number of
free parameters).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import DataError

if TYPE_CHECKING:  # pragma: no cover
    from rover_hil.wheel.model import WheelModel

    from .dataset import Dataset

# A column with 2..MAX_GROUPS distinct values is a candidate grouping (wheel, β, trial).
MAX_GROUPS = 8
# Groups differ when an F-test of a group offset, on top of a common smooth in slip and
# load (a level per slip band of about 6 points, at most 10 bands, plus slip, log load
# and slip·log load), gives p below this. A heuristic: on the CMU data it separates β
# (p ~ 1e-50 on one wheel) and the two wheels at β = 0 (p ~ 3e-4) from the trial number
# (p > 0.2); a smaller value lets stronger mixing through, as a warning.
MIXED_GROUP_P = 1e-3
_POINTS_PER_BIN = 6
_MAX_SLIP_BINS = 10
# Mean pressure of the load over the wheel's projected area (2r·b). Planetary-rover
# wheels and single-wheel test beds run at 1–50 kPa; outside 10 Pa–1 MPa the load or the
# wheel geometry is in the wrong unit (a load in kN or mN, a radius in mm).
PRESSURE_RANGE_PA = (10.0, 1e6)
# |drawbar pull| ≤ W·tan φ + c·A stays near W for any soil (CMU braking reaches 1.3 W);
# beyond FORCE_RATIO·W (or FORCE_RATIO·W·r for torque) a unit is wrong.
FORCE_RATIO = 5.0
_SHOWN_LINES = 4


def check_loaded(dataset: Dataset, mapped_columns, filtered_columns,
                 explicit_channels) -> list[str]:
    """Checks that need the file's own columns, on the selected rows: repeated rows
    (refused), mapped channels left empty (refused if mapped with ``--columns``, else a
    warning) and mixed groups (refused when the groups' measurements differ, else a
    warning). Returns the warnings."""
    warnings = _duplicates(dataset)
    warnings += _empty_channels(dataset, explicit_channels)
    warnings += _mixed_groups(dataset, set(mapped_columns) | set(filtered_columns))
    return warnings


def check_against_model(dataset: Dataset, model: WheelModel,
                        held_out: Dataset | None = None) -> list[str]:
    """Checks that need the wheel: sinkage within the radius, a mean pressure in
    `PRESSURE_RANGE_PA`, forces and torques within `FORCE_RATIO` of the load (refused);
    loads beyond the starting soil's bearing capacity (a warning). Returns the warnings,
    the data's own first. (Enough values for the free parameters is checked where they are
    chosen, `baseline.prepare`.)"""
    warnings = list(dataset.warnings)
    for data in (dataset, held_out):
        if data is not None:
            warnings += _units(data, model)
    return warnings


def _at(data: Dataset, index: int) -> str:
    return f"{data.source}, line {data.line_numbers[index]}"


def _units(data: Dataset, model: WheelModel) -> list[str]:
    wheel = model.parameters.wheel
    radius, width = wheel.radius_m, wheel.width_m
    geometry = f"the wheel (r = {radius * 1e3:g} mm, b = {width * 1e3:g} mm)"
    sinkage = data.channels.get("sinkage_m")
    if sinkage is not None:
        deep = np.flatnonzero(np.abs(np.nan_to_num(sinkage)) > radius)
        if deep.size:
            i = deep[0]
            hint = (" It looks like mm: map it with sinkage_m=COLUMN/1000."
                    if abs(sinkage[i]) / 1000.0 <= radius else "")
            raise DataError(f"{_at(data, i)}: sinkage {sinkage[i]:g} m is beyond the radius "
                            f"of {geometry}.{hint}")
    with np.errstate(over="ignore"):
        pressure = data.load_N / (2.0 * radius * width)
    low, high = PRESSURE_RANGE_PA
    odd = np.flatnonzero((pressure < low) | (pressure > high))
    if odd.size:
        i = odd[0]
        raise DataError(
            f"{_at(data, i)}: a load of {data.load_N[i]:g} N on {geometry} is a mean "
            f"pressure of {pressure[i]:.3g} Pa, far outside the {low:g} Pa–{high:g} Pa of "
            f"wheels on soil: check the load's unit (N) and --wheel-radius/--wheel-width (m)")
    for channel, scale, unit in (("drawbar_pull_N", 1.0, "N"), ("torque_Nm", radius, "N·m")):
        values = data.channels.get(channel)
        if values is None:
            continue
        big = np.flatnonzero(np.abs(np.nan_to_num(values)) > FORCE_RATIO * data.load_N * scale)
        if big.size:
            i = big[0]
            what = "its load" if scale == 1.0 else "its load times the wheel radius"
            raise DataError(f"{_at(data, i)}: {channel} {values[i]:g} {unit} is more than "
                            f"{FORCE_RATIO:g} times {what}: check its unit")
    capacity = model.bearing_capacity_N()
    heavy = data.load_N > capacity
    if heavy.any():
        return [f"{int(heavy.sum())} of {data.n_points} points of {data.source} carry more "
                f"load (up to {data.load_N.max():.4g} N) than the starting soil holds under "
                f"{geometry} ({capacity:.4g} N, sunk to the axle); the model has no answer "
                f"there unless the calibration stiffens the soil: check the load's unit or "
                f"start from a stiffer soil (--params)"]
    return []


def _row_keys(dataset: Dataset, columns) -> list[tuple]:
    def cell(text: str):
        try:
            value = float(text)
        except ValueError:
            return text
        return value if math.isfinite(value) else text

    values = [dataset.columns[c] for c in columns]
    return [tuple(cell(v[i]) for v in values) for i in range(dataset.n_points)]


def _repeats(keys: list[tuple]) -> list[list[int]]:
    seen: dict[tuple, list[int]] = {}
    for i, key in enumerate(keys):
        seen.setdefault(key, []).append(i)
    return [rows for rows in seen.values() if len(rows) > 1]


def _lines(dataset: Dataset, rows) -> str:
    numbers = [str(dataset.line_numbers[i]) for i in rows[:_SHOWN_LINES]]
    if len(rows) > _SHOWN_LINES:
        return ", ".join(numbers) + ", ..."
    return ", ".join(numbers[:-1]) + " and " + numbers[-1]


def _duplicates(dataset: Dataset) -> list[str]:
    """Rows identical in every column are refused: a copy counts one measurement twice,
    halving its σ. Rows identical in the fitted fields but told apart by another column
    (a trial number) are two measurements: a warning says so."""
    if not dataset.columns:
        return []
    copies = _repeats(_row_keys(dataset, sorted(dataset.columns)))
    if copies:
        extra = sum(len(rows) - 1 for rows in copies) - (len(copies[0]) - 1)
        more = f" (and {extra} more repeated row{'s' if extra != 1 else ''})" if extra else ""
        raise DataError(
            f"{dataset.source}: lines {_lines(dataset, copies[0])} are the same row{more}: "
            "a repeated row counts one measurement twice and halves its σ; remove the "
            "copies, or add a column (such as a trial number) that tells repeat "
            "measurements apart")
    fields = np.column_stack([dataset.slip, dataset.load_N,
                              *(np.nan_to_num(dataset.channels[c], nan=np.inf)
                                for c in sorted(dataset.channels))])
    same = _repeats([tuple(row) for row in fields])
    if not same:
        return []
    count = sum(len(rows) - 1 for rows in same)
    return [f"{count} row{'s' if count != 1 else ''} of {dataset.source} repeat another's "
            f"slip, load and readings exactly (lines {_lines(dataset, same[0])}), told apart "
            "only by other columns; each is counted as a measurement of its own"]


def _empty_channels(dataset: Dataset, explicit_channels) -> list[str]:
    warnings = []
    for channel, values in dataset.channels.items():
        if np.isfinite(values).any():
            continue
        if channel in explicit_channels:
            raise DataError(f"{dataset.source}: {channel}, mapped with --columns, is empty in "
                            "every selected row: drop it from --columns, or check the --where")
        warnings.append(f"the {channel} column of {dataset.source} is empty in every "
                        "selected row and is not fitted")
    return warnings


def _mixed_groups(dataset: Dataset, seen_columns) -> list[str]:
    warnings = []
    for column in sorted(set(dataset.columns) - set(seen_columns)):
        labels = np.asarray(dataset.columns[column]).astype(str)
        values, groups = np.unique(labels, return_inverse=True)
        if not 2 <= values.size <= min(MAX_GROUPS, dataset.n_points // 2):
            continue
        if not _groups_overlap(dataset.slip, groups):
            continue  # a setting that sets the slip (a carriage speed), not a second group
        shown = ", ".join(_sorted_values(values))
        tests = [(p, c) for c in dataset.measured_channels
                 if (p := _group_p_value(dataset, c, groups)) is not None]
        if tests and min(tests)[0] < MIXED_GROUP_P:
            p, channel = min(tests)
            raise DataError(
                f"{dataset.source}: column '{column}' has {values.size} values ({shown}) whose "
                f"{channel} differs between them (F-test p = {p:.2g}), and the selection "
                f"mixes them: keep one with --where {column}={_sorted_values(values)[0]}, or "
                f"map it as the experiment label (--columns experiment={column}) if they "
                "belong together")
        why = (f"their measurements do not differ beyond the noise (p ≥ {MIXED_GROUP_P:g})"
               if tests else "too few points to tell whether their measurements differ")
        warnings.append(
            f"column '{column}' of {dataset.source} has {values.size} values ({shown}) fitted "
            f"together; {why}; --where {column}=VALUE separates them")
    return warnings


def _sorted_values(values) -> list[str]:
    def key(text):
        try:
            return (0, float(text), text)
        except ValueError:
            return (1, 0.0, text)
    return sorted(values, key=key)


def _groups_overlap(slip: np.ndarray, groups: np.ndarray) -> bool:
    """Whether two groups of 3+ points share at least half the narrower one's slip span."""
    spans = [(slip[groups == g].min(), slip[groups == g].max())
             for g in np.unique(groups) if np.sum(groups == g) >= 3]
    for i, (lo_a, hi_a) in enumerate(spans):
        for lo_b, hi_b in spans[i + 1:]:
            narrower = min(hi_a - lo_a, hi_b - lo_b)
            shared = min(hi_a, hi_b) - max(lo_a, lo_b)
            if narrower > 0 and shared >= 0.5 * narrower:
                return True
    return False


def _group_p_value(dataset: Dataset, channel: str, groups: np.ndarray) -> float | None:
    """p of a group offset on top of a common smooth (see `MIXED_GROUP_P`), or None when
    there are too few points to test it."""
    from scipy import stats

    keep = np.isfinite(dataset.channels[channel])
    y, s, g = dataset.channels[channel][keep], dataset.slip[keep], groups[keep]
    labels = np.unique(g)
    if labels.size < 2:
        return None
    with np.errstate(all="ignore"):  # values too large to square are refused later
        y = (y - np.mean(y)) / (np.std(y) or 1.0)
        w = np.log(dataset.load_N[keep])
        w = (w - np.mean(w)) / (np.std(w) or 1.0)
        bins = int(np.clip(y.size // _POINTS_PER_BIN, 2, _MAX_SLIP_BINS))
        edges = np.quantile(s, np.linspace(0.0, 1.0, bins + 1)[1:-1])
        band = np.digitize(s, edges)
        common = np.column_stack([*((band == b).astype(float) for b in np.unique(band)),
                                  s, w, w * s])
        full = np.column_stack([common, *((g == label).astype(float) for label in labels[1:])])
        if not (np.all(np.isfinite(full)) and np.all(np.isfinite(y))):
            return None
        try:
            p_common, p_full = np.linalg.matrix_rank(common), np.linalg.matrix_rank(full)
            dof = y.size - p_full
            if dof < 2 or p_full == p_common:
                return None
            rss = [float(np.sum((y - x @ np.linalg.lstsq(x, y, rcond=None)[0]) ** 2))
                   for x in (common, full)]
        except np.linalg.LinAlgError:
            return None
    if rss[1] <= 1e-12 * max(rss[0], 1e-300):
        return 0.0 if rss[0] > 0 else None
    f = ((rss[0] - rss[1]) / (p_full - p_common)) / (rss[1] / dof)
    return float(stats.f.sf(f, p_full - p_common, dof))


__all__ = ["FORCE_RATIO", "MAX_GROUPS", "MIXED_GROUP_P", "PRESSURE_RANGE_PA",
           "check_against_model", "check_loaded"]
