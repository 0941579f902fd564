"""The fault catalog and its spec syntax, `rover-hil faults`, `emulate --fault`, and a
scenario file's [[faults]]."""

from __future__ import annotations

import json
import math

import pytest

from rover_hil.fault_catalog import KINDS, LAYERS, FaultError, check_link, parse_fault
from rover_hil.scenarios import ScenarioError, scenario_from_toml
from tests.harness import run_cli


def test_a_spec_gives_kind_parameters_and_window_in_board_time():
    spec = parse_fault("byte_loss:rate=0.01@2+3")
    assert (spec.kind, spec.values, spec.start_s, spec.end_s) == (
        "byte_loss", {"rate": 0.01, "to": "both"}, 2.0, 5.0)
    stuck = parse_fault("encoder_stuck:wheel=FL@4")
    assert stuck.values == {"wheel": "fl"} and stuck.end_s == math.inf
    reset = parse_fault("board_reset@5")
    assert reset.start_s == reset.end_s == 5.0
    always = parse_fault("velocity_sensor_lost")
    assert always.start_s == 0.0 and always.end_s == math.inf
    # The canonical text parses back to the same spec.
    for text in ("byte_loss:rate=0.01@2+3", "latency:delay_s=0.02@1", "imu_bias_step:gyro_rad_s=0.1"):
        assert parse_fault(parse_fault(text).text()) == parse_fault(text)


@pytest.mark.parametrize(("text", "words"), [
    ("byte_los:rate=0.1", ["unknown fault kind 'byte_los'", "byte_loss"]),
    ("stuck", ["did you mean", "encoder_stuck", "pwm_stuck"]),
    ("zzz", ["`rover-hil faults` lists them"]),
    ("byte_loss:rate=0.9", ["rate = 0.9 is outside its range 0 … 0.5"]),
    ("latency:delay_s=2", ["delay_s = 2 is outside its range 0 … 1 s"]),
    ("latency:delay_s=x", ["delay_s must be a number (s)"]),
    ("baud_mismatch:baud=9600.5", ["whole number"]),
    ("encoder_stuck", ["needs wheel (fl | fr | rl | rr | all)"]),
    ("encoder_stuck:wheel=left", ["wheel must be one of fl, fr, rl, rr, all"]),
    ("byte_loss:rate=0.1,speed=3", ["does not take speed; it takes rate, to"]),
    ("byte_loss:rate", ["'rate' is not PARAM=VALUE"]),
    ("board_reset@5+1", ["instant event"]),
    ("byte_loss:rate=0.1@-1", ["start -1 s is outside"]),
    ("byte_loss:rate=0.1@1+0", ["duration 0 s is outside (0"]),
    ("byte_loss:rate=0.1@nan", ["start nan s is outside"]),
    ("imu_bias_step", ["needs accel_m_s2 or gyro_rad_s"]),
])
def test_a_bad_spec_is_one_sentence_naming_the_problem(text, words):
    with pytest.raises(FaultError) as caught:
        parse_fault(text)
    message = str(caught.value)
    assert "\n" not in message and all(w in message for w in words), message


def test_every_kind_names_its_layer_and_link_faults_their_links():
    assert {k.layer for k in KINDS.values()} == set(LAYERS)
    check_link(parse_fault("can_frame_loss:rate=0.1"), "can")
    with pytest.raises(FaultError, match="frame_drop is a fault of the serial link, not of can; "
                                         "on can use can_frame_loss"):
        check_link(parse_fault("frame_drop:rate=0.1"), "can")


def test_rover_hil_faults_lists_every_kind_with_its_parameters_units_and_ranges():
    listing = run_cli("faults")
    assert listing.returncode == 0, listing.stderr
    for kind in KINDS.values():
        assert f"  {kind.name}  (" in listing.stdout
    assert "delay_s: 0 … 1 s  added latency" in listing.stdout
    rows = json.loads(run_cli("faults", "--json").stdout)
    assert [r["kind"] for r in rows] == list(KINDS)
    latency = next(r for r in rows if r["kind"] == "latency")
    assert latency["params"][0] == {"name": "delay_s", "unit": "s", "description": "added latency",
                                    "default": None, "range": [0.0, 1.0]}


def test_emulate_refuses_a_bad_fault_in_one_sentence_before_starting_anything():
    result = run_cli("emulate", "--fault", "byte_loss:rate=3")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "byte_loss: rate = 3 is outside its range 0 … 0.5" in result.stderr
    result = run_cli("emulate", "--link", "can", "--fault", "baud_mismatch:baud=9600")
    assert result.returncode == 2 and "baud_mismatch is a fault of the serial link" in result.stderr


SCENARIO = """
name = "faulty"
duration_s = 2.0
[terrain]
kind = "flat"
[[faults]]
kind = "encoder_stuck"
wheel = "rr"
start_s = 0.5
duration_s = 0.5
[[faults]]
kind = "board_reset"
start_s = 1.5
"""


def test_a_scenario_file_lists_its_faults_in_faults_tables(tmp_path):
    scenario = scenario_from_toml(SCENARIO, "faulty.toml")
    assert [s.text() for s in scenario.faults] == ["encoder_stuck:wheel=rr@0.5+0.5", "board_reset@1.5"]
    bad = SCENARIO.replace('wheel = "rr"', 'wheel = "rr"\nrate = 2')
    with pytest.raises(ScenarioError, match=r"faulty.toml: \[\[faults\]\] entry 1: "
                                            "encoder_stuck does not take rate"):
        scenario_from_toml(bad, "faulty.toml")
    with pytest.raises(ScenarioError, match="array of tables"):
        scenario_from_toml('faults = "x"', "x.toml")
    with pytest.raises(ScenarioError, match="entry 1: a .* needs kind"):
        scenario_from_toml("[[faults]]\nrate = 1", "x.toml")


def test_emulate_scenario_injects_the_scenarios_faults_and_the_command_lines(emulator, tmp_path):
    path = tmp_path / "faulty.toml"
    path.write_text(SCENARIO)
    board = emulator("--scenario", str(path), "--fault", "latency:delay_s=0.01@1")
    assert board.info["faults"] == ["encoder_stuck:wheel=rr@0.5+0.5", "board_reset@1.5",
                                    "latency:delay_s=0.01,jitter_s=0,to=both@1"]
    board.stop()
    rows = (board.folder / "truth-faults.csv").read_text().splitlines()
    assert [r.split(",")[2] for r in rows[1:]] == ["scheduled"] * 3  # nothing ran: no host
