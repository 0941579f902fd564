"""The plant runs a fitted wheel model: the library's physical effects in the rover kernel.

Each physical effect is one implementation (`rover_hil.wheel.effects`, ``to_kernel``): the
arguments it gives ``wheel_point``, which both ``WheelModel.evaluate`` and the rover's
compiled step pass. These tests hold the two paths to each other, and the plant to its
recorded references: `tests/plant/data/rover_physics.json` to 1e-10 (never re-recorded) and
`tests/plant/data/rover_bits.json` bit for bit on the platform it was recorded on
(re-recorded with ``python tools/record_plant_reference.py "why"`` only for a change meant
to move the numbers).
"""

import json
import platform
from pathlib import Path

import numba
import numpy as np
import pytest

from rover_hil.plant.build import build_rover, describe_model, load_plant_model
from rover_hil.plant.rover import Rover, RoverGeometry
from rover_hil.plant.terrain import flat, hump, slope
from rover_hil.wheel import kernel as ws
from rover_hil.wheel.effects import INSTRUMENT_EFFECTS, LIBRARY, PHYSICAL_EFFECTS, kernel_terms
from rover_hil.wheel.errors import ModelFileError
from rover_hil.wheel.kernel import wheel_point
from rover_hil.wheel.model import WheelModel
from rover_hil.wheel.options import COHESION_UNITS, ModelOptions

from .test_rover import assert_comes_to_rest_without_duty

PHYSICS = Path(__file__).with_name("data") / "rover_physics.json"
BITS = Path(__file__).with_name("data") / "rover_bits.json"

SINGLE = [("grouser", 0.02), ("bulldozing", 4e5), ("slip_sinkage", 0.4), ("exit_angle", 0.3)]
COMBINATIONS = [
    *[(effect,) for effect in SINGLE],
    (("grouser", 0.02), ("bulldozing", 4e5)),
    (("slip_sinkage", 0.4), ("exit_angle", 0.3)),
    (("grouser", 0.015), ("slip_sinkage", 0.25)),
]
SLIPS = (-0.8, -0.3, -0.05, 0.0, 0.05, 0.3, 0.6, 0.95)
LOADS = (15.0, 24.5, 61.3)
OPTIONS = (ModelOptions(), ModelOptions(exit_angle="literal"),
           ModelOptions(exit_angle="negated", rear_stress="mirror", static_sinkage="projected"))


def kernel(model: WheelModel, s: float, load: float, hk_state: float = -1.0,
           theta_s: float = -1.0):
    """``wheel_point`` with the model's effects as the rover's step passes them."""
    p, o = model.parameters, model.options
    soil, wheel = p.soil, p.wheel
    t = kernel_terms(p, o, model.effects)
    codes = o.codes()
    return wheel_point(
        s, load, hk_state, wheel.radius_m, wheel.width_m, t.shear_radius_m,
        soil.cohesion * COHESION_UNITS[o.cohesion_unit], soil.friction_angle_rad,
        soil.shear_deformation_m, soil.kc_N_m_n1, soil.kphi_N_m_n2, soil.n, soil.c1,
        soil.c2_m, t.c3, codes[0], codes[1], codes[2], codes[3], ws.GL_NODES, ws.GL_WEIGHTS,
        ws.GL_STATIC_NODES, ws.GL_STATIC_WEIGHTS, theta_s, t.shear_gain, t.bulldozing_N_m3,
        t.n1)


def _assert_forces_match(got, result, rtol):
    # Drawbar pull is a difference of shear and compaction terms and can pass through 0:
    # its tolerance is relative to the thrust scale T/r as well as to itself.
    dp, torque, fz = got[0], got[1], got[2]
    thrust = abs(float(result.torque_Nm)) / 0.09
    assert dp == pytest.approx(float(result.drawbar_pull_N), rel=rtol, abs=rtol * thrust + 1e-12)
    assert torque == pytest.approx(float(result.torque_Nm), rel=rtol, abs=1e-14)
    assert fz == pytest.approx(float(result.vertical_force_N), rel=rtol)
    assert got[3] == pytest.approx(float(result.sinkage_static_m), rel=rtol)
    assert got[4] == pytest.approx(float(result.sinkage_kinetic_m), rel=rtol, abs=1e-15)


