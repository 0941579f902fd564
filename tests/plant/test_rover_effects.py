"""Each rover effect as the plant runs it: neutral is the plant without it, to the bit,
and switched on it changes what its physics says it changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rover_hil.plant.effects import LIBRARY, RoverEffectError, parse_effect
from rover_hil.plant.rover import Rover
from rover_hil.plant.terrain import flat

DUTY = [0.6] * 4


def _run(effects=(), seconds=3.0, duty=DUTY):
    rover = Rover(terrain=flat(), rover_effects=effects)
    rover.run(duty, seconds)
    return rover


@pytest.mark.parametrize("name", list(LIBRARY))
def test_an_effect_at_its_neutral_values_is_the_plant_without_it(name):
    neutral = _run(((name, LIBRARY[name].defaults),))
    np.testing.assert_array_equal(neutral.snapshot(), _run().snapshot())
    assert neutral.sensed() == _run().sensed()


def test_motor_friction_slows_the_wheels_and_draws_more_current():
    plain, rubbing = _run(), _run((("motor_friction", (0.2, 0.02)),))
    assert rubbing.truth().omega_rad_s.mean() < plain.truth().omega_rad_s.mean()
    assert rubbing.truth().current_A.mean() > plain.truth().current_A.mean()


def test_a_duty_inside_the_deadband_drives_nothing():
    stalled = _run((("pwm_deadband", (0.2,)),), duty=[0.15] * 4)
    assert np.all(stalled.truth().omega_rad_s == 0.0)
    assert _run(duty=[0.15] * 4).truth().omega_rad_s.min() > 0.0


def test_a_larger_rolling_radius_travels_further_on_the_same_wheel_turns():
    plain, larger = _run(), _run((("wheel_radius_error", (0.1,)),))
    ratio = larger.truth().x_m / plain.truth().x_m
    assert 1.03 < ratio < 1.12


def test_an_unmodelled_slope_pitches_the_rover_and_holds_it_back():
    plain, uphill = _run(), _run((("unmodelled_slope", (3.0,)),))
    assert uphill.truth().pitch_rad == pytest.approx(math.radians(3.0), abs=2e-3)
    assert uphill.truth().x_m < plain.truth().x_m


def test_a_shorter_sinkage_lag_sinks_the_wheels_sooner():
    slow, fast = _run(seconds=1.0), _run((("sinkage_lag", (0.5,)),), seconds=1.0)
    assert fast.truth().sinkage_kinetic_m.mean() > slow.truth().sinkage_kinetic_m.mean()


def test_sensor_effects_change_the_reading_and_not_the_motion():
    plain = _run(seconds=0.5)
    biased = _run((("imu_bias", (0.3,)),), seconds=0.5)
    np.testing.assert_array_equal(biased.snapshot(), plain.snapshot())
    assert biased.sensed().accel_m_s2 == pytest.approx(plain.sensed().accel_m_s2 + 0.3)
    # a lagging velocity sensor reads less while the rover speeds up
    rover = Rover(terrain=flat(), rover_effects=(("velocity_sensor_lag", (0.5,)),))
    for _ in range(50):
        rover.run(DUTY, 0.01)
        reading = rover.sensed()
    assert 0.0 < reading.velocity_m_s < 0.8 * rover.truth().velocity_m_s


def test_effect_specs_name_what_is_wrong():
    assert parse_effect("motor_friction=0.2") == ("motor_friction", (0.2, 0.0))
    assert parse_effect("motor_friction=0.2,0.01") == ("motor_friction", (0.2, 0.01))
    for text, needle in (("motor_frictio=0.2", "did you mean motor_friction"),
                         ("motor_friction", "NAME=VALUE"), ("imu_bias=x", "not a number"),
                         ("pwm_deadband=0.5", "outside its range"),
                         ("pwm_deadband=0.1,0.2", "takes 1 value \\(deadband\\), got 2")):
        with pytest.raises(RoverEffectError, match=needle):
            parse_effect(text)
