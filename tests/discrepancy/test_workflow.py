"""The workflow on data whose truth is known: it names a hidden effect, adds nothing when
there is nothing, says "ambiguous" or "unexplained" when it should, keeps held-out points
out of the fit, and carries a calibration from one wheel to another on the same soil."""

from __future__ import annotations

import numpy as np
import pytest

from rover_hil.discrepancy.synthetic import TRUE_SOIL, make_dataset, true_model
from rover_hil.discrepancy.workflow import Settings, run_discrepancy
from rover_hil.wheel.model import WheelModel

REQUIRED_SUMMARY_KEYS = {"verdict", "effects", "candidates", "baseline", "final",
                         "parameter_shifts"}


def test_no_hidden_effect_adds_nothing():
    result = run_discrepancy(make_dataset(seed=11), WheelModel())
    summary = result.summary()
    assert summary["verdict"] == "none"
    assert summary["effects"] == []
    assert result.final.fit is result.baseline.fit
    assert set(summary) >= REQUIRED_SUMMARY_KEYS
    for block in ("baseline", "final"):
        assert set(summary[block]["rmse"]) == {"drawbar_pull_N", "torque_Nm", "sinkage_m"}
        assert set(summary[block]["holdout_rmse"]) == set(summary[block]["rmse"])


def test_a_hidden_grouser_is_named_and_unbiases_the_soil():
    result = run_discrepancy(make_dataset({"grouser": 0.01}, seed=12), WheelModel())
    summary = result.summary()
    assert summary["verdict"] == "named"
    assert [e["name"] for e in summary["effects"]] == ["grouser"]
    lo, hi = summary["effects"][0]["ci"]
    assert lo <= 0.01 <= hi
    # The missing effect hid in biased soil parameters; with it in, they come back.
    def excluded(ci_key):
        return [p["name"] for p in summary["parameter_shifts"]
                if not p[ci_key][0] <= TRUE_SOIL[p["name"]] <= p[ci_key][1]]

    assert len(excluded("baseline_ci")) >= 2
    assert len(excluded("final_ci")) <= 1
    for c in summary["final"]["holdout_rmse"]:
        assert summary["final"]["holdout_rmse"][c] <= summary["baseline"]["holdout_rmse"][c]
    ranked = [c["name"] for c in summary["candidates"] if c["round"] == 1]
    assert ranked[0] == "grouser"


def test_two_hidden_effects_are_both_named():
    result = run_discrepancy(make_dataset({"grouser": 0.01, "dp_sensor_offset": 1.0},
                                          seed=13), WheelModel())
    assert sorted(c.name for c in result.accepted) == ["dp_sensor_offset", "grouser"]


@pytest.mark.parametrize("seed", [0, 2])
def test_degenerate_candidates_are_ambiguous_and_a_measurement_is_proposed(seed):
    """Drawbar pull alone at a few slips cannot tell grouser from a longer rear contact;
    torque can."""
    data = make_dataset({"grouser": 0.01}, seed=seed, channels=("drawbar_pull_N",),
                        slips=(0.3, 0.5, 0.7), loads=(30.0,), replicates=3)
    result = run_discrepancy(data, true_model(), settings=Settings(soil_mode="fixed"))
    assert result.verdict == "ambiguous"
    assert sorted(result.ambiguity["between"]) == ["exit_angle", "grouser"]
    best = result.ambiguity["proposal"]["best"]
    assert best["channel"] == "torque_Nm" and not best["measured_already"]
    assert best["separation_sigma"] > 3.0
    assert result.summary()["effects"] == []


def _dip(slip, load, values):
    values["drawbar_pull_N"] = values["drawbar_pull_N"] - 1.5 * np.exp(-((slip - 0.35) / 0.08)
                                                                       ** 2)
    return values


def _load_trend(slip, load, values):
    values["drawbar_pull_N"] = values["drawbar_pull_N"] + 0.08 * (load - 30.0)
    return values


def _sinkage_hump(slip, load, values):
    values["sinkage_m"] = values["sinkage_m"] + 0.003 * np.exp(-((slip - 0.5) / 0.1) ** 2)
    return values


def _dp_gain(slip, load, values):
    values["drawbar_pull_N"] = 1.15 * values["drawbar_pull_N"]
    return values


@pytest.mark.parametrize("distortion", [_dip, _load_trend, _sinkage_hump, _dp_gain])
@pytest.mark.parametrize("seed", [21, 22])
def test_an_effect_not_in_the_library_is_unexplained_never_misnamed(distortion, seed):
    result = run_discrepancy(make_dataset(seed=seed, distortion=distortion), WheelModel())
    summary = result.summary()
    assert summary["verdict"] == "unexplained"
    assert summary["effects"] == []
    assert summary["unexplained"]["reasons"]


def test_unexplained_says_where():
    result = run_discrepancy(make_dataset(seed=23, distortion=_dip), WheelModel())
    where = result.summary()["unexplained"]["where"]
    assert any("drawbar_pull_N" in w and "slip 0.2 to 0.4" in w for w in where)


def test_held_out_rows_are_never_used_in_fitting():
    data = make_dataset({"dp_sensor_offset": 1.0}, seed=14)
    held_mask = data.load_N == 40.0
    fit_part, held = data.subset(~held_mask), data.subset(held_mask)
    corrupted = held.subset(np.ones(held.n_points, dtype=bool))
    corrupted.channels["drawbar_pull_N"][:] += 100.0
    a = run_discrepancy(fit_part, WheelModel(), held)
    b = run_discrepancy(fit_part, WheelModel(), corrupted)
    assert a.final.fit.values() == b.final.fit.values()
    assert a.verdict == b.verdict == "named"
    sa, sb = a.summary(), b.summary()
    assert sa["final"]["holdout_rmse"]["drawbar_pull_N"] < sa["baseline"]["holdout_rmse"][
        "drawbar_pull_N"]
    assert sb["final"]["holdout_rmse"]["drawbar_pull_N"] > 50.0
    assert sa["holdout"]["kind"] == "rows"


def test_calibrating_on_one_wheel_and_testing_another_on_the_same_soil():
    smooth = run_discrepancy(make_dataset(seed=15), WheelModel())
    assert smooth.verdict == "none"
    reference = smooth.final_model
    assert reference.calibration and reference.calibration["effect_estimates"]
    grousered = make_dataset({"grouser": 0.008}, seed=16)
    result = run_discrepancy(grousered, reference, settings=Settings(soil_mode="prior"))
    assert [c.name for c in result.accepted] == ["grouser"]
    # Soil effects were held to what the smooth wheel saw on the same soil.
    exit_candidate = next(c for c in result.candidates if c.name == "exit_angle")
    assert exit_candidate.reference_estimate is not None
