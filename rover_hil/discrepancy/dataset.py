"""Steady-state single-wheel measurements: reading, mapping and selecting them.

A dataset has one row per measured point: ``slip``, ``load_N`` and one or more measured
channels (:data:`CHANNELS`), with an optional ``experiment`` label (points measured
together). Files that use other names or units are mapped with
:func:`parse_column_mapping`; rows are selected with :func:`parse_row_filter`.

A channel left empty in a row is "not measured there" and is skipped by the fit; an empty
slip or load is an error. What is implausible (repeated rows, a channel empty throughout,
groups mixed in one selection, values in the wrong unit) is refused or warned about by
`rover_hil.discrepancy.plausibility` (see docs/data-checks.md).
"""

from __future__ import annotations

import csv
import math
import operator
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import DataError
from .plausibility import check_loaded

CHANNELS = ("drawbar_pull_N", "torque_Nm", "sinkage_m")
CHANNEL_UNITS = {"drawbar_pull_N": "N", "torque_Nm": "N·m", "sinkage_m": "m"}
INPUTS = ("slip", "load_N")
TARGETS = (*INPUTS, *CHANNELS, "experiment")
MAX_FILE_BYTES = 100_000_000
# No single-wheel test reads a slip, load, force, torque or sinkage beyond this in SI
# units; the wheel-specific checks (`plausibility.check_against_model`) are tighter.
MAX_MAGNITUDE = 1e9

_MAPPING_RE = re.compile(
    r"^\s*(?P<target>[A-Za-z_][\w]*)\s*=\s*(?P<source>[^*/]+?)\s*"
    r"(?:(?P<op>[*/])\s*(?P<factor>[^*/\s]+))?\s*$"
)
_FILTER_RE = re.compile(r"^\s*(?P<column>[^=!<>]+?)\s*(?P<op>==|!=|<=|>=|=|<|>)\s*(?P<value>.*?)\s*$")
_COMPARE = {
    "=": operator.eq, "==": operator.eq, "!=": operator.ne,
    "<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge,
}


@dataclass(frozen=True)
class ColumnSource:
    """Where a dataset field comes from: a file column times a unit factor."""

    column: str
    factor: float = 1.0

    def describe(self) -> str:
        return self.column if self.factor == 1.0 else f"{self.column}*{self.factor:g}"


def parse_column_mapping(text: str) -> dict[str, ColumnSource]:
    """``TARGET=COLUMN[*FACTOR|/DIVISOR]``, comma-separated.

    TARGET is one of :data:`TARGETS`; the factor converts the file's unit to SI, e.g.
    ``sinkage_m=sinkage_mm*0.001`` or ``sinkage_m=sinkage_mm/1000``."""
    mapping: dict[str, ColumnSource] = {}
    for item in (part for part in text.split(",") if part.strip()):
        match = _MAPPING_RE.match(item)
        if not match:
            raise DataError(
                f"column mapping {item.strip()!r}: write TARGET=COLUMN, TARGET=COLUMN*FACTOR "
                "or TARGET=COLUMN/DIVISOR"
            )
        target = match["target"]
        if target not in TARGETS:
            raise DataError(
                f"column mapping {item.strip()!r}: unknown target '{target}'; "
                f"targets are {', '.join(TARGETS)}"
            )
        factor = 1.0
        if match["op"]:
            try:
                factor = float(match["factor"])
            except ValueError:
                raise DataError(
                    f"column mapping {item.strip()!r}: factor {match['factor']!r} is not a number"
                ) from None
            if match["op"] == "/":
                if factor == 0.0:
                    raise DataError(f"column mapping {item.strip()!r}: division by zero")
                factor = 1.0 / factor
            if not math.isfinite(factor) or factor == 0.0:
                raise DataError(f"column mapping {item.strip()!r}: factor must be finite, non-zero")
        if target == "experiment" and factor != 1.0:
            raise DataError("column mapping: 'experiment' is a label and takes no factor")
        mapping[target] = ColumnSource(match["source"], factor)
    return mapping


@dataclass(frozen=True)
class RowFilter:
    """``COLUMN=VALUE`` (also ``!=``, ``<``, ``<=``, ``>``, ``>=``) on a file column, or on
    a mapped field such as ``load_N`` when the file has no column of that name.

    Values compare as numbers when both sides are numbers, else as text."""

    column: str
    op: str
    value: str

    def describe(self) -> str:
        return f"{self.column}{self.op}{self.value}"

    def matches(self, values: np.ndarray) -> np.ndarray:
        compare = _COMPARE[self.op]
        target = _as_number(self.value)
        numbers = np.array([_as_number(v) for v in values], dtype=float)
        numeric = ~np.isnan(numbers)
        if self.op in ("=", "==", "!="):
            out = np.array([compare(str(v).strip(), self.value) for v in values], dtype=bool)
            if not math.isnan(target):
                close = np.isclose(numbers, target, rtol=1e-9, atol=1e-12) & numeric
                out = np.where(numeric, close if self.op != "!=" else ~close, out)
            return out
        if math.isnan(target):
            raise DataError(f"filter {self.describe()!r}: '{self.op}' needs a number on the right")
        return numeric & compare(np.where(numeric, numbers, 0.0), target)


