"""The 25 kg four-wheel rover of the paper's section 4, driven by PWM duties.

State: travel distance x and speed v along the body's heading, and per wheel the
angular velocity ω, the rotation angle, the kinetic sinkage hk (Fig. 5 lag) and the
steering angle. One fixed step (default 1 ms) does, in this order:

1. ground height under each wheel (terrain profiles) → loads and body attitude from
   the suspension (bogie or rigid chassis, see ``suspension``);
2. per wheel: slip from eq. (1), drawbar pull and resisting torque from the wheel–soil
   model at the wheel's load and current kinetic sinkage;
3. motor torque from the duty and ω (back-EMF); semi-implicit Euler for ω (the
   back-EMF damping, the stiff part, is taken implicitly), explicit for v and x;
4. kinetic sinkage and steering servos advance by their exact first-order updates.

The step is linearly implicit in the four wheel speeds and the travel speed (one
small arrowhead solve), using the slip derivatives of the wheel–soil forces: the soil
contact is stiff near standstill, where eq. (1) divides by a small speed, and an
explicit step would chatter there. Everything is deterministic: same scenario, same
duties, same bits out.

Eq. (1) is singular at standstill: its denominator is floored at
``STANDSTILL_SPEED_M_S``. Beyond its range (a wheel spun forwards while the rover slides
back, say) the slip is held at ±1, where the shear has saturated. Backward travel is the
mirror image of forward travel, and within a few ``STANDSTILL_SPEED_M_S`` of rest the
forward and mirrored forces are blended with weights ½(1 ± tanh(v / that speed)): the
motion resistance then acts like regularised stiction — a rover at rest on flat ground
feels no force, one on a slope is held by the soil up to what it can bear — without the
force flipping sign from step to step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from rover_hil.units import GRAVITY_M_S2
from rover_hil.wheel.effects import kernel_terms
from rover_hil.wheel.kernel import (
    GL_NODES,
    GL_STATIC_NODES,
    GL_STATIC_WEIGHTS,
    GL_WEIGHTS,
    static_table,
    table_contact_angle,
    wheel_point,
)
from rover_hil.wheel.motor import MotorParameters
from rover_hil.wheel.options import COHESION_UNITS, DEFAULT, ModelOptions
from rover_hil.wheel.parameters import PAPER_DRY_SAND, ParameterSet
from rover_hil.wheel.sinkage import DEFAULT_TIME_CONSTANT_S
from rover_hil.wheel.slip import STANDSTILL_SPEED_M_S

from .suspension import bogie_loads, rigid_loads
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


# Packed parameter vector for the compiled step.
_P_NAMES = (
    "mass", "wheelbase", "track", "cg_height", "rigid", "steer_tau",
    "r", "b", "r_shear", "cohesion", "phi", "k", "kc", "kphi", "n", "c1", "c2", "c3",
    "sink_tau", "volts", "res", "kt", "ke", "gear", "eta", "i_max", "t_coulomb",
    "w_coulomb", "visc", "inertia",
    # Model effects (``kernel_terms``), neutral by default: shear gain, bulldozing
    # modulus K_b, slip-sinkage gain n1.
    "shear_gain", "bulldozing", "n1",
)
_P = {name: i for i, name in enumerate(_P_NAMES)}

# State vector layout.
_S_X, _S_V, _S_T = 0, 1, 2
_S_OMEGA, _S_ANGLE, _S_HK, _S_STEER = 3, 7, 11, 15
_S_POSE = 19  # rigid-chassis warm start: 3 values
_S_SIZE = 22

# Output vector layout (per step).
_O_NAMES = ("accel", "pitch", "roll")
_O_WHEEL = ("slip", "load", "dp", "soil_torque", "motor_torque", "current", "hs")
_O_SIZE = 3 + 4 * len(_O_WHEEL)
_O_CURRENT = 3 + 4 * _O_WHEEL.index("current")


@njit(cache=True)
def _rover_step(state, duty, steer_cmd, dt, p, tx, tzl, tzr, codes, nodes, weights,
                snodes, sweights, table, out):
    (mass, wheelbase, track, cg_height, rigid, steer_tau, r, b, r_shear, cohesion, phi, k,
     kc, kphi, n, c1, c2, c3, sink_tau, volts_supply, resistance, kt, ke, gear, eta, i_max,
     t_coulomb, w_coulomb, visc, inertia, shear_gain, bulldozing, n1) = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12],
        p[13], p[14], p[15], p[16], p[17], p[18], p[19], p[20], p[21], p[22], p[23], p[24],
        p[25], p[26], p[27], p[28], p[29], p[30], p[31], p[32])
    x = state[_S_X]
    v = state[_S_V]
    half_base = 0.5 * wheelbase
    ground = np.empty(4)
    ground[0] = np.interp(x + half_base, tx, tzl)
    ground[1] = np.interp(x + half_base, tx, tzr)
    ground[2] = np.interp(x - half_base, tx, tzl)
    ground[3] = np.interp(x - half_base, tx, tzr)
    loads = np.empty(4)
    accel_guess = out[0]
    if rigid > 0.5:
        pitch, roll = rigid_loads(ground, accel_guess, mass, wheelbase, track, cg_height,
                                  state[_S_POSE:_S_POSE + 3], table[2], table[0], loads)
    else:
        pitch, roll = bogie_loads(ground, accel_guess, mass, wheelbase, track, cg_height,
                                  loads)

    torque_per_amp = eta * gear * kt
    damping = torque_per_amp * ke * gear / resistance  # back-EMF, as dT/dω at the wheel
    floor = STANDSTILL_SPEED_M_S
    # Eq. (1) describes forward travel (slip held at ±1 beyond its range, where the
    # shear has saturated); backward travel is its mirror image. Near standstill the two
    # are blended smoothly in v, so the soil holds a stalled rover like stiction.
    tanh_v = math.tanh(v / floor)
    forward_weight = 0.5 * (1.0 + tanh_v)
    weight_slope = 0.5 * (1.0 - tanh_v ** 2) / floor  # d(forward weight)/dv
    sink_decay = math.exp(-dt / sink_tau)
    steer_decay = math.exp(-dt / steer_tau)
    # Linearised implicit step in the four wheel speeds and the travel speed: the soil's
    # forces are stiff in both near standstill, where eq. (1) divides by a small speed.
    wheel_rhs = np.empty(4)
    wheel_diag = np.empty(4)
    wheel_by_v = np.empty(4)  # ∂(wheel equation)/∂v
    body_by_wheel = np.empty(4)  # ∂(body equation)/∂ω_i
    traction = 0.0
    traction_by_v = 0.0
    for i in range(4):
        omega = state[_S_OMEGA + i]
        rw = r * omega
        dp = 0.0
        soil_torque = 0.0
        dp_w = dp_v = tq_w = tq_v = 0.0  # derivatives by ω and by v
        forward_dp = backward_dp = 0.0
        hs = 0.0
        sinkage_slip = 0.0
        # The static-sinkage table is built for one n; with slip sinkage n depends on s
        # and wheel_point solves eq. (10) per branch instead (θs < 0: not known).
        theta_s = table_contact_angle(loads[i], table[0], table[1]) if n1 == 0.0 else -1.0
        for direction in range(2):
            sign = 1.0 if direction == 0 else -1.0
            weight = forward_weight if direction == 0 else 1.0 - forward_weight
            if weight < 1e-12 or loads[i] <= 0.0:
                continue
            u = sign * rw
            w = sign * v
            denominator = max(max(abs(u), abs(w)), floor)
            s = (u - w) / denominator
            s_u = s_w = 0.0
            if -1.0 < s < 1.0:
                if denominator == abs(u) and u > floor:
                    s_u, s_w = w / (u * u), -1.0 / u
                elif denominator == abs(w) and w > floor:
                    s_u, s_w = 1.0 / w, -u / (w * w)
                else:
                    s_u, s_w = 1.0 / floor, -1.0 / floor
            else:
                s = min(1.0, max(-1.0, s))
            res = wheel_point(s, loads[i], state[_S_HK + i], r, b, r_shear, cohesion, phi,
                              k, kc, kphi, n, c1, c2, c3, codes[0], codes[1], codes[2],
                              codes[3], nodes, weights, snodes, sweights, theta_s,
                              shear_gain, bulldozing, n1)
            if direction == 0:
                forward_dp = res[0]
            else:
                backward_dp = -res[0]
            dp += weight * sign * res[0]
            soil_torque += weight * sign * res[1]
            # World forces are sign·f(s(sign·rω, sign·v)): the signs cancel in the slopes.
            # res[9], res[10] are through the shear displacement (times the shear gain);
            # bulldozing has none at fixed hk, the part through n1·|s| is left out.
            dp_w += weight * res[9] * s_u * r
            dp_v += weight * res[9] * s_w
            tq_w += weight * res[10] * s_u * r
            tq_v += weight * res[10] * s_w
            hs = res[3]
            sinkage_slip += weight * abs(s)
        dp_v += weight_slope * (forward_dp - backward_dp)
        # Motor: duty·V against back-EMF (duty in [−1, 1]), current-limited, through the gear.
        volts = duty[i] * volts_supply
        current = (volts - ke * gear * omega) / resistance
        limited = abs(current) > i_max
        if limited:
            current = math.copysign(i_max, current)
        drive = torque_per_amp * current
        friction = t_coulomb * math.tanh(omega / w_coulomb)
        motor_damping = 0.0 if limited else damping
        wheel_rhs[i] = drive - friction - soil_torque - visc * omega
        # dt = 0 places the rover (loads and outputs only): nothing moves.
        wheel_diag[i] = (inertia / dt if dt > 0.0 else math.inf) + motor_damping + visc + \
            max(tq_w, 0.0)
        wheel_by_v[i] = tq_v
        body_by_wheel[i] = -dp_w
        traction += dp
        traction_by_v += dp_v
        # Kinetic sinkage: exact first-order step towards c2·|s|.
        target = c2 * sinkage_slip
        state[_S_HK + i] = target + (state[_S_HK + i] - target) * sink_decay
        state[_S_STEER + i] = steer_cmd[i] + (state[_S_STEER + i] - steer_cmd[i]) * steer_decay
        base = 3
        # Report eq. (1) on the world velocities, as a host estimating slip would see it.
        out[base + i] = min(1.0, max(-1.0, (rw - v) / max(max(abs(rw), abs(v)), floor)))
        out[base + 4 + i] = loads[i]
        out[base + 8 + i] = dp
        out[base + 12 + i] = soil_torque
        out[base + 16 + i] = drive
        out[base + 20 + i] = current
        out[base + 24 + i] = hs
    accel = traction / mass - GRAVITY_M_S2 * math.sin(pitch)
    # Arrowhead system: (diag_i) Δω_i + (wheel_by_v_i) Δv = rhs_i ;
    # (m/dt − ∂F/∂v) Δv + Σ (body_by_wheel_i) Δω_i = F − m g sin(pitch).
    body_diag = (mass / dt if dt > 0.0 else math.inf) - min(traction_by_v, 0.0)
    body_rhs = mass * accel
    for i in range(4):
        body_diag -= body_by_wheel[i] * wheel_by_v[i] / wheel_diag[i]
        body_rhs -= body_by_wheel[i] * wheel_rhs[i] / wheel_diag[i]
    delta_v = body_rhs / body_diag
    for i in range(4):
        omega = state[_S_OMEGA + i]
        omega_new = omega + (wheel_rhs[i] - wheel_by_v[i] * delta_v) / wheel_diag[i]
        state[_S_OMEGA + i] = omega_new
        state[_S_ANGLE + i] += 0.5 * dt * (omega + omega_new)
    accel = delta_v / dt if dt > 0.0 else accel
    state[_S_X] = x + dt * (v + 0.5 * delta_v)
    state[_S_V] = v + delta_v
    state[_S_T] += dt
    out[0] = accel
    out[1] = pitch
    out[2] = roll


@njit(cache=True)
def _rover_run(n_steps, state, duty, steer_cmd, dt, p, tx, tzl, tzr, codes, nodes, weights,
               snodes, sweights, table, out):
    for _ in range(n_steps):
        _rover_step(state, duty, steer_cmd, dt, p, tx, tzl, tzr, codes, nodes, weights,
                    snodes, sweights, table, out)


@dataclass
class Rover:
    """The plant: a rover on a terrain, stepped at a fixed rate.

    ``effects`` are the physical effects of a fitted wheel model, ``(name, value)`` as in
    ``WheelModel.physical().effects`` (grouser, slip_sinkage, bulldozing, exit_angle);
    the wheel forces are then those of ``WheelModel.evaluate``. The rigid chassis's
    load–sinkage law (``suspension.rigid_loads``) stays the static one of eq. (10) at the
    parameter set's n, also with slip sinkage."""

    parameters: ParameterSet = PAPER_DRY_SAND
    options: ModelOptions = DEFAULT
    geometry: RoverGeometry = field(default_factory=RoverGeometry)
    motor: MotorParameters = field(default_factory=MotorParameters)
    terrain: Terrain = field(default_factory=flat)
    sinkage_time_constant_s: float = DEFAULT_TIME_CONSTANT_S
    dt_s: float = 1e-3
    initial_x_m: float = 0.0
    effects: tuple[tuple[str, float], ...] = ()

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
        }
        self._p = np.array([values[name] for name in _P_NAMES], dtype=float)
        self._codes = np.array(self.options.codes(), dtype=np.int64)
        self._terrain = self.terrain.arrays()
        self._table = np.stack(static_table(
            soil.kc_N_m_n1 / wheel.width_m + soil.kphi_N_m_n2, wheel.radius_m, wheel.width_m,
            soil.n, self._codes[3], GL_STATIC_NODES, GL_STATIC_WEIGHTS))
        self._duty = np.zeros(4)
        self._steer = np.zeros(4)
        self.reset()
        # Compile the stepping loop now (0 steps: no state changes), not on the first
        # advance: the plant process says it is ready once its physics is compiled, and a
        # first request that compiles would reach the boards far too late.
        self.advance(0, self._duty)

    def reset(self, x_m: float | None = None) -> None:
        self.state = np.zeros(_S_SIZE)
        self.state[_S_X] = self.initial_x_m if x_m is None else x_m
        # Rigid chassis: start the wheel-bottom plane one static sinkage below the ground.
        quarter_weight = self.geometry.mass_kg * GRAVITY_M_S2 / 4.0
        log_w, _, log_h = self._table
        self.state[_S_POSE] = -math.exp(np.interp(math.log(quarter_weight), log_w, log_h))
        self._out = np.zeros(_O_SIZE)
        # Settle the suspension (and the rigid chassis's pose) before the first step.
        self.step(np.zeros(4), dt_s=0.0)

    def _set_inputs(self, duty, steering_rad) -> None:
        self._duty[:] = duty
        if not all(-1.0 <= d <= 1.0 for d in self._duty.tolist()):  # also refuses NaN
            raise ValueError(f"duty {self._duty.tolist()} outside [-1, 1]")
        if steering_rad is not None:
            self._steer[:] = steering_rad

    def step(self, duty, steering_rad=None, dt_s: float | None = None) -> None:
        self._set_inputs(duty, steering_rad)
        _rover_step(self.state, self._duty, self._steer, self.dt_s if dt_s is None else dt_s,
                    self._p, *self._terrain, self._codes, GL_NODES, GL_WEIGHTS,
                    GL_STATIC_NODES, GL_STATIC_WEIGHTS, self._table, self._out)

    def run(self, duty, duration_s: float, steering_rad=None) -> None:
        """Hold the duties for ``duration_s``: one compiled loop, no per-step Python."""
        self.advance(int(round(duration_s / self.dt_s)), duty, steering_rad)

    def advance(self, n_steps: int, duty, steering_rad=None) -> None:
        """``n_steps`` steps holding the duties (each in [−1, 1]) and steering set-points."""
        self._set_inputs(duty, steering_rad)
        _rover_run(n_steps, self.state, self._duty, self._steer, self.dt_s, self._p,
                   *self._terrain, self._codes, GL_NODES, GL_WEIGHTS, GL_STATIC_NODES,
                   GL_STATIC_WEIGHTS, self._table, self._out)

    @property
    def time_s(self) -> float:
        return float(self.state[_S_T])

    def truth(self) -> RoverTruth:
        s, o = self.state, self._out
        wheel = {name: o[3 + 4 * k: 7 + 4 * k].copy() for k, name in enumerate(_O_WHEEL)}
        return RoverTruth(
            time_s=float(s[_S_T]), x_m=float(s[_S_X]), velocity_m_s=float(s[_S_V]),
            accel_m_s2=float(o[0]), pitch_rad=float(o[1]), roll_rad=float(o[2]),
            omega_rad_s=s[_S_OMEGA:_S_OMEGA + 4].copy(),
            wheel_angle_rad=s[_S_ANGLE:_S_ANGLE + 4].copy(),
            slip=wheel["slip"], load_N=wheel["load"], drawbar_pull_N=wheel["dp"],
            soil_torque_Nm=wheel["soil_torque"], motor_torque_Nm=wheel["motor_torque"],
            current_A=wheel["current"], sinkage_static_m=wheel["hs"],
            sinkage_kinetic_m=s[_S_HK:_S_HK + 4].copy(),
            steering_rad=s[_S_STEER:_S_STEER + 4].copy(),
        )

    def attitude(self) -> tuple[float, float]:
        """Pitch and roll after the last step, rad."""
        return float(self._out[1]), float(self._out[2])

    def sensed(self) -> RoverSensed:
        s, o = self.state.tolist(), self._out.tolist()
        return RoverSensed(s[_S_T], s[_S_V], o[0], o[1], o[2], s[_S_OMEGA:_S_OMEGA + 4],
                           s[_S_ANGLE:_S_ANGLE + 4], s[_S_STEER:_S_STEER + 4],
                           o[_O_CURRENT:_O_CURRENT + 4])

    def place(self, *, x_m: float | None = None, velocity_m_s: float | None = None,
              omega_rad_s=None, sinkage_kinetic_m=None, accel_m_s2: float = 0.0) -> RoverTruth:
        """Put the rover in a motion state (what is not given stays) and evaluate every force
        there without advancing: the loads with the body accelerating at ``accel_m_s2``
        (quasi-static), the wheel–soil forces as the step computes them. Returns the truth."""
        if x_m is not None:
            self.state[_S_X] = x_m
        if velocity_m_s is not None:
            self.state[_S_V] = velocity_m_s
        if omega_rad_s is not None:
            self.state[_S_OMEGA:_S_OMEGA + 4] = omega_rad_s
        if sinkage_kinetic_m is not None:
            self.state[_S_HK:_S_HK + 4] = sinkage_kinetic_m
        self._out[0] = accel_m_s2
        self.step(self._duty, dt_s=0.0)
        return self.truth()

    def static_loads(self, x_m: float, accel_m_s2: float = 0.0) -> np.ndarray:
        """Wheel loads with the rover placed at ``x_m`` (quasi-static), N."""
        return self.place(x_m=x_m, accel_m_s2=accel_m_s2).load_N

    def snapshot(self) -> np.ndarray:
        """The whole state and the last step's outputs, as one array: two rovers that
        agree here agree in every bit of what they will do and report."""
        return np.concatenate((self.state, self._out))
