"""The 25 kg four-wheel rover of the paper's section 4, driven by PWM duties.

State: travel distance x and speed v along the body's heading, and per wheel the
angular velocity ω, the rotation angle, the kinetic sinkage hk (Fig. 5 lag) and the
steering angle, stepped at a fixed rate by the compiled step of `rover_hil.plant.step`
(which says what one step does). `Rover` holds the parameters, state and terrain,
advances them, and reports the truth and what the body's sensors could read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from rover_hil.units import GRAVITY_M_S2
from rover_hil.wheel.effects import kernel_terms
from rover_hil.wheel.kernel import GL_NODES, GL_STATIC_NODES, GL_STATIC_WEIGHTS, GL_WEIGHTS, static_table
from rover_hil.wheel.motor import MotorParameters
from rover_hil.wheel.options import COHESION_UNITS, DEFAULT, ModelOptions
from rover_hil.wheel.parameters import PAPER_DRY_SAND, ParameterSet
from rover_hil.wheel.sinkage import DEFAULT_TIME_CONSTANT_S

from .effects import RoverEffects
from .step import (
    O_CURRENT,
    O_SIZE,
    O_WHEEL,
    PARAMETER_NAMES,
    S_ANGLE,
    S_HK,
    S_OMEGA,
    S_POSE,
    S_SIZE,
    S_STEER,
    S_T,
    S_V,
    S_X,
    TRUTH_INDEX,
    healthy_motors,
    rover_run,
    rover_step,
)
from .terrain import Terrain, flat

SUSPENSIONS = ("bogie", "rigid")


@dataclass(frozen=True)
class RoverGeometry:
    """The paper's test bed: 0.95 m × 0.70 m × 0.56 m, about 25 kg. Wheelbase, track
    and centre-of-mass height are not printed; these fit inside that envelope with the
    0.09 m-radius wheels at the corners."""

    mass_kg: float = 25.0
    wheelbase_m: float = 0.70
    track_m: float = 0.60
    cg_height_m: float = 0.25
    suspension: str = "bogie"
    steering_time_constant_s: float = 0.1

    def __post_init__(self):
        if self.suspension not in SUSPENSIONS:
            raise ValueError(f"suspension {self.suspension!r}: choose one of {SUSPENSIONS}")


@dataclass
class RoverTruth:
    """Ground truth after a step: what the plant knows and the host link never carries."""

    time_s: float
    x_m: float
    velocity_m_s: float
    accel_m_s2: float
    pitch_rad: float
    roll_rad: float
    omega_rad_s: np.ndarray
    wheel_angle_rad: np.ndarray
    slip: np.ndarray
    load_N: np.ndarray
    drawbar_pull_N: np.ndarray
    soil_torque_Nm: np.ndarray
    motor_torque_Nm: np.ndarray
    current_A: np.ndarray
    sinkage_static_m: np.ndarray
    sinkage_kinetic_m: np.ndarray
    steering_rad: np.ndarray

    @property
    def sinkage_m(self) -> np.ndarray:
        return self.sinkage_static_m + self.sinkage_kinetic_m


class RoverSensed(NamedTuple):
    """What sensors on the rover could measure after a step, in Python floats: the part of
    `RoverTruth` the boards see, read without building the whole truth (the plant's reply
    to each request is made of it)."""

    time_s: float
    velocity_m_s: float
    accel_m_s2: float
    pitch_rad: float
    roll_rad: float
    omega_rad_s: list[float]
    wheel_angle_rad: list[float]
    steering_rad: list[float]
    current_A: list[float]


@dataclass
class Rover:
    """The plant: a rover on a terrain, stepped at a fixed rate.

    ``effects`` are the physical effects of a fitted wheel model, ``(name, value)`` as in
    ``WheelModel.physical().effects`` (grouser, slip_sinkage, bulldozing, exit_angle);
    the wheel forces are then those of ``WheelModel.evaluate``. The rigid chassis's
    load–sinkage law (``suspension.rigid_loads``) stays the static one of eq. (10) at the
    parameter set's n, also with slip sinkage.

    ``rover_effects`` are effects of the whole rover, ``(name, values)``
    (`rover_hil.plant.effects`): friction in its motors, a PWM deadband, a rolling radius,
    a tilt of the ground, the sinkage lag, what its velocity sensor and accelerometer
    read (`sensed`; the truth stays true)."""

    parameters: ParameterSet = PAPER_DRY_SAND
    options: ModelOptions = DEFAULT
    geometry: RoverGeometry = field(default_factory=RoverGeometry)
    motor: MotorParameters = field(default_factory=MotorParameters)
    terrain: Terrain = field(default_factory=flat)
    sinkage_time_constant_s: float = DEFAULT_TIME_CONSTANT_S
    dt_s: float = 1e-3
    initial_x_m: float = 0.0
    effects: tuple[tuple[str, float], ...] = ()
    rover_effects: tuple = ()

    def __post_init__(self):
        if self.options.vertical_balance:
            # The balanced model has no kinetic sinkage state to lag; refusing beats
            # silently ignoring the Fig. 5 dynamics.
            raise ValueError("the rover integrates the Fig. 5 sinkage lag; use "
                             "vertical_balance=False for the plant")
        soil, wheel, g, m = self.parameters.soil, self.parameters.wheel, self.geometry, self.motor
        self.effects = tuple((str(name), float(value)) for name, value in self.effects)
        terms = kernel_terms(self.parameters, self.options, self.effects)
        values = {
            "mass": g.mass_kg, "wheelbase": g.wheelbase_m, "track": g.track_m,
            "cg_height": g.cg_height_m, "rigid": float(g.suspension == "rigid"),
            "steer_tau": g.steering_time_constant_s,
            "r": wheel.radius_m, "b": wheel.width_m, "r_shear": terms.shear_radius_m,
            "cohesion": soil.cohesion * COHESION_UNITS[self.options.cohesion_unit],
            "phi": soil.friction_angle_rad, "k": soil.shear_deformation_m,
            "kc": soil.kc_N_m_n1, "kphi": soil.kphi_N_m_n2, "n": soil.n, "c1": soil.c1,
            "c2": soil.c2_m, "c3": terms.c3, "sink_tau": self.sinkage_time_constant_s,
            "volts": m.supply_voltage_V, "res": m.resistance_ohm,
            "kt": m.torque_constant_Nm_A, "ke": m.back_emf_V_s_rad, "gear": m.gear_ratio,
            "eta": m.gear_efficiency, "i_max": m.current_limit_A,
            "t_coulomb": m.coulomb_friction_Nm, "w_coulomb": m.coulomb_smoothing_rad_s,
            "visc": m.viscous_friction_Nm_s_rad, "inertia": m.inertia_at_wheel_kg_m2,
            "shear_gain": terms.shear_gain, "bulldozing": terms.bulldozing_N_m3, "n1": terms.n1,
            "r_roll": wheel.radius_m,
        }
        self.applied_effects = RoverEffects(self.rover_effects)
        self.rover_effects = self.applied_effects.items
        self.applied_effects.plant_parameters(values)
        self._p = np.array([values[name] for name in PARAMETER_NAMES], dtype=float)
        self._codes = np.array(self.options.codes(), dtype=np.int64)
        tx, tzl, tzr = self.terrain.arrays()
        self._terrain = (tx, *self.applied_effects.terrain(tx, tzl, tzr))
        self._table = np.stack(static_table(
            soil.bekker_modulus_N_m_n2(wheel.width_m), wheel.radius_m, wheel.width_m,
            soil.n, self._codes[3], GL_STATIC_NODES, GL_STATIC_WEIGHTS))
        self._command = np.zeros(4)  # the duty commanded; _duty is what the motors get
        self._duty = np.zeros(4)
        self._steer = np.zeros(4)
        self.motor_faults = healthy_motors()  # injected actuator faults (`step`'s layout)
        self.reset()
        # Compile the stepping loop now (0 steps: no state changes), not on the first
        # advance: the plant process says it is ready once its physics is compiled, and a
        # first request that compiles would reach the boards far too late.
        self.advance(0, self._command)

    def reset(self, x_m: float | None = None) -> None:
        self.state = np.zeros(S_SIZE)
        self.state[S_X] = self.initial_x_m if x_m is None else x_m
        # Rigid chassis: start the wheel-bottom plane one static sinkage below the ground.
        quarter_weight = self.geometry.mass_kg * GRAVITY_M_S2 / 4.0
        log_w, _, log_h = self._table
        self.state[S_POSE] = -math.exp(np.interp(math.log(quarter_weight), log_w, log_h))
        self._out = np.zeros(O_SIZE)
        self.applied_effects.reset()
        # Settle the suspension (and the rigid chassis's pose) before the first step.
        self.step(np.zeros(4), dt_s=0.0)

    def _set_inputs(self, duty, steering_rad) -> None:
        self._command[:] = duty
        if not all(-1.0 <= d <= 1.0 for d in self._command.tolist()):  # also refuses NaN
            raise ValueError(f"duty {self._command.tolist()} outside [-1, 1]")
        self._duty[:] = (self.applied_effects.duty(self._command.tolist())
                         if self.applied_effects.changes_duty else self._command)
        if steering_rad is not None:
            self._steer[:] = steering_rad

    def step(self, duty, steering_rad=None, dt_s: float | None = None) -> None:
        self._set_inputs(duty, steering_rad)
        rover_step(self.state, self._duty, self._steer, self.dt_s if dt_s is None else dt_s,
                    self._p, *self._terrain, self._codes, GL_NODES, GL_WEIGHTS,
                    GL_STATIC_NODES, GL_STATIC_WEIGHTS, self._table, self._out, self.motor_faults)

    def run(self, duty, duration_s: float, steering_rad=None) -> None:
        """Hold the duties for ``duration_s``: one compiled loop, no per-step Python."""
        self.advance(int(round(duration_s / self.dt_s)), duty, steering_rad)

    def advance(self, n_steps: int, duty, steering_rad=None) -> None:
        """``n_steps`` steps holding the duties (each in [−1, 1]) and steering set-points."""
        self._set_inputs(duty, steering_rad)
        rover_run(n_steps, self.state, self._duty, self._steer, self.dt_s, self._p,
                   *self._terrain, self._codes, GL_NODES, GL_WEIGHTS, GL_STATIC_NODES,
                   GL_STATIC_WEIGHTS, self._table, self._out, self.motor_faults)

    def set_motor_fault(self, wheel: int, mode: float, torque_share: float = 1.0) -> None:
        """An actuator fault of wheel ``wheel`` from the next step on (`rover_hil.plant.step`'s
        modes; ``MOTOR_OK`` with share 1 heals it)."""
        self.motor_faults[wheel] = torque_share
        self.motor_faults[4 + wheel] = mode

    @property
    def time_s(self) -> float:
        return float(self.state[S_T])

    def truth(self) -> RoverTruth:
        s, o = self.state, self._out
        wheel = {name: o[3 + 4 * k: 7 + 4 * k].copy() for k, name in enumerate(O_WHEEL)}
        return RoverTruth(
            time_s=float(s[S_T]), x_m=float(s[S_X]), velocity_m_s=float(s[S_V]),
            accel_m_s2=float(o[0]), pitch_rad=float(o[1]), roll_rad=float(o[2]),
            omega_rad_s=s[S_OMEGA:S_OMEGA + 4].copy(),
            wheel_angle_rad=s[S_ANGLE:S_ANGLE + 4].copy(),
            slip=wheel["slip"], load_N=wheel["load"], drawbar_pull_N=wheel["dp"],
            soil_torque_Nm=wheel["soil_torque"], motor_torque_Nm=wheel["motor_torque"],
            current_A=wheel["current"], sinkage_static_m=wheel["hs"],
            sinkage_kinetic_m=s[S_HK:S_HK + 4].copy(),
            steering_rad=s[S_STEER:S_STEER + 4].copy(),
        )

    def truth_vector(self) -> list[float]:
        """The ground truth in one flat list, `TRUTH_VECTOR`'s order: what a log writes
        each step without building a `RoverTruth`."""
        return np.concatenate((self.state, self._out))[TRUTH_INDEX].tolist()

    def attitude(self) -> tuple[float, float]:
        """Pitch and roll after the last step, rad."""
        return float(self._out[1]), float(self._out[2])

    def sensed(self) -> RoverSensed:
        """What the sensors read now, the rover's sensor effects included."""
        s, o = self.state.tolist(), self._out.tolist()
        velocity, accel = s[S_V], o[0]
        if self.applied_effects.filters:
            velocity, accel = self.applied_effects.read(s[S_T], velocity, accel)
        return RoverSensed(s[S_T], velocity, accel, o[1], o[2], s[S_OMEGA:S_OMEGA + 4],
                           s[S_ANGLE:S_ANGLE + 4], s[S_STEER:S_STEER + 4],
                           o[O_CURRENT:O_CURRENT + 4])

    def place(self, *, x_m: float | None = None, velocity_m_s: float | None = None,
              omega_rad_s=None, sinkage_kinetic_m=None, accel_m_s2: float = 0.0) -> RoverTruth:
        """Put the rover in a motion state (what is not given stays) and evaluate every force
        there without advancing: the loads with the body accelerating at ``accel_m_s2``
        (quasi-static), the wheel–soil forces as the step computes them. Returns the truth."""
        if x_m is not None:
            self.state[S_X] = x_m
        if velocity_m_s is not None:
            self.state[S_V] = velocity_m_s
        if omega_rad_s is not None:
            self.state[S_OMEGA:S_OMEGA + 4] = omega_rad_s
        if sinkage_kinetic_m is not None:
            self.state[S_HK:S_HK + 4] = sinkage_kinetic_m
        self._out[0] = accel_m_s2
        self.step(self._command, dt_s=0.0)
        return self.truth()

    def static_loads(self, x_m: float, accel_m_s2: float = 0.0) -> np.ndarray:
        """Wheel loads with the rover placed at ``x_m`` (quasi-static), N."""
        return self.place(x_m=x_m, accel_m_s2=accel_m_s2).load_N

    def snapshot(self) -> np.ndarray:
        """The whole state and the last step's outputs, as one array: two rovers that
        agree here agree in every bit of what they will do and report."""
        return np.concatenate((self.state, self._out))