def parse_row_filter(text: str) -> RowFilter:
    match = _FILTER_RE.match(text)
    if not match or not match["column"].strip():
        raise DataError(
            f"filter {text!r}: write COLUMN=VALUE (or !=, <, <=, >, >=), e.g. wheel=smooth"
        )
    return RowFilter(match["column"].strip(), match["op"], match["value"])


def _as_number(text) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return math.nan
    return value if math.isfinite(value) else math.nan


@dataclass(frozen=True)
class Dataset:
    slip: np.ndarray
    load_N: np.ndarray
    channels: dict[str, np.ndarray]
    experiment: np.ndarray | None = None
    # The file's own columns for these rows, as text, so that filters can use them.
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    line_numbers: np.ndarray | None = None
    source: str = "data"
    # What the plausibility checks found and let through (`plausibility.check_loaded`),
    # one sentence each; the workflow carries them into its report.
    warnings: tuple[str, ...] = ()

    @property
    def n_points(self) -> int:
        return int(self.slip.size)

    @property
    def measured_channels(self) -> tuple[str, ...]:
        return tuple(c for c in CHANNELS
                     if c in self.channels and np.any(np.isfinite(self.channels[c])))

    def n_values(self) -> int:
        return int(sum(np.isfinite(self.channels[c]).sum() for c in self.measured_channels))

    def subset(self, mask) -> Dataset:
        mask = np.asarray(mask)
        return replace(
            self,
            slip=self.slip[mask],
            load_N=self.load_N[mask],
            channels={k: v[mask] for k, v in self.channels.items()},
            experiment=None if self.experiment is None else self.experiment[mask],
            columns={k: v[mask] for k, v in self.columns.items()},
            line_numbers=None if self.line_numbers is None else self.line_numbers[mask],
        )

    def values_of(self, column: str) -> np.ndarray:
        """A file column's values, or a mapped field's (``load_N``, ``experiment``...)."""
        if column in self.columns:
            return self.columns[column]
        if column == "slip":
            return self.slip
        if column == "load_N":
            return self.load_N
        if column in self.channels:
            return self.channels[column]
        if column == "experiment" and self.experiment is not None:
            return self.experiment
        known = sorted(set(self.columns) | {"slip", "load_N", *self.channels})
        raise DataError(f"no column '{column}' in {self.source}; columns: {', '.join(known)}")

    def mask(self, filters) -> np.ndarray:
        keep = np.ones(self.n_points, dtype=bool)
        for row_filter in filters:
            keep &= row_filter.matches(self.values_of(row_filter.column))
        return keep

    def select(self, filters, what: str = "--where") -> Dataset:
        filters = list(filters)
        if not filters:
            return self
        keep = self.mask(filters)
        if not keep.any():
            hints = []
            for row_filter in filters:
                values = sorted({str(v) for v in self.values_of(row_filter.column)})
                shown = ", ".join(values[:8]) + (", ..." if len(values) > 8 else "")
                hints.append(f"'{row_filter.column}' has {shown}")
            raise DataError(
                f"no rows of {self.source} match {what} "
                f"{' '.join(f.describe() for f in filters)} ({'; '.join(hints)})"
            )
        return self.subset(keep)


