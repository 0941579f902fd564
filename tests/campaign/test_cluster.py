"""Campaigns on a real Dask cluster: a ``dask scheduler`` and two ``dask worker`` processes
on localhost, reached with --scheduler. An interrupted campaign is finished by --resume
with only the missing runs; a worker killed mid-campaign has its runs redone by the other."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

from rover_hil.campaign.table import read_rows
from tests.campaign.common import campaign_file, finish, run, start, wait_for_rows


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(the scheduler's address, the two worker processes); all stopped at teardown."""
    folder = tmp_path_factory.mktemp("dask")
    address_file = folder / "scheduler.json"
    log = open(folder / "dask.log", "w")  # noqa: SIM115 - closed at teardown
    quiet = {"stdout": log, "stderr": subprocess.STDOUT, "stdin": subprocess.DEVNULL}
    processes = [subprocess.Popen(["dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                                   "--dashboard-address", ":0", "--scheduler-file",
                                   str(address_file)], **quiet)]
    try:
        deadline = time.monotonic() + 60
        while not address_file.exists():
            assert time.monotonic() < deadline and processes[0].poll() is None, "no scheduler"
            time.sleep(0.05)
        time.sleep(0.2)  # written whole? read it until it parses
        address = json.loads(address_file.read_text())["address"]
        for name in ("a", "b"):
            processes.append(subprocess.Popen(
                ["dask", "worker", address, "--nthreads", "1", "--no-nanny", "--name", name,
                 "--no-dashboard", "--local-directory", str(folder / name)], **quiet))
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address, processes[1:]
    finally:
        for process in reversed(processes):
            _stop(process)
        log.close()


def test_resume_after_an_interrupted_campaign_runs_only_the_missing_runs(cluster, tmp_path):
    address, _ = cluster
    path = campaign_file(tmp_path, duration=4.0, more='"slip.target_slip" = [0.2, 0.3]')
    out = tmp_path / "out"
    process = start(str(path), "--out", str(out), "--scheduler", address, "--link", "none")
    wait_for_rows(out, process)
    process.send_signal(signal.SIGINT)
    code, _, err = finish(process)
    assert code == 130, err
    assert "--resume" in err and not (out / "report.md").exists()
    before = read_rows(out)
    assert 0 < len(before) < 12  # the speed runs ignore the slip axis: 12 distinct runs
    code, stdout, err = run(str(path), "--out", str(out), "--scheduler", address, "--link",
                            "none", "--resume")
    assert code == 0, err
    after = read_rows(out)
    assert after[:len(before)] == before  # the finished runs kept as they were
    keys = [row["key"] for row in after]
    assert len(keys) == len(set(keys)) == 12  # the missing ones, each once
    assert f"{len(before)} already in" in err and (out / "report.md").exists()


def _running_on(client, name: str) -> list[str]:
    """The run keys the worker called ``name`` is running now."""
    workers = client.scheduler_info()["workers"]
    address = next(a for a, info in workers.items() if info["name"] == name)
    return [key.rsplit("-", 1)[1] for key in client.processing().get(address, ())]


def test_a_worker_killed_mid_campaign_has_its_runs_redone_elsewhere(cluster, tmp_path):
    from distributed import Client

    address, (killed, survivor) = cluster
    path = campaign_file(tmp_path, duration=4.0, more='"slip.target_slip" = [0.2, 0.3]')
    out = tmp_path / "out"
    process = start(str(path), "--out", str(out), "--scheduler", address, "--link", "none")
    wait_for_rows(out, process)
    with Client(address, timeout=30) as client:
        # Frozen first, so that what the scheduler says it runs is not finished meanwhile.
        deadline = time.monotonic() + 60
        while True:
            assert time.monotonic() < deadline, "worker a ran nothing"
            if _running_on(client, "a"):
                os.kill(killed.pid, signal.SIGSTOP)
                time.sleep(0.3)
                if lost := _running_on(client, "a"):
                    break
                os.kill(killed.pid, signal.SIGCONT)
            time.sleep(0.01)
        os.kill(killed.pid, signal.SIGKILL)
        killed.wait()
    lost_at = time.time()
    code, _, err = finish(process)
    assert code == 0, err
    rows = read_rows(out)
    keys = [row["key"] for row in rows]
    assert len(keys) == len(set(keys)) == 12  # complete, nothing written twice
    assert all(row["error"] is None for row in rows)
    by_key = {row["key"]: row for row in rows}
    assert all(by_key[key]["pid"] == survivor.pid for key in lost)  # redone elsewhere
    later = [row for row in rows if row["started_at"] > lost_at]
    assert later and {row["pid"] for row in later} == {survivor.pid}
    assert {row["pid"] for row in rows} <= {killed.pid, survivor.pid}
