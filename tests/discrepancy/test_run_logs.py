"""The discrepancy workflow on whole run logs, recorded through the real harness: the
boards and their plant in one process (with a hidden rover effect from the scenario's
[effects], or a fault outside the library), the station with its slip controller in the
loop, over a pty in lockstep; then `rover-hil discrepancy LOG --kind run` as a user runs it."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rover_hil.discrepancy.runs.log import read_run_log
from rover_hil.discrepancy.runs.replay import Replay
from rover_hil.discrepancy.runs.workflow import run_log_discrepancy
from rover_hil.host.control import make_controller
from rover_hil.plant.build import model_rover_effects
from rover_hil.scenarios import ScenarioError, load_scenario, scenario_from_toml
from rover_hil.scenarios.run import (
    process_gone,
    run_scenario,
    start_emulator,
    stop_emulator,
    with_hidden,
)
from rover_hil.wheel.model import WheelModel
from tests.harness import CLI, one_sentence_error, run_cli, wait_until

SCENARIO = """
name = "{name}"
duration_s = 8.0
[terrain]
{terrain}
[slip]
target_slip = 0.3
target_duty = 0.9
gain = 3.0
{extra}
"""
FIG12 = 'kind = "slope"\nangle_deg = 4.3\nstart_x_m = 1.1'
HUMP = 'kind = "hump"\nheight_m = 0.05\nlength_m = 1.0\ncenter_x_m = 1.0'
FRICTION = "[effects]\nmotor_friction = [0.15, 0.0]"
HIDDEN = {  # name: (terrain, what is hidden)
    "clean": (FIG12, ""),
    "friction": (FIG12, FRICTION),
    "friction_hump": (HUMP, FRICTION),
    "friction_flat": ('kind = "flat"', FRICTION),
    "torque_loss": (FIG12, '[[faults]]\nkind = "torque_loss"\nwheel = "fl"\nfraction = 0.4'),
}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("run-logs")
    out = {}
    for name, (terrain, extra) in HIDDEN.items():
        path = root / f"{name}.toml"
        path.write_text(SCENARIO.format(name=name, terrain=terrain, extra=extra))
        scenario = load_scenario(str(path))
        summary, _ = run_scenario(root / name, scenario, make_controller("slip", scenario.slip),
                                  seed=11)
        assert summary["stopped_by"] == "duration"
        out[name] = root / name / "link.csv"
    out["hump.toml"] = root / "friction_hump.toml"
    return out


def _analyse(log, out_dir, *more, workers: int = 2):
    result = run_cli("discrepancy", str(log), "--kind", "run", "--terrain", "fig12", "--out",
                     str(out_dir), "--quiet", "--json", "--no-plots", "--workers", str(workers),
                     *more, timeout_s=600)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_a_replay_of_the_start_of_a_log_is_the_start_of_the_whole_replay(logs):
    # what lets a fit that sees only the start of a log replay only that
    replay = Replay(read_run_log(logs["friction"]), load_scenario("fig12").terrain)
    whole = replay.run(WheelModel(), (("motor_friction", (0.1, 0.01)),))
    start = replay.run(WheelModel(), (("motor_friction", (0.1, 0.01)),), rows=300)
    for channel, values in whole.items():
        np.testing.assert_array_equal(start[channel][:300], values[:300], err_msg=channel)
        assert np.isnan(start[channel][300:]).all() and np.isfinite(values).all(), channel


def test_a_clean_log_names_nothing_with_one_worker_or_two(logs, tmp_path):
    summary = _analyse(logs["clean"], tmp_path / "out", workers=1)
    assert summary["verdict"] == "none", summary["candidates"]
    assert summary["effects"] == []
    replay = Replay(read_run_log(logs["clean"]), load_scenario("fig12").terrain)
    two = run_log_discrepancy([replay], WheelModel(), workers=2)
    assert two.verdict == "none"
    assert {c.name: c.values for c in two.candidates} == {
        c["name"]: c["values"] for c in summary["candidates"]}


def test_a_hidden_motor_friction_is_named_with_its_value_and_runs_in_the_plant(logs, tmp_path):
    summary = _analyse(logs["friction"], tmp_path / "out")
    assert summary["verdict"] == "named", summary["candidates"]
    (effect,) = summary["effects"]
    assert effect["name"] == "motor_friction"
    low, high = effect["ci"]
    assert 0.1 < effect["value"] < 0.2 and low < high
    for channel, before in summary["baseline"]["holdout_rmse"].items():
        assert summary["final"]["holdout_rmse"][channel] <= before * 1.05, channel
    # model.json carries the effect, and the emulated rover runs it
    model = tmp_path / "out" / "model.json"
    assert dict(model_rover_effects(model))["motor_friction"][0] == pytest.approx(effect["value"])
    process, info = start_emulator(tmp_path, terrain="fig12", seed=1,
                                   extra=("--model", str(model)))
    try:
        assert dict((name, values) for name, values in info["rover_effects"]) == {
            "motor_friction": pytest.approx(effect["values"])}
    finally:
        assert stop_emulator(process, info) == []


def test_two_logs_fitted_jointly_and_the_gap_shrinks_on_a_held_out_log_of_another_scenario(
        logs, tmp_path):
    result = run_cli("discrepancy", str(logs["friction"]), str(logs["friction_hump"]),
                     "--kind", "run", "--terrain", "fig12", "--terrain", str(logs["hump.toml"]),
                     "--terrain", "flat", "--holdout-log", str(logs["friction_flat"]),
                     # the effects that come closest to friction on these runs (the whole
                     # library is the self-test's, benchmarks/runlogs.py)
                     "--effects", "motor_friction,sinkage_lag,wheel_radius_error,unmodelled_slope",
                     "--out", str(tmp_path / "out"), "--quiet", "--json", "--workers", "2",
                     timeout_s=600)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert [e["name"] for e in summary["effects"]] == ["motor_friction"], summary["candidates"]
    assert [log["terrain"]["kind"] for log in summary["data"]["logs"]] == ["slope", "hump"]
    assert summary["holdout"]["kind"] == "logs" and summary["holdout"]["gain"]["passes"]
    before, after = summary["baseline"]["holdout_rmse"], summary["final"]["holdout_rmse"]
    assert after["external_velocity_m_s"] < 0.5 * before["external_velocity_m_s"]
    assert after["current_fl_a"] < 0.5 * before["current_fl_a"]
    for name in ("report.md", "run-1.png", "run-2.png", "model.json"):
        assert (tmp_path / "out" / name).is_file()


def test_a_fault_outside_the_library_is_not_named(logs, tmp_path):
    summary = _analyse(logs["torque_loss"], tmp_path / "out")
    assert summary["verdict"] in ("unexplained", "ambiguous"), summary["effects"]
    assert summary["detection"]["lack_of_fit"]["p_value"] < 0.01


def test_a_bad_effect_is_one_sentence():
    one_sentence_error(run_cli("emulate", "--pty", "--effect", "motor_frictio=0.2"),
                       "motor_frictio", "did you mean motor_friction", usage=True)
    with pytest.raises(ScenarioError, match="coulomb_Nm = 3"):
        scenario_from_toml("[effects]\nmotor_friction = 3.0\n", "x.toml")


def test_a_log_that_is_not_a_run_log_is_one_sentence(tmp_path):
    path = tmp_path / "points.csv"
    path.write_text("slip,load_N,drawbar_pull_N\n0.1,20,3\n")
    one_sentence_error(run_cli("discrepancy", str(path), "--kind", "run", "--terrain", "flat",
                               "--out", str(tmp_path / "o")), "not a run log")


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_a_killed_analysis_leaves_no_worker_behind(logs, tmp_path):
    process = subprocess.Popen([*CLI, "discrepancy", str(logs["clean"]), "--kind", "run",
                                "--terrain", "fig12", "--out", str(tmp_path / "out"), "--quiet",
                                "--workers", "2"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        wait_until(lambda: len(_descendants(process.pid)) >= 3, 120.0,
                   "the fork server and its two workers")
        workers = _descendants(process.pid)
    finally:
        process.kill()
        process.wait()
    wait_until(lambda: all(process_gone(pid) for pid in workers), 30.0,
               "the workers to end with the analysis")


def test_a_wheel_effect_of_the_single_wheel_library_can_be_named_on_a_run(tmp_path):
    model = tmp_path / "grouser.json"
    WheelModel().with_effect("grouser", 0.015).save(model)
    scenario = with_hidden(load_scenario("fig12"), tmp_path, duration_s=8.0)
    run_scenario(tmp_path / "run", scenario, make_controller("slip", scenario.slip), seed=5,
                 model=str(model))
    summary = _analyse(tmp_path / "run" / "link.csv", tmp_path / "out", "--effects",
                       "grouser,motor_friction,unmodelled_slope")
    assert [e["name"] for e in summary["effects"]] == ["grouser"], summary["candidates"]
    assert summary["effects"][0]["value"] == pytest.approx(0.015, rel=0.1)
    written = json.loads((tmp_path / "out" / "model.json").read_text())
    assert [e["name"] for e in written["effects"]] == ["grouser"]
    assert written["rover_effects"] == []


def test_options_of_the_other_kind_are_one_sentence(tmp_path):
    log = tmp_path / "run.csv"
    log.write_text("direction,msg_type,time_s\n")
    one_sentence_error(run_cli("discrepancy", str(log), "--kind", "run", "--terrain", "flat",
                               "--calibrate", "c1", "--out", str(tmp_path / "o")),
                       "--calibrate is for single-wheel data", usage=True)
    one_sentence_error(run_cli("discrepancy", str(log), "--terrain", "flat", "--out",
                               str(tmp_path / "o")), "--terrain", usage=True)
