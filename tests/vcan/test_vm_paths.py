"""What the vcan guest keeps visible through its fresh /tmp: everything the jobs' Python
needs from under the host's /tmp (a CI clone, a virtualenv there and its site-packages),
so that the guest runs the same interpreter with the same packages. No VM is booted."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import click
import vm  # tools/vcan_vm/vm.py (see conftest.py)
from vm import kept_through_tmp, paths_the_jobs_need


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


def _keep_paths_function() -> str:
    """The guest init's keep_paths shell function, as written in tools/vcan_vm/init.sh."""
    text = (Path(vm.__file__).parent / "init.sh").read_text()
    start = text.index("keep_paths() {")
    return text[start:text.index("\n}\n", start) + 3]


def test_the_guest_binds_each_kept_path_aside_and_back(tmp_path):
    # The init script's own function, with mount, mkdir and die standing in as echoes.
    script = (
        'mount() { echo mount "$@"; }\nmkdir() { echo mkdir "$@"; }\ndie() { echo "die $*"; exit 1; }\n'
        + _keep_paths_function()
        + 'KEEP_PATHS="/tmp/ci venv\n/tmp/clone*"\nkeep_paths save\necho ---\nkeep_paths restore\n'
    )
    done = subprocess.run(["sh", "-c", script], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "mkdir -p /keep/1", "mount --bind /host/tmp/ci venv /keep/1",
        "mkdir -p /keep/2", "mount --bind /host/tmp/clone* /keep/2",
        "---",
        "mkdir -p /host/tmp/ci venv", "mount --bind /keep/1 /host/tmp/ci venv",
        "mkdir -p /host/tmp/clone*", "mount --bind /keep/2 /host/tmp/clone*",
    ]


def test_nothing_to_keep_binds_nothing():
    script = 'mount() { echo mount "$@"; }\nmkdir() { echo mkdir "$@"; }\n' + _keep_paths_function() \
        + 'KEEP_PATHS=""\nkeep_paths save\nkeep_paths restore\n'
    done = subprocess.run(["sh", "-c", script], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0 and done.stdout == ""
