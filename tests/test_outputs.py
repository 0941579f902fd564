"""rover_hil.outputs: files appear whole or not at all, nothing is written through a
symbolic link, and an earlier run or log is not overwritten without --force."""

from __future__ import annotations

import os

import pytest

from rover_hil.outputs import (
    OutputError,
    atomic_path,
    open_stream,
    prepare_folder,
    write_atomically,
)


def test_an_atomic_write_replaces_the_file_whole_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("old")
    write_atomically(target, "new\n")
    assert target.read_text() == "new\n"
    assert os.listdir(tmp_path) == ["summary.json"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "fig6.png"
    target.write_bytes(b"old plot")
    with pytest.raises(RuntimeError), atomic_path(target) as temporary:
        assert temporary.suffix == ".png" and temporary.parent == tmp_path
        temporary.write_bytes(b"half a plo")
        raise RuntimeError("the plot failed")
    assert target.read_bytes() == b"old plot"
    assert os.listdir(tmp_path) == ["fig6.png"]


def test_an_atomic_file_gets_the_mode_of_a_new_file(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    write_atomically(tmp_path / "atomic.txt", "x")
    assert (tmp_path / "atomic.txt").stat().st_mode == plain.stat().st_mode


def test_nothing_is_written_through_a_symbolic_link(tmp_path):
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    link = tmp_path / "out.csv"
    link.symlink_to(victim)
    for write in (lambda: write_atomically(link, "x"),
                  lambda: open_stream(link, force=True),
                  lambda: open_stream(link)):
        with pytest.raises(OutputError, match="out.csv: it is a symbolic link"):
            write()
    assert victim.read_text() == "keep me" and link.is_symlink()


def test_a_missing_folder_is_one_sentence(tmp_path):
    with pytest.raises(OutputError, match=f"folder {tmp_path / 'nope'} does not exist"):
        write_atomically(tmp_path / "nope" / "ready.json", "{}", "ready file")


def test_a_stream_log_is_not_overwritten_unless_forced(tmp_path):
    log = tmp_path / "run.csv"
    with open_stream(log) as stream:
        stream.write("first\n")
    with pytest.raises(OutputError, match="run.csv already exists: use --force"):
        open_stream(log)
    assert log.read_text() == "first\n"
    with open_stream(log, force=True) as stream:
        stream.write("second\n")
    assert log.read_text() == "second\n"


def test_a_run_folder_with_files_is_refused_unless_forced(tmp_path):
    out = tmp_path / "demo-out"
    assert prepare_folder(out) == out and out.is_dir()  # new
    assert prepare_folder(out) == out  # empty: fine
    (out / "fig12.png").write_bytes(b"an earlier run")
    with pytest.raises(OutputError, match=f"{out} already holds files: use --force"):
        prepare_folder(out)
    assert prepare_folder(out, force=True) == out
    assert (out / "fig12.png").read_bytes() == b"an earlier run"  # --force writes over, one by one


def test_a_run_folder_that_is_a_link_or_a_file_is_refused(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "linked").symlink_to(tmp_path / "real")
    with pytest.raises(OutputError, match="symbolic link"):
        prepare_folder(tmp_path / "linked", force=True)
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="it is a file"):
        prepare_folder(tmp_path / "file")
