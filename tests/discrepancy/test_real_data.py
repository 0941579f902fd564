"""Real measurements: the paper's Fig. 6 points and the CMU smooth/grousered wheels.

Nothing here asserts today's numbers or verdicts: each test states a property that any
sound answer on these data must have, whatever the workflow concludes — nothing named
where there is nothing to name, no interval past a bound, a bound reported as a finding
and not as misfit, held-out rows far off the model never called a fit, and an effect
accepted only with an interval that excludes "no effect" and a held-out error lower than
the model's without it by more than its spread (recomputed here from the per-point
held-out residuals, not read from the workflow's own verdict)."""

from __future__ import annotations

import json
import math

import pytest
from click.testing import CliRunner

from rover_hil.cli import main

from .conftest import CMU_DP_COLUMNS, assert_accepted_effects_are_supported


def run_cli(args):
    result = CliRunner().invoke(main, ["discrepancy", *args, "--json", "--no-plots", "--quiet"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def assert_intervals_inside_bounds(summary):
    for block in ("baseline", "final"):
        for p in summary[block]["parameters"]:
            lo, hi = p["bounds"]
            assert lo <= p["ci"][0] <= p["value"] <= p["ci"][1] <= hi, p
    for c in summary["candidates"]:
        lo, hi = c["range"]
        assert lo <= c["ci"][0] <= c["ci"][1] <= hi, c


def test_paper_points_held_out_far_off_the_model_are_never_called_a_fit(paper_csv, tmp_path):
    """Fitted on 24.5 N, the 34.3 N points are predicted many σ off: whatever the verdict,
    it cannot be "fits within the measurement noise"."""
    summary = run_cli([str(paper_csv), "--where", "source=experiment", "--holdout",
                       "load_N=34.3", "--out", str(tmp_path / "paper")])
    assert summary["holdout"]["kind"] == "rows" and summary["holdout"]["n_points"] == 6
    sigma = summary["noise"][0]["sigma"]
    held = summary["final"]["holdout_rmse"]["drawbar_pull_N"]
    assert held > 3 * sigma
    assert summary["verdict"] != "none"
    assert any("held-out rows" in r for r in summary["detection"]["reasons"])
    assert_intervals_inside_bounds(summary)
    assert_accepted_effects_are_supported(summary)


def test_paper_points_fit_on_the_heavier_load_need_a_dry_sands_cohesion_bound(paper_csv, tmp_path):
    """Six points at 34.3 N cannot tell friction from cohesion (r = -1): with the library's
    generic cohesion range the fit leans on cohesion, which does not grow with load, and
    predicts the 24.5 N points no better than the printed model. Bounded to what a dry
    sand has (Wong's dry sand: 1.04 kPa) the friction angle carries the thrust instead."""
    bounded = run_cli([str(paper_csv), "--where", "source=experiment", "--holdout", "load_N=24.5",
                       "--bound", "cohesion_Pa=0:1000", "--out", str(tmp_path / "dry")])
    printed = bounded["start"]["holdout_rmse"]["drawbar_pull_N"]
    assert bounded["final"]["holdout_rmse"]["drawbar_pull_N"] < 0.9 * printed
    parameters = {p["name"]: p for p in bounded["final"]["parameters"]}
    assert parameters["cohesion_Pa"]["bounds"] == [0.0, 1000.0]
    assert bounded["command"]["bounds"] == ["cohesion_Pa=0:1000"]
    assert_intervals_inside_bounds(bounded)


def test_paper_points_a_parameter_at_its_bound_is_a_finding_not_misfit(paper_csv, tmp_path):
    summary = run_cli([str(paper_csv), "--where", "source=experiment",
                       "--out", str(tmp_path / "paper")])
    assert summary["holdout"]["kind"] == "cross-validation by load"
    at_bound = summary["detection"]["parameters_at_implausible_bounds"]
    findings = summary["detection"]["bound_findings"]
    assert [f["name"] for f in findings] == at_bound
    for f in findings:
        assert f"--bound {f['name']}=" in f["text"]
    # Misfit, if any, is the data's (lack of fit, held-out error), never a bound.
    for reason in summary["detection"]["reasons"]:
        assert "bound" not in reason
    if summary["verdict"] == "unexplained":
        assert summary["detection"]["reasons"]
    assert_intervals_inside_bounds(summary)
    assert_accepted_effects_are_supported(summary)


def _cmu(cmu_csv, tmp_path, wheel, *extra):
    common = ["--columns", CMU_DP_COLUMNS, "--where", "beta_deg=0", "--where", "slip>-0.05"]
    return run_cli([str(cmu_csv), *common, "--where", f"wheel={wheel}", *extra,
                    "--out", str(tmp_path / wheel)])


@pytest.fixture(scope="module")
def cmu_smooth(cmu_csv, tmp_path_factory):
    """The README's first CMU command: the smooth wheel, driving points, drawbar pull."""
    tmp = tmp_path_factory.mktemp("cmu")
    return _cmu(cmu_csv, tmp, "smooth", "--wheel-radius", "0.058", "--wheel-width", "0.05"), tmp


def test_cmu_smooth_wheel_names_nothing_and_its_rig_estimates_carry(cmu_smooth):
    """The smooth wheel has no grousers and no known extra effect: nothing may be named on
    it. Its instrument estimates go to rig.json for the next wheel on the same rig."""
    smooth, tmp_path = cmu_smooth
    assert smooth["effects"] == []
    assert smooth["verdict"] != "named"
    assert_intervals_inside_bounds(smooth)
    for reason in smooth["detection"]["reasons"]:
        assert "bound" not in reason
    rig = json.loads((tmp_path / "smooth" / "rig.json").read_text())["rig_estimates"]
    assert rig == smooth["rig_estimates"]
    assert rig["dp_sensor_offset"]["se"] > 0


def test_cmu_grousered_wheel_on_the_smooth_wheels_soil(cmu_csv, cmu_smooth):
    """The grousered wheel run with the smooth wheel's calibration as prior and its rig
    estimates: the misfit is far beyond the noise (the start model misses by several σ),
    so the answer cannot be "none"; anything it names must be supported by data alone;
    and the rig's sensor offset is tested against the first run's estimate."""
    _, tmp_path = cmu_smooth
    grouser = _cmu(cmu_csv, tmp_path, "grouser",
                   "--params", str(tmp_path / "smooth" / "model.json"),
                   "--rig", str(tmp_path / "smooth" / "rig.json"))
    assert grouser["settings"]["soil_mode"] == "prior"
    sigma = grouser["noise"][0]["sigma"]
    assert grouser["start"]["rmse"]["drawbar_pull_N"] > 3 * sigma
    assert grouser["verdict"] != "none"
    assert_intervals_inside_bounds(grouser)
    assert_accepted_effects_are_supported(grouser)
    baseline = grouser["baseline"]
    excess = baseline["chi2"] - baseline["dof"]
    for c in (c for c in grouser["candidates"] if c["round"] == 1):
        # Evidence from the data alone: a candidate is credited with no more of the
        # baseline's excess than the data χ² it removes (the prior penalty it relieves
        # is not misfit explained), and its ΔBIC is the data χ² drop less ln n.
        drop = baseline["chi2"] - c["chi2"]
        assert c["explained_fraction"] <= max(drop, 0.0) / excess + 1e-9, c
        n_values = baseline["dof"] + len(baseline["parameters"])
        assert math.isclose(c["delta_bic"], drop - math.log(n_values), abs_tol=1e-6)
    offset = next(c for c in grouser["candidates"] if c["name"] == "dp_sensor_offset")
    assert offset["reference_estimate"] is not None
