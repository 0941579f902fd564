"""Controllers and estimators on their own, fed with observations built from the plant.

The acceptance runs (Fig. 12 over a real pty) are in tests/link; these pin down the
pieces a user would reuse or replace."""

import math

import numpy as np
import pytest

from rover_hil.host.control import CONTROLLERS, ConstantDuty, SlipController, SpeedController
from rover_hil.host.control.slip import soil_torque_limit_table
from rover_hil.host.estimation import FusedVelocity, ImuVelocity, SlipEstimator, make_velocity_estimator
from rover_hil.host.observation import Observation
from rover_hil.plant.rover import Rover
from rover_hil.plant.terrain import flat, slope, terrain_from_spec
from rover_hil.scenarios import ScenarioError, load_scenario, scenario_from_toml
from rover_hil.units import GRAVITY_M_S2 as G
from rover_hil.wheel.model import WheelModel
from rover_hil.wheel.motor import Motor

PERIOD_S = 0.01


def observe(time_s, truth, external=True):
    specific_force = np.array([truth.accel_m_s2 + G * math.sin(truth.pitch_rad), 0.0,
                               G * math.cos(truth.pitch_rad)])
    return Observation(time_s, int(time_s / PERIOD_S), truth.omega_rad_s.copy(), np.zeros(4),
                       np.zeros(4), specific_force, np.zeros(3), truth.pitch_rad,
                       truth.roll_rad, truth.current_A.copy(), np.zeros(4),
                       truth.velocity_m_s if external else None)


def closed_loop(controller, terrain, seconds=8.0, estimators=()):
    rover = Rover(terrain=terrain)
    controller.reset()
    rows = []
    for k in range(int(seconds / PERIOD_S)):
        truth = rover.truth()
        obs = observe(k * PERIOD_S, truth)
        for est in estimators:
            est.update(obs, PERIOD_S)
        duty = controller.update(obs, PERIOD_S)
        assert np.all(np.abs(duty) <= 1.0)
        rows.append((truth, duty.copy(), [e.velocity_m_s for e in estimators]))
        rover.advance(10, duty)
    return rows


def test_speed_controller_holds_the_wheel_speed_on_flat_sand():
    rows = closed_loop(SpeedController(target_omega_rad_s=2.0), flat())
    omega = np.array([r[0].omega_rad_s for r in rows[-100:]])
    np.testing.assert_allclose(omega, 2.0, atol=0.02)


def test_speed_controller_does_not_wind_up_when_the_duty_saturates():
    controller = SpeedController(target_omega_rad_s=10.0)  # beyond the no-load speed
    closed_loop(controller, flat(), seconds=3.0)
    assert np.all(controller.duty == 1.0)
    # Once the target is reachable again the duty comes off the limit at the rate limit.
    controller.target = 1.0
    rover = Rover(terrain=flat())
    rover.run(np.ones(4), 3.0)
    for _ in range(50):
        duty = controller.update(observe(0.0, rover.truth()), PERIOD_S)
        rover.advance(10, duty)
    assert np.all(duty < 0.6)


def test_duty_is_rate_limited():
    controller = SpeedController(duty_rate_limit_per_s=2.0)
    rover = Rover(terrain=flat())
    first = controller.update(observe(0.0, rover.truth()), PERIOD_S)
    assert np.all(first <= 2.0 * PERIOD_S + 1e-12)


def test_soil_torque_limit_comes_from_the_wheel_model_at_the_drawbar_pull_peak():
    model = WheelModel()
    loads, peak_slip, peak_torque = soil_torque_limit_table(model)
    i = int(np.argmin(np.abs(loads - 61.3)))
    slips = np.linspace(0.02, 1.0, 50)
    res = model.evaluate(slips, loads[i])
    assert peak_slip[i] == slips[np.argmax(res.drawbar_pull_N)]
    assert peak_torque[i] == pytest.approx(res.torque_Nm[np.argmax(res.drawbar_pull_N)])


def test_slip_controller_duty_limit_gives_the_soil_limited_torque():
    controller = SlipController()
    motor = Motor()
    omega = np.array([0.0, 0.5, 1.0, 2.0])
    duty = controller.soil_duty_limit(omega, 61.3)
    torque = motor.p.torque_per_amp_at_wheel * motor.current_A(duty, omega)
    _, _, peak_torque = soil_torque_limit_table(WheelModel())
    expected = np.interp(61.3, *soil_torque_limit_table(WheelModel())[::2])
    np.testing.assert_allclose(torque, expected, rtol=1e-9)
    assert peak_torque.max() > expected > peak_torque.min()


