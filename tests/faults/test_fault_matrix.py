"""The fault matrix: every fault kind against a short Fig. 12 run in lockstep, over serial
(a pty) and CAN (the emulated SLCAN adapter), with what must hold with today's station:
the run finishes, or stops with a clear reason; the wheels are safe once the host has
lost control; the host's log holds every frame and every counted error; the fault is in
the truth log's fault file at its time; and the fault did what it says.

The cases run three at a time (each is two processes and a host thread, mostly waiting)
in one module fixture; each case is then its own test. docs/faults.md has the table
(`python -m tests.faults.matrix`, or ROVER_HIL_FAULT_TABLE=FILE while this test runs)."""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from protocol import DUTY_FIELDS, ExternalVelocityFlags
from protocol.can import ERROR_COUNTERS as CAN_ERRORS
from protocol.can import SEGMENTS as CAN_SEGMENTS
from protocol.framing import MAX_WIRE_LEN
from protocol.stream import ERROR_COUNTERS as SERIAL_ERRORS
from rover_hil.fault_catalog import KINDS, parse_fault
from rover_hil.units import WHEELS

from .matrix import FAULT_AT_S, RUN_S, STATION, WORKERS, cases, markdown, run_case, window_s

pytestmark = pytest.mark.slow  # minutes: see docs/faults.md
CASES = cases()
STOPS = {"disconnect", "bus_off", "baud_mismatch", "board_silent"}
PERIOD_S = 0.01  # the lockstep control period (telemetry rate 0)
LONGEST_MESSAGE_BYTES = {  # on the wire: a stuffed frame; on CAN: a message's segments
    "serial": MAX_WIRE_LEN,
    "can": max(sum(s.layout.size for s in CAN_SEGMENTS if s.message == message)
               for message in {s.message for s in CAN_SEGMENTS}),
}


@pytest.fixture(scope="module")
def outcomes(request, tmp_path_factory):
    """The outcome of every case selected in this session (``-k`` runs fewer)."""
    folder = tmp_path_factory.mktemp("matrix")
    selected = [(item.callspec.params["kind"], item.callspec.params["link"])
                for item in request.session.items if getattr(item, "originalname", "") == "test_fault"]

    def one(case):
        kind, link = case
        try:
            return run_case(kind, link, folder / f"{kind}-{link}")
        except Exception as exc:  # noqa: BLE001 - reported by that case's test
            return exc

    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        results = dict(zip(selected, pool.map(one, selected), strict=True))
    table = os.environ.get("ROVER_HIL_FAULT_TABLE")  # where to write the docs' table too
    if table:
        Path(table).write_text(markdown([r for r in results.values() if not isinstance(r, Exception)]))
    return results


def _in_window(rows, start_s, end_s, column="time_s"):
    return [r for r in rows if r.get(column) and start_s <= float(r[column]) < end_s]


def _telemetry(outcome):
    return [r for r in outcome.rows if r["direction"] == "rx" and r["msg_type"] == "TELEMETRY"]


