"""Each fault kind where it is implemented, in this process: the link's port wrapper on an
in-memory cable, the boards' sensors, PWM driver, reset and silence, and the motors'
physics in the plant, with the events in the truth log's fault file."""

from __future__ import annotations

import io

import numpy as np
import pytest

from firmware_sim.actuators import DutyOutput
from firmware_sim.config import BoardConfig
from firmware_sim.faults import BoardFaults
from protocol import ErrorCode, FrameDecoder, encode_message
from rover_hil.fault_catalog import parse_fault
from rover_hil.link.fault_injection import LinkFaultPort
from rover_hil.link.memory import memory_ports
from rover_hil.link.uart import resample
from rover_hil.plant.truth import FAULT_COLUMNS, fault_log_path
from rover_hil.units import WHEELS
from tests.harness import boards_on_a_cable, flat_plant


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _serial(seed=3, clock=None):
    host, boards = memory_ports(capacity_bytes=1 << 22)
    port = LinkFaultPort(boards, link="serial", seed=seed, **({"clock": clock} if clock else {}))
    return host, port


def _through(port, host, data: bytes, chunk: int) -> bytes:
    for i in range(0, len(data), chunk):
        port.write(data[i:i + chunk])
    return host.read(1 << 22, 0.0)


PAYLOAD = np.random.default_rng(0).integers(1, 256, 20_000, dtype=np.uint8).tobytes()


def test_byte_loss_and_bit_errors_hit_each_byte_and_bit_whatever_the_chunking():
    outputs = []
    for chunk in (1, 7, 4096):
        host, port = _serial()
        port.start("byte_loss", {"rate": 0.1, "to": "host"})
        outputs.append(_through(port, host, PAYLOAD, chunk))
        assert len(PAYLOAD) - len(outputs[-1]) == port.tally()["to_host.bytes_lost"]
    assert outputs[0] == outputs[1] == outputs[2]
    assert 0.08 < 1 - len(outputs[0]) / len(PAYLOAD) < 0.12
    host, port = _serial()
    port.start("bit_errors", {"ber": 0.001, "to": "both"})
    out = _through(port, host, PAYLOAD, 333)
    flipped = int(np.unpackbits(np.frombuffer(out, np.uint8) ^ np.frombuffer(PAYLOAD, np.uint8)).sum())
    assert flipped == port.tally()["to_host.bits_flipped"] > 100
    port.stop("bit_errors", {"ber": 0.001, "to": "both"})
    assert _through(port, host, PAYLOAD, 333) == PAYLOAD  # off again


def test_a_direction_is_hit_only_when_asked_and_the_boards_read_what_the_host_sends():
    host, port = _serial()
    port.start("byte_loss", {"rate": 0.5, "to": "boards"})
    assert _through(port, host, PAYLOAD[:1000], 100) == PAYLOAD[:1000]
    host.write(PAYLOAD[:1000])
    got = port.read(1 << 20, 0.1)
    assert len(got) == 1000 - port.tally()["to_boards.bytes_lost"] < 600


def test_frame_drop_drops_whole_frames_and_garbage_comes_once():
    frames = b"".join(encode_message("HEARTBEAT", {"time_s": 0.01 * i}, i).raw for i in range(200))
    host, port = _serial()
    port.start("frame_drop", {"rate": 0.25, "to": "host"})
    decoded = FrameDecoder().feed(_through(port, host, frames, 50))
    assert len(decoded) == 200 - port.tally()["to_host.frames_dropped"]
    assert all(f.msg_type == "HEARTBEAT" for f in decoded) and 30 < len(decoded) < 170
    port.stop("frame_drop", {"rate": 0.25, "to": "host"})
    port.start("garbage_burst", {"count": 300, "to": "host"})
    assert len(_through(port, host, b"", 1)) == 0 and len(_through(port, host, b"x", 1)) == 301


def test_baud_mismatch_is_the_uart_model_both_ways():
    host, port = _serial()
    port.start("baud_mismatch", {"baud": 9600})
    assert _through(port, host, PAYLOAD[:500], 500) == resample(PAYLOAD[:500], 9600, 115_200)
    host.write(PAYLOAD[:500])
    assert port.read(1 << 20, 0.1) == resample(PAYLOAD[:500], 115_200, 9600)


def test_latency_holds_units_in_order_until_due_and_a_disconnect_passes_nothing():
    clock = _Clock()
    host, port = _serial(clock=clock)
    port.start("latency", {"delay_s": 0.05, "jitter_s": 0.02, "to": "both"})
    port.write(b"abc")
    clock.now = 0.01
    port.write(b"def")
    assert host.read(100, 0.0) == b""
    clock.now = 0.2
    port.read(100, 0.0)  # the boards' loop reading is what lets due bytes out
    assert host.read(100, 0.0) == b"abcdef"
    host.write(b"xyz")
    assert port.read(100, 0.0) == b""  # held on its way in
    clock.now = 0.4
    assert port.read(100, 0.0) == b"xyz"
    port.stop("latency", {"delay_s": 0.05, "jitter_s": 0.02, "to": "both"})
    port.start("disconnect", {})
    port.write(b"lost")
    host.write(b"lost too")
    assert port.read(100, 0.0) == b"" and host.read(100, 0.0) == b""
    port.stop("disconnect", {})
    port.write(b"back")
    assert host.read(100, 0.0) == b"back"
    assert port.tally()["units_lost_cut"] == 12


