"""Polling instead of sleeping while an answer is due within a millisecond or two.

In lockstep without pacing, the host, the boards and the plant hand one message along at a
time, and each hand-over wakes a sleeping process. On a virtual machine such a wake-up
costs more than the work it starts, and the work itself runs slower on the caches a sleep
left cold (`benchmarks/link.py` measures it: on the 2-core VM of this project the loop ran
about a third faster once the boards polled). So in that mode the boards poll:

- for the plant's reply (`PLANT_REPLY_POLL_S`), which follows the request after the
  physics, about 100 µs for a 10 ms control period;
- after writing to the host, for its next command (`HOST_COMMAND_POLL_S`).

Each poll is bounded; past it the boards sleep as before. Polling needs a CPU of its own,
so by default it is on only in unpaced lockstep where this process may use two or more.
While they poll, the boards and their plant keep to one CPU (`keep_to_one_cpu`): the two
hand over strictly in turn (the boards poll while the plant steps), and the plant, woken
on the CPU where the host works, would wait for the host's log writing there (seen with
``perf sched timehist``); the host then has the other CPU to itself.
Between polls the boards yield the CPU (`rover_hil.transport.polling.give_way`, shared with
the host station): the kernel thread that moves a pty's bytes, and the plant, are often
queued on the polling CPU, and a poller that does not yield keeps them waiting for the rest
of its time slice, up to the whole poll (seen with ``perf sched timehist``: 1 ms stalls of
that kernel thread, gone once the poller yields).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from rover_hil.transport.polling import read_soon, usable_cpus

__all__ = ["HOST_COMMAND_POLL_S", "PLANT_REPLY_POLL_S", "HostCommandPoll", "default_busy_wait",
           "keep_to_one_cpu", "read_soon", "usable_cpus"]

PLANT_REPLY_POLL_S = 0.002
HOST_COMMAND_POLL_S = 0.001


def keep_to_one_cpu() -> int | None:
    """Bind this process, and the processes it starts from now on, to the CPU it runs on
    (where the system put it: two emulators started together rarely start on one CPU);
    returns that CPU, or None where the system cannot bind."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    allowed = os.sched_getaffinity(0)
    cpu = _current_cpu()
    if cpu not in allowed:
        cpu = max(allowed)
    os.sched_setaffinity(0, {cpu})
    return cpu


def _current_cpu() -> int | None:
    """The CPU this process last ran on (Linux: field 39 of /proc/self/stat)."""
    try:
        return int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[36])
    except (OSError, ValueError, IndexError):
        return None


def default_busy_wait(lockstep: bool, paced: bool) -> bool:
    """On in unpaced lockstep (the mode whose point is speed) with two CPUs or more."""
    return lockstep and not paced and usable_cpus() >= 2


class HostCommandPoll:
    """The boards' reads of the host link: after each answer (`answered`), a read polls
    for up to `HOST_COMMAND_POLL_S` before it sleeps; otherwise it just sleeps. Off
    (``enabled`` False), every read sleeps."""

    def __init__(self, enabled: bool, clock=time.monotonic):
        self.enabled = enabled
        self._clock = clock
        self._until = -math.inf

    def answered(self) -> None:
        if self.enabled:
            self._until = self._clock() + HOST_COMMAND_POLL_S

    def read(self, read, size: int, deadline_s: float):
        """``read(size, timeout_s)`` returning by ``deadline_s`` at the latest."""
        if self._clock() < self._until:
            return read_soon(read, size, self._until, deadline_s, self._clock)
        return read(size, max(0.0, deadline_s - self._clock()))
