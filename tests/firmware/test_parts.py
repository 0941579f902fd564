"""Sensor models, duty output, watchdog, byte pacing and the baud-mismatch model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.actuators import DutyOutput, Watchdog
from firmware_sim.config import BoardConfig, SensorConfig
from firmware_sim.sensors import SensorModels
from protocol import FrameDecoder, encode
from rover_hil.link.pacing import LinePacer
from rover_hil.link.uart import resample
from tests.harness import flat_plant

BYTE_115200 = 10 / 115_200


@pytest.fixture(scope="module")
def plant_sample():
    plant = flat_plant()
    plant.step([(500, (0.5,) * 4)], (0.2, -0.2, 0.0, 0.0))
    return plant.sample


def test_encoder_counts_per_wheel_revolution():
    sensors = SensorModels(SensorConfig(encoder_counts_per_rev=4096), seed=0)
    assert sensors.encoder_counts([2 * math.pi, -1e-9, 0.0, math.pi]) == [4096, -1, 0, 2048]
    sensors.wheel_speed([0, 0, 0, 0], 1.0)
    speed = sensors.wheel_speed([4096, 2048, -1024, 0], 1.5)
    assert speed == pytest.approx([4 * math.pi, 2 * math.pi, -math.pi, 0.0])
    assert sensors.wheel_speed([4096, 2048, -1024, 0], 1.5) == speed  # no time passed: held


def test_potentiometer_readings_are_quantised_to_the_adc_step():
    config = SensorConfig(steering_adc_bits=8, steering_range_rad=1.0, steering_adc_noise_lsb=0.0)
    sensors = SensorModels(config, seed=0)
    step = 2.0 / 255
    angles = np.linspace(-1.2, 1.2, 97)
    readings = sensors.potentiometer(angles, np.zeros(angles.size))
    codes = (np.array(readings) + 1.0) / step
    assert np.allclose(codes, np.round(codes), atol=1e-9)
    inside = np.abs(angles) <= 1.0
    assert np.all(np.abs(np.array(readings)[inside] - angles[inside]) <= step / 2 + 1e-12)
    assert min(readings) == pytest.approx(-1.0) and max(readings) == pytest.approx(1.0)  # rails


def test_imu_noise_and_bias_are_seeded_and_have_the_configured_size(plant_sample):
    config = SensorConfig(accel_noise_m_s2=0.05, accel_bias_m_s2=0.2, gyro_noise_rad_s=0.01)
    a, b, c = (SensorModels(config, seed) for seed in (5, 5, 6))
    samples_a = [a.sample(plant_sample) for _ in range(3000)]
    samples_b = [b.sample(plant_sample) for _ in range(3000)]
    assert samples_a == samples_b  # same seed: bit for bit
    assert a.accel_bias_m_s2 != c.accel_bias_m_s2  # another seed: other biases
    accel = np.array([s["accel_m_s2"] for s in samples_a])
    assert accel.std(axis=0) == pytest.approx([0.05] * 3, rel=0.1)
    expected = np.array(plant_sample.specific_force_m_s2) + a.accel_bias_m_s2
    assert accel.mean(axis=0) == pytest.approx(expected, abs=0.005)
    gyro = np.array([s["gyro_rad_s"] for s in samples_a])
    assert gyro.std(axis=0) == pytest.approx([0.01] * 3, rel=0.1)


def test_duty_output_slews_towards_its_clamped_target():
    output = DutyOutput(limit=0.8, slew_rate_per_s=10.0, update_period_s=0.001)
    output.set_target([1.0, -1.0, 0.005, 0.0])
    assert output.target == [0.8, -0.8, 0.005, 0.0]
    for _ in range(5):
        output.update()
    assert output.applied == pytest.approx([0.05, -0.05, 0.005, 0.0])
    assert not output.settled
    for _ in range(100):
        output.update()
    assert output.settled and output.applied == [0.8, -0.8, 0.005, 0.0]
    output.force_zero()
    assert output.applied == [0.0] * 4 and output.settled


def test_watchdog_arms_on_the_first_command_and_a_zero_timeout_disables_it():
    dog = Watchdog(0.25)
    assert not dog.expired(1e9)
    dog.feed(10.0)
    assert not dog.expired(10.249) and dog.expired(10.25)
    dog.trip()
    assert dog.latched and not dog.expired(20.0)  # reported once
    dog.clear(0.0)
    dog.feed(30.0)
    assert not dog.expired(1e9)


def test_board_config_names_bad_values():
    with pytest.raises(ValueError, match="time mode"):
        BoardConfig(time_mode="fast")
    with pytest.raises(ValueError, match="duty limit"):
        BoardConfig(duty_limit=1.5)
    assert BoardConfig(time_mode="lockstep").telemetry_rate_hz == 0.0
    assert BoardConfig(time_mode="realtime").telemetry_rate_hz == 50.0


def test_the_pacer_releases_bytes_when_the_wire_would_have_delivered_them():
    pacer = LinePacer(115_200, chunk_bytes=16)
    frame = bytes(range(1, 88))
    assert pacer.push_tx(frame, 0.0) and pacer.push_tx(frame, 0.0)
    assert pacer.due_tx(15.5 * BYTE_115200) == b""  # not a whole chunk yet
    assert pacer.next_deadline() == pytest.approx(16 * BYTE_115200)
    assert pacer.due_tx(16.01 * BYTE_115200) == frame[:16]
    assert pacer.due_tx(20 * BYTE_115200) == b""  # less than a chunk waiting
    assert pacer.due_tx(86.99 * BYTE_115200) == frame[16:86]  # all that is in
    assert pacer.due_tx(87.01 * BYTE_115200) == frame[86:]  # the frame's end goes at once
    # The second frame queued behind the first: its last byte is in at 2 × 87 byte times.
    assert pacer.due_tx(173.9 * BYTE_115200) != b""
    assert pacer.queued_bytes == 1
    assert pacer.due_tx(174.01 * BYTE_115200) == frame[-1:]
    assert pacer.next_deadline() == math.inf


def test_the_pacer_drops_whole_frames_when_its_transmit_queue_is_full():
    pacer = LinePacer(115_200, tx_capacity_bytes=200)
    frame = bytes(87)
    assert pacer.push_tx(frame, 0.0) and pacer.push_tx(frame, 0.0)
    assert not pacer.push_tx(frame, 0.0)
    assert pacer.frames_dropped == 1 and pacer.queued_bytes == 174


def test_the_pacer_hands_over_each_frame_when_its_last_byte_is_in():
    pacer = LinePacer(115_200)
    first, second = encode("IDENTIFY_REQUEST", {}, 1), encode("IDENTIFY_REQUEST", {}, 2)
    ends: list[int] = []
    items = FrameDecoder().receive(first + second, ends)
    pacer.push_rx(items, ends, len(first + second), 0.0)
    assert pacer.due_rx(len(first) * BYTE_115200 * 0.999) == []
    ((arrived, frame),) = pacer.due_rx(len(first) * BYTE_115200 * 1.001)
    assert frame.raw == first and arrived == pytest.approx(len(first) * BYTE_115200)
    assert pacer.next_deadline() == pytest.approx((len(first) + len(second)) * BYTE_115200)
    ((arrived, frame),) = pacer.due_rx(1.0)  # late: still with the time it was in
    assert frame.raw == second and pacer.has_room
    assert arrived == pytest.approx((len(first) + len(second)) * BYTE_115200)


@settings(max_examples=60, deadline=None)
@given(sizes=st.lists(st.integers(1, 130), min_size=1, max_size=20),
       polls=st.lists(st.floats(0.0, 0.3), min_size=1, max_size=40))
def test_no_byte_leaves_the_pacer_before_its_time(sizes, polls):
    pacer = LinePacer(115_200, tx_capacity_bytes=10_000, chunk_bytes=8)
    for size in sizes:
        pacer.push_tx(bytes(size), 0.0)
    released = 0
    for now in sorted(polls) + [1.0]:
        released += len(pacer.due_tx(now))
        assert released <= now / BYTE_115200 + 1e-6
    assert released == sum(sizes)  # and nothing is lost


def test_a_matching_baud_rate_passes_bytes_unchanged():
    data = bytes(range(256))
    assert resample(data, 115_200, 115_200) == data


def test_a_receiver_at_half_the_speed_samples_every_other_bit():
    # 0xF0 sent at 230400 is 0 (start) 0000 1111 (LSB first) 1 (stop); a 115200 receiver
    # samples the sender's bits 3, 5, 7, …: 0, 1, 1, 1, 1, 1, 1, 1 → 0xFE, stop bit in idle.
    assert resample(b"\xf0", 230_400, 115_200) == b"\xfe"


@pytest.mark.parametrize("receiver", [9_600, 57_600, 230_400, 460_800])
def test_a_baud_mismatch_destroys_every_frame(receiver):
    stream = b"".join(encode("HEARTBEAT", {"time_s": i * 0.1}, i) for i in range(40))
    garbled = resample(stream, 115_200, receiver)
    decoder = FrameDecoder()
    assert decoder.feed(garbled) == []
    assert garbled != stream