def test_slip_controller_regulates_slip_near_its_target_on_a_moderate_slope():
    controller = SlipController(target_slip=0.3)
    rows = closed_loop(controller, slope(3.0, start_x_m=-10.0), seconds=10.0)
    late = np.array([r[0].slip for r in rows[-200:]])
    assert controller.mode == "regulating"
    assert np.all(late < 0.45) and np.all(late > 0.1)
    assert rows[-1][0].velocity_m_s > 0.05


def test_slip_controller_stops_the_wheels_when_the_rover_stalls():
    controller = SlipController()
    rows = closed_loop(controller, slope(8.0, start_x_m=1.1), seconds=12.0)
    assert controller.mode == "stalled"
    assert max(r[0].slip.max() for r in rows) < 1.0
    assert np.all(np.abs(rows[-1][0].omega_rad_s) < 0.05)
    assert controller.diagnostics()["stalled"] == 1.0


@pytest.mark.parametrize("source", ["external", "imu", "fused"])
def test_velocity_estimators_track_travel_speed_on_flat_ground(source):
    estimator = make_velocity_estimator(source)
    rows = closed_loop(SpeedController(2.0), flat(), seconds=8.0, estimators=[estimator])
    errors = np.array([est[0] - truth.velocity_m_s for truth, _, est in rows])
    tolerance = {"external": 1e-12, "imu": 0.01, "fused": 0.01}[source]
    assert np.sqrt(np.mean(errors**2)) < tolerance


def test_imu_estimate_resets_when_every_wheel_stops():
    estimator = ImuVelocity()
    estimator.velocity_m_s = 0.3  # drifted
    rover = Rover(terrain=flat())
    estimator.update(observe(0.0, rover.truth()), PERIOD_S)
    assert estimator.velocity_m_s == 0.0


def test_fused_estimator_learns_an_accelerometer_bias_at_rest():
    estimator = FusedVelocity()
    rover = Rover(terrain=flat())
    truth = rover.truth()
    for k in range(3000):
        obs = observe(k * PERIOD_S, truth)
        obs = Observation(**{**obs.__dict__, "accel_m_s2": obs.accel_m_s2 + [0.05, 0, 0]})
        estimator.update(obs, PERIOD_S)
    assert estimator.state[1] == pytest.approx(0.05, abs=0.01)
    assert abs(estimator.velocity_m_s) < 1e-3


def test_slip_estimate_follows_equation_1():
    estimator = SlipEstimator("external")
    rover = Rover(terrain=flat())
    obs = observe(0.0, rover.truth())
    obs = Observation(**{**obs.__dict__, "omega_rad_s": np.array([2.0, 2.0, 1.0, 0.0]),
                         "external_velocity_m_s": 0.09})
    np.testing.assert_allclose(estimator.update(obs, PERIOD_S), [0.5, 0.5, 0.0, -1.0])


def test_unknown_velocity_source_is_named():
    with pytest.raises(ValueError, match="unknown velocity source 'gps'"):
        make_velocity_estimator("gps")


def test_registry_and_constant_duty():
    assert set(CONTROLLERS) >= {"constant", "speed", "slip"}
    assert np.all(ConstantDuty(0.25).update(None, PERIOD_S) == 0.25)
    with pytest.raises(ValueError, match="outside"):
        ConstantDuty(1.5)


def test_builtin_scenarios_load_and_bad_files_are_named():
    fig12 = load_scenario("fig12")
    assert terrain_from_spec(fig12.terrain).height_m(fig12.terrain["start_x_m"] + 1.0) > 0.0
    with pytest.raises(ScenarioError, match="unknown terrain kind 'lava'"):
        scenario_from_toml('[terrain]\nkind = "lava"', "x.toml")
    with pytest.raises(ScenarioError, match=r"\[slip\] does not take"):
        scenario_from_toml('[slip]\nturbo = 1', "x.toml")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        scenario_from_toml("name = ", "x.toml")
    piecewise = scenario_from_toml('[terrain]\nkind = "piecewise"\nx_m = [0, 1, 2]\n'
                                   'z_m = [0, 0.1, 0]', "p.toml")
    assert terrain_from_spec(piecewise.terrain).height_m(1.0, "right") == pytest.approx(0.1)
