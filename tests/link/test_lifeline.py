"""`die_with`: a process that must end with another ends with it, also when the other
ended before it could start watching (a worker forked just before its analysis died)."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

WATCHER = ("import sys, time; from rover_hil.link.lifeline import die_with; "
           "die_with(int(sys.argv[1])); time.sleep(60)")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pidfd is Linux's")
def test_a_process_tied_to_one_that_ended_already_ends_at_once():
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    watcher = subprocess.run([sys.executable, "-c", WATCHER, str(gone.pid)], timeout=30)
    assert watcher.returncode == -signal.SIGTERM


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pidfd is Linux's")
def test_a_process_tied_to_another_ends_when_it_ends():
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(1)"])
    watcher = subprocess.run([sys.executable, "-c", WATCHER, str(other.pid)], timeout=30)
    other.wait()
    assert watcher.returncode == -signal.SIGTERM