@pytest.mark.parametrize(("kind", "link"), CASES, ids=[f"{k}-{link}" for k, link in CASES])
def test_fault(outcomes, kind, link):
    outcome = outcomes[(kind, link)]
    if isinstance(outcome, Exception):
        raise outcome
    info = KINDS[kind]
    summary, board = outcome.summary, outcome.board

    # The run finishes, or stops with a clear reason; nothing outlives the emulator. A cut
    # stops the station; a reset is re-identified and the run goes on; a sensor or actuator
    # fault never reaches the link. Lost and damaged frames cost resends, which a loaded
    # machine can stretch beyond the watchdog: a link fault may also stop the run, clearly.
    if kind in STOPS:
        assert outcome.stopped_by.startswith("fault:"), outcome.stopped_by
    elif info.layer == "link" and outcome.stopped_by != "duration":
        assert outcome.stopped_by.startswith(("fault: WATCHDOG", "error: ")), outcome.stopped_by
        assert "\n" not in outcome.stopped_by and "Traceback" not in outcome.stopped_by
    else:
        assert outcome.stopped_by == "duration", outcome.stopped_by
        assert summary["duration_s"] == pytest.approx(3.0)
    assert outcome.emulator_exit == 0 and not outcome.orphans

    # Wheels safe: at the end every driver is told 0 (the host's last command, or the
    # watchdog's zero once the host lost control), and none is held at a duty.
    output = board["faults"]["output"]
    assert output["target"] == [0.0] * 4
    if outcome.stopped_by != "duration" and kind != "board_reset":
        assert board["board"]["watchdog_trips"] >= 1
        assert output["applied"] == [0.0] * 4
    if info.cuts:  # the plant ran on while the host was cut off: stopped within the watchdog
        cut_off = _in_window(outcome.truth, FAULT_AT_S + STATION.watchdog_timeout_s + 0.1,
                             FAULT_AT_S + window_s(kind))
        assert cut_off, "the plant must go on during a cut"
        assert all(float(r[f"duty_{w}"]) == 0.0 for r in cut_off for w in WHEELS)

    # The host's log is complete: a row for every frame sent and received and for every
    # counted error, and every byte received accounted for.
    rows = outcome.rows
    assert sum(r["direction"] == "tx" for r in rows) == summary["frames_tx"]
    assert sum(r["direction"] == "rx" and r["msg_type"] != "" for r in rows) == summary["frames_rx"]
    errors = [name for r in rows if r["direction"] == "rx" and r["error"]
              for name in r["error"].split("+")]  # a CAN row may name two counters
    for counter in SERIAL_ERRORS if link == "serial" else (*SERIAL_ERRORS, *CAN_ERRORS):
        assert errors.count(counter) == summary[counter], counter
    # ... or held as the beginning of a message a cut interrupted (its last frames never
    # came): less than one message.
    held = summary["bytes_buffered"]
    assert held == 0 or (info.cuts and held < LONGEST_MESSAGE_BYTES[link]), held
    if link == "serial":
        good = sum(int(r["bytes"]) for r in rows if r["direction"] == "rx" and r["msg_type"])
        assert summary["bytes_rx"] == good + summary["bytes_discarded"] + summary["bytes_idle"]

    # The fault is in the truth log's fault file, scheduled at 0, at its start and its end.
    spec = parse_fault(outcome.spec)
    events = {e["event"]: e for e in outcome.fault_events}
    assert set(events) == {"scheduled", "start", "end"}
    assert all(e["spec"] == spec.text() and e["layer"] == info.layer for e in events.values())
    assert float(events["scheduled"]["time_s"]) == 0.0
    start_s, end_s = float(events["start"]["time_s"]), float(events["end"]["time_s"])
    assert FAULT_AT_S - 1e-9 <= start_s < FAULT_AT_S + PERIOD_S + 1e-9
    if info.instant:
        assert end_s == start_s
    elif outcome.stopped_by == "duration" or info.cuts:
        slack = 0.05 if info.cuts else PERIOD_S  # a cut ends on the wall clock's sync
        assert FAULT_AT_S + window_s(kind) - 1e-9 <= end_s < FAULT_AT_S + window_s(kind) + slack
    if info.layer == "link":
        assert events["end"]["counts"], "a link fault injected nothing"

    # And it did what it says.
    check = EFFECTS.get(kind)
    if check is not None:
        check(outcome, start_s, end_s)


# ---- what each kind does, as the host or the truth log shows it ----------------------------

def _host_noticed(outcome, start_s, end_s):
    s = outcome.summary
    assert s["reply_timeouts"] + s["seq_gaps"] + outcome.host_errors > 0


def _encoder_stuck(outcome, start_s, end_s):
    counts = {r["encoder_count_fl"] for r in _in_window(_telemetry(outcome), start_s + PERIOD_S, end_s)}
    assert len(counts) == 1
    moving = {r["encoder_count_fr"] for r in _in_window(_telemetry(outcome), start_s + PERIOD_S, end_s)}
    assert len(moving) > 10


def _encoder_dropout(outcome, start_s, end_s):
    window = _in_window(_telemetry(outcome), start_s + PERIOD_S, end_s)
    still = sum(float(r["omega_fl_rad_s"]) == 0.0 for r in window)
    assert 0.3 * len(window) < still < 0.7 * len(window)
    assert not any(float(r["omega_fr_rad_s"]) == 0.0 for r in window)


def _imu_bias_step(outcome, start_s, end_s):
    def mean(rows, name):
        return sum(float(r[name]) for r in rows) / len(rows)

    telemetry = _telemetry(outcome)
    before = _in_window(telemetry, start_s - 0.3, start_s)
    during = _in_window(telemetry, start_s + PERIOD_S, start_s + 0.3)
    assert mean(during, "gyro_x_rad_s") - mean(before, "gyro_x_rad_s") == pytest.approx(0.05, abs=0.005)
    # The accelerometer also sees the rover's own acceleration change: a loose bound.
    assert mean(during, "accel_x_m_s2") - mean(before, "accel_x_m_s2") == pytest.approx(0.5, abs=0.15)


def _inclinometer_stuck(outcome, start_s, end_s):
    window = _in_window(_telemetry(outcome), start_s + PERIOD_S, end_s)
    assert len({(r["incline_pitch_rad"], r["incline_roll_rad"]) for r in window}) == 1
    after = _in_window(_telemetry(outcome), end_s + PERIOD_S, end_s + 0.5)
    assert len({r["incline_pitch_rad"] for r in after}) > 1


