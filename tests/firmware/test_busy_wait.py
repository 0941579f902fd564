"""Polling for an answer that is due soon, and when the boards do it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from firmware_sim import busy_wait
from firmware_sim.busy_wait import HostCommandPoll, default_busy_wait
from rover_hil.transport import polling
from rover_hil.transport.polling import read_soon


class SteppedClock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def scripted_read(clock: SteppedClock, answers: dict[int, bytes], calls: list):
    """A link whose answer arrives on the n-th call; a poll costs 10 µs, a wait its timeout."""

    def read(size: int, timeout_s: float) -> bytes:
        calls.append(timeout_s)
        clock.now_s += timeout_s or 10e-6
        return answers.get(len(calls), b"")

    return read


def test_an_answer_that_comes_while_polling_is_taken_without_sleeping():
    clock, calls = SteppedClock(), []
    read = scripted_read(clock, {3: b"reply"}, calls)
    assert read_soon(read, 64, poll_until_s=1e-3, deadline_s=0.05, clock=clock) == b"reply"
    assert calls == [0.0, 0.0, 0.0]


def test_between_polls_the_cpu_is_offered_to_other_tasks(monkeypatch):
    """A poller that keeps its CPU holds up whatever the kernel queued behind it there
    (the thread that moves the pty's bytes, the plant): it yields after each empty poll."""
    clock, calls, log = SteppedClock(), [], []
    read = scripted_read(clock, {4: b"reply"}, calls)

    def traced_read(size, timeout_s):
        log.append("poll")
        return read(size, timeout_s)

    monkeypatch.setattr(polling, "give_way", lambda: log.append("yield"))
    assert read_soon(traced_read, 64, poll_until_s=1e-3, deadline_s=0.05, clock=clock) == b"reply"
    assert log == ["poll", "yield"] * 3 + ["poll"]


def test_past_the_poll_it_waits_until_the_deadline():
    clock, calls = SteppedClock(), []
    read = scripted_read(clock, {}, calls)
    assert read_soon(read, 64, poll_until_s=1e-3, deadline_s=0.05, clock=clock) == b""
    assert all(timeout == 0.0 for timeout in calls[:-1]) and len(calls) == 101
    assert calls[-1] == pytest.approx(0.05 - 1e-3)  # the wait ends at the deadline, not later


@pytest.mark.parametrize(("lockstep", "paced", "cpus", "expected"), [
    (True, False, 2, True), (True, False, 1, False), (True, True, 4, False), (False, False, 4, False)])
def test_the_boards_poll_only_in_unpaced_lockstep_with_a_cpu_to_spare(monkeypatch, lockstep, paced,
                                                                       cpus, expected):
    monkeypatch.setattr(busy_wait, "usable_cpus", lambda: cpus)
    assert default_busy_wait(lockstep, paced) is expected


@pytest.mark.parametrize("enabled", [True, False])
def test_the_boards_poll_after_an_answer_only_when_enabled(enabled):
    clock, calls = SteppedClock(), []
    poll = HostCommandPoll(enabled, clock)
    read = scripted_read(clock, {}, calls)
    assert poll.read(read, 64, deadline_s=0.05) == b""
    assert calls == [0.05]  # nothing answered yet: one wait, to the deadline
    poll.answered()
    calls.clear()
    poll.read(read, 64, deadline_s=clock.now_s + 0.05)
    assert (len(calls) > 1 and calls[0] == 0.0) if enabled else calls == [pytest.approx(0.05)]


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs a system that binds processes to CPUs, and two CPUs")
@pytest.mark.parametrize("cpu", ["first", "last"])
def test_the_boards_keep_to_the_cpu_they_run_on(cpu):
    """In a process of its own: binding is for the rest of the process's life."""
    allowed = sorted(os.sched_getaffinity(0))
    target = allowed[0] if cpu == "first" else allowed[-1]
    code = ("import os, time; from firmware_sim.busy_wait import keep_to_one_cpu; "
            f"os.sched_setaffinity(0, {{{target}}}); time.sleep(0.01); "
            f"os.sched_setaffinity(0, {set(allowed)!r}); "
            "print(keep_to_one_cpu(), sorted(os.sched_getaffinity(0)))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)
    assert result.stdout.split(maxsplit=1) == [str(target), f"[{target}]\n"]
