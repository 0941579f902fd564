"""The plant's side of the channel: requests in, sensor-level samples out, truth to its log.

`PlantServer` answers requests (`rover_hil.plant.channel`) against a `Rover`; `serve` runs
it over a pair of file descriptors (the plant process's stdin and stdout); `InProcessPlant`
gives the boards the same server in their own process, through the same request and
response bytes (tests, software in the loop).
"""

from __future__ import annotations

import os

import numpy as np

from .channel import (
    HELLO,
    MAGIC,
    MAX_FAULT_RECORD,
    OP_FAULT,
    OP_QUIT,
    OP_STEP,
    REQUEST,
    RESPONSE,
    SEGMENT,
    PlantProtocolError,
    PlantSample,
    check_step,
    pack_step,
    requests,
    unpack_fault,
)
from .sensing import body_rates, specific_force
from .truth import TruthLog

READ_SIZE = 1 << 16


class PlantServer:
    """Runs requests against ``rover``; writes the ground truth to ``truth_stream``."""

    def __init__(self, rover, truth_stream=None):
        self.rover = rover
        self.current_limit_A = float(rover.motor.current_limit_A)
        self.steps = 0
        self._duty = np.zeros(4)
        self._steer = np.zeros(4)
        self._rates = (0.0, 0.0, 0.0)
        self._log_pending = False
        self.truth = None
        if truth_stream is not None:
            self.truth = TruthLog(truth_stream)
            self.truth.write(rover, 0, self._duty.tolist(), self._steer.tolist())

    @property
    def dt_s(self) -> float:
        return float(self.rover.dt_s)

    def hello(self) -> bytes:
        return HELLO.pack(MAGIC, self.dt_s, self.current_limit_A)

    def step(self, segments, steering_rad) -> bytes:
        """Run the segments in order; return the RESPONSE bytes."""
        total = check_step(segments, steering_rad)
        rover, duty = self.rover, self._duty
        self._steer[:] = steering_rad
        before = None  # attitude before the last segment that advanced
        last_steps = 0
        for n_steps, values in segments:
            duty[:] = values
            if n_steps:
                before = rover.attitude()
                last_steps = n_steps
                rover.advance(n_steps, duty, self._steer)
        self.steps += total
        sensed = rover.sensed()
        if before is not None:
            elapsed = last_steps * self.dt_s
            pitch_rate = (sensed.pitch_rad - before[0]) / elapsed
            roll_rate = (sensed.roll_rad - before[1]) / elapsed
            self._rates = body_rates(pitch_rate, roll_rate, sensed.roll_rad)
        # The truth row is written after the reply has gone (log_last_request).
        self._log_pending = total > 0
        current = sensed.current_A
        return RESPONSE.pack(
            sensed.time_s, self.steps, *sensed.wheel_angle_rad, *sensed.omega_rad_s,
            *sensed.steering_rad, *current, *rover.motor.at_current_limit(current),
            *specific_force(sensed.accel_m_s2, sensed.pitch_rad, sensed.roll_rad), *self._rates,
            sensed.pitch_rad, sensed.roll_rad, sensed.velocity_m_s)

    def fault(self, fields, text: bytes) -> None:
        """An OP_FAULT: set the motors' physics faults it carries, log the event."""
        event, record, mask, mode, share = unpack_fault(fields, text)
        for wheel in range(4):
            if mask >> wheel & 1:
                self.rover.set_motor_fault(wheel, mode, share)
        if self.truth is not None:
            self.truth.fault_event(self.rover.time_s, self.steps, event, record)

    def log_last_request(self) -> None:
        """Write the truth row of the last request, if it advanced the plant, and hand it
        to the kernel: a plant killed outright (SIGKILL) leaves whole rows, up to the last
        control period's. After the reply has gone, so it costs the boards no time."""
        if self.truth is not None and self._log_pending:
            self.truth.write(self.rover, self.steps, self._duty.tolist(), self._steer.tolist())
            self.truth.stream.flush()
        self._log_pending = False


