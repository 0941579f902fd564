"""The plant as its own process, and the channel the boards use to talk to it."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import pytest

from firmware_sim.plant_link import InProcessPlant, PlantError, PlantLink
from rover_hil.plant.process import (
    REQUEST,
    TRUTH_COLUMNS,
    body_rates,
    specific_force,
)

G = 9.81
DUTY = (0.6, 0.6, 0.6, 0.6)
STEER = (0.1, 0.1, 0.0, 0.0)


def test_the_plant_process_steps_logs_truth_and_exits_cleanly(tmp_path):
    truth = tmp_path / "truth.csv"
    plant = PlantLink(terrain="slope:4:0.3", truth_log=str(truth))
    try:
        plant.wait_ready(240)
        assert plant.dt_s == 1e-3 and plant.current_limit_A == 2.0
        for _ in range(100):
            sample = plant.step(10, DUTY, STEER)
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


@pytest.mark.parametrize("busy_wait", [False, True])
def test_the_process_gives_the_same_bits_as_the_physics_in_process(busy_wait):
    local = InProcessPlant(terrain="hump")
    remote = PlantLink(terrain="hump", busy_wait=busy_wait)
    try:
        remote.wait_ready(240)
        for n in (0, 1, 10, 37, 500):
            a, b = local.step(n, DUTY, STEER), remote.step(n, DUTY, STEER)
            assert [getattr(a, s) for s in a.__slots__] == [getattr(b, s) for s in b.__slots__]
    finally:
        remote.close()


def test_the_plant_ends_when_its_channel_closes():
    plant = PlantLink()
    plant.wait_ready(240)
    plant.process.stdin.close()  # what the boards' death looks like from the plant
    assert plant.process.wait(30) == 0
    plant.close()


def test_a_plant_that_cannot_start_says_why():
    plant = PlantLink(terrain="nowhere")
    with pytest.raises(PlantError, match="unknown terrain"):
        plant.wait_ready(240)
    plant.close()


def test_a_malformed_request_stops_the_plant_with_a_message():
    process = subprocess.Popen([sys.executable, "-m", "rover_hil.plant.process"],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.read(20)  # HELLO
    process.stdin.write(REQUEST.pack(99, 1, *(0.0,) * 8))
    process.stdin.flush()
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1 and b"unknown request op 99" in stderr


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


def test_the_plant_gives_up_its_cpu_after_each_reply_before_it_logs_truth(monkeypatch):
    """The boards wait for the reply, the truth row does not: on a shared CPU the plant
    lets whoever is queued there (the boards) run before it writes the row."""
    import io
    import os

    from rover_hil.plant import process

    events = []

    class Truth(io.StringIO):
        def write(self, text):
            events.append("truth")
            return super().write(text)

    write_all = process._write_all
    monkeypatch.setattr(process, "_write_all", lambda fd, data: (events.append("reply"),
                                                                  write_all(fd, data)))
    monkeypatch.setattr(process.os, "sched_yield", lambda: events.append("yield"))
    server = process.PlantServer(process.build_rover("flat", "bogie", 1e-3), Truth())
    requests_r, requests_w = os.pipe()
    replies_r, replies_w = os.pipe()
    os.write(requests_w, REQUEST.pack(process.OP_STEP, 10, *DUTY, *STEER) * 2)
    os.close(requests_w)  # end of file after the two requests
    events.clear()
    try:
        process.serve(server, requests_r, replies_w)
    finally:
        for fd in (requests_r, replies_r, replies_w):
            os.close(fd)
    assert events == ["reply"] + ["reply", "yield", "truth"] * 2  # hello, then each request
