"""The boards' side of the local channel to the plant process (`rover_hil.plant.channel`).

The boards own no physics: they start the plant as a child process
(``python -m rover_hil.plant``) and exchange fixed binary structs with it over its stdin
and stdout pipes, as real boards exchange PWM and sensor signals with their drivers and
sensors: one request per control period, carrying the period's PWM duty segments. The
plant's stdin is its lifeline: when the boards exit, however they exit, the pipe closes
and the plant ends too.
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

from rover_hil.plant.channel import (
    HELLO,
    MAGIC,
    RESPONSE_SIZE,
    PlantSample,
    pack_quit,
    pack_step,
    requests,
)


class PlantError(RuntimeError):
    """The plant process failed; the message says how, in one sentence."""


class PlantLink:
    """``terrain`` is a terrain spec (a dict, `rover_hil.plant.terrain`); ``model`` the
    path of a ``model.json`` the plant process loads itself."""

    def __init__(self, *, terrain: dict, suspension: str = "bogie", dt_s: float = 1e-3,
                 truth_log: str | None = None, model: str | None = None,
                 python: str = sys.executable):
        command = [python, "-m", "rover_hil.plant", "--terrain", json.dumps(terrain),
                   "--suspension", suspension, "--dt", repr(dt_s)]
        if truth_log:
            command += ["--truth-log", str(truth_log)]
        if model:
            command += ["--model", os.fspath(model)]
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the plant
        self.process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=self._stderr, bufsize=0, close_fds=True)
        self._in = self.process.stdin.fileno()
        self._out = self.process.stdout.fileno()
        self.dt_s = dt_s
        self.current_limit_A = float("nan")
        self.requests = 0
        self.steps = 0
        self.sample = None
        self._buffer = bytearray(RESPONSE_SIZE)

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
        self.sample = self.step([(0, (0.0,) * 4)], (0.0,) * 4)

    def step(self, segments, steering_rad) -> PlantSample:
        """Run the (n_steps, duties) segments in order with these steering set-points;
        return the plant's sample after the last."""
        for request in requests(segments):
            self._exchange(pack_step(request, steering_rad))
            self.steps += sum(n for n, _ in request)
        return self.sample

    def fault(self, request: bytes) -> None:
        """Tell the plant of an injected fault (an OP_FAULT request; not answered)."""
        try:
            os.write(self._in, request)
        except BrokenPipeError:
            raise self._failure("went away") from None

    def _exchange(self, request: bytes) -> None:
        try:
            os.write(self._in, request)
            view = memoryview(self._buffer)
            got = 0
            while got < RESPONSE_SIZE:  # the read sleeps in the kernel until the reply comes
                n = os.readv(self._out, [view[got:]])
                if n == 0:
                    raise self._failure("closed its channel")
                got += n
        except BrokenPipeError:
            raise self._failure("went away") from None
        self.requests += 1
        self.sample = PlantSample(self._buffer)

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the plant (it flushes its truth log) and reap it; kill it if it hangs."""
        if self.process.poll() is None:
            with contextlib.suppress(OSError):  # already gone: the wait below reaps it
                os.write(self._in, pack_quit())
        for stream in (self.process.stdin, self.process.stdout):
            with contextlib.suppress(OSError):
                stream.close()
        try:
            self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._stderr.close()


__all__ = ["PlantError", "PlantLink"]
