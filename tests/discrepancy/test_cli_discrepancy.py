"""``rover-hil discrepancy`` end to end: files, pure JSON on stdout, progress on stderr,
the fitted model usable by ``wheel --model``, and one-sentence errors."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from rover_hil.cli import main
from rover_hil.discrepancy.plots import candidate_class, legend_entries
from rover_hil.discrepancy.synthetic import make_dataset
from rover_hil.wheel.model import load_model


def write_csv(path, dataset, experiment=None, mm=False):
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["run", "s", "W", "dp", "torque_Nm", "h_mm" if mm else "sinkage_m"])
        for i in range(dataset.n_points):
            sinkage = dataset.channels["sinkage_m"][i] * (1e3 if mm else 1.0)
            writer.writerow([experiment[i] if experiment is not None else "a",
                             dataset.slip[i], dataset.load_N[i],
                             dataset.channels["drawbar_pull_N"][i],
                             dataset.channels["torque_Nm"][i], sinkage])
    return path


COLUMNS = "slip=s,load_N=W,drawbar_pull_N=dp,sinkage_m=h_mm/1000"


@pytest.fixture(scope="module")
def grouser_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    data = write_csv(tmp / "bed.csv", make_dataset({"grouser": 0.01}, seed=31), mm=True)
    out = tmp / "out"
    result = CliRunner().invoke(main, ["discrepancy", str(data), "--columns", COLUMNS,
                                       "--out", str(out), "--json"])
    return result, out


def test_outputs_and_pure_json(grouser_run):
    result, out = grouser_run
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)  # stdout is nothing but the JSON
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["verdict"] == "named"
    assert summary["effects"][0]["name"] == "grouser"
    assert {"verdict", "effects", "candidates", "baseline", "final",
            "parameter_shifts"} <= set(summary)
    for name in ("report.md", "model.json", "measured_vs_model.png", "residuals.png",
                 "candidates.png"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert "named: grouser" in report and "## Candidate effects" in report
    assert "calibrating" in result.stderr and "round 1" in result.stderr
    assert summary["holdout"]["kind"] == "cross-validation by load"


def test_model_json_runs_in_the_wheel_command(grouser_run):
    _, out = grouser_run
    model = load_model(out / "model.json")
    assert [n for n, _ in model.effects] == ["grouser"]
    result = CliRunner().invoke(main, ["wheel", "--model", str(out / "model.json"), "--load",
                                       "30", "--slip", "0.2,0.6", "--json"])
    assert result.exit_code == 0, result.output
    records = json.loads(result.stdout)
    want = model.evaluate(np.array([0.2, 0.6]), 30.0).drawbar_pull_N
    np.testing.assert_allclose([r["drawbar_pull_N"] for r in records], want, rtol=1e-12)


def test_cross_validation_by_experiment(tmp_path):
    data = make_dataset(seed=32)
    experiment = np.where(np.arange(data.n_points) < data.n_points // 2, "day1", "day2")
    path = write_csv(tmp_path / "bed.csv", data, experiment=experiment)
    result = CliRunner().invoke(main, [
        "discrepancy", str(path), "--columns", "slip=s,load_N=W,drawbar_pull_N=dp,"
        "experiment=run", "--out", str(tmp_path / "out"), "--json", "--quiet", "--no-plots"])
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    summary = json.loads(result.stdout)
    assert summary["holdout"]["kind"] == "cross-validation by experiment"
    assert summary["data"]["channels"] == ["drawbar_pull_N", "torque_Nm", "sinkage_m"]


@pytest.fixture
def small_csv(tmp_path):
    return write_csv(tmp_path / "bed.csv", make_dataset(seed=33, slips=(0.1, 0.5, 0.9),
                                                        loads=(20.0, 30.0)))


@pytest.mark.parametrize("args, message", [
    (["--columns", "drawbar_pull_N=Fx"], "no column 'Fx'"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--where", "run=b"], "no rows of"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--effects", "paddles"],
     "unknown effect 'paddles'"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--holdout", "W=99"],
     "no rows match W=99"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--holdout", "W>0"], "nothing left"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--noise", "dp=0.1"], "CHANNEL=SIGMA"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--soil", "prior"], "earlier"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--calibrate", "phi"],
     "unknown soil parameter 'phi'"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--params", "absent.json"],
     "cannot read the model file"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--params", "moon-dust"],
     "no parameter set or file named 'moon-dust'"),
    (["--columns", "speed=s"], "unknown target 'speed'"),
    (["--columns", "slip=s,load_N=W,drawbar_pull_N=dp", "--rig", "absent.json"],
     "cannot read absent.json"),
])
def test_bad_input_is_one_sentence_and_a_nonzero_exit(small_csv, tmp_path, args, message):
    result = CliRunner().invoke(main, ["discrepancy", str(small_csv), *args, "--out",
                                       str(tmp_path / "out"), "--quiet"])
    assert result.exit_code != 0
    assert message in result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_unparsable_number_names_the_line(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("slip,load_N,drawbar_pull_N\n0.1,20,1.0\n0.5,20,lots\n0.9,20,2.0\n")
    result = CliRunner().invoke(main, ["discrepancy", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code != 0
    assert "line 3, column 'drawbar_pull_N': 'lots' is not a finite number" in result.output
    assert "Traceback" not in result.output


def test_missing_data_file(tmp_path):
    result = CliRunner().invoke(main, ["discrepancy", str(tmp_path / "absent.csv"), "--out",
                                       str(tmp_path / "o")])
    assert result.exit_code != 0
    assert "no such file" in result.output


def test_a_model_json_start_fixes_the_options_and_defaults_to_a_prior(grouser_run, small_csv,
                                                                      tmp_path):
    _, out = grouser_run
    model = str(out / "model.json")
    clash = CliRunner().invoke(main, ["discrepancy", str(small_csv), "--columns",
                                      "slip=s,load_N=W,drawbar_pull_N=dp", "--params", model,
                                      "--literal", "--out", str(tmp_path / "o")])
    assert clash.exit_code != 0 and "fixes the model options" in clash.output
    result = CliRunner().invoke(main, ["discrepancy", str(small_csv), "--columns",
                                       "slip=s,load_N=W,drawbar_pull_N=dp", "--params", model,
                                       "--out", str(tmp_path / "o"), "--json", "--quiet",
                                       "--no-plots"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["settings"]["soil_mode"] == "prior"
    # The earlier run's grouser stays in the model and is refitted within its prior.
    assert [e["name"] for e in summary["baseline"]["effects"]] == ["grouser"]


@pytest.mark.parametrize("where", ["/proc/nope", "a-file/out"])
def test_an_output_folder_that_cannot_be_written_fails_before_fitting(small_csv, tmp_path,
                                                                     where):
    (tmp_path / "a-file").write_text("not a folder")
    out = where if where.startswith("/") else str(tmp_path / where)
    result = CliRunner().invoke(main, ["discrepancy", str(small_csv), "--columns",
                                       "slip=s,load_N=W,drawbar_pull_N=dp", "--out", out])
    assert result.exit_code != 0
    assert f"cannot write the output folder {out}" in result.output
    assert "Traceback" not in result.output and "calibrating" not in result.output


def test_rig_estimates_written_by_one_run_are_read_by_the_next(grouser_run, small_csv, tmp_path):
    _, out = grouser_run
    rig = json.loads((out / "rig.json").read_text())["rig_estimates"]
    assert {"dp_sensor_offset", "torque_sensor_offset", "sinkage_sensor_offset"} <= set(rig)
    result = CliRunner().invoke(main, ["discrepancy", str(small_csv), "--columns",
                                       "slip=s,load_N=W,drawbar_pull_N=dp",
                                       "--rig", str(out / "rig.json"), "--out",
                                       str(tmp_path / "o"), "--json", "--quiet", "--no-plots"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["settings"]["rig"] == {k: [v["value"], v["se"]] for k, v in rig.items()}
    offset = next(c for c in summary["candidates"] if c["name"] == "dp_sensor_offset")
    assert offset["reference_estimate"]["se"] == pytest.approx(rig["dp_sensor_offset"]["se"])


def test_the_candidate_legend_names_only_colours_its_bars_have():
    rejected = SimpleNamespace(accepted=False, reasons=["BIC falls by 1.2 < 10"])
    accepted = SimpleNamespace(accepted=True, reasons=[])
    colors = [candidate_class(c) for c in (rejected, rejected)]
    assert [label for _, label in legend_entries(colors)] == [
        "rejected (see the report for why)"]
    colors = [candidate_class(c) for c in (accepted, rejected)]
    assert {color for color, _ in legend_entries(colors)} == set(colors)


def test_an_earlier_run_is_not_overwritten_without_force(small_csv, tmp_path):
    out = tmp_path / "o"
    args = ["discrepancy", str(small_csv), "--columns", "slip=s,load_N=W,drawbar_pull_N=dp",
            "--out", str(out), "--quiet", "--no-plots"]
    assert CliRunner().invoke(main, args).exit_code == 0
    report = (out / "report.md").read_text()
    again = CliRunner().invoke(main, args)
    assert again.exit_code != 0
    assert f"the output folder {out} already holds files: use --force" in again.output
    assert "calibrating" not in again.output and (out / "report.md").read_text() == report
    assert CliRunner().invoke(main, [*args, "--force"]).exit_code == 0


def test_results_are_not_written_through_a_symbolic_link(small_csv, tmp_path):
    target = tmp_path / "elsewhere.md"
    target.write_text("keep me")
    out = tmp_path / "o"
    out.mkdir()
    (out / "report.md").symlink_to(target)
    result = CliRunner().invoke(main, ["discrepancy", str(small_csv), "--columns",
                                       "slip=s,load_N=W,drawbar_pull_N=dp", "--out", str(out),
                                       "--quiet", "--no-plots", "--force"])
    assert result.exit_code != 0
    assert "symbolic link" in result.output and "Traceback" not in result.output
    assert target.read_text() == "keep me"
