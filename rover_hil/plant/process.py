"""The plant as its own OS process: the physics behind the emulated boards.

    python -m rover_hil.plant.process [--terrain NAME] [--suspension bogie|rigid]
        [--dt S] [--truth-log PATH] [--model MODEL.json]

The boards (``firmware_sim``) start this process and talk to it over its stdin and stdout
the way real boards talk to their motor drivers and sensors: they set PWM duties and
steering set-points, and read back sensor-level quantities. Nothing here knows about the
host link; nothing on the host link comes from here except through the boards' sensor
models. Ground truth (travel distance and velocity, slip, sinkage, wheel loads, drawbar
pull…) goes to the truth log only.

Channel (all little-endian, fixed size, no framing needed on a pipe):

- On start-up, once the physics is compiled and ready, the plant writes one ``HELLO``:
  magic ``b"RHP1"``, plant step ``dt_s`` (f64), motor current limit (f64, A).
- Each request is one ``REQUEST``: op (u8), n_steps (u32), duty[4] (f64, −1…1),
  steering set-point[4] (f64, rad). ``OP_STEP`` holds the duties and set-points for
  ``n_steps`` plant steps (0 samples without advancing) and answers one ``RESPONSE``;
  ``OP_QUIT`` (or end of file on stdin) ends the process cleanly.
- ``RESPONSE`` (see `PlantSample`): plant time, total steps, per wheel the rotation
  angle, angular velocity, steering angle, motor current and a current-limited flag; the
  body's specific force and angular rate in body axes; pitch and roll; the true travel
  velocity (what the paper's external velocity sensor measures).

Body axes: x forward, y left, z up; rates right-handed about them. Pitch is positive nose
up, roll positive left side up (as the plant reports them), so a nose-up pitch rate is a
negative rate about y. The specific force is what an accelerometer at the body's centre
reads: ``(a + g·sin p, g·cos p·sin r, g·cos p·cos r)`` with ``a`` the acceleration along
the heading. The plant is planar (no yaw, no pitch dynamics beyond the terrain): angular
rates come from the change of pitch and roll over each request's steps.

Truth log (``--truth-log``): CSV, one row per request that advanced the plant (and one at
t = 0), written after the response, and after yielding the CPU to whoever was waiting for
it, so that it costs the control loop nothing. Columns:
``TRUTH_COLUMNS``; wheel columns end in the wheel (fl, fr, rl, rr).

Wheel model (``--model``): a ``model.json`` written by ``rover-hil discrepancy --out``
(`rover_hil.wheel.model.load_model`). The plant then runs that model's parameter
set, model options and physical effects (its sensor offsets are the instrument's, not the
soil's, and are left out: ``WheelModel.physical()``); without it, the paper's dry sand.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import struct
import sys

import numpy as np

WHEELS = ("fl", "fr", "rl", "rr")
GRAVITY_M_S2 = 9.81  # the plant's own value (rover_hil.plant.suspension); checked in main()

MAGIC = b"RHP1"
HELLO = struct.Struct("<4sdd")
REQUEST = struct.Struct("<BI4d4d")
OP_STEP = 1
OP_QUIT = 2
MAX_STEPS_PER_REQUEST = 600_000  # ten minutes of 1 kHz steps: a catch-up, not a runaway

RESPONSE = struct.Struct("<dQ4d4d4d4d4B3d3dddd")
RESPONSE_SIZE = RESPONSE.size


class PlantSample:
    """One RESPONSE, decoded: tuples of floats (wheel order fl, fr, rl, rr; axes x, y, z)."""

    __slots__ = ("time_s", "steps", "wheel_angle_rad", "omega_rad_s", "steering_rad",
                 "current_A", "current_limited", "specific_force_m_s2", "angular_rate_rad_s",
                 "pitch_rad", "roll_rad", "velocity_m_s")

    def __init__(self, data: bytes):
        v = RESPONSE.unpack(data)
        self.time_s, self.steps = v[0], v[1]
        self.wheel_angle_rad = v[2:6]
        self.omega_rad_s = v[6:10]
        self.steering_rad = v[10:14]
        self.current_A = v[14:18]
        self.current_limited = tuple(bool(flag) for flag in v[18:22])
        self.specific_force_m_s2 = v[22:25]
        self.angular_rate_rad_s = v[25:28]
        self.pitch_rad, self.roll_rad, self.velocity_m_s = v[28], v[29], v[30]

_TRUTH_WHEEL = ("duty", "steer_setpoint_rad", "omega_rad_s", "slip", "load_N", "drawbar_pull_N",
                "soil_torque_Nm", "motor_torque_Nm", "current_A", "current_limited",
                "sinkage_m", "sinkage_static_m", "sinkage_kinetic_m", "steering_rad")
TRUTH_COLUMNS = (
    "time_s", "steps", "x_m", "velocity_m_s", "accel_m_s2", "pitch_rad", "roll_rad",
    *(f"{name}_{wheel}" for name in _TRUTH_WHEEL for wheel in WHEELS),
)
# 17 significant digits give back the very double (and the same text for the same bits,
# so two identical runs give identical files), at about half the cost of repr, which
# searches for the shortest such text; counts and flags are integers.
_TRUTH_ROW = ",".join("%d" if name == "steps" or name.startswith("current_limited_") else "%.17g"
                      for name in TRUTH_COLUMNS) + "\n"


class PlantProtocolError(RuntimeError):
    """The other end of the channel sent something that is not a plant request."""


def specific_force(accel_m_s2: float, pitch_rad: float, roll_rad: float) -> tuple[float, float, float]:
    """Accelerometer reading in body axes for acceleration ``accel`` along the heading."""
    cos_p = math.cos(pitch_rad)
    return (accel_m_s2 + GRAVITY_M_S2 * math.sin(pitch_rad),
            GRAVITY_M_S2 * cos_p * math.sin(roll_rad),
            GRAVITY_M_S2 * cos_p * math.cos(roll_rad))


def body_rates(pitch_rate: float, roll_rate: float, roll_rad: float) -> tuple[float, float, float]:
    """Gyro reading in body axes from Euler-angle rates (no yaw: the plant is planar).

    With the body's y axis to the left a nose-up pitch is a negative rotation about y;
    for the Z-Y-X sequence the body rates are (φ̇, θ̇·cos φ, −θ̇·sin φ) with θ = −pitch.
    """
    return (roll_rate, -pitch_rate * math.cos(roll_rad), pitch_rate * math.sin(roll_rad))


class PlantServer:
    """Runs requests against a `Rover`; separate from the pipes so that tests can drive it."""

    def __init__(self, rover, truth_file=None):
        self.rover = rover
        self.truth_file = truth_file
        self.current_limit_A = float(rover.motor.current_limit_A)
        self.steps = 0
        self._duty = np.zeros(4)
        self._steer = np.zeros(4)
        truth = rover.truth()
        self._pitch, self._roll = truth.pitch_rad, truth.roll_rad
        self._rates = (0.0, 0.0, 0.0)
        self._log_pending = False
        if truth_file is not None:
            truth_file.write(",".join(TRUTH_COLUMNS) + "\n")
            self._write_truth(truth)

    @property
    def dt_s(self) -> float:
        return float(self.rover.dt_s)

    def hello(self) -> bytes:
        return HELLO.pack(MAGIC, self.dt_s, self.current_limit_A)

    def step(self, n_steps: int, duty, steering_rad) -> bytes:
        """Advance ``n_steps`` with these inputs; return the RESPONSE bytes."""
        if not 0 <= n_steps <= MAX_STEPS_PER_REQUEST:
            raise PlantProtocolError(f"n_steps={n_steps} outside [0, {MAX_STEPS_PER_REQUEST}]")
        if not all(map(math.isfinite, (*duty, *steering_rad))):
            raise PlantProtocolError("non-finite duty or steering set-point")
        self._duty[:] = [min(1.0, max(-1.0, d)) for d in duty]
        self._steer[:] = steering_rad
        if n_steps:
            self.rover.advance(n_steps, self._duty, self._steer)
            self.steps += n_steps
        sensed = self.rover.sensed()
        if n_steps:
            elapsed = n_steps * self.dt_s
            pitch_rate = (sensed.pitch_rad - self._pitch) / elapsed
            roll_rate = (sensed.roll_rad - self._roll) / elapsed
            self._rates = body_rates(pitch_rate, roll_rate, sensed.roll_rad)
            self._pitch, self._roll = sensed.pitch_rad, sensed.roll_rad
        # The truth row is built after the reply has gone (log_last_step).
        self._log_pending = n_steps > 0
        limit = self.current_limit_A * (1 - 1e-9)
        current = sensed.current_A
        return RESPONSE.pack(
            sensed.time_s, self.steps, *sensed.wheel_angle_rad, *sensed.omega_rad_s,
            *sensed.steering_rad, *current, *(abs(c) >= limit for c in current),
            *specific_force(sensed.accel_m_s2, sensed.pitch_rad, sensed.roll_rad), *self._rates,
            sensed.pitch_rad, sensed.roll_rad, sensed.velocity_m_s)

    def log_last_step(self) -> None:
        """Write the truth row of the last request, if it advanced the plant."""
        if self.truth_file is not None and self._log_pending:
            self._write_truth(self.rover.truth())
        self._log_pending = False

    def _write_truth(self, truth) -> None:
        limited = (np.abs(truth.current_A) >= self.current_limit_A * (1 - 1e-9)).astype(int)
        values = [truth.time_s, self.steps, truth.x_m, truth.velocity_m_s, truth.accel_m_s2,
                  truth.pitch_rad, truth.roll_rad]
        for column in (self._duty, self._steer, truth.omega_rad_s, truth.slip, truth.load_N,
                       truth.drawbar_pull_N, truth.soil_torque_Nm, truth.motor_torque_Nm,
                       truth.current_A, limited, truth.sinkage_m, truth.sinkage_static_m,
                       truth.sinkage_kinetic_m, truth.steering_rad):
            values.extend(column.tolist())
        self.truth_file.write(_TRUTH_ROW % tuple(values))


def _read_exactly(fd: int, size: int) -> bytes | None:
    """``size`` bytes from ``fd``, or None at a clean end of file before the first byte."""
    data = os.read(fd, size)
    if not data:
        return None
    while len(data) < size:
        more = os.read(fd, size - len(data))
        if not more:
            raise PlantProtocolError(f"channel closed inside a request ({len(data)}/{size} bytes)")
        data += more
    return data


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def serve(server: PlantServer, in_fd: int, out_fd: int) -> None:
    """Answer requests until OP_QUIT or end of file."""
    _write_all(out_fd, server.hello())
    while True:
        request = _read_exactly(in_fd, REQUEST.size)
        if request is None:
            return
        op, n_steps, *values = REQUEST.unpack(request)
        if op == OP_QUIT:
            return
        if op != OP_STEP:
            raise PlantProtocolError(f"unknown request op {op}")
        _write_all(out_fd, server.step(n_steps, values[:4], values[4:]))
        # The boards, waiting for this reply, may be queued on this very CPU: they go
        # first, the truth row is written when they have moved on.
        os.sched_yield()
        server.log_last_step()


def load_plant_model(path):
    """The physical part of the wheel model in ``path``, checked for the plant; raises
    ``ModelFileError`` (one sentence) for a file the plant cannot run."""
    from rover_hil.wheel.effects import kernel_terms
    from rover_hil.wheel.errors import ModelFileError
    from rover_hil.wheel.model import load_model

    model = load_model(path).physical()
    if model.options.vertical_balance:
        raise ModelFileError(f"{path}: the model solves the vertical balance "
                             f"(vertical_balance), which the rover plant cannot run: it "
                             f"integrates the kinetic sinkage as a lag (Fig. 5)")
    try:
        kernel_terms(model.parameters, model.options, model.effects)
    except ValueError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    return model


def describe_model(model, path=None) -> str:
    """One line naming a plant's wheel model: file, parameter set, effects."""
    if model is None:
        return "built-in wheel model (paper dry sand, no effects)"
    effects = ", ".join(f"{name}={value:.6g}" for name, value in model.effects) or "no effects"
    where = f"{path}: " if path is not None else ""
    return f"wheel model {where}{model.parameters.name}, {effects}"


