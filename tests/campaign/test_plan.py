"""A campaign file's runs: keys that name the resolved parameters, seeds from the campaign
seed and the key, the three samplings, scenario files, and a run's inputs read back exact."""

from __future__ import annotations

from rover_hil.campaign.runs import plan
from rover_hil.campaign.spec import load_campaign
from rover_hil.fault_catalog import parse_fault
from rover_hil.scenarios import load_scenario

HEAD = '[campaign]\nbase = "fig12"\nseed = {seed}\nduration_s = 1.0\n'


def _runs(tmp_path, text: str, seed: int = 5, link: str = "serial"):
    path = tmp_path / "c.toml"
    path.write_text(HEAD.format(seed=seed) + text)
    return plan(load_campaign(path), link)


def test_keys_name_the_resolved_run_and_seeds_follow_the_campaign_seed(tmp_path):
    grid = '[axes]\nslope_deg = [2.0, 4.0]\ncontroller = ["speed", "slip"]\n'
    runs = _runs(tmp_path, grid)
    assert len(runs) == len({r.key for r in runs}) == len({r.seed for r in runs}) == 4
    assert [r.key for r in _runs(tmp_path, grid)] == [r.key for r in runs]  # stable
    assert [r.key for r in _runs(tmp_path, grid, link="none")] == [r.key for r in runs]
    other = _runs(tmp_path, grid, seed=6)
    assert [r.key for r in other] == [r.key for r in runs]
    assert not {r.seed for r in other} & {r.seed for r in runs}
    moved = _runs(tmp_path, '[axes]\nslope_deg = [2.0, 4.0000001]\ncontroller = ["speed", "slip"]\n')
    assert len({r.key for r in moved} & {r.key for r in runs}) == 2


def test_replicates_are_runs_of_their_own_and_equal_points_are_one_run(tmp_path):
    runs = _runs(tmp_path, '[axes]\ncontroller = ["speed", "slip"]\n"slip.target_slip" = [0.2, 0.3]\n')
    # the speed controller ignores the slip axis: its two points are one run
    assert sorted(r.controller for r in runs) == ["slip", "slip", "speed"]
    replicated = _runs(tmp_path, 'replicates = 3\n[axes]\ncontroller = ["slip"]\n')
    assert [r.replicate for r in replicated] == [0, 1, 2] and len({r.seed for r in replicated}) == 3


def test_random_sampling_draws_within_the_ranges_reproducibly(tmp_path):
    text = ('[axes]\nslope_deg = {low = 1.0, high = 7.0}\n"soil.n" = {low = 1.0, high = 1.5}\n'
            'controller = ["speed", "slip"]\n')
    head = HEAD.replace("duration_s", 'sampling = "random"\nsamples = 20\nduration_s')
    path = tmp_path / "r.toml"
    path.write_text(head.format(seed=3) + text)
    runs = plan(load_campaign(path), "serial")
    again = plan(load_campaign(path), "serial")
    assert [r.key for r in runs] == [r.key for r in again] and len(runs) == 20
    slopes = [dict(r.point)["slope_deg"] for r in runs]
    assert all(1.0 <= s <= 7.0 for s in slopes) and len(set(slopes)) == 20
    assert {r.controller for r in runs} == {"speed", "slip"}


def test_list_sampling_and_a_scenario_file_beside_the_campaign(tmp_path):
    (tmp_path / "hill.toml").write_text('duration_s = 3.0\n[terrain]\nkind = "hump"\n'
                                        'height_m = 0.05\n[slip]\ntarget_slip = 0.25\n')
    text = ('[[runs]]\nscenario = "hill.toml"\ncontroller = "slip"\n'
            '[[runs]]\nslope_deg = 3.0\ncontroller = "speed"\n'
            'fault = "imu_bias_step:accel_m_s2=0.1@0.5+0.25"\n')
    head = HEAD.replace("duration_s = 1.0\n", 'sampling = "list"\n')
    path = tmp_path / "l.toml"
    path.write_text(head.format(seed=2) + text)
    hill, slope = plan(load_campaign(path), "serial")
    assert hill.resolved["terrain"]["kind"] == "hump" and hill.settings == {"target_slip": 0.25}
    assert hill.resolved["duration_s"] == 3.0
    assert slope.resolved["terrain"] == {"kind": "slope", "angle_deg": 3.0, "start_x_m": 1.1}
    # the run's scenario file gives back its very terrain, duration and faults
    slope.write_inputs(tmp_path)
    scenario = load_scenario(str(tmp_path / "scenario.toml"))
    assert scenario.terrain == slope.resolved["terrain"]
    assert scenario.duration_s == 12.0
    assert scenario.faults == (parse_fault("imu_bias_step:accel_m_s2=0.1@0.5+0.25"),)
