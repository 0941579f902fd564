"""Wheel loads from the suspension: the paper's bogie, and a rigid chassis for contrast.

Quasi-static: the body's bounce and pitch modes are fast next to the traction dynamics
the harness is for, so each step the loads are those that balance the weight, the
d'Alembert force of the body's acceleration and the terrain under the four wheels.
Loads act normal to the body plane; tangential forces act at the ground.

Wheel order everywhere: 0 front-left, 1 front-right, 2 rear-left, 3 rear-right — the
paper's wheels 1–4, so that (1, 4) and (2, 3) are the diagonal pairs of its Fig. 10.

Bogie (paper section 4, Fig. 8): on each side a free-pivot link carries the front and
rear wheel; a differential holds the body pitch midway between the two link angles.
A free pivot transmits no moment, and the differential makes the moment it passes to
each link equal, so the fore–aft load transfer is the same on both sides and the
static problem is determinate — no soil compliance is needed.

Rigid chassis: four wheels fixed to the body are statically indeterminate; the loads
come from the soil's own compliance, the load–sinkage law of eq. (10), with the body
pose (height, pitch, roll) solved by Newton's method so that loads and moments balance.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rover_hil.units import GRAVITY_M_S2


@njit(cache=True)
def bogie_loads(ground_z, accel_x, mass, wheelbase, track, cg_height, loads):
    """Fills ``loads`` (N) from the ground height under each wheel; returns pitch, roll."""
    beta_left = math.atan2(ground_z[0] - ground_z[2], wheelbase)
    beta_right = math.atan2(ground_z[1] - ground_z[3], wheelbase)
    pitch = 0.5 * (beta_left + beta_right)
    roll = math.atan2(0.5 * (ground_z[0] + ground_z[2] - ground_z[1] - ground_z[3]), track)
    weight = mass * GRAVITY_M_S2
    normal = weight * math.cos(pitch) * math.cos(roll)
    pitch_moment = mass * (GRAVITY_M_S2 * math.sin(pitch) + accel_x) * cg_height
    roll_moment = weight * math.cos(pitch) * math.sin(roll) * cg_height
    side_left = 0.5 * normal - roll_moment / track
    side_right = 0.5 * normal + roll_moment / track
    transfer = pitch_moment / (2.0 * wheelbase)
    loads[0] = 0.5 * side_left - transfer
    loads[1] = 0.5 * side_right - transfer
    loads[2] = 0.5 * side_left + transfer
    loads[3] = 0.5 * side_right + transfer
    for i in range(4):
        if loads[i] < 0.0:  # a wheel lifting off: the rover is tipping
            loads[i] = 0.0
    return pitch, roll


@njit(cache=True)
def soil_contact_load(penetration, log_sinkage, log_loads):
    """Eq. (10) as a contact law, from the static table: load (N) and stiffness dW/dδ
    (N/m) at penetration δ (m). Beyond the table's deepest point the last stiffness
    holds, so the law stays monotone."""
    if penetration <= 0.0:
        return 0.0, 0.0
    x = math.log(penetration)
    last = log_sinkage.size - 1
    i = np.searchsorted(log_sinkage, x) - 1
    i = min(max(i, 0), last - 1)
    exponent = (log_loads[i + 1] - log_loads[i]) / (log_sinkage[i + 1] - log_sinkage[i])
    if x > log_sinkage[last]:
        edge_load = math.exp(log_loads[last])
        stiffness = exponent * edge_load / math.exp(log_sinkage[last])
        return edge_load + stiffness * (penetration - math.exp(log_sinkage[last])), stiffness
    load = math.exp(log_loads[i] + exponent * (x - log_sinkage[i]))
    return load, exponent * load / penetration


@njit(cache=True)
def rigid_loads(ground_z, accel_x, mass, wheelbase, track, cg_height, offset, log_sinkage,
                log_loads, loads):
    """Fills ``loads`` for a rigid chassis. Returns pitch, roll.

    The unknown is the wheel-bottom plane [height, tan pitch, tan roll]. ``offset`` holds
    its last solution relative to the plane fitted through the four ground heights and
    is updated in place: a warm start that stays good when the rover is moved."""
    xs = np.empty(4)
    ys = np.empty(4)
    for i in range(4):
        xs[i] = 0.5 * wheelbase * (1.0 if i < 2 else -1.0)
        ys[i] = 0.5 * track * (1.0 if i % 2 == 0 else -1.0)
    weight = mass * GRAVITY_M_S2
    fit = np.empty(3)
    fit[0] = 0.25 * (ground_z[0] + ground_z[1] + ground_z[2] + ground_z[3])
    fit[1] = (ground_z[0] + ground_z[1] - ground_z[2] - ground_z[3]) / (2.0 * wheelbase)
    fit[2] = (ground_z[0] + ground_z[2] - ground_z[1] - ground_z[3]) / (2.0 * track)
    pose = fit + offset
    stiff = np.empty(4)
    jac = np.empty((3, 3))
    res = np.empty(3)
    for _ in range(50):
        pitch = math.atan(pose[1])
        roll = math.atan(pose[2])
        normal = weight * math.cos(pitch) * math.cos(roll)
        pitch_moment = mass * (GRAVITY_M_S2 * math.sin(pitch) + accel_x) * cg_height
        roll_moment = weight * math.cos(pitch) * math.sin(roll) * cg_height
        for i in range(4):
            bottom = pose[0] + xs[i] * pose[1] + ys[i] * pose[2]
            loads[i], stiff[i] = soil_contact_load(ground_z[i] - bottom, log_sinkage,
                                                   log_loads)
            stiff[i] += 1.0  # N/m: keeps the Newton matrix regular with wheels in the air
        res[0] = loads.sum() - normal
        res[1] = (loads * xs).sum() + pitch_moment
        res[2] = (loads * ys).sum() + roll_moment
        if abs(res[0]) + abs(res[1]) / wheelbase + abs(res[2]) / track < 1e-9 * weight:
            break
        jac[0, 0] = -stiff.sum()
        jac[0, 1] = jac[1, 0] = -(stiff * xs).sum()
        jac[0, 2] = jac[2, 0] = -(stiff * ys).sum()
        jac[1, 1] = -(stiff * xs * xs).sum()
        jac[1, 2] = jac[2, 1] = -(stiff * xs * ys).sum()
        jac[2, 2] = -(stiff * ys * ys).sum()
        step = np.linalg.solve(jac, res)
        # Soil stiffness grows with sinkage; a full step from a light contact overshoots.
        limit = 0.02
        scale = 1.0
        for k in range(3):
            bound = limit if k == 0 else limit / (0.5 * (wheelbase if k == 1 else track))
            if abs(step[k]) * scale > bound:
                scale = bound / abs(step[k])
        for k in range(3):
            pose[k] -= scale * step[k]
    offset[:] = pose - fit
    return math.atan(pose[1]), math.atan(pose[2])