def build_rover(terrain_name: str, suspension: str, dt_s: float, model=None):
    """The plant's rover; ``model`` is a ``WheelModel`` (its physical part runs) or None."""
    from rover_hil.scenarios import resolve_terrain

    from .rover import Rover, RoverGeometry

    extra = {}
    if model is not None:
        physical = model.physical()
        extra = {"parameters": physical.parameters, "options": physical.options,
                 "effects": physical.effects}
    return Rover(geometry=RoverGeometry(suspension=suspension), terrain=resolve_terrain(terrain_name),
                 dt_s=dt_s, **extra)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rover_hil.plant.process",
                                     description="The rover plant, served over stdin/stdout.")
    parser.add_argument("--terrain", default="flat")
    parser.add_argument("--suspension", default="bogie", choices=("bogie", "rigid"))
    parser.add_argument("--dt", type=float, default=1e-3, help="plant step, s")
    parser.add_argument("--truth-log", default=None, help="ground-truth CSV file")
    parser.add_argument("--model", default=None,
                        help="wheel model (model.json from rover-hil discrepancy --out)")
    args = parser.parse_args(argv)
    # Ctrl-C in a terminal reaches the whole process group: the boards stop the plant
    # themselves (end of file on stdin), so the plant must outlive the signal to flush.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    in_fd, out_fd = sys.stdin.fileno(), sys.stdout.fileno()
    # Nothing else may write to the channel: stray prints would corrupt it.
    sys.stdout = sys.stderr
    from .suspension import GRAVITY_M_S2 as plant_gravity
    from .terrain import TerrainError

    if plant_gravity != GRAVITY_M_S2:
        print(f"plant: gravity {plant_gravity} differs from the sensor model's", file=sys.stderr)
        return 2
    if not 1e-5 <= args.dt <= 0.1:
        print(f"plant: --dt {args.dt} s is outside [1e-5, 0.1]", file=sys.stderr)
        return 2
    model = None
    if args.model is not None:
        from rover_hil.wheel.errors import ModelFileError

        try:
            model = load_plant_model(args.model)
        except ModelFileError as exc:
            print(f"plant: {exc}", file=sys.stderr)
            return 2
    try:
        rover = build_rover(args.terrain, args.suspension, args.dt, model)
    except (TerrainError, ValueError) as exc:
        print(f"plant: {exc}", file=sys.stderr)
        return 2
    truth_file = None
    try:
        if args.truth_log:
            truth_file = open(args.truth_log, "w", buffering=1 << 16)  # noqa: SIM115
        serve(PlantServer(rover, truth_file), in_fd, out_fd)
    except OSError as exc:
        print(f"plant: {exc}", file=sys.stderr)
        return 1
    except PlantProtocolError as exc:
        print(f"plant: {exc}", file=sys.stderr)
        return 1
    finally:
        if truth_file is not None:
            truth_file.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
