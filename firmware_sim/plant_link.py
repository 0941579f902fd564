"""The boards' side of the local channel to the plant process (``rover_hil.plant.process``).

The boards own no physics: they start the plant as a child process and exchange fixed
binary structs with it over its stdin/stdout pipes, as real boards exchange PWM and
sensor signals with their drivers and sensors. The plant's stdin is its lifeline: when
the boards exit, however they exit, the pipe closes and the plant ends too.
"""

from __future__ import annotations

import contextlib
import os
import select
import subprocess
import sys
import tempfile
import time

from rover_hil.plant.process import (
    HELLO,
    MAGIC,
    MAX_STEPS_PER_REQUEST,
    OP_QUIT,
    OP_STEP,
    REQUEST,
    RESPONSE_SIZE,
    PlantSample,
)
from rover_hil.transport.polling import give_way

from .busy_wait import PLANT_REPLY_POLL_S


class PlantError(RuntimeError):
    """The plant process failed; the message says how, in one sentence."""


class PlantLink:
    def __init__(self, *, terrain: str = "flat", suspension: str = "bogie", dt_s: float = 1e-3,
                 truth_log: str | None = None, model: str | None = None,
                 python: str = sys.executable, busy_wait: bool = False):
        """``busy_wait``: poll the channel for each reply, up to
        `firmware_sim.busy_wait.PLANT_REPLY_POLL_S`, before sleeping on it."""
        command = [python, "-m", "rover_hil.plant.process", "--terrain", terrain,
                   "--suspension", suspension, "--dt", repr(dt_s)]
        if truth_log:
            command += ["--truth-log", str(truth_log)]
        if model:
            # The child loads the file itself (rover_hil.wheel.model.load_model).
            command += ["--model", os.fspath(model)]
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the plant
        self.process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=self._stderr, bufsize=0, close_fds=True)
        self._in = self.process.stdin.fileno()
        self._out = self.process.stdout.fileno()
        os.set_blocking(self._out, False)  # read when select says so, or polled
        self.busy_wait = busy_wait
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
        self.sample = self.step(0, (0.0,) * 4, (0.0,) * 4)

    def step(self, n_steps: int, duty, steering_rad):
        """Advance ``n_steps`` plant steps with these inputs; return the response record."""
        while n_steps > MAX_STEPS_PER_REQUEST:
            self._exchange(MAX_STEPS_PER_REQUEST, duty, steering_rad)
            n_steps -= MAX_STEPS_PER_REQUEST
        return self._exchange(n_steps, duty, steering_rad)

    def _exchange(self, n_steps: int, duty, steering_rad):
        d0, d1, d2, d3 = duty
        s0, s1, s2, s3 = steering_rad
        try:
            os.write(self._in, REQUEST.pack(OP_STEP, n_steps, d0, d1, d2, d3, s0, s1, s2, s3))
            view = memoryview(self._buffer)
            got = 0
            poll_until = time.monotonic() + PLANT_REPLY_POLL_S if self.busy_wait else 0.0
            while got < RESPONSE_SIZE:
                try:
                    n = os.readv(self._out, [view[got:]])
                except BlockingIOError:
                    if time.monotonic() >= poll_until:
                        select.select([self._out], [], [])
                    else:
                        give_way()  # the plant may be queued on this very CPU
                    continue
                if n == 0:
                    raise self._failure("closed its channel")
                got += n
        except BrokenPipeError:
            raise self._failure("went away") from None
        self.requests += 1
        self.steps += n_steps
        self.sample = PlantSample(self._buffer)
        return self.sample

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the plant (it flushes its truth log) and reap it; kill it if it hangs."""
        if self.process.poll() is None:
            with contextlib.suppress(OSError):  # already gone: the wait below reaps it
                os.write(self._in, REQUEST.pack(OP_QUIT, 0, *(0.0,) * 8))
        for stream in (self.process.stdin, self.process.stdout):
            with contextlib.suppress(OSError):
                stream.close()
        try:
            self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._stderr.close()


class InProcessPlant:
    """The same interface as `PlantLink` with the plant in this process: the same physics
    and the same response bytes, without the pipes (tests, notebooks)."""

    def __init__(self, *, terrain: str = "flat", suspension: str = "bogie", dt_s: float = 1e-3,
                 truth_file=None, model=None):
        """``model``: a ``model.json`` path or a ``WheelModel``, as ``PlantLink``'s."""
        from rover_hil.plant.process import PlantServer, build_rover, load_plant_model

        if model is not None and isinstance(model, (str, os.PathLike)):
            model = load_plant_model(model)
        self.server = PlantServer(build_rover(terrain, suspension, dt_s, model), truth_file)
        self.dt_s = dt_s
        self.current_limit_A = self.server.current_limit_A
        self.requests = 0
        self.steps = 0
        self.sample = self.step(0, (0.0,) * 4, (0.0,) * 4)

    def step(self, n_steps: int, duty, steering_rad):
        self.requests += 1
        self.steps += n_steps
        self.sample = PlantSample(self.server.step(n_steps, tuple(duty), tuple(steering_rad)))
        self.server.log_last_step()
        return self.sample

    def close(self) -> None:
        """Nothing to stop; the truth file, if any, belongs to the caller."""
