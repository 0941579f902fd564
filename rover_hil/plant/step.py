"""The rover's compiled step: one fixed step (default 1 ms) of the whole plant, in this order:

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
explicit step would chatter there. Everything is deterministic: same inputs, same
bits out.

Eq. (1) is singular at standstill: its denominator is floored at
``STANDSTILL_SPEED_M_S``. Beyond its range (a wheel spun forwards while the rover slides
back, say) the slip is held at ±1, where the shear has saturated. Backward travel is the
mirror image of forward travel, and within a few ``STANDSTILL_SPEED_M_S`` of rest the
forward and mirrored forces are blended with weights ½(1 ± tanh(v / that speed)): the
motion resistance then acts like regularised stiction — a rover at rest on flat ground
feels no force, one on a slope is held by the soil up to what it can bear — without the
force flipping sign from step to step.

The state, parameter and output vectors are flat float arrays with the layouts below;
`rover_hil.plant.rover.Rover` owns them. ``motor_faults`` holds the injected actuator
faults of the motors' physics (`rover_hil.fault_catalog`), per wheel: the share of the
motor's torque that reaches the wheel (``torque_loss``: 1 − fraction; 1 is healthy, and
then the step's arithmetic is the same to the bit) and a mode, ``MOTOR_OK``,
``MOTOR_OPEN_CIRCUIT`` (no current, no torque, no back-EMF braking) or ``MOTOR_STALLED``
(the gear train jammed: the wheel is held at rest and the motor draws its stall current).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rover_hil.units import GRAVITY_M_S2
from rover_hil.wheel.kernel import table_contact_angle, wheel_point
from rover_hil.wheel.slip import STANDSTILL_SPEED_M_S

from .channel import MOTOR_OPEN_CIRCUIT, MOTOR_STALLED
from .suspension import bogie_loads, rigid_loads

# Packed parameter vector for the compiled step.
PARAMETER_NAMES = (
    "mass", "wheelbase", "track", "cg_height", "rigid", "steer_tau",
    "r", "b", "r_shear", "cohesion", "phi", "k", "kc", "kphi", "n", "c1", "c2", "c3",
    "sink_tau", "volts", "res", "kt", "ke", "gear", "eta", "i_max", "t_coulomb",
    "w_coulomb", "visc", "inertia",
    # Model effects (``kernel_terms``), neutral by default: shear gain, bulldozing
    # modulus K_b, slip-sinkage gain n1.
    "shear_gain", "bulldozing", "n1",
    # The rolling radius of eq. (1)'s kinematics (r unless a rover effect changes it,
    # `rover_hil.plant.effects`).
    "r_roll",
)

# State vector layout.
S_X, S_V, S_T = 0, 1, 2
S_OMEGA, S_ANGLE, S_HK, S_STEER = 3, 7, 11, 15
S_POSE = 19  # rigid-chassis warm start: 3 values
S_SIZE = 22

# Output vector layout (per step).
O_NAMES = ("accel", "pitch", "roll")
O_WHEEL = ("slip", "load", "dp", "soil_torque", "motor_torque", "current", "hs")
O_SIZE = 3 + 4 * len(O_WHEEL)
O_CURRENT = 3 + 4 * O_WHEEL.index("current")

# `Rover.truth_vector`'s layout, as indices into the state and outputs concatenated.
TRUTH_VECTOR = (
    "time_s", "x_m", "velocity_m_s", "accel_m_s2", "pitch_rad", "roll_rad",
    *(f"{name}[4]" for name in ("omega_rad_s", "slip", "load_N", "drawbar_pull_N",
                                "soil_torque_Nm", "motor_torque_Nm", "current_A",
                                "sinkage_static_m", "sinkage_kinetic_m", "steering_rad")),
)
# Actuator faults, `motor_faults` layout: torque share[4], then mode[4] (the channel's).
MOTOR_FAULTS_SIZE = 8


def healthy_motors() -> np.ndarray:
    motor_faults = np.zeros(MOTOR_FAULTS_SIZE)
    motor_faults[:4] = 1.0
    return motor_faults


TRUTH_INDEX = np.array([
    S_T, S_X, S_V, S_SIZE, S_SIZE + 1, S_SIZE + 2,
    *range(S_OMEGA, S_OMEGA + 4),
    *range(S_SIZE + 3, S_SIZE + 3 + 4 * len(O_WHEEL)),  # slip … current, hs
    *range(S_HK, S_HK + 4), *range(S_STEER, S_STEER + 4),
])


@njit(cache=True)
def rover_step(state, duty, steer_cmd, dt, p, tx, tzl, tzr, codes, nodes, weights,
                snodes, sweights, table, out, motor_faults):
    (mass, wheelbase, track, cg_height, rigid, steer_tau, r, b, r_shear, cohesion, phi, k,
     kc, kphi, n, c1, c2, c3, sink_tau, volts_supply, resistance, kt, ke, gear, eta, i_max,
     t_coulomb, w_coulomb, visc, inertia, shear_gain, bulldozing, n1, r_roll) = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12],
        p[13], p[14], p[15], p[16], p[17], p[18], p[19], p[20], p[21], p[22], p[23], p[24],
        p[25], p[26], p[27], p[28], p[29], p[30], p[31], p[32], p[33])
    x = state[S_X]
    v = state[S_V]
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
                                  state[S_POSE:S_POSE + 3], table[2], table[0], loads)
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
        mode = motor_faults[4 + i]
        if mode == MOTOR_STALLED:
            state[S_OMEGA + i] = 0.0
        omega = state[S_OMEGA + i]
        rw = r_roll * omega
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
            res = wheel_point(s, loads[i], state[S_HK + i], r, b, r_shear, cohesion, phi,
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
            dp_w += weight * res[9] * s_u * r_roll
            dp_v += weight * res[9] * s_w
            tq_w += weight * res[10] * s_u * r_roll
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
        if mode == MOTOR_OPEN_CIRCUIT:
            current = 0.0
            limited = True  # no back-EMF braking either
        share = motor_faults[i]  # of the motor's torque, at the wheel
        drive = share * torque_per_amp * current
        friction = t_coulomb * math.tanh(omega / w_coulomb)
        motor_damping = 0.0 if limited else share * damping
        wheel_rhs[i] = drive - friction - soil_torque - visc * omega
        # dt = 0 places the rover (loads and outputs only): nothing moves. A stalled wheel's
        # infinite inertia holds it at rest, and takes it out of the body's equation.
        wheel_diag[i] = (inertia / dt if dt > 0.0 and mode != MOTOR_STALLED else math.inf) + \
            motor_damping + visc + max(tq_w, 0.0)
        wheel_by_v[i] = tq_v
        body_by_wheel[i] = -dp_w
        traction += dp
        traction_by_v += dp_v
        # Kinetic sinkage: exact first-order step towards c2·|s|.
        target = c2 * sinkage_slip
        state[S_HK + i] = target + (state[S_HK + i] - target) * sink_decay
        state[S_STEER + i] = steer_cmd[i] + (state[S_STEER + i] - steer_cmd[i]) * steer_decay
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
        omega = state[S_OMEGA + i]
        omega_new = omega + (wheel_rhs[i] - wheel_by_v[i] * delta_v) / wheel_diag[i]
        state[S_OMEGA + i] = omega_new
        state[S_ANGLE + i] += 0.5 * dt * (omega + omega_new)
    accel = delta_v / dt if dt > 0.0 else accel
    state[S_X] = x + dt * (v + 0.5 * delta_v)
    state[S_V] = v + delta_v
    state[S_T] += dt
    out[0] = accel
    out[1] = pitch
    out[2] = roll


@njit(cache=True)
def rover_run(n_steps, state, duty, steer_cmd, dt, p, tx, tzl, tzr, codes, nodes, weights,
               snodes, sweights, table, out, motor_faults):
    for _ in range(n_steps):
        rover_step(state, duty, steer_cmd, dt, p, tx, tzl, tzr, codes, nodes, weights,
                    snodes, sweights, table, out, motor_faults)
