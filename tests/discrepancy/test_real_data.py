"""Real measurements: the paper's Fig. 6 points and the CMU smooth/grousered wheels."""

from __future__ import annotations

import json

from click.testing import CliRunner

from rover_hil.cli import main

from .conftest import CMU_COLUMNS, CMU_DP_COLUMNS


def run_cli(args):
    result = CliRunner().invoke(main, ["discrepancy", *args, "--json", "--no-plots"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_paper_points_fit_on_one_load_held_out_error_falls(paper_csv, tmp_path):
    summary = run_cli([str(paper_csv), "--where", "source=experiment", "--holdout",
                       "load_N=34.3", "--out", str(tmp_path / "paper")])
    assert summary["holdout"]["kind"] == "rows"
    assert summary["holdout"]["n_points"] == 6
    printed = summary["start"]["holdout_rmse"]["drawbar_pull_N"]
    final = summary["final"]["holdout_rmse"]["drawbar_pull_N"]
    assert final < 0.7 * printed
    # Whatever it says, it never claims an effect it cannot support.
    for effect in summary["effects"]:
        assert effect["ci"][0] > 0 or effect["ci"][1] < 0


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
    assert parameters["cohesion_Pa"]["value"] <= 1000.0
    assert bounded["command"]["bounds"] == ["cohesion_Pa=0:1000"]


def test_paper_points_both_loads(paper_csv, tmp_path):
    summary = run_cli([str(paper_csv), "--where", "source=experiment",
                       "--out", str(tmp_path / "paper")])
    assert summary["holdout"]["kind"] == "cross-validation by load"
    assert summary["start"]["rmse"]["drawbar_pull_N"] > 2 * summary["final"]["rmse"][
        "drawbar_pull_N"]
    assert summary["verdict"] in ("named", "none", "ambiguous", "unexplained")


def _two_step(cmu_csv, tmp_path, columns, extra):
    common = ["--columns", columns, "--where", "beta_deg=0", *extra]
    smooth = run_cli([str(cmu_csv), *common, "--where", "wheel=smooth", "--wheel-radius",
                      "0.058", "--wheel-width", "0.05", "--out", str(tmp_path / "smooth")])
    grouser = run_cli([str(cmu_csv), *common, "--where", "wheel=grouser", "--params",
                       str(tmp_path / "smooth" / "model.json"), "--out",
                       str(tmp_path / "grouser")])
    return smooth, grouser


def test_cmu_calibrated_on_smooth_wheel_names_grouser_on_grousered_wheel(cmu_csv, tmp_path):
    """Driving points, drawbar pull: the traction the grousers add."""
    smooth, grouser = _two_step(cmu_csv, tmp_path, CMU_DP_COLUMNS, ["--where", "slip>-0.05"])
    assert "grouser" not in [e["name"] for e in smooth["effects"]]
    assert grouser["settings"]["soil_mode"] == "prior"
    assert grouser["verdict"] == "named"
    assert [e["name"] for e in grouser["effects"]] == ["grouser"]
    value = grouser["effects"][0]
    assert 0.0 < value["ci"][0] < value["value"] < value["ci"][1] <= 0.03
    assert (grouser["final"]["holdout_rmse"]["drawbar_pull_N"]
            < grouser["baseline"]["holdout_rmse"]["drawbar_pull_N"])
    # Without the smooth wheel's evidence, a longer rear contact would do as well: with
    # it, that explanation of the same soil is ruled out.
    exit_angle = next(c for c in grouser["candidates"] if c["name"] == "exit_angle")
    assert exit_angle["reference_estimate"] is not None and not exit_angle["accepted"]


def test_cmu_with_sinkage_names_no_wrong_effect(cmu_csv, tmp_path):
    """With sinkage too, the grousered wheel also sinks more with slip than the smooth one
    on the same soil, which no library effect explains: no wrong name is given."""
    _, grouser = _two_step(cmu_csv, tmp_path, CMU_COLUMNS, ["--where", "slip>-0.05"])
    assert [e["name"] for e in grouser["effects"]] in ([], ["grouser"])
    if grouser["verdict"] != "named":
        assert grouser["verdict"] == "unexplained"
        assert any("sinkage_m" in w for w in grouser["unexplained"]["where"])