def test_can_error_frames_take_the_boards_bus_off_and_lose_the_message_being_sent():
    sent = []

    class Bus:
        name = "bus"

        def write(self, frames):
            sent.extend(frames)

        def read(self, n, timeout):
            return []

        def reset_input(self):
            pass

        def close(self):
            pass

    port = LinkFaultPort(Bus(), link="can", seed=1)
    port.start("can_error_frames", {"rate": 0.9})
    message = [(0x21, bytes([i])) for i in range(13)]
    for _ in range(10):
        port.write(message)
    tally = port.tally()
    assert tally["to_host.bus_off_events"] >= 1
    assert len(sent) == 130 - tally["to_host.can_frames_lost_bus_off"]
    port.stop("can_error_frames", {"rate": 0.9})
    port.write(message)
    assert sent[-13:] == message


def test_a_stuck_pwm_driver_ignores_commands_and_the_watchdog():
    output = DutyOutput(1.0, 10.0, 0.001)
    output.set_target([0.8] * 4)
    output.stick(0, 0.4)
    for _ in range(100):
        output.update()
    assert output.applied == [0.4, 0.8, 0.8, 0.8] and output.settled
    output.force_zero()
    assert output.applied == [0.4, 0.0, 0.0, 0.0]
    output.stick(0, None)
    assert output.applied[0] == 0.4 and not output.settled  # slews down from there
    output.update()
    assert output.applied[0] == pytest.approx(0.39)


def _boards(*specs, truth=None):
    faults = BoardFaults([parse_fault(s) for s in specs], seed=0)
    wire, board = boards_on_a_cable(BoardConfig(time_mode="lockstep"), flat_plant(truth),
                                    faults=faults)
    return wire, board


def _exchange(wire, board, name, fields, seq, now=0.0):
    wire.write(encode_message(name, fields, seq).raw)
    for _, item in board.link.poll(0.0):
        board.receive(item, now)
    return FrameDecoder().feed(wire.read(1 << 20, 0.0))


def _duty(cycle, value=0.6):
    return {"cycle": cycle, **{f"duty_{w}": value for w in WHEELS},
            **{f"steer_setpoint_{w}_rad": 0.0 for w in WHEELS}}


def test_sensor_faults_act_on_what_the_boards_read():
    wire, board = _boards("encoder_stuck:wheel=fr@0.2+0.2", "velocity_sensor_lost@0.3",
                          "inclinometer_stuck@0.2", "encoder_dropout:wheel=rl,rate=1@0.2+0.1")
    replies = [_exchange(wire, board, "SET_DUTY", _duty(c), c)[0].fields for c in range(1, 51)]
    stuck = [r["encoder_count_fr"] for r in replies[20:40]]
    assert len(set(stuck)) == 1 and replies[45]["encoder_count_fr"] > stuck[0] + 100
    assert all(r["omega_rl_rad_s"] == 0.0 for r in replies[20:30])
    assert replies[35]["omega_rl_rad_s"] > 0.5
    # Dropped pulses never come back: rl lags fl by what was lost.
    assert replies[49]["encoder_count_fl"] - replies[49]["encoder_count_rl"] > 100
    assert len({r["incline_pitch_rad"] for r in replies[20:]}) == 1
    assert all(r["external_velocity_flags"] & 1 for r in replies[:29])
    assert not any(r["external_velocity_flags"] & 1 for r in replies[30:])


def test_a_board_reset_restarts_the_sequence_and_refuses_commands_until_identified_and_configured():
    wire, board = _boards("board_reset@0.1")
    for cycle in range(1, 11):
        (reply,) = _exchange(wire, board, "SET_DUTY", _duty(cycle), cycle)
    assert reply.seq == 9 and reply.msg_type == "TELEMETRY"
    (nack,) = _exchange(wire, board, "SET_DUTY", _duty(11), 11)
    assert nack.msg_type == "NACK" and nack.seq == 0
    assert nack.fields["error_code"] == ErrorCode.BAD_STATE
    assert board.output.applied == [0.0] * 4
    (nack,) = _exchange(wire, board, "CONFIGURE", {"telemetry_rate_hz": 0, "watchdog_timeout_s": 1}, 12)
    assert nack.msg_type == "ACK"  # configured, but not identified: still refused
    (nack,) = _exchange(wire, board, "SET_DUTY", _duty(12), 13)
    assert nack.msg_type == "NACK"
    _exchange(wire, board, "IDENTIFY_REQUEST", {}, 14)
    _exchange(wire, board, "CONFIGURE", {"telemetry_rate_hz": 0, "watchdog_timeout_s": 1}, 15)
    (reply,) = _exchange(wire, board, "SET_DUTY", _duty(13), 16)
    assert reply.msg_type == "TELEMETRY" and reply.fields["cycle"] == 13


