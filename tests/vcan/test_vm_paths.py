"""What the vcan guest keeps visible through its fresh /tmp: everything the jobs' Python
needs from under the host's /tmp (a CI clone, a virtualenv there and its site-packages),
so that the guest runs the same interpreter with the same packages. No VM is booted."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from vm import kept_through_tmp, paths_the_jobs_need  # tools/vcan_vm/vm.py (see conftest.py)


def test_only_folders_under_tmp_are_kept_each_once_and_outermost_first():
    kept = kept_through_tmp([
        "/tmp/venv/bin", "/tmp/venv", "/tmp/venv/lib/python3.11/site-packages", "/usr/lib/python3",
        "/tmp/clone/rover-hil", "/tmp/clone/rover-hil/", "/tmp", "/tmpfoo/x", "/work/main",
    ])
    assert kept == ["/tmp/clone/rover-hil", "/tmp/venv"]


def test_the_running_interpreter_and_its_packages_are_among_the_paths():
    paths = paths_the_jobs_need()
    assert Path(sys.prefix) in paths and Path(sys.executable).parent in paths
    # What failed in the guest ("No module named 'click'") is importable from one of them.
    assert any(Path(click.__file__).resolve().is_relative_to(p.resolve()) for p in paths)
    assert any(Path(__file__).resolve().is_relative_to(p.resolve()) for p in paths)


def test_a_virtualenv_under_tmp_is_kept(monkeypatch):
    monkeypatch.setattr(sys, "prefix", "/tmp/ci-venv")
    monkeypatch.setattr(sys, "exec_prefix", "/tmp/ci-venv")
    monkeypatch.setattr(sys, "executable", "/tmp/ci-venv/bin/python3")
    monkeypatch.setenv("PYTHONPATH", "/tmp/ci-clone")
    kept = kept_through_tmp(paths_the_jobs_need())
    assert "/tmp/ci-venv" in kept and "/tmp/ci-clone" in kept
