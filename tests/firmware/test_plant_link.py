"""The plant as its own process, and the channel the boards use to talk to it."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import pytest

from firmware_sim.plant_link import PlantError, PlantLink
from rover_hil.plant.build import build_rover
from rover_hil.plant.channel import REQUEST, SEGMENT, pack_step
from rover_hil.plant.sensing import body_rates, specific_force
from rover_hil.plant.server import InProcessPlant
from rover_hil.plant.truth import TRUTH_COLUMNS
from rover_hil.units import GRAVITY_M_S2 as G

DUTY = (0.6, 0.6, 0.6, 0.6)
STEER = (0.1, 0.1, 0.0, 0.0)
SLOPE = {"kind": "slope", "angle_deg": 4.0, "start_x_m": 0.3}
HUMP = {"kind": "hump"}


def test_the_plant_process_steps_logs_truth_and_exits_cleanly(tmp_path):
    truth = tmp_path / "truth.csv"
    plant = PlantLink(terrain=SLOPE, truth_log=str(truth))
    try:
        plant.wait_ready(240)
        assert plant.dt_s == 1e-3 and plant.current_limit_A == 2.0
        for _ in range(100):
            sample = plant.step([(10, DUTY)], STEER)
        assert sample.time_s == pytest.approx(1.0) and sample.steps == 1000
        assert len(sample.wheel_angle_rad) == 4 and sample.omega_rad_s[0] > 1.0
        assert sample.steering_rad[0] == pytest.approx(0.1, abs=1e-3)  # servo settled
        assert sample.velocity_m_s > 0.05
    finally:
        plant.close()
    assert plant.process.returncode == 0
    with open(truth, newline="") as stream:
        rows = list(csv.reader(stream))
    assert tuple(rows[0]) == TRUTH_COLUMNS
    assert len(rows) == 1 + 1 + 100  # header, t = 0, one row per stepping request
    last = dict(zip(rows[0], rows[-1], strict=True))
    assert float(last["time_s"]) == pytest.approx(1.0)
    assert float(last["duty_fl"]) == 0.6 and float(last["x_m"]) > 0.05
    for name in ("slip_fl", "load_N_rr", "sinkage_m_fl", "drawbar_pull_N_fl"):
        assert math.isfinite(float(last[name]))


def test_one_request_carries_the_periods_duty_segments():
    """Three segments in one request give the same plant as three requests, and the truth
    log's row holds the last segment's duties."""
    import io

    one_stream, three_stream = io.StringIO(), io.StringIO()
    one = InProcessPlant(build_rover(HUMP), one_stream)
    three = InProcessPlant(build_rover(HUMP), three_stream)
    segments = [(1, (0.1,) * 4), (1, (0.2,) * 4), (8, (0.3,) * 4)]
    for _ in range(20):
        a = one.step(segments, STEER)
        for segment in segments:
            b = three.step([segment], STEER)
    assert [getattr(a, s) for s in a.__slots__] == [getattr(b, s) for s in b.__slots__]
    # (+ the sample each takes at start-up)
    assert one.requests == 1 + 20 and three.requests == 1 + 60 and one.steps == three.steps == 200
    rows = list(csv.DictReader(io.StringIO(one_stream.getvalue())))
    assert len(rows) == 1 + 20 and float(rows[-1]["duty_rr"]) == 0.3


def test_the_process_gives_the_same_bits_as_the_physics_in_process():
    local = InProcessPlant(build_rover(HUMP))
    remote = PlantLink(terrain=HUMP)
    try:
        remote.wait_ready(240)
        for n in (0, 1, 10, 37, 500):
            segments = [(n, DUTY)] if n < 10 else [(3, (0.2,) * 4), (n - 3, DUTY)]
            a, b = local.step(segments, STEER), remote.step(segments, STEER)
            assert [getattr(a, s) for s in a.__slots__] == [getattr(b, s) for s in b.__slots__]
    finally:
        remote.close()


def test_the_plant_ends_when_its_channel_closes():
    plant = PlantLink(terrain={"kind": "flat"})
    plant.wait_ready(240)
    plant.process.stdin.close()  # what the boards' death looks like from the plant
    assert plant.process.wait(30) == 0
    plant.close()


def test_a_plant_that_cannot_start_says_why():
    plant = PlantLink(terrain={"kind": "nowhere"})
    with pytest.raises(PlantError, match="unknown terrain"):
        plant.wait_ready(240)
    plant.close()


@pytest.mark.parametrize(("request_bytes", "message"), [
    (REQUEST.pack(99, 0, *(0.0,) * 4), b"unknown request op 99"),
    (REQUEST.pack(1, 1, *(0.0,) * 4) + SEGMENT.pack(10, 1.5, 0.0, 0.0, 0.0), b"outside [-1, 1]"),
    (pack_step([(10, DUTY)], (math.nan, 0.0, 0.0, 0.0)), b"non-finite steering"),
])
def test_a_malformed_request_stops_the_plant_with_a_message(request_bytes, message):
    process = subprocess.Popen([sys.executable, "-m", "rover_hil.plant"],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.read(20)  # HELLO
    process.stdin.write(request_bytes)
    process.stdin.flush()
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1 and message in stderr


def test_specific_force_is_what_an_accelerometer_reads():
    assert specific_force(0.0, 0.0, 0.0) == pytest.approx((0.0, 0.0, G))
    # At rest, nose up on a slope: gravity's component along the body's x axis.
    assert specific_force(0.0, 0.1, 0.0) == pytest.approx((G * math.sin(0.1), 0.0, G * math.cos(0.1)))
    assert specific_force(0.5, 0.0, 0.0)[0] == pytest.approx(0.5)
    # Left side up (positive roll): the reading points towards +y, the body's left.
    assert specific_force(0.0, 0.0, 0.2)[1] == pytest.approx(G * math.sin(0.2))


def test_body_rates_follow_the_right_hand_axes():
    # A nose-up pitch rate is a negative rate about y (y to the left).
    assert body_rates(0.3, 0.0, 0.0) == pytest.approx((0.0, -0.3, 0.0))
    assert body_rates(0.0, 0.2, 0.0) == pytest.approx((0.2, 0.0, 0.0))