def test_a_silent_board_answers_nothing_and_runs_the_plant_on_the_clock_until_it_speaks_again():
    wire, board = _boards("board_silent@0.05+1.4")
    for cycle in range(1, 6):
        _exchange(wire, board, "SET_DUTY", _duty(cycle), cycle, now=0.0)
    assert _exchange(wire, board, "SET_DUTY", _duty(6), 6, now=0.0) == []  # silent from 0.05 s
    # Lockstep, but cut off: time passes on the wall clock; the watchdog (1 s) still trips.
    for now in np.arange(0.0, 1.6, 0.01):
        board.poll(float(now))
    assert board.time_s == pytest.approx(0.05 + 1.4, abs=0.03)  # ended, lockstep again
    assert board.counters.watchdog_trips == 1 and board.output.applied == [0.0] * 4
    assert wire.read(1 << 20, 0.0) == b""  # not even the watchdog's FAULT
    (nack,) = _exchange(wire, board, "SET_DUTY", _duty(7), 7, now=1.6)
    assert nack.msg_type == "NACK"  # the watchdog's fault is latched: the host must configure


def test_the_motors_physics_faults_reach_the_plant_and_every_event_its_fault_file(tmp_path):
    truth_path = tmp_path / "truth.csv"
    with open(truth_path, "w") as truth:
        wire, board = _boards("motor_stall:wheel=fl@0.1+0.1", "open_circuit:wheel=fr@0.1",
                              "torque_loss:wheel=rl,fraction=0.75@0.1", "board_reset@0.5",
                              truth=truth)  # the run ends before the reset
        samples = []
        for cycle in range(1, 31):
            _exchange(wire, board, "SET_DUTY", _duty(cycle, 0.8), cycle)
            samples.append(board.plant.server.rover.truth())
        board.faults.finish(0.0)
    during, after = samples[15], samples[25]
    assert during.omega_rad_s[0] == 0.0 and during.current_A[0] == 2.0  # stalled, limited
    assert after.omega_rad_s[0] > 1.0  # released
    assert during.current_A[1] == 0.0 == during.motor_torque_Nm[1]  # open circuit
    per_amp = during.motor_torque_Nm[2:] / during.current_A[2:]
    assert per_amp[0] == pytest.approx(0.25 * per_amp[1], rel=1e-12)
    rows = fault_log_path(truth_path).read_text().splitlines()
    assert rows[0] == ",".join(FAULT_COLUMNS)
    events = [row.split(",")[2:4] for row in rows[1:]]
    assert events[:4] == [["scheduled", k] for k in ("motor_stall", "open_circuit", "torque_loss",
                                                     "board_reset")]
    assert ["start", "motor_stall"] in events and ["end", "motor_stall"] in events
    assert events[-2:] == [["end", "open_circuit"], ["end", "torque_loss"]]  # on till the end
    assert len(events) == 4 + 3 * 2


def test_a_plant_in_memory_keeps_its_events(tmp_path):
    stream = io.StringIO()
    wire, board = _boards("imu_bias_step:accel_m_s2=1@0.02", truth=stream)
    for cycle in range(1, 5):
        _exchange(wire, board, "SET_DUTY", _duty(cycle), cycle)
    events = board.plant.server.truth.events
    assert [e["event"] for e in events] == ["scheduled", "start"]
    assert float(events[1]["time_s"]) == pytest.approx(0.02)


def test_in_real_time_a_fault_starts_and_ends_on_the_boards_clock():
    faults = BoardFaults([parse_fault("encoder_stuck:wheel=fl@0.2+0.2")], seed=0)
    wire, board = boards_on_a_cable(BoardConfig(time_mode="realtime", telemetry_rate_hz=50.0),
                                    flat_plant(), faults=faults)
    _exchange(wire, board, "SET_DUTY", _duty(1), 0, now=0.0)
    telemetry = []
    for now in np.arange(0.0, 0.6, 0.005):
        board.poll(float(now))
        if float(now) < 0.55:  # keep the watchdog fed
            wire.write(encode_message("SET_DUTY", _duty(2), 1).raw)
            for _, item in board.link.poll(0.0):
                board.receive(item, float(now))
        telemetry += [f.fields for f in FrameDecoder().feed(wire.read(1 << 20, 0.0))
                      if f.msg_type == "TELEMETRY"]
    by_time = [(t["time_s"], t["encoder_count_fl"]) for t in telemetry]
    stuck = {c for t, c in by_time if 0.23 < t < 0.39}
    assert len(stuck) == 1
    assert len({c for t, c in by_time if t > 0.42}) > 3
