"""The boards' side of the local channel to the plant process (`rover_hil.plant.channel`).

The boards own no physics: they start the plant as a child process
(``python -m rover_hil.plant``) and exchange fixed binary structs with it over its stdin
and stdout pipes, as real boards exchange PWM and sensor signals with their drivers and
sensors: one request per control period, carrying the period's PWM duty segments. The
plant's stdin is its lifeline: when the boards exit, however they exit, the pipe closes
and the plant ends too; on Linux it also gets SIGTERM when the boards die
(`rover_hil.link.lifeline.die_with_parent`).

The boards keep their own time: every answer is waited for at most ``answer_bound_s``
plus the simulated time the request advances. A plant that does not answer within that
(stopped, swapped out, hung) is *stalled*: `step` calls ``on_stall`` (the boards report
a FAULT unless one is latched) and returns the last sample; while stalled no new request is sent and
every `step` only looks, without waiting, for the answer still owed; once it comes the
plant is back. ``busy`` is true while the boards wait for the plant, so that a signal
handler knows it must not wait for the wait to end.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import subprocess
import sys
import tempfile
import time

from rover_hil.link.lifeline import die_with_parent
from rover_hil.plant.channel import (
    HELLO,
    MAGIC,
    RESPONSE_SIZE,
    PlantSample,
    pack_quit,
    pack_step,
    requests,
)

ANSWER_BOUND_S = 1.0  # beyond the simulated time a request advances: the plant is stalled


class PlantError(RuntimeError):
    """The plant process failed; the message says how, in one sentence."""


class _Stalled(Exception):
    """No answer within the bound; the answer is still owed."""


class PlantLink:
    """``terrain`` is a terrain spec (a dict, `rover_hil.plant.terrain`); ``model`` the
    path of a ``model.json`` the plant process loads itself; ``rover_effects`` the rover
    effects it runs besides (`rover_hil.plant.effects`, ``(name, values)``)."""

    def __init__(self, *, terrain: dict, suspension: str = "bogie", dt_s: float = 1e-3,
                 truth_log: str | None = None, model: str | None = None,
                 python: str = sys.executable, answer_bound_s: float = ANSWER_BOUND_S,
                 on_stall=None, rover_effects=()):
        command = [python, "-m", "rover_hil.plant", "--terrain", json.dumps(terrain),
                   "--suspension", suspension, "--dt", repr(dt_s)]
        if truth_log:
            command += ["--truth-log", str(truth_log)]
        if model:
            command += ["--model", os.fspath(model)]
        if rover_effects:
            command += ["--effects", json.dumps([[name, list(values)]
                                                 for name, values in rover_effects])]
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the plant
        self.process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=self._stderr, bufsize=0, close_fds=True,
                                        preexec_fn=die_with_parent())
        self._in = self.process.stdin.fileno()
        self._out = self.process.stdout.fileno()
        self.dt_s = dt_s
        self.current_limit_A = float("nan")
        self.requests = 0
        self.steps = 0
        self.sample = None
        self._buffer = bytearray(RESPONSE_SIZE)
        self._got = 0  # bytes of the owed answer read so far
        self.answer_bound_s = float(answer_bound_s)
        self.on_stall = on_stall  # called once when the plant stops answering
        self.stalled = False
        self.stalls = 0
        self.busy = False
        self.ready = False  # until `wait_ready` has seen HELLO

    @property
    def pid(self) -> int:
        return self.process.pid

    def _failure(self, what: str) -> PlantError:
        code = self.process.poll()
        self._stderr.seek(0)
        lines = [line for line in self._stderr.read().decode(errors="replace").splitlines()
                 if line.strip()]
        detail = f": {lines[-1].strip()}" if lines else ""
        state = f" (exit code {code})" if code is not None else ""
        return PlantError(f"the plant process {what}{state}{detail}")

    def wait_ready(self, timeout_s: float = 300.0) -> None:
        """Wait for HELLO. The first run on a machine compiles the physics (numba): slow."""
        deadline = time.monotonic() + timeout_s
        data = b""
        while len(data) < HELLO.size:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise self._failure(f"did not start within {timeout_s:g} s")
            ready, _, _ = select.select([self._out], [], [], min(remaining, 0.5))
            if ready:
                chunk = os.read(self._out, HELLO.size - len(data))
                if not chunk:
                    raise self._failure("exited during start-up")
                data += chunk
            elif self.process.poll() is not None:
                raise self._failure("exited during start-up")
        magic, dt_s, current_limit = HELLO.unpack(data)
        if magic != MAGIC:
            raise PlantError(f"the plant process answered {magic!r}, not {MAGIC!r}")
        if dt_s != self.dt_s:
            raise PlantError(f"the plant runs at dt = {dt_s} s, not the requested {self.dt_s} s")
        self.current_limit_A = current_limit
        # The first sample (no step) may still be slow: it is part of the start-up.
        try:
            self._exchange(pack_step([(0, (0.0,) * 4)], (0.0,) * 4),
                           max(self.answer_bound_s, deadline - time.monotonic()))
        except _Stalled:
            raise self._failure(f"did not start within {timeout_s:g} s") from None
        self.ready = True

    def step(self, segments, steering_rad) -> PlantSample:
        """Run the (n_steps, duties) segments in order with these steering set-points;
        return the plant's sample after the last (the last one it gave, while stalled)."""
        try:
            if self.stalled:
                self._answer(0.0)  # the answer owed: the plant is back once it comes
                self.stalled = False
            for request in requests(segments):
                n_steps = sum(n for n, _ in request)
                self._exchange(pack_step(request, steering_rad),
                               self.answer_bound_s + n_steps * self.dt_s)
                self.steps += n_steps
        except _Stalled:
            self.stalls += not self.stalled
            self.stalled = True
            if self.on_stall is not None:
                self.on_stall()
        return self.sample

    def fault(self, request: bytes) -> None:
        """Tell the plant of an injected fault (an OP_FAULT request; not answered)."""
        try:
            os.write(self._in, request)
        except BrokenPipeError:
            raise self._failure("went away") from None

    def _exchange(self, request: bytes, bound_s: float) -> None:
        try:
            os.write(self._in, request)
        except BrokenPipeError:
            raise self._failure("went away") from None
        self._got = 0
        self._answer(bound_s)

    def _answer(self, bound_s: float) -> None:
        """Read the owed answer, waiting at most ``bound_s`` (in the kernel) for it."""
        view = memoryview(self._buffer)
        deadline = time.monotonic() + bound_s
        self.busy = True
        try:
            while self._got < RESPONSE_SIZE:
                ready, _, _ = select.select([self._out], [], [],
                                            max(0.0, deadline - time.monotonic()))
                if not ready:
                    raise _Stalled
                n = os.readv(self._out, [view[self._got:]])
                if n == 0:
                    raise self._failure("closed its channel")
                self._got += n
        finally:
            self.busy = False
        self.requests += 1
        self.sample = PlantSample(self._buffer)

    def quit(self) -> None:
        """Tell the plant to stop (it flushes its truth log and exits); do not wait. Once:
        the pipes' descriptor numbers are free for the next plant's afterwards."""
        if self._in is None:
            return
        if self.process.poll() is None:
            with contextlib.suppress(OSError):  # already gone: the wait reaps it
                os.write(self._in, pack_quit())
        for stream in (self.process.stdin, self.process.stdout):
            with contextlib.suppress(OSError):
                stream.close()
        self._in = self._out = None

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the plant (it flushes its truth log) and reap it; kill it if it hangs."""
        self.quit()
        try:  # a stalled plant is not waited for long: it may be stopped for good
            self.process.wait(min(timeout_s, 0.5) if self.stalled else timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._stderr.close()


__all__ = ["ANSWER_BOUND_S", "PlantError", "PlantLink"]