@pytest.mark.parametrize("options", OPTIONS, ids=("default", "literal-exit", "negated-mirror"))
@pytest.mark.parametrize("effects", COMBINATIONS, ids=lambda e: "+".join(n for n, _ in e))
def test_kernel_forces_equal_the_models_evaluation(effects, options):
    """Steady state (hk = c2·|s|), driving and braking. Both paths run the same
    quadrature at the same angles; the grouser's output pass (compaction + g·shear) is a
    rearrangement of the kernel's τ·g sum, so they agree to rounding (~1e-15)."""
    model = WheelModel(options=options, effects=effects)
    for s in SLIPS:
        for load in LOADS:
            _assert_forces_match(kernel(model, s, load), model.evaluate(s, load), 1e-9)


@pytest.mark.parametrize("effects", COMBINATIONS, ids=lambda e: "+".join(n for n, _ in e))
def test_kernel_forces_equal_the_model_at_a_lagging_sinkage_state(effects):
    """The rover passes its kinetic-sinkage state, not c2·|s|."""
    model = WheelModel(effects=effects)
    for s, hk in ((0.4, 0.002), (-0.3, 0.011), (0.9, 0.0)):
        _assert_forces_match(kernel(model, s, 40.0, hk), model.evaluate(s, 40.0, hk), 1e-9)


def test_vertical_balance_is_solved_unscaled_as_the_grouser_effect_defines_it():
    model = WheelModel(options=ModelOptions(vertical_balance=True),
                       effects=(("grouser", 0.02), ("bulldozing", 3e5)))
    for s in (-0.4, 0.2, 0.7):
        _assert_forces_match(kernel(model, s, 30.0), model.evaluate(s, 30.0), 1e-9)


def _place(rover: Rover, slip: float, v: float = 0.1):
    """Put the rover in a steady state at ``slip`` (driving or braking) and sample its
    wheel forces without advancing: the kernel as the step calls it."""
    r = rover.parameters.wheel.radius_m
    rim = v / (1.0 - slip) if slip >= 0 else v * (1.0 + slip)
    return rover.place(velocity_m_s=v, omega_rad_s=[rim / r] * 4,
                       sinkage_kinetic_m=[rover.parameters.soil.c2_m * abs(slip)] * 4)


@pytest.mark.parametrize("effects", COMBINATIONS, ids=lambda e: "+".join(n for n, _ in e))
def test_the_rover_step_applies_the_effects(effects):
    """The rover's own wheel forces at a steady state, against the model. With slip
    sinkage the step solves eq. (10) per point, as ``evaluate`` does (1e-9); otherwise it
    reads θs from the static-sinkage table, within ~1e-6 of the solve."""
    model = WheelModel(effects=effects)
    rover = Rover(effects=effects, terrain=flat())
    tabulated = dict(effects).get("slip_sinkage", 0.0) == 0.0
    for slip in (-0.5, -0.1, 0.1, 0.4, 0.8):
        truth = _place(rover, slip)
        result = model.evaluate(truth.slip, truth.load_N, truth.sinkage_kinetic_m)
        rtol = 2e-5 if tabulated else 1e-9
        np.testing.assert_allclose(truth.soil_torque_Nm, result.torque_Nm, rtol=rtol)
        scale = np.maximum(np.abs(result.torque_Nm) / 0.09, np.abs(result.drawbar_pull_N))
        assert np.all(np.abs(truth.drawbar_pull_N - result.drawbar_pull_N) <= rtol * scale)
        np.testing.assert_allclose(truth.sinkage_static_m, result.sinkage_static_m, rtol=rtol)


def test_every_physical_effect_of_the_library_has_a_plant_mapping():
    physical = {name for name, effect in LIBRARY.items() if not effect.is_sensor}
    sensors = {name for name, effect in LIBRARY.items() if effect.is_sensor}
    assert physical == set(PHYSICAL_EFFECTS)
    assert sensors == set(INSTRUMENT_EFFECTS)
    with pytest.raises(ValueError, match="instrument effect"):
        Rover(effects=(("dp_sensor_offset", 1.0),))
    with pytest.raises(ValueError, match="no plant mapping"):
        Rover(effects=(("paddles", 1.0),))