def load_dataset(path, columns: dict[str, ColumnSource] | None = None,
                 where=()) -> Dataset:
    """Read a CSV of steady-state measurements; see the module docstring."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise DataError(f"{path}: larger than {MAX_FILE_BYTES // 1_000_000} MB; a "
                            "steady-state data set is a few thousand rows")
        with path.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            rows = [row for row in reader]
    except FileNotFoundError:
        raise DataError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DataError(f"{path}: cannot read it as CSV ({exc})") from None
    rows = [(number, row) for number, row in enumerate(rows, start=1)
            if any(cell.strip() for cell in row)]
    if not rows:
        raise DataError(f"{path}: the file is empty")
    header = [h.strip() for h in rows[0][1]]
    body = rows[1:]
    if not body:
        raise DataError(f"{path}: the file has a header but no data rows")
    if len(set(header)) != len(header):
        raise DataError(f"{path}: repeated column names in the header")
    for number, row in body:
        if len(row) != len(header):
            raise DataError(
                f"{path}, line {number}: {len(row)} fields where the header has {len(header)}"
            )
    raw = {name: np.array([row[i].strip() for _, row in body], dtype=object)
           for i, name in enumerate(header)}
    line_numbers = np.array([number for number, _ in body])

    mapping = {t: ColumnSource(t) for t in TARGETS if t in raw}
    mapping.update(columns or {})
    for target, src in mapping.items():
        if src.column not in raw:
            raise DataError(
                f"{path}: no column '{src.column}' (for {target}); columns are "
                f"{', '.join(header)}"
            )
    for needed in INPUTS:
        if needed not in mapping:
            raise DataError(
                f"{path}: no '{needed}' column; map one with --columns {needed}=COLUMN"
            )
    present = [c for c in CHANNELS if c in mapping]
    if not present:
        raise DataError(
            f"{path}: no measured channel; give at least one of {', '.join(CHANNELS)} "
            "(map with --columns, e.g. drawbar_pull_N=Fx_N)"
        )

    def numbers(target: str, required: bool) -> np.ndarray:
        src = mapping[target]
        out = np.empty(len(body))
        for i, text in enumerate(raw[src.column]):
            if text == "" and not required:
                out[i] = np.nan
                continue
            value = _as_number(text)
            if math.isnan(value) or not math.isfinite(value * src.factor):
                what = ("empty" if text == "" else f"{_shown(text)} is not a finite number"
                        + ("" if math.isnan(value) else f" once scaled by {src.factor:g}"))
                raise DataError(f"{path}, line {line_numbers[i]}, column '{src.column}': {what}")
            if abs(value * src.factor) > MAX_MAGNITUDE:
                raise DataError(f"{path}, line {line_numbers[i]}, column '{src.column}': "
                                f"{_shown(text)} is {target} {value * src.factor:g} in SI "
                                f"units, beyond the ±{MAX_MAGNITUDE:g} of any wheel test")
            out[i] = value * src.factor
        return out

    dataset = Dataset(
        slip=numbers("slip", True),
        load_N=numbers("load_N", True),
        channels={c: numbers(c, False) for c in present},
        experiment=(raw[mapping["experiment"].column].astype(str)
                    if "experiment" in mapping else None),
        columns=raw,
        line_numbers=line_numbers,
        source=str(path),
    )
    filters = [f if isinstance(f, RowFilter) else parse_row_filter(f) for f in where]
    dataset = dataset.select(filters)
    _check_ranges(dataset)
    warnings = check_loaded(dataset, {src.column for src in mapping.values()},
                            {f.column for f in filters}, set(columns or {}) & set(CHANNELS))
    return replace(dataset, warnings=tuple(warnings))


def _shown(text: str) -> str:
    return repr(text) if len(text) <= 40 else repr(text[:37]) + "..."


def _check_ranges(dataset: Dataset) -> None:
    bad_slip = np.flatnonzero(np.abs(dataset.slip) > 1.0)
    if bad_slip.size:
        line = dataset.line_numbers[bad_slip[0]]
        raise DataError(f"{dataset.source}, line {line}: slip {dataset.slip[bad_slip[0]]:g} "
                        "lies outside [-1, 1] (is it in percent? map it with slip=COLUMN/100)")
    bad_load = np.flatnonzero(dataset.load_N <= 0.0)
    if bad_load.size:
        line = dataset.line_numbers[bad_load[0]]
        raise DataError(f"{dataset.source}, line {line}: load {dataset.load_N[bad_load[0]]:g} N "
                        "must be positive")
    if dataset.n_values() == 0:
        raise DataError(f"{dataset.source}: every measured channel is empty in the selected rows")


def from_arrays(slip, load_N, source: str = "arrays", experiment=None, **channels) -> Dataset:
    """A dataset built in memory (synthetic data, tests)."""
    slip = np.asarray(slip, dtype=float)
    load = np.broadcast_to(np.asarray(load_N, dtype=float), slip.shape).copy()
    chans = {k: np.asarray(v, dtype=float).copy() for k, v in channels.items() if v is not None}
    unknown = set(chans) - set(CHANNELS)
    if unknown:
        raise DataError(f"unknown channel(s) {', '.join(sorted(unknown))}")
    dataset = Dataset(
        slip=slip, load_N=load, channels=chans,
        experiment=None if experiment is None else np.asarray(experiment).astype(str),
        line_numbers=np.arange(2, slip.size + 2), source=source,
    )
    _check_ranges(dataset)
    return dataset
