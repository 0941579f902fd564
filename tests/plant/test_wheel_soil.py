"""Wheel–soil model: the physics a user of the single-wheel calculator relies on."""

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import quad

from rover_hil.wheel.kernel import (
    GL_STATIC_NODES,
    GL_STATIC_WEIGHTS,
    static_contact_angle,
    static_table,
    table_contact_angle,
)
from rover_hil.wheel.model import WheelModel
from rover_hil.wheel.options import DEFAULT, EXIT_ANGLE_MODES, LITERAL, REAR_STRESS_MODES, ModelOptions
from rover_hil.wheel.parameters import PAPER_DRY_SAND
from rover_hil.wheel.slip import slip_ratio

SLIPS = np.linspace(0.0, 1.0, 101)


@pytest.mark.parametrize("load", [24.5, 34.3, 61.3])
def test_drawbar_pull_rises_then_falls_with_peak_mid_slip(load):
    dp = WheelModel().evaluate(SLIPS, load).drawbar_pull_N
    peak = int(np.argmax(dp))
    assert 0.3 <= SLIPS[peak] <= 0.7
    assert np.all(np.diff(dp[: peak + 1]) > 0)
    assert np.all(np.diff(dp[peak:]) < 0)


def test_torque_and_sinkage_grow_with_slip_and_load():
    # Over the test bed's loads; at a quarter of the rover's weight (61 N) the torque
    # levels off above s ≈ 0.9 (checked below up to there).
    loads = np.array([10.0, 24.5, 34.3])[:, None]
    res = WheelModel().evaluate(SLIPS[None, :], loads)
    for quantity in (res.torque_Nm, res.sinkage_m):
        assert np.all(np.diff(quantity, axis=1) > 0), "must grow with slip"
        assert np.all(np.diff(quantity, axis=0) > 0), "must grow with load"
    rover_wheel = WheelModel().evaluate(SLIPS[SLIPS <= 0.9], 61.3)
    assert np.all(np.diff(rover_wheel.torque_Nm) > 0)
    assert np.all(np.diff(rover_wheel.sinkage_m) > 0)


@pytest.mark.parametrize("exit_angle", ["rebound", "negated"])
@pytest.mark.parametrize("rear", REAR_STRESS_MODES)
def test_vertical_balance_holds_when_enabled(exit_angle, rear):
    opts = ModelOptions(exit_angle=exit_angle, rear_stress=rear, vertical_balance=True)
    loads = np.array([5.0, 24.5, 34.3, 100.0])[:, None]
    res = WheelModel(options=opts).evaluate(np.linspace(-0.8, 1.0, 19)[None, :], loads)
    assert np.all(np.abs(res.vertical_force_N / loads - 1.0) < 0.01)


def test_without_balance_the_printed_procedure_does_not_carry_the_load():
    # The paper's procedure never enforces eq. (3): the imbalance is reported, not hidden.
    res = WheelModel().evaluate(0.5, 24.5)
    assert abs(float(res.vertical_force_N) / 24.5 - 1.0) > 0.2


def _reference(model: WheelModel, slip: float, load: float):
    """Eqs. (2)–(6) integrated by adaptive quadrature, at the model's contact angles."""
    p = model.kernel_inputs()
    r, b, n = p["radius_m"], p["width_m"], p["n"]
    bekker = p["kc_N_m_n1"] / b + p["kphi_N_m_n2"]
    res = model.evaluate(slip, load)
    tf, tr, tm = (float(res.theta_f_rad), float(res.theta_r_rad), float(res.theta_m_rad))
    ratio = 1 - slip if slip >= 0 else 1 / (1 + slip)
    mirror = model.options.rear_stress == "mirror"

    def sigma(th):
        if th >= tm:
            equiv = th
        elif mirror:
            equiv = 2 * tm - th
        else:
            equiv = tf - (th - tr) / (tm - tr) * (tf - tm)
        depth = math.cos(equiv) - math.cos(tf)
        return bekker * (r * depth) ** n if depth > 0 else 0.0

    def tau(th):
        j = r * ((tf - th) - ratio * (math.sin(tf) - math.sin(th)))
        magnitude = (p["cohesion_Pa"] + sigma(th) * math.tan(p["friction_angle_rad"])) * (
            1 - math.exp(-abs(j) / p["shear_deformation_m"]))
        return math.copysign(magnitude, j)

    def integral(f):
        return quad(f, tr, tf, points=[tm], epsabs=0, epsrel=1e-11, limit=400)[0]

    thrust = integral(lambda t: tau(t) * math.cos(t))
    resistance = integral(lambda t: sigma(t) * math.sin(t))
    fz = r * b * (integral(lambda t: sigma(t) * math.cos(t)) + integral(lambda t: tau(t) * math.sin(t)))
    return {
        "drawbar_pull_N": r * b * (thrust - resistance),
        "drawbar_scale": r * b * (abs(thrust) + abs(resistance)),
        "torque_Nm": r * r * b * integral(tau),
        "vertical_force_N": fz,
    }, res


@pytest.mark.parametrize("options", [DEFAULT, ModelOptions(rear_stress="mirror"),
                                     ModelOptions(exit_angle="negated")],
                         ids=["default", "mirror", "negated"])
