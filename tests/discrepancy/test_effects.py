"""The effect library: each effect is neutral at its default, acts where it says, and has
the model form its module cites."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from rover_hil.cli import main
from rover_hil.plant.effects import LIBRARY as ROVER_EFFECTS
from rover_hil.wheel.effects import LIBRARY, get_effect
from rover_hil.wheel.errors import EffectError
from rover_hil.wheel.evaluate import evaluate_arrays
from rover_hil.wheel.model import WheelModel

REQUIRED = ("grouser", "slip_sinkage", "bulldozing", "exit_angle", "dp_sensor_offset",
            "sinkage_sensor_offset")
SLIP = np.array([-0.4, -0.1, 0.0, 0.1, 0.3, 0.5, 0.7, 0.9])
LOAD = np.array([20.0, 24.5, 30.0, 34.3, 20.0, 24.5, 30.0, 34.3])
CHANNEL_FIELDS = {"drawbar_pull_N": "drawbar_pull_N", "torque_Nm": "torque_Nm",
                  "sinkage_m": "sinkage_m"}


def channels_of(result):
    return {c: getattr(result, f) for c, f in CHANNEL_FIELDS.items()}


def typical(effect):
    lo, hi = effect.range
    return effect.default + 0.4 * (hi - effect.default)


def test_library_has_the_required_effects_with_complete_descriptions():
    for name in REQUIRED:
        assert name in LIBRARY
    for effect in LIBRARY.values():
        d = effect.describe()
        assert d["range"][0] <= d["default"] <= d["range"][1]
        assert d["range"][0] < d["range"][1]
        assert set(d["channels"]) <= set(CHANNEL_FIELDS)
        assert d["unit"] and d["description"] and d["source"] and d["parameter"]


@pytest.mark.parametrize("name", list(LIBRARY))
def test_effect_at_its_default_is_the_model_without_it(name):
    base = channels_of(WheelModel().evaluate(SLIP, LOAD))
    with_default = channels_of(WheelModel().with_effect(name, get_effect(name).default)
                               .evaluate(SLIP, LOAD))
    for c in base:
        np.testing.assert_allclose(with_default[c], base[c], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(LIBRARY))
def test_effect_changes_its_declared_channels_and_no_other(name):
    effect = get_effect(name)
    base = channels_of(WheelModel().evaluate(SLIP, LOAD))
    changed = channels_of(WheelModel().with_effect(name, typical(effect)).evaluate(SLIP, LOAD))
    for c in base:
        moved = np.max(np.abs(changed[c] - base[c]))
        if c in effect.channels:
            assert moved > 1e-4 * max(np.max(np.abs(base[c])), 1e-3), c
        else:
            assert moved == 0.0, c


def test_grouser_scales_the_shear_integrals_by_the_tip_radius():
    """Ding et al.: DP = r_s·b∫τcos − r·b∫σ sin, T = r_s²·b∫τ, with r_s also in j."""
    gain_m = 0.01
    plain = WheelModel()
    arrays = plain.kernel_inputs()
    r = arrays["radius_m"]
    tip = dict(arrays, shear_radius_m=r + gain_m)
    full = evaluate_arrays(plain.options, slip=SLIP, load_N=LOAD, **tip)
    no_shear = evaluate_arrays(plain.options, slip=SLIP, load_N=LOAD,
                               **dict(tip, friction_angle_rad=0.0, cohesion_Pa=0.0))
    expected_dp = no_shear.drawbar_pull_N + (r + gain_m) / r * (
        full.drawbar_pull_N - no_shear.drawbar_pull_N)
    got = WheelModel().with_effect("grouser", gain_m).evaluate(SLIP, LOAD)
    np.testing.assert_allclose(got.drawbar_pull_N, expected_dp, rtol=1e-12)
    np.testing.assert_allclose(got.torque_Nm, ((r + gain_m) / r) ** 2 * full.torque_Nm,
                               rtol=1e-12)
    # Grousers add traction when driving.
    driving = SLIP > 0.05
    assert np.all(got.drawbar_pull_N[driving] > WheelModel().evaluate(SLIP, LOAD)
                  .drawbar_pull_N[driving])


def test_slip_sinkage_is_the_kernel_with_n_growing_with_slip():
    n1 = 0.4
    plain = WheelModel()
    arrays = plain.kernel_inputs()
    expected = evaluate_arrays(plain.options, slip=SLIP, load_N=LOAD,
                               **dict(arrays, n=arrays["n"] + n1 * np.abs(SLIP)))
    got = WheelModel().with_effect("slip_sinkage", n1).evaluate(SLIP, LOAD)
    np.testing.assert_allclose(got.sinkage_m, expected.sinkage_m, rtol=1e-12)
    np.testing.assert_allclose(got.drawbar_pull_N, expected.drawbar_pull_N, rtol=1e-12)


def test_bulldozing_subtracts_bekkers_frictional_term():
    k_b = 3e5
    base = WheelModel().evaluate(SLIP, LOAD)
    got = WheelModel().with_effect("bulldozing", k_b).evaluate(SLIP, LOAD)
    width = WheelModel().parameters.wheel.width_m
    np.testing.assert_allclose(base.drawbar_pull_N - got.drawbar_pull_N,
                               k_b * width * base.sinkage_m**2, rtol=1e-12)


@pytest.mark.parametrize("reading", ["rebound", "negated", "literal"])
def test_exit_angle_moves_the_exit_back_by_a_fraction_of_the_entry_angle(reading):
    from rover_hil.wheel.options import ModelOptions

    options = ModelOptions(exit_angle=reading)
    delta = 0.2
    base = WheelModel(options=options).evaluate(SLIP, LOAD)
    got = WheelModel(options=options).with_effect("exit_angle", delta).evaluate(SLIP, LOAD)
    np.testing.assert_allclose(got.theta_r_rad, base.theta_r_rad - delta * base.theta_f_rad,
                               rtol=1e-9, atol=1e-12)


def test_sensor_offsets_add_to_their_reading_and_physical_drops_them():
    model = (WheelModel().with_effect("dp_sensor_offset", 0.7)
             .with_effect("sinkage_sensor_offset", 0.002).with_effect("grouser", 0.01))
    got = model.evaluate(SLIP, LOAD)
    physical = model.physical().evaluate(SLIP, LOAD)
    np.testing.assert_allclose(got.drawbar_pull_N - physical.drawbar_pull_N, 0.7, rtol=1e-12)
    np.testing.assert_allclose(got.sinkage_m - physical.sinkage_m, 0.002, rtol=1e-9)
    assert [n for n, _ in model.physical().effects] == ["grouser"]


def test_unknown_effect_is_a_clear_error():
    with pytest.raises(EffectError, match="unknown effect 'paddles'"):
        WheelModel().with_effect("paddles", 0.01)
    with pytest.raises(EffectError, match="finite"):
        WheelModel().with_effect("grouser", float("nan"))


def test_effects_command_lists_both_libraries():
    runner = CliRunner()
    result = runner.invoke(main, ["effects", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)
    assert [r["name"] for r in rows] == [*LIBRARY, *ROVER_EFFECTS]
    assert {r["name"] for r in rows if r["acts_on"] == "rover"} == {
        "motor_friction", "pwm_deadband", "wheel_radius_error", "velocity_sensor_lag",
        "imu_bias", "unmodelled_slope", "sinkage_lag"}
    for row in rows:
        assert {"name", "parameter", "unit", "default", "range", "channels", "description",
                "source"} <= set(row)
    text = runner.invoke(main, ["effects"])
    assert text.exit_code == 0
    for name in REQUIRED:
        assert name in text.stdout
