"""The same seed and fault list in lockstep give the same run, bit for bit: the truth log,
its fault file and the host's log (but its wall-clock column), over serial and CAN.

The station waits 0.6 s for a reply before it resends: a reply that is merely slow on a
loaded machine must not look like a lost one (a resend advances the lockstep plant)."""

from __future__ import annotations

import pytest

from rover_hil.host.station import StationConfig

from .matrix import run_case

pytestmark = pytest.mark.slow  # four lockstep runs: about a minute
PATIENT = StationConfig(watchdog_timeout_s=2.0, reply_timeout_s=0.6, give_up_s=5.0)
# Faults of every layer but the cuts (which follow the wall clock while they last).
SERIAL = ("byte_loss:rate=0.0005,to=host@0.5+1", "bit_errors:ber=0.0002,to=boards@0.8+0.4",
          "encoder_dropout:wheel=fl,rate=0.3@1", "imu_bias_step:gyro_rad_s=0.02@1.2",
          "torque_loss:wheel=rr,fraction=0.4@1.5", "pwm_stuck:wheel=rl,duty=0.3@1.7+0.3",
          "garbage_burst:count=100,to=host@2")
CAN = ("can_frame_loss:rate=0.002@0.5+0.5", "can_frame_repeat:rate=0.05@0.5+1",
       "can_frame_reorder:rate=0.005,to=host@1+0.3", "can_error_frames:rate=0.15@1.5+0.3",
       "encoder_stuck:wheel=fr@1+1", "motor_stall:wheel=fl@1.5+0.5")


def _comparable(rows):
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in rows]


@pytest.mark.parametrize(("link", "specs"), [("serial", SERIAL), ("can", CAN)])
def test_a_seeded_fault_run_in_lockstep_is_reproducible_bit_for_bit(tmp_path, link, specs):
    first = run_case("", link, tmp_path / "first", seed=7, specs=specs, station=PATIENT)
    second = run_case("", link, tmp_path / "second", seed=7, specs=specs, station=PATIENT)
    for outcome in (first, second):
        assert outcome.stopped_by == "duration"
        assert len(outcome.fault_events) == 3 * len(specs)
    # The faults did something (the host saw it), the same in both runs.
    assert first.summary["reply_timeouts"] > 0
    assert (tmp_path / "first" / "truth.csv").read_bytes() == \
        (tmp_path / "second" / "truth.csv").read_bytes()
    assert (tmp_path / "first" / "truth-faults.csv").read_bytes() == \
        (tmp_path / "second" / "truth-faults.csv").read_bytes()
    assert _comparable(first.rows) == _comparable(second.rows)
