"""Motor closed forms and the Fig. 5 kinetic sinkage lag."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rover_hil.wheel.motor import Motor, MotorParameters
from rover_hil.wheel.parameters import PAPER_DRY_SAND
from rover_hil.wheel.sinkage import KineticSinkageLag


@pytest.mark.parametrize("duty", [1.0, 0.5, 0.2, -0.7])
def test_stall_torque_matches_closed_form(duty):
    motor = Motor()
    p = motor.p
    current = min(abs(duty) * p.supply_voltage_V / p.resistance_ohm, p.current_limit_A)
    expected = np.sign(duty) * p.gear_efficiency * p.gear_ratio * p.torque_constant_Nm_A * current
    assert motor.wheel_torque_Nm(duty, 0.0) == pytest.approx(expected, rel=1e-12)
    assert motor.stall_torque_Nm(duty) == pytest.approx(expected, rel=1e-12)


def test_current_limit_caps_stall_current():
    motor = Motor(MotorParameters(current_limit_A=1.0))
    assert motor.current_A(1.0, 0.0) == 1.0
    assert motor.current_A(-1.0, 0.0) == -1.0


@pytest.mark.parametrize("duty", [1.0, 0.6, -0.4])
def test_unloaded_wheel_settles_at_the_closed_form_no_load_speed(duty):
    motor = Motor()
    inertia = motor.p.inertia_at_wheel_kg_m2
    sol = solve_ivp(lambda t, w: motor.wheel_torque_Nm(duty, w) / inertia, (0.0, 2.0), [0.0],
                    rtol=1e-10, atol=1e-12)
    assert sol.y[0, -1] == pytest.approx(motor.no_load_speed_rad_s(duty), rel=1e-6)


def test_back_emf_limits_speed_in_proportion_to_duty():
    motor = Motor()
    assert motor.no_load_speed_rad_s(0.5) < motor.no_load_speed_rad_s(1.0)
    assert motor.current_A(1.0, motor.no_load_speed_rad_s(1.0)) < 0.1 * motor.p.current_limit_A


@pytest.mark.parametrize("slip", [0.561, 0.763])
def test_fig5_lag_settles_to_c2_times_slip(slip):
    lag = KineticSinkageLag(PAPER_DRY_SAND.soil.c2_m)
    sinkage = 0.0
    for _ in range(int(30.0 / 0.01)):
        sinkage = lag.step(sinkage, slip, 0.01)
    assert sinkage == pytest.approx(PAPER_DRY_SAND.soil.c2_m * slip, rel=1e-3)
    history = lag.history(slip, [0.0, lag.time_constant_s, 30.0])
    assert history[0] == 0.0
    assert history[1] == pytest.approx((1 - np.exp(-1)) * 0.025 * slip)


def test_lag_step_is_exact_for_any_step_size():
    lag = KineticSinkageLag(0.025, time_constant_s=4.0)
    coarse = lag.step(0.0, 0.5, 8.0)
    fine = 0.0
    for _ in range(800):
        fine = lag.step(fine, 0.5, 0.01)
    assert coarse == pytest.approx(fine, rel=1e-12)
    assert coarse == pytest.approx(float(lag.history(0.5, 8.0)), rel=1e-12)


def test_lag_rejects_a_non_positive_time_constant():
    with pytest.raises(ValueError, match="time constant"):
        KineticSinkageLag(0.025, time_constant_s=0.0)
