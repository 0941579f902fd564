"""A bad campaign file or command line is one sentence and a non-zero exit, before any run."""

from __future__ import annotations

import subprocess

import pytest
from click.testing import CliRunner

from rover_hil.cli import main
from tests.harness import one_sentence_error

GOOD_HEAD = '[campaign]\nbase = "fig12"\nduration_s = 1.0\n'


def _run(*args: str) -> subprocess.CompletedProcess:
    result = CliRunner().invoke(main, ["campaign", *args])
    return subprocess.CompletedProcess(args, result.exit_code, result.stdout, result.stderr)


@pytest.mark.parametrize(("text", "needles"), [
    (GOOD_HEAD + "[axes]\nslope = [1.0, 2.0]\n", ("unknown axis 'slope'", "slope_deg")),
    (GOOD_HEAD + "[axes]\n\"slip.target\" = [0.2]\n", ("unknown axis 'slip.target'", "target_slip")),
    (GOOD_HEAD + "[axes]\nslope_deg = {start = 5.0, stop = 1.0, step = 1.0}\n",
     ("axis slope_deg", "holds no value")),
    (GOOD_HEAD + "[axes]\nslope_deg = []\n", ("axis slope_deg", "empty")),
    ('[campaign]\nsampling = "random"\nsamples = 4\n[axes]\nslope_deg = {low = 3.0, high = 3.0}\n',
     ("axis slope_deg", "is empty")),
    ('[campaign]\ncriteria = ["max_slip < zero"]\n', ("criterion", "'zero' is not a number")),
    ('[campaign]\ncriteria = ["top_speed > 1"]\n', ("unknown metric 'top_speed'", "max_slip")),
    ('[campaign]\ncriteria = ["max_slip about 0.9"]\n', ("is not METRIC OP NUMBER",)),
    (GOOD_HEAD + "[axes]\nfault = [\"encoder_stuk:wheel=fl\"]\n", ("unknown fault kind",)),
    (GOOD_HEAD + "[axes]\n\"soil.n\" = [9.0]\n", ("soil.n", "outside")),
    ("[campaign\n", ("not a valid TOML",)),
])
def test_a_bad_campaign_file_is_one_sentence(tmp_path, text, needles):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    result = _run(str(path), "--out", str(tmp_path / "out"), "--link", "none")
    one_sentence_error(result, str(path), *needles)
    assert not (tmp_path / "out").exists()


def test_a_fault_of_the_other_link_is_refused(tmp_path):
    path = tmp_path / "can.toml"
    path.write_text(GOOD_HEAD + "[axes]\nfault = [\"can_frame_loss:rate=0.1\"]\n")
    one_sentence_error(_run(str(path), "--out", str(tmp_path / "out")),
                       "can_frame_loss is a fault of the can link")


def test_a_folder_holding_files_needs_resume(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(GOOD_HEAD)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x").write_text("")
    one_sentence_error(_run(str(path), "--out", str(tmp_path / "out"), "--link", "none"),
                       "already holds files", "--resume")


def test_an_unreachable_scheduler_is_one_sentence(tmp_path):
    import dask

    path = tmp_path / "ok.toml"
    path.write_text(GOOD_HEAD)
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        one_sentence_error(_run(str(path), "--out", str(tmp_path / "out"), "--link", "none",
                                "--scheduler", "tcp://127.0.0.1:9"),
                           "cannot reach the Dask scheduler")