class _Requests:
    """Whole requests from a byte stream (one read may carry several, or part of one)."""

    def __init__(self, fd: int):
        self.fd = fd
        self.buffer = bytearray()

    def _need(self, size: int) -> bool:
        while len(self.buffer) < size:
            data = os.read(self.fd, READ_SIZE)
            if not data:
                if self.buffer:
                    raise PlantProtocolError(f"channel closed inside a request "
                                             f"({len(self.buffer)}/{size} bytes)")
                return False
            self.buffer += data
        return True

    def next(self):
        """(op, segments, steering), or None at a clean end of file; for OP_FAULT, (op,
        the record's bytes, the header's four values)."""
        if not self._need(REQUEST.size):
            return None
        op, count, *steering = REQUEST.unpack_from(self.buffer)
        if op == OP_FAULT:
            if count > MAX_FAULT_RECORD:
                raise PlantProtocolError(f"fault record of {count} bytes, more than "
                                         f"{MAX_FAULT_RECORD}")
            size = REQUEST.size + count
            if not self._need(size):
                raise PlantProtocolError("channel closed inside a request")
            text = bytes(self.buffer[REQUEST.size:size])
            del self.buffer[:size]
            return op, text, steering
        size = REQUEST.size + count * SEGMENT.size
        if op == OP_STEP and not self._need(size):
            raise PlantProtocolError("channel closed inside a request")
        segments = []
        if op == OP_STEP:
            for offset in range(REQUEST.size, size, SEGMENT.size):
                n_steps, *duty = SEGMENT.unpack_from(self.buffer, offset)
                segments.append((n_steps, duty))
        del self.buffer[:size if op == OP_STEP else REQUEST.size]
        return op, segments, steering


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def serve(server: PlantServer, in_fd: int, out_fd: int) -> None:
    """Answer requests until OP_QUIT or end of file."""
    _write_all(out_fd, server.hello())
    incoming = _Requests(in_fd)
    while True:
        request = incoming.next()
        if request is None:
            return
        op, segments, steering = request
        if op == OP_QUIT:
            return
        if op == OP_FAULT:
            server.fault(steering, segments)
            continue
        if op != OP_STEP:
            raise PlantProtocolError(f"unknown request op {op}")
        _write_all(out_fd, server.step(segments, steering))
        server.log_last_request()  # while the boards work with the reply


class InProcessPlant:
    """The plant in this process behind the interface the boards use for the plant
    process (`firmware_sim.plant_link.PlantLink`): the same requests, server and response
    bytes, without the pipes."""

    def __init__(self, rover, truth_stream=None):
        self.server = PlantServer(rover, truth_stream)
        self.dt_s = self.server.dt_s
        self.current_limit_A = self.server.current_limit_A
        self.requests = 0
        self.steps = 0
        self.sample = self.step([(0, (0.0,) * 4)], (0.0,) * 4)

    def step(self, segments, steering_rad) -> PlantSample:
        for request in requests(segments):
            # Through the channel's bytes, as the plant process would receive them.
            incoming = _Requests(-1)
            incoming.buffer += pack_step(request, steering_rad)
            _, parsed, steering = incoming.next()
            self.sample = PlantSample(self.server.step(parsed, steering))
            self.server.log_last_request()
            self.requests += 1
            self.steps += sum(n for n, _ in request)
        return self.sample

    def fault(self, request: bytes) -> None:
        """An OP_FAULT request (`rover_hil.plant.channel.pack_fault`), through its bytes."""
        incoming = _Requests(-1)
        incoming.buffer += request
        _, text, fields = incoming.next()
        self.server.fault(fields, text)

    def close(self) -> None:
        """Nothing to stop; the truth stream, if any, belongs to the caller."""


__all__ = ["InProcessPlant", "PlantServer", "serve"]
