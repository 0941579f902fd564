"""Polling a link for an answer that is due within a millisecond or two, instead of sleeping.

On a virtual machine, waking a sleeping process, and the idle CPU it sleeps on, costs tens
of microseconds: more than a fast loop's own work. Both ends of the harness's link poll
when an answer is due that soon: the emulated boards (`firmware_sim.busy_wait`) and the
host station (`rover_hil.host.Station`, for the reply to its command). Each poll is
bounded and yields the CPU between tries (`give_way`), so whatever the kernel has queued
on that CPU (the thread that moves a pty's bytes, the plant) is not kept waiting.
"""

from __future__ import annotations

import os
import time


def give_way() -> None:
    """Let any task that is ready to run on this CPU have it before the next poll."""
    os.sched_yield()


def usable_cpus() -> int:
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def read_soon(read, size: int, poll_until_s: float, deadline_s: float, clock=time.monotonic):
    """``read(size, timeout_s)`` that polls (timeout 0) until ``poll_until_s`` and then waits
    until ``deadline_s`` (times on ``clock``)."""
    while clock() < poll_until_s:
        data = read(size, 0.0)
        if data:
            return data
        give_way()
    return read(size, max(0.0, deadline_s - clock()))
