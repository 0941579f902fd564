"""Shared data locations for the discrepancy tests."""

from __future__ import annotations

import math
import os
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from rover_hil.wheel.effects import get_effect

REPO = Path(__file__).resolve().parents[2]
_CMU_NAME = Path("cmu-singlewheel") / "cmu_k10mini_singlewheel.csv"


def _shared_data() -> Path:
    """``shared/data`` beside the repository (or beside a folder above it, as for a git
    worktree); ``ROVER_HIL_SHARED_DATA`` names it explicitly."""
    explicit = os.environ.get("ROVER_HIL_SHARED_DATA")
    if explicit:
        return Path(explicit)
    for parent in REPO.parents:
        if (parent / "shared" / "data" / _CMU_NAME).exists():
            return parent / "shared" / "data"
    return REPO.parent / "shared" / "data"


CMU_CSV = _shared_data() / _CMU_NAME
CMU_COLUMNS = "drawbar_pull_N=Fx_drawbar_N,load_N=Fz_load_N,sinkage_m=sinkage_mm*0.001"
CMU_DP_COLUMNS = "drawbar_pull_N=Fx_drawbar_N,load_N=Fz_load_N"


@pytest.fixture(scope="session")
def paper_csv() -> Path:
    """The packaged copy of the paper's digitised Fig. 6 points."""
    return Path(str(resources.files("rover_hil") / "data" / "yoshida-dp-vs-slip.csv"))


@pytest.fixture(scope="session")
def cmu_csv() -> Path:
    if not CMU_CSV.exists():
        pytest.skip(f"CMU single-wheel data not found at {CMU_CSV} (it lives in ../shared/data "
                    "next to the repository and is not shipped with it)")
    return CMU_CSV


def held_out_gain(summary, before="baseline", after="final"):
    """Paired per-point gain in squared held-out error (σ² units) of ``after`` over
    ``before`` and its standard error, from summary.json's per-point CV residuals."""
    sigma = {n["channel"]: n["sigma"] for n in summary["noise"]}
    d = []
    for c, r_before in summary[before]["cv_residuals"].items():
        a = np.array([math.nan if x is None else x for x in r_before], float)
        b = np.array([math.nan if x is None else x for x in summary[after]["cv_residuals"][c]],
                     float)
        both = np.isfinite(a) & np.isfinite(b)
        d.append((a[both] ** 2 - b[both] ** 2) / sigma[c] ** 2)
    d = np.concatenate(d)
    return float(d.mean()), float(d.std(ddof=1) / math.sqrt(d.size))


def assert_accepted_effects_are_supported(summary):
    """An accepted effect's interval excludes its neutral value, and the model with the
    effects predicts held-out points better than the baseline beyond the gain's spread."""
    for e in summary["effects"]:
        neutral = get_effect(e["name"]).default
        assert not e["ci"][0] <= neutral <= e["ci"][1], e
    if summary["effects"]:
        mean, se = held_out_gain(summary)
        assert mean > 2 * se, (mean, se)