def test_quadrature_matches_adaptive_reference_to_0p1_percent(options):
    model = WheelModel(options=options)
    for slip, load in itertools.product(np.linspace(-0.9, 1.0, 9), (5.0, 24.5, 61.3, 150.0)):
        ref, res = _reference(model, float(slip), load)
        assert float(res.torque_Nm) == pytest.approx(ref["torque_Nm"], rel=1e-3)
        assert float(res.vertical_force_N) == pytest.approx(ref["vertical_force_N"], rel=1e-3)
        # DP is a difference of two integrals and crosses zero: 0.1 % of their size.
        assert abs(float(res.drawbar_pull_N) - ref["drawbar_pull_N"]) <= 1e-3 * ref["drawbar_scale"]


def test_static_sinkage_solves_equation_10():
    model = WheelModel()
    p = model.kernel_inputs()
    r, b, n = p["radius_m"], p["width_m"], p["n"]
    bekker = p["kc_N_m_n1"] / b + p["kphi_N_m_n2"]
    for load in (1.0, 24.5, 34.3, 61.3, 200.0):
        theta_s = float(model.evaluate(0.0, load).theta_s_rad)
        w = quad(lambda t, ts=theta_s: bekker * (r * (math.cos(t) - math.cos(ts))) ** n * r * b,
                 -theta_s, theta_s, epsrel=1e-12)[0]
        assert w == pytest.approx(load, rel=1e-6)
        hs = float(model.evaluate(0.0, load).sinkage_static_m)
        assert hs == pytest.approx(r * (1 - math.cos(theta_s)), rel=1e-12)


def test_static_table_for_hot_loops_is_within_1e_5_of_the_solver():
    soil, wheel = PAPER_DRY_SAND.soil, PAPER_DRY_SAND.wheel
    bekker = soil.kc_N_m_n1 / wheel.width_m + soil.kphi_N_m_n2
    log_w, log_theta, _ = static_table(bekker, wheel.radius_m, wheel.width_m, soil.n, 0,
                                       GL_STATIC_NODES, GL_STATIC_WEIGHTS)
    for load in np.geomspace(0.01, 500.0, 97):
        exact = static_contact_angle(load, bekker, wheel.radius_m, wheel.width_m, soil.n, 0,
                                     GL_STATIC_NODES, GL_STATIC_WEIGHTS)
        assert table_contact_angle(load, log_w, log_theta) == pytest.approx(exact, rel=1e-5)


def test_kinetic_sinkage_is_c2_times_slip_and_sets_the_entry_angle():
    model = WheelModel()
    res = model.evaluate(SLIPS, 24.5)
    np.testing.assert_allclose(res.sinkage_kinetic_m, PAPER_DRY_SAND.soil.c2_m * SLIPS)
    r = PAPER_DRY_SAND.wheel.radius_m
    np.testing.assert_allclose(np.cos(res.theta_f_rad), 1 - res.sinkage_m / r, rtol=1e-12)
    # A given (e.g. lagging) kinetic sinkage replaces the steady state.
    lagging = model.evaluate(0.5, 24.5, sinkage_kinetic_m=0.004)
    assert float(lagging.sinkage_kinetic_m) == 0.004
    assert float(lagging.drawbar_pull_N) != float(res.drawbar_pull_N[50])


@pytest.mark.parametrize("mode,sign", [("literal", 1.0), ("negated", -1.0), ("rebound", -0.1)])
def test_exit_angle_readings(mode, sign):
    res = WheelModel(options=ModelOptions(exit_angle=mode)).evaluate(0.3, 24.5)
    assert float(res.theta_r_rad) == pytest.approx(sign * 1.1 * float(res.theta_f_rad)
                                                   if mode != "rebound" else
                                                   -0.1 * float(res.theta_f_rad))


def test_literal_reading_folds_the_contact_patch_and_loses_the_traction():
    literal = WheelModel(options=LITERAL).evaluate(SLIPS, 24.5)
    ours = WheelModel().evaluate(SLIPS, 24.5)
    assert np.all(literal.theta_r_rad > literal.theta_f_rad)
    assert literal.drawbar_pull_N.max() < 0.2 * ours.drawbar_pull_N.max()


def test_braking_gives_negative_drawbar_pull_and_torque():
    res = WheelModel().evaluate(np.linspace(-1.0, -0.05, 20), 24.5)
    assert np.all(res.drawbar_pull_N < 0)
    # A towed wheel still needs a little torque to roll: it turns negative past s ≈ −0.07.
    assert np.all(res.torque_Nm[res.slip <= -0.1] < 0)
    assert np.all(np.diff(res.drawbar_pull_N) > 0), "harder braking, more braking force"


def test_vectorised_matches_pointwise():
    model = WheelModel()
    grid = model.evaluate(SLIPS[:, None], np.array([24.5, 34.3])[None, :])
    for i in (0, 37, 100):
        for j, load in enumerate((24.5, 34.3)):
            single = model.evaluate(float(SLIPS[i]), load)
            assert float(single.drawbar_pull_N) == grid.drawbar_pull_N[i, j]


def test_slip_ratio_definitions():
    r = 0.09
    assert float(slip_ratio(10.0, 0.45, r)) == pytest.approx((0.9 - 0.45) / 0.9)  # driving
    assert float(slip_ratio(5.0, 0.9, r)) == pytest.approx((0.45 - 0.9) / 0.9)  # braking
    assert float(slip_ratio(0.0, 0.0, r)) == 0.0
    assert float(slip_ratio(10.0, 0.0, r)) == 1.0  # spinning in place
    assert float(slip_ratio(0.0, 0.5, r)) == -1.0  # locked, sliding


def test_unknown_option_is_named():
    with pytest.raises(ValueError, match="exit_angle"):
        ModelOptions(exit_angle="sideways")
    assert set(EXIT_ANGLE_MODES) == {"literal", "negated", "rebound"}
