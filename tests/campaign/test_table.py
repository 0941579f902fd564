"""The results table: parts as runs finish, every column kept, one row per key."""

from __future__ import annotations

from rover_hil.campaign.table import PartWriter, read_rows, read_table
from tests.harness import wait_until


def test_parts_merge_into_one_row_per_key_with_every_column(tmp_path):
    writer = PartWriter(tmp_path, batch=2, every_s=3600.0)
    # a run that could not run has no metrics; it comes first here
    assert writer.add({"key": "a", "error": "the emulator exited during start-up", "passed": False})
    assert writer.add({"key": "b", "error": None, "max_slip": 0.4, "passed": True})
    assert not writer.add({"key": "b", "error": None, "max_slip": 0.5, "passed": True})
    writer.close()
    assert writer.parts_written == 2 and len(read_rows(tmp_path)) == 2  # the first at once
    assert [p.name for p in (tmp_path / "results").iterdir() if not p.name.startswith("part-")] == []
    # --resume: the run that could not run is done again, and its new row wins
    again = PartWriter(tmp_path, written={"b"})
    assert not again.add({"key": "b", "error": None, "max_slip": 0.6, "passed": True})
    assert again.add({"key": "a", "error": None, "max_slip": 0.95, "passed": False})
    again.close()
    table = read_table(tmp_path).to_pylist()
    assert sorted((r["key"], r["max_slip"], r["error"]) for r in table) == [
        ("a", 0.95, None), ("b", 0.4, None)]


def test_a_finished_run_is_written_without_waiting_for_the_next(tmp_path):
    writer = PartWriter(tmp_path, batch=64, every_s=0.2)
    writer.add({"key": "a", "error": None})  # the first part: at once
    writer.add({"key": "b", "error": None})  # waits for the next part, which comes by itself
    try:
        wait_until(lambda: len(read_rows(tmp_path)) == 2, 30.0, "the second row's part")
    finally:
        writer.close()
    assert writer.parts_written == 2
