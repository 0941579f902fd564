"""The four-wheel rover: suspension statics, the hump, and deterministic dynamics."""

import math

import numpy as np
import pytest

from rover_hil.plant.rover import Rover, RoverGeometry
from rover_hil.plant.terrain import (
    TerrainError,
    flat,
    hump,
    parse_terrain,
    piecewise,
    slope,
    terrain_from_spec,
)
from rover_hil.reports import paper
from rover_hil.units import GRAVITY_M_S2

WEIGHT_N = 25.0 * GRAVITY_M_S2


@pytest.mark.parametrize("suspension", ["bogie", "rigid"])
def test_static_loads_sum_to_the_weight_on_flat_ground(suspension):
    rover = Rover(geometry=RoverGeometry(suspension=suspension), terrain=flat())
    loads = rover.static_loads(0.0)
    assert loads.sum() == pytest.approx(WEIGHT_N, rel=1e-9)
    np.testing.assert_allclose(loads, WEIGHT_N / 4, rtol=1e-9)


@pytest.mark.parametrize("suspension", ["bogie", "rigid"])
@pytest.mark.parametrize("angle_deg", [5.0, 15.0, -10.0])
def test_loads_on_a_slope_split_as_statics_says(suspension, angle_deg):
    geometry = RoverGeometry(suspension=suspension)
    rover = Rover(geometry=geometry, terrain=slope(angle_deg, start_x_m=-50.0))
    loads = rover.static_loads(0.0)
    pitch = rover.truth().pitch_rad
    # The rigid chassis's rear wheels sink deeper under their larger load: it pitches
    # a little more than the ground.
    assert pitch == pytest.approx(math.radians(angle_deg), abs=2e-3 if suspension == "bogie" else 1e-2)
    # Moments about the front contact: weight's normal part at L/2, its slope part at h.
    front = WEIGHT_N * (math.cos(pitch) / 2
                        - math.sin(pitch) * geometry.cg_height_m / geometry.wheelbase_m)
    assert loads[:2].sum() == pytest.approx(front, rel=1e-6)
    assert loads.sum() == pytest.approx(WEIGHT_N * math.cos(pitch), rel=1e-6)
    assert loads[0] == pytest.approx(loads[1], rel=1e-6)


def test_over_the_hump_the_bogie_keeps_loads_far_more_even_than_a_rigid_chassis():
    figure = paper.fig10()
    ratios = {}
    for suspension in ("rigid", "bogie"):
        loads = np.column_stack([figure.columns[f"load_N_{suspension}_wheel{w}"]
                                 for w in range(1, 5)])
        ratios[suspension] = loads.max(axis=1) / np.maximum(loads.min(axis=1), 1e-3)
        assert loads.sum(axis=1).min() > 0.85 * WEIGHT_N
    assert ratios["bogie"].max() < 2.0
    assert ratios["rigid"].max() > 10 * ratios["bogie"].max()


def test_rigid_chassis_loads_and_unloads_diagonal_pairs_on_the_hump():
    rover = Rover(geometry=RoverGeometry(suspension="rigid"), terrain=hump(side="left"))
    # Wheel 3 (rear-left) on the hump: wheels 3 and 2 carry it, 1 and 4 unload (Fig. 10).
    x = 6.0 + 0.35 + 0.1
    loads = rover.static_loads(x)
    assert min(loads[1], loads[2]) > 2 * max(loads[0], loads[3])


def _drive(suspension="bogie", seconds=3.0, duty=0.6):
    rover = Rover(geometry=RoverGeometry(suspension=suspension), terrain=hump())
    rover.run(np.full(4, duty), seconds)
    return rover


@pytest.mark.parametrize("suspension", ["bogie", "rigid"])
def test_dynamics_are_bit_for_bit_deterministic(suspension):
    a, b = _drive(suspension), _drive(suspension)
    assert a.state.tobytes() == b.state.tobytes()


def test_stepping_one_at_a_time_equals_the_compiled_loop():
    looped = _drive(seconds=0.5)
    stepped = Rover(terrain=hump())
    for _ in range(500):
        stepped.step(np.full(4, 0.6))
    assert looped.state.tobytes() == stepped.state.tobytes()


def test_constant_duty_on_flat_reaches_a_steady_speed_with_small_slip():
    rover = Rover(terrain=flat())
    rover.run(np.full(4, 0.5), 30.0)
    first = rover.truth()
    rover.run(np.full(4, 0.5), 1.0)
    truth = rover.truth()
    assert truth.velocity_m_s == pytest.approx(first.velocity_m_s, rel=1e-3)
    assert 0.1 < truth.velocity_m_s < 0.5 * 0.09 * 2 * 2.99  # below half no-load speed·r·2
    assert np.all((truth.slip > 0) & (truth.slip < 0.2))
    # After five sinkage time constants the lag sits on c2·s.
    np.testing.assert_allclose(truth.sinkage_kinetic_m, 0.025 * truth.slip, rtol=1e-3)


def test_rover_comes_to_rest_without_duty():
    assert_comes_to_rest_without_duty(Rover(terrain=flat()))


def assert_comes_to_rest_without_duty(rover: Rover) -> None:
    rover.run(np.full(4, 0.8), 3.0)
    assert rover.truth().velocity_m_s > 0.1
    rover.run(np.zeros(4), 5.0)
    assert abs(rover.truth().velocity_m_s) < 2e-3
    assert np.all(np.abs(rover.truth().omega_rad_s) < 0.05)


def test_too_steep_a_slope_stops_the_rover_and_spins_its_wheels_into_the_soil():
    rover = Rover(terrain=slope(25.0, start_x_m=-50.0))
    rover.run(np.full(4, 1.0), 1.0)
    early = rover.truth()
    rover.run(np.full(4, 1.0), 2.0)
    truth = rover.truth()
    assert abs(truth.x_m) < 0.05 and abs(truth.velocity_m_s) < 0.01
    assert np.all(truth.slip > 0.95)
    assert np.all(truth.omega_rad_s > 2.0)
    assert np.all(truth.sinkage_kinetic_m > early.sinkage_kinetic_m + 0.003)


def test_terrain_names_and_errors():
    def named(text):
        return terrain_from_spec(parse_terrain(text))

    assert named("slope:10:4").height_m(5.0) == pytest.approx(math.tan(math.radians(10)))
    assert named("hump:0.3:right").height_m(6.0, "right") == pytest.approx(0.3)
    with pytest.raises(TerrainError, match="unknown terrain"):
        named("moon")
    with pytest.raises(TerrainError, match="strictly increasing"):
        piecewise([0, 0, 1], [0, 0, 0])


def test_rover_drives_its_wheels_through_the_motor_model():
    from rover_hil.wheel.motor import Motor

    rover = Rover(terrain=flat())
    rover.run(np.full(4, 0.7), 2.0)
    omega_before = rover.truth().omega_rad_s
    duty = np.array([0.7, 0.3, -0.2, 1.0])
    rover.step(duty)
    truth = rover.truth()
    motor = Motor()
    np.testing.assert_allclose(truth.current_A, motor.current_A(duty, omega_before), rtol=1e-12)
    np.testing.assert_allclose(truth.motor_torque_Nm,
                               motor.p.torque_per_amp_at_wheel * truth.current_A, rtol=1e-12)