def test_effect_terms_are_neutral_without_effects_and_follow_each_effect():
    p = WheelModel().parameters
    none = kernel_terms(p, ModelOptions())
    assert (none.shear_radius_m, none.c3, none.shear_gain, none.bulldozing_N_m3, none.n1) == (
        p.wheel.effective_shear_radius_m, p.soil.c3, 1.0, 0.0, 0.0)
    t = kernel_terms(p, ModelOptions(), (("grouser", 0.018), ("exit_angle", 0.2)))
    assert t.shear_radius_m == p.wheel.radius_m + 0.018
    assert t.shear_gain == 1.0 + 0.018 / p.wheel.radius_m
    assert t.c3 == p.soil.c3 + 0.2
    assert kernel_terms(p, ModelOptions(exit_angle="literal"), (("exit_angle", 0.2),)).c3 == \
        p.soil.c3 - 0.2


# -- no effects: bit for bit what the plant did before it took effects ----------------


def reference_runs():
    """The runs the references hold: three trajectories (state and outputs after each leg
    of a duty schedule) and a grid of wheel forces."""

    def trajectory(rover, schedule):
        rows = []
        for n, duty in schedule:
            rover.advance(n, np.asarray(duty, float))
            rows.append(rover.snapshot().tolist())
        return rows

    runs = {
        "bogie_hump": trajectory(Rover(terrain=hump()), [
            (300, [0.6] * 4), (300, [0.9, 0.2, -0.4, 1.0]), (200, [-0.5] * 4)]),
        "rigid_hump": trajectory(Rover(geometry=RoverGeometry(suspension="rigid"),
                                       terrain=hump()), [(300, [0.6] * 4), (200, [-0.3] * 4)]),
        "bogie_slope": trajectory(Rover(terrain=slope(12.0, start_x_m=-50.0)), [
            (400, [1.0] * 4), (200, [0.0] * 4)]),
    }
    res = WheelModel().evaluate(np.linspace(-0.9, 0.95, 9)[:, None],
                                    np.array([15.0, 24.5, 61.0])[None, :], None)
    runs["wheel"] = [res.drawbar_pull_N.ravel().tolist(), res.torque_Nm.ravel().tolist(),
                     res.vertical_force_N.ravel().tolist()]
    return runs


def _same_platform(recorded: dict) -> bool:
    return (recorded["machine"] == platform.machine() and recorded["numpy"] == np.__version__
            and recorded["numba"] == numba.__version__)


def test_without_effects_the_plant_holds_its_physics_reference():
    """To 1e-10 on any platform: a reordering of the arithmetic (the quadrature's) moves
    the last bits, 3e-12 at most, a change of the physics far more."""
    expected = json.loads(PHYSICS.read_text())
    expected.pop("recorded_with")
    got = reference_runs()
    for name, rows in expected.items():
        np.testing.assert_allclose(np.array(got[name]), np.array(rows), rtol=1e-10,
                                   atol=1e-12, err_msg=name)


def test_the_plant_is_bit_for_bit_its_reference():
    """Exact on the platform the reference was recorded on: a change that moves any bit
    of the physics shows here first."""
    expected = json.loads(BITS.read_text())
    recorded = expected.pop("recorded_with")
    if not _same_platform(recorded):
        pytest.skip(f"reference recorded with numpy {recorded['numpy']}, numba "
                    f"{recorded['numba']} on {recorded['machine']}: another libm or compiler "
                    "may round differently (the test above still holds it to 1e-10)")
    got = reference_runs()
    for name, rows in expected.items():
        assert got[name] == rows, name  # every float equal


def test_effects_at_their_neutral_values_change_no_bit():
    neutral = tuple((name, LIBRARY[name].default) for name in PHYSICAL_EFFECTS)
    a = Rover(terrain=hump())
    b = Rover(terrain=hump(), effects=neutral)
    for rover in (a, b):
        rover.run(np.full(4, 0.7), 0.4)
        rover.run(np.array([0.9, -0.2, 0.5, 1.0]), 0.2)
    assert a.snapshot().tobytes() == b.snapshot().tobytes()


# -- dynamics with effects -------------------------------------------------------------


# Mild values, so that the rover still drives on flat ground: at its 24 mm static
# sinkage K_b = 5e4 N/m³ already costs ≈ 3–5 N per wheel of a ≈ 5 N peak drawbar pull,
# and n1 = 0.5 lowers the pull beyond s ≈ 0.3 enough to stall it (both physics).
ALL_PHYSICAL = (("grouser", 0.02), ("bulldozing", 1e4), ("slip_sinkage", 0.2),
                ("exit_angle", 0.2))


