"""Process lifetimes at either end of a link: children that die with their parent, and
pids that still name the process that wrote them.

- `die_with_parent` is a ``preexec_fn`` for `subprocess.Popen`: the child asks Linux
  (``prctl(PR_SET_PDEATHSIG)``) for a signal when its parent dies, however it dies
  (``kill -9`` included), so a killed ``demo`` takes its emulator with it and a killed
  emulator its plant. SIGTERM, so that the child ends cleanly (an emulator stops its
  plant, a plant flushes its truth log). Elsewhere than Linux it does nothing: the plant
  still ends on the end of file of its stdin.
- `die_with` is for a process whose parent is not the one it must end with (a worker
  that a multiprocessing fork server forked): a thread waits on the other's pid file
  descriptor and signals this process when it ends.
- `process_start_ticks` is when a process started (``/proc/PID/stat``, clock ticks since
  boot): a pid and its start time name one process for ever, where a pid alone may be
  reused once its process is gone.
"""

from __future__ import annotations

import os
import select
import signal
import sys
from pathlib import Path

_PR_SET_PDEATHSIG = 1


def die_with_parent(signum: int = signal.SIGTERM):
    """A ``preexec_fn``: the child gets ``signum`` when the process that started it dies."""
    parent = os.getpid()

    def preexec() -> None:
        _tie(parent, signum)

    return preexec


def die_with(pid: int, signum: int = signal.SIGTERM) -> None:
    """Called in a process that ``pid`` did not start itself, such as a worker that a
    multiprocessing fork server forked for it: this process gets ``signum`` when ``pid``
    ends. A thread waits in the kernel on the pid's file descriptor (Linux ≥ 5.3); where
    there is none, nothing is done. If ``pid`` has already ended (a worker forked just
    before the analysis was killed), the signal comes at once."""
    import threading

    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:  # it ended before this process could watch it
        os.kill(os.getpid(), signum)
        return
    except (AttributeError, OSError):
        return

    def wait() -> None:
        select.select([fd], [], [])
        os.kill(os.getpid(), signum)

    threading.Thread(target=wait, name=f"die-with-{pid}", daemon=True).start()


def _tie(parent: int, signum: int) -> None:
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the request took effect
        os.kill(os.getpid(), signum)


def process_start_ticks(pid: int) -> int | None:
    """When ``pid`` started (clock ticks since boot), or None if it is gone or unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        fields = stat.rsplit(")", 1)[1].split()
        return None if fields[0] == "Z" else int(fields[19])  # field 22: starttime
    except (IndexError, ValueError):
        return None


def process_gone(pid: int) -> bool:
    """Whether ``pid`` has exited (a zombie nobody reaped yet has exited all the same)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")
    except (OSError, IndexError):
        return True


__all__ = ["die_with", "die_with_parent", "process_gone", "process_start_ticks"]
