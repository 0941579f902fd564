"""Measurement noise per channel, estimated from the data themselves.

Two estimators, both on model residuals so that the model's dependence on slip and load
is taken out:

- replicates ("pure error"): points measured at the same slip and load; the scatter of
  their residuals about the cluster mean is noise, whatever the model gets wrong, since a
  smooth model error is the same for every member of a cluster (Draper & Smith, Applied
  Regression Analysis, 3rd ed., §2.1, lack of fit and pure error);
- successive differences: residuals ordered by slip within a load group, σ² =
  Σ(e_{i+1} − e_i)²/(2m) (Rice 1984, Ann. Statist. 12:1215–1230), for data without
  replicates; a smooth misfit adds only its (small) second-order variation.

Replicates are used when they give at least :data:`MIN_PURE_ERROR_DOF` degrees of freedom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dataset import Dataset
from .thresholds import (
    LOAD_GROUP_GAP,  # relative gap between sorted loads that starts a new group
    MIN_PURE_ERROR_DOF,
    REPLICATE_LOAD_TOLERANCE,  # relative
    REPLICATE_SLIP_TOLERANCE,
)


@dataclass(frozen=True)
class NoiseEstimate:
    sigma: float
    dof: int
    method: str  # "replicates" | "differences" | "given"

    def to_dict(self, channel: str) -> dict:
        return {"channel": channel, "sigma": self.sigma, "dof": self.dof, "method": self.method}


def _split_by_gaps(values: np.ndarray, order: np.ndarray, gap, relative: bool) -> np.ndarray:
    labels = np.empty(values.size, dtype=int)
    label = 0
    previous = None
    for i in order:
        if previous is not None:
            step = values[i] - values[previous]
            limit = gap * abs(values[previous]) if relative else gap
            if step > limit:
                label += 1
        labels[i] = label
        previous = i
    return labels


def load_groups(load_N: np.ndarray) -> np.ndarray:
    """Loads that belong together: sorted loads split where they jump by > 10 %."""
    return _split_by_gaps(load_N, np.argsort(load_N, kind="stable"), LOAD_GROUP_GAP, True)


def replicate_labels(dataset: Dataset) -> np.ndarray:
    """Clusters of points at the same slip (±0.01, chained) and load (±10 %)."""
    slip_groups = _split_by_gaps(dataset.slip, np.argsort(dataset.slip, kind="stable"),
                                 REPLICATE_SLIP_TOLERANCE, False)
    labels = np.empty(dataset.n_points, dtype=int)
    next_label = 0
    for g in np.unique(slip_groups):
        idx = np.flatnonzero(slip_groups == g)
        loads = dataset.load_N[idx]
        sub = _split_by_gaps(loads, np.argsort(loads, kind="stable"), REPLICATE_LOAD_TOLERANCE,
                             True)
        labels[idx] = sub + next_label
        next_label += sub.max() + 1
    return labels


def pure_error(residuals: np.ndarray, labels: np.ndarray) -> tuple[float, int]:
    """(σ, dof) from the scatter within replicate clusters; NaN residuals are skipped."""
    ss, dof = 0.0, 0
    finite = np.isfinite(residuals)
    for label in np.unique(labels):
        r = residuals[(labels == label) & finite]
        if r.size >= 2:
            ss += float(np.sum((r - r.mean()) ** 2))
            dof += r.size - 1
    return (math.sqrt(ss / dof) if dof else math.nan), dof


def difference_sigma(residuals: np.ndarray, slip: np.ndarray, groups: np.ndarray) -> tuple[float, int]:
    ss, m = 0.0, 0
    for g in np.unique(groups):
        idx = np.flatnonzero((groups == g) & np.isfinite(residuals))
        if idx.size < 2:
            continue
        ordered = residuals[idx[np.argsort(slip[idx], kind="stable")]]
        diffs = np.diff(ordered)
        ss += float(np.sum(diffs**2))
        m += diffs.size
    # The differences overlap, so they carry about two thirds of m independent pieces.
    return (math.sqrt(ss / (2 * m)) if m else math.nan), max(int(round(2 * m / 3)), 1 if m else 0)


def estimate_noise(dataset: Dataset, residuals: dict[str, np.ndarray],
                   given: dict[str, float] | None = None) -> dict[str, NoiseEstimate]:
    """σ per channel. ``residuals`` are full-length (NaN where a channel is not measured);
    ``given`` overrides the estimate for the channels it names."""
    given = given or {}
    labels = replicate_labels(dataset)
    groups = load_groups(dataset.load_N)
    out = {}
    for channel, r in residuals.items():
        if channel in given:
            out[channel] = NoiseEstimate(float(given[channel]), 10**6, "given")
            continue
        sigma, dof = pure_error(r, labels)
        method = "replicates"
        if dof < MIN_PURE_ERROR_DOF:
            sigma, dof = difference_sigma(r, dataset.slip, groups)
            method = "differences"
        scale = np.nanmax(np.abs(dataset.channels[channel])) if np.any(np.isfinite(r)) else 1.0
        # Identical replicates (digitised duplicates, say) would give σ = 0 and infinite
        # weights; a floor of 0.1 % of the channel's range keeps the fit finite.
        floor = 1e-3 * max(float(scale), 1e-12)
        if not math.isfinite(sigma) or sigma < floor:
            sigma = floor
        out[channel] = NoiseEstimate(float(sigma), int(dof), method)
    return out


def full_length(dataset: Dataset, channel: str, values_on_measured: np.ndarray) -> np.ndarray:
    """Spread values given on the measured points of ``channel`` back over all rows."""
    out = np.full(dataset.n_points, np.nan)
    out[np.isfinite(dataset.channels[channel])] = values_on_measured
    return out
