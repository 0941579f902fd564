"""The output rules (`rover_hil.outputs`) where the commands write: an earlier log, truth
log or run folder is refused in one sentence before anything starts, unless --force, and
nothing is written through a symbolic link. Each refusal comes before the slow part (the
link, the plant's start-up, the runs), so these tests start no rover."""

from __future__ import annotations

import subprocess
import sys

from tests.harness import run_cli, run_drive


def test_drive_refuses_an_existing_log_before_opening_the_link(tmp_path):
    log = tmp_path / "run.csv"
    log.write_text("an earlier run\n")
    result = run_drive("--port", str(tmp_path / "no-such-port"), "--log", str(log))
    assert result.returncode == 1
    assert f"the log {log} already exists: use --force to overwrite it" in result.stderr
    assert "Traceback" not in result.stderr and log.read_text() == "an earlier run\n"
    # With --force the log is no obstacle: the missing port is what stops it now.
    forced = run_drive("--port", str(tmp_path / "no-such-port"), "--log", str(log), "--force")
    assert forced.returncode == 1 and "already exists" not in forced.stderr
    assert "no-such-port" in forced.stderr


def test_emulate_refuses_an_existing_truth_log_before_the_plant_starts(tmp_path):
    truth = tmp_path / "truth.csv"
    truth.write_text("an earlier run\n")
    result = run_cli("emulate", "--pty", "--lockstep", "--truth-log", str(truth), timeout_s=60)
    assert result.returncode == 1
    assert f"the truth log {truth} already exists: use --force to overwrite it" in result.stderr
    assert "Traceback" not in result.stderr and truth.read_text() == "an earlier run\n"


def test_the_plant_does_not_write_its_truth_through_a_symbolic_link(tmp_path):
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    link = tmp_path / "truth.csv"
    link.symlink_to(precious)
    result = subprocess.run([sys.executable, "-m", "rover_hil.plant", "--terrain", "flat",
                             "--truth-log", str(link)], stdin=subprocess.DEVNULL,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "symbolic link" in result.stderr and "Traceback" not in result.stderr
    assert precious.read_text() == "keep me"


def test_demo_refuses_a_folder_holding_an_earlier_run(tmp_path):
    out = tmp_path / "demo-out"
    out.mkdir()
    (out / "summary.md").write_text("an earlier demo\n")
    result = run_cli("demo", "--out", str(out), timeout_s=60)
    assert result.returncode == 1
    assert f"the output folder {out} already holds files: use --force" in result.stderr
    assert "Traceback" not in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["summary.md"]
