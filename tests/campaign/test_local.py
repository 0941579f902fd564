"""A small campaign on the embedded LocalCluster, in process (--link none) and over a pty:
the same table, the same truth bit for bit, a report whose replay command replays a run."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from rover_hil.campaign.metrics import METRICS
from rover_hil.campaign.table import read_rows, read_table
from tests.campaign.common import all_gone, campaign_file, descendants, finish, start, wait_for_rows


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """The same eight-run campaign with --link none and --link serial, logs kept; and the
    processes each command had started, seen while it ran."""
    folder = tmp_path_factory.mktemp("campaign")
    path = campaign_file(folder)
    results = {}
    for link in ("none", "serial"):
        out = folder / link
        process = start(str(path), "--out", str(out), "--workers", "2", "--link", link, "--logs")
        wait_for_rows(out, process)
        children = descendants(process.pid)
        code, stdout, stderr = finish(process)
        assert code == 0, stderr
        results[link] = (out, stdout, stderr, children)
    return results


def _by_key(out: Path) -> dict[str, dict]:
    return {row["key"]: row for row in read_table(out).to_pylist()}


def test_every_run_is_one_row_with_its_parameters_metrics_and_verdicts(both):
    out, stdout, stderr, _ = both["none"]
    rows = read_rows(out)
    assert len(rows) == len({row["key"] for row in rows}) == 8
    assert {(r["slope_deg"], r["controller"], r["fault"]) for r in rows} == {
        (s, c, f) for s in (2.0, 8.0) for c in ("speed", "slip")
        for f in ("none", "encoder_stuck:wheel=fl@0.3")}
    for row in rows:
        assert row["error"] is None and row["control_cycles"] >= 100
        assert row["pass[max_slip < 0.5]"] == (row["max_slip"] < 0.5)
        assert row["passed"] == (row["max_slip"] < 0.5 and row["distance_m"] > 0.05
                                 and row["watchdog_trips"] == 0)
        assert row["wall_time_s"] > 0 and row["host"] and row["seed"] >= 0
    assert len({row["seed"] for row in rows}) == 8  # each run its own seed
    failing = [row for row in rows if not row["passed"]]
    assert failing and len(failing) < 8
    assert "8 runs" in stdout and "runs done" in stderr


def test_in_process_and_over_a_pty_give_the_same_truth_bit_for_bit(both):
    none, serial = _by_key(both["none"][0]), _by_key(both["serial"][0])
    assert none.keys() == serial.keys()
    for key, row in none.items():
        assert {m: row[m] for m in METRICS} == {m: serial[key][m] for m in METRICS}
        truth = (both["none"][0] / "runs" / key / "run" / "truth.csv").read_bytes()
        assert truth == (both["serial"][0] / "runs" / key / "run" / "truth.csv").read_bytes()


def test_the_report_replays_its_worst_run_alone_over_a_pty(both):
    out = both["none"][0]
    report = (out / "report.md").read_text()
    assert "![pass rate](pass-rate.png)" in report and (out / "pass-rate.png").stat().st_size
    assert (out / "metrics.png").stat().st_size
    command = report.split("```sh\n", 1)[1].split("\n", 1)[0]
    key = report.split("### `", 1)[1].split("`", 1)[0]
    done = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    replayed = (out / "replay" / key / "truth.csv").read_bytes()
    assert replayed == (out / "runs" / key / "run" / "truth.csv").read_bytes()


def test_no_process_outlives_the_command(both):
    for link, (_, _, _, children) in both.items():
        assert children, link
        assert not all_gone(children), link