def _quiet(rover: Rover, duty, steps: int = 300):
    """Step one at a time holding ``duty``; return the per-step speeds and wheel speeds."""
    v, omega = [], []
    for _ in range(steps):
        rover.step(duty)
        v.append(rover.truth().velocity_m_s)
        omega.append(rover.truth().omega_rad_s.copy())
    return np.array(v), np.array(omega)


@pytest.mark.parametrize("effects", [(("slip_sinkage", 0.5),), ALL_PHYSICAL],
                         ids=("slip_sinkage", "all"))
def test_a_stalled_rover_with_the_effects_does_not_chatter(effects):
    """The slip derivative through n1·|s| is left out of the implicit step: a rover that
    stalls on a slope with its wheels spinning, and one held at rest by the soil, must
    still settle without step-to-step oscillation."""
    spinning = Rover(terrain=slope(25.0, start_x_m=-50.0), effects=effects)
    spinning.run(np.full(4, 1.0), 3.0)
    v, omega = _quiet(spinning, np.full(4, 1.0))
    truth = spinning.truth()
    assert abs(truth.x_m) < 0.05 and np.all(np.abs(v) < 0.01)
    assert np.all(truth.slip > 0.95) and np.all(truth.omega_rad_s > 2.0)
    assert np.max(np.abs(np.diff(v))) < 1e-4
    assert np.max(np.abs(np.diff(omega, axis=0))) < 1e-3

    # Held by the soil like regularised stiction: it creeps back at a fraction of the
    # standstill speed, smoothly, as the plain rover does.
    held = Rover(terrain=slope(4.0, start_x_m=-50.0), effects=effects)
    held.run(np.zeros(4), 3.0)
    v, omega = _quiet(held, np.zeros(4))
    assert np.all(np.abs(v) < 2e-3) and np.all(np.abs(omega) < 0.05)
    assert np.max(np.abs(np.diff(v))) < 1e-6
    assert np.max(np.abs(np.diff(omega, axis=0))) < 1e-5


def test_a_rover_with_the_effects_comes_to_rest_without_duty():
    assert_comes_to_rest_without_duty(Rover(terrain=flat(), effects=ALL_PHYSICAL))


def test_grousers_carry_the_rover_farther_and_bulldozing_less_far():
    def distance(effects):
        rover = Rover(terrain=slope(4.3, start_x_m=0.5), effects=effects)
        rover.run(np.full(4, 0.5), 4.0)
        return rover.truth().x_m

    plain = distance(())
    assert distance((("grouser", 0.02),)) > plain + 0.02
    assert distance((("bulldozing", 8e5),)) < plain - 0.02


# -- the plant process's model loading ----------------------------------------------


def test_the_plant_builds_a_model_files_physical_part(tmp_path):
    model = WheelModel(effects=(("grouser", 0.02), ("bulldozing", 2e5),
                                ("dp_sensor_offset", 1.5)))
    path = tmp_path / "model.json"
    model.save(path)
    loaded = load_plant_model(path)
    assert loaded.effects == (("grouser", 0.02), ("bulldozing", 2e5))
    rover = build_rover({"kind": "flat"}, "bogie", 1e-3, loaded)
    assert rover.effects == loaded.effects
    assert "grouser=0.02" in describe_model(loaded, path) and str(path) in describe_model(
        loaded, path)
    assert "no effects" in describe_model(None)


@pytest.mark.parametrize("case", ["missing", "not-json", "not-a-model", "balanced", "bad-effect"])
def test_a_model_file_the_plant_cannot_run_is_one_sentence(tmp_path, case):
    path = tmp_path / "model.json"
    needles = {"missing": "cannot read", "not-json": "not valid JSON",
               "not-a-model": "not a rover-hil wheel model", "balanced": "vertical balance",
               "bad-effect": "unknown effect"}
    if case == "not-json":
        path.write_text("{")
    elif case == "not-a-model":
        path.write_text("{}")
    elif case == "balanced":
        WheelModel(options=ModelOptions(vertical_balance=True)).save(path)
    elif case == "bad-effect":
        data = WheelModel().to_dict()
        data["effects"] = [{"name": "paddles", "value": 1.0}]
        path.write_text(json.dumps(data))
    with pytest.raises(ModelFileError, match=needles[case]) as info:
        load_plant_model(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path))