def _velocity_sensor_lost(outcome, start_s, end_s):
    valid = int(ExternalVelocityFlags.VALID)
    window = _in_window(_telemetry(outcome), start_s + PERIOD_S, end_s)
    assert window and all(int(r["external_velocity_flags"]) & valid == 0 for r in window)
    assert all(float(r["external_velocity_m_s"]) == 0.0 for r in window)
    before = _in_window(_telemetry(outcome), 0.1, start_s)
    assert all(int(r["external_velocity_flags"]) & valid for r in before)
    # The station saw it: one episode, its frames counted, logged where it began and ended.
    invalid = [r for r in _telemetry(outcome) if not int(r["external_velocity_flags"]) & valid]
    assert outcome.summary["velocity_sensor_invalid"] == 1
    assert outcome.summary["velocity_sensor_invalid_samples"] == len(invalid) >= len(window)
    events = [r["error"] for r in outcome.rows if r["direction"] == "event"]
    assert events.count("velocity_sensor_invalid") == events.count("velocity_sensor_valid") == 1


def _truth_window(outcome, start_s, end_s):
    return _in_window(outcome.truth, start_s + PERIOD_S + 1e-9, end_s)


def _motor_stall(outcome, start_s, end_s):
    window = _truth_window(outcome, start_s, end_s)
    assert all(float(r["omega_rad_s_fl"]) == 0.0 for r in window)
    driven = [r for r in window if float(r["duty_fl"]) > 0.5]
    assert driven and all(float(r["current_A_fl"]) == 2.0 for r in driven)  # stall, limited
    assert float(window[0]["omega_rad_s_fr"]) > 1.0


def _open_circuit(outcome, start_s, end_s):
    window = _truth_window(outcome, start_s, end_s)
    assert all(float(r["current_A_fl"]) == 0.0 == float(r["motor_torque_Nm_fl"]) for r in window)
    assert all(float(r["current_A_fr"]) > 0.0 for r in window)


def _torque_loss(outcome, start_s, end_s):
    for row in _truth_window(outcome, start_s, end_s):
        per_amp = {w: float(row[f"motor_torque_Nm_{w}"]) / float(row[f"current_A_{w}"])
                   for w in ("fl", "fr")}
        assert per_amp["fl"] == pytest.approx(0.5 * per_amp["fr"], rel=1e-9)


def _pwm_stuck(outcome, start_s, end_s):
    window = _truth_window(outcome, start_s, end_s)
    assert window and all(float(r["duty_fl"]) == 0.5 for r in window)
    commanded = [r for r in outcome.rows if r["direction"] == "tx" and r["msg_type"] == "SET_DUTY"]
    assert any(float(r["duty_fl"]) != 0.5 for r in commanded[120:180])
    assert DUTY_FIELDS[0] == "duty_fl"


def _board_reset(outcome, start_s, end_s):
    # The boards numbered their messages from 0 again: the host saw the sequence restart,
    # reported one board reset, identified and configured the boards again and went on.
    assert outcome.summary["seq_restarts"] == 1
    assert outcome.summary["board_resets"] == 1
    sent = [r["msg_type"] for r in outcome.rows if r["direction"] == "tx"]
    assert sent.count("IDENTIFY_REQUEST") == 2 and sent.count("CONFIGURE") == 2
    reconfigured = len(sent) - 1 - sent[::-1].index("CONFIGURE")
    assert sent[reconfigured + 1:].count("SET_DUTY") > 50  # commanding again, to the end
    # Board time counted once across the reset (the boards' clock, the plant's, goes on):
    # as many control cycles as a run with no fault (the refused command advanced nothing),
    # and the plant ran the whole 3 s.
    assert outcome.summary["control_cycles"] >= round(RUN_S / PERIOD_S) - 5
    assert float(outcome.truth[-1]["time_s"]) >= RUN_S


def _board_silent(outcome, start_s, end_s):
    assert outcome.board["faults"]["items_ignored"] > 0
    resends = math.floor(window_s("board_silent") / STATION.reply_timeout_s) - 1
    assert outcome.summary["reply_timeouts"] >= resends


def _unplugged(outcome, start_s, end_s):
    events = [r["error"] for r in outcome.rows if r["direction"] == "event"]
    assert events.index("port_disconnected") < events.index("port_reconnected")
    assert outcome.summary["disconnects"] == outcome.summary["reconnects"] == 1


EFFECTS = {
    "disconnect": _unplugged,
    "byte_loss": _host_noticed, "bit_errors": _host_noticed, "frame_drop": _host_noticed,
    "can_frame_loss": _host_noticed, "can_frame_reorder": _host_noticed,
    "encoder_stuck": _encoder_stuck, "encoder_dropout": _encoder_dropout,
    "imu_bias_step": _imu_bias_step, "inclinometer_stuck": _inclinometer_stuck,
    "velocity_sensor_lost": _velocity_sensor_lost, "motor_stall": _motor_stall,
    "open_circuit": _open_circuit, "torque_loss": _torque_loss, "pwm_stuck": _pwm_stuck,
    "board_reset": _board_reset, "board_silent": _board_silent,
}
