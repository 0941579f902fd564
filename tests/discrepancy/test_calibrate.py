"""Calibration and noise estimation on data whose truth is known."""

from __future__ import annotations

import numpy as np
import pytest

from rover_hil.discrepancy.calibrate import FitProblem, Prior, calibrate
from rover_hil.discrepancy.noise import estimate_noise, full_length
from rover_hil.discrepancy.parameters import default_soil_parameters, fit_parameter, get_value, set_values
from rover_hil.discrepancy.synthetic import NOMINAL_NOISE, TRUE_SOIL, make_dataset
from rover_hil.wheel.model import WheelModel

SOIL = default_soil_parameters(("drawbar_pull_N", "torque_Nm", "sinkage_m"))


def problem(dataset, names=SOIL, sigma=None, prior=None, model=None):
    return FitProblem(dataset, model or WheelModel(), tuple(fit_parameter(n) for n in names),
                      dict(sigma or NOMINAL_NOISE), prior)


def test_recovers_the_true_soil_from_noise_free_data():
    clean = make_dataset(noise={c: 0.0 for c in NOMINAL_NOISE})
    fit = calibrate(problem(clean), starts=6)
    for name in ("friction_angle_deg", "shear_deformation_m", "c2_m", "n"):
        assert fit.values()[name] == pytest.approx(TRUE_SOIL[name], rel=0.02), name
    assert fit.chi2 < 1e-3


def test_confidence_intervals_cover_the_truth_on_noisy_data():
    covered = 0
    total = 0
    for seed in range(3):
        fit = calibrate(problem(make_dataset(seed=seed)), starts=4)
        for name in ("friction_angle_deg", "shear_deformation_m", "c2_m", "n",
                     "bekker_modulus_N_m_n2"):
            lo, hi = fit.confidence_interval(name)
            covered += lo <= TRUE_SOIL[name] <= hi
            total += 1
    assert covered >= total - 2  # 95 % intervals: a miss or two in 15 is allowed


def test_a_parameter_the_data_push_past_its_bound_is_flagged():
    steep = set_values(WheelModel(), {**TRUE_SOIL, "friction_angle_deg": 58.0})
    data = make_dataset(model=steep, seed=1)
    fit = calibrate(problem(data), starts=4)
    assert "friction_angle_deg" in fit.at_bounds
    assert fit.values()["friction_angle_deg"] == pytest.approx(50.0)


def test_a_prior_from_an_earlier_calibration_holds_parameters_the_new_data_cannot_see():
    rich = make_dataset(seed=3)
    earlier = calibrate(problem(rich), starts=4)
    prior = Prior.from_calibration(earlier.calibration_record())
    # Drawbar pull alone at one load says little about the sinkage law.
    poor = make_dataset(seed=4, loads=(30.0,), channels=("drawbar_pull_N",))
    free = calibrate(problem(poor), starts=4)
    held = calibrate(problem(poor, prior=prior), starts=[earlier.u])
    truth = TRUE_SOIL["c2_m"]
    assert abs(held.values()["c2_m"] - truth) < abs(free.values()["c2_m"] - truth) + 1e-4
    width_free = np.diff(free.confidence_interval("c2_m"))[0]
    width_held = np.diff(held.confidence_interval("c2_m"))[0]
    assert width_held < width_free


def test_noise_from_replicates_and_from_differences():
    data = make_dataset(seed=5, noise={"drawbar_pull_N": 0.5, "torque_Nm": 0.02,
                                       "sinkage_m": 0.001})
    truth_model = set_values(WheelModel(), TRUE_SOIL)
    fit = calibrate(problem(data, model=truth_model), starts=[problem(data, model=truth_model)
                                                              .internal(truth_model)])
    residuals = {c: full_length(data, c, r) for c, r in fit.residuals().items()}
    noise = estimate_noise(data, residuals)
    assert noise["drawbar_pull_N"].method == "replicates"
    assert noise["drawbar_pull_N"].sigma == pytest.approx(0.5, rel=0.3)
    assert noise["sinkage_m"].sigma == pytest.approx(0.001, rel=0.3)
    single = make_dataset(seed=6, replicates=1, noise={"drawbar_pull_N": 0.5,
                                                       "torque_Nm": 0.02, "sinkage_m": 0.001})
    fit1 = calibrate(problem(single, model=truth_model),
                     starts=[problem(single, model=truth_model).internal(truth_model)])
    residuals1 = {c: full_length(single, c, r) for c, r in fit1.residuals().items()}
    noise1 = estimate_noise(single, residuals1)
    assert noise1["drawbar_pull_N"].method == "differences"
    assert noise1["drawbar_pull_N"].sigma == pytest.approx(0.5, rel=0.35)


def test_get_and_set_values_are_inverse():
    model = set_values(WheelModel(), {"friction_angle_deg": 33.0, "cohesion_Pa": 150.0,
                                      "bekker_modulus_N_m_n2": 2e6, "grouser": 0.004})
    assert get_value(model, "friction_angle_deg") == pytest.approx(33.0)
    assert get_value(model, "cohesion_Pa") == pytest.approx(150.0)
    assert get_value(model, "bekker_modulus_N_m_n2") == pytest.approx(2e6)
    assert get_value(model, "grouser") == pytest.approx(0.004)
    soil = model.parameters.soil
    base = WheelModel().parameters.soil
    # kc and kφ keep their ratio: one wheel width cannot tell them apart.
    assert soil.kc_N_m_n1 / soil.kphi_N_m_n2 == pytest.approx(base.kc_N_m_n1 / base.kphi_N_m_n2)
