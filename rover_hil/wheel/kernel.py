"""Rigid wheel on deformable soil: the compiled kernel of eqs. (2)–(14), Yoshida et al. (2003).

Procedure (paper section 2.5): load W and slip s → static contact angle θs and sinkage
hs from (10)–(11) → kinetic sinkage hk = c2·|s| (12) → entry angle θf (13) and exit
angle θr (14) → θm (7) → σ(θ) (6, 8) → τ(θ) (2) → vertical force (3), drawbar pull (4)
and torque (5). How each open point of the printed equations is read is a model option
(`rover_hil.wheel.options`), passed as the integer codes of `ModelOptions.codes`.

Braking (s < 0). With the paper's braking slip s = (rω − v)/v the travel speed is
v = rω/(1 + s), so integrating the slip velocity rω − v·cos θ along the contact gives the
shear displacement

    j(θ) = r_s·[(θf − θ) − v/(rω)·(sin θf − sin θ)],   v/(rω) = 1 − s (s ≥ 0), 1/(1 + s) (s < 0)

which reduces to eq. (2)'s bracket when driving; τ takes the sign of j. Kinetic
sinkage uses |s| (a skidding wheel bulldozes and digs in too), and θm = c1·s·θf is kept
within [min(θr, θf), θf].

Integrals use Gauss–Legendre quadrature on [θm, θf] and [θr, θm] separately, because σ
has a kink at θm; within each piece the integrands are smooth except for the
(cos θ − cos θf)^n endpoint behaviour, to which Gauss–Legendre converges as N^(-2n-2).
The tests check the result against adaptive quadrature to 0.1 %.

Scalars in, scalars out: the rover's compiled step calls `wheel_point` per wheel, and
`evaluate_arrays` (`rover_hil.wheel.evaluate`) calls it per point.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

QUADRATURE_NODES = 16
GL_NODES, GL_WEIGHTS = np.polynomial.legendre.leggauss(QUADRATURE_NODES)
# contact_forces pairs node i with node N−1−i: numpy makes the nodes exactly symmetric.
assert np.array_equal(GL_NODES, -GL_NODES[::-1]) and np.array_equal(GL_WEIGHTS, GL_WEIGHTS[::-1])
# Static sinkage integrand (cos θ − cos θs)^n on [0, θs]: one smooth piece.
GL_STATIC_NODES, GL_STATIC_WEIGHTS = np.polynomial.legendre.leggauss(24)

_BALANCE_TOLERANCE = 1e-7  # relative, on the vertical force


@njit(cache=True)
def _static_load_and_slope(theta_s, bekker, r, b, n, projected, nodes, weights):
    """Eq. (10) load W(θs) and dW/dθs (Leibniz; the integrand vanishes at θs)."""
    half = 0.5 * theta_s
    cos_s = math.cos(theta_s)
    sin_s = math.sin(theta_s)
    load = 0.0
    slope = 0.0
    for i in range(nodes.size):
        th = half * (nodes[i] + 1.0)
        depth = r * (math.cos(th) - cos_s)
        if depth <= 0.0:
            continue
        p_over_depth = depth ** (n - 1.0)
        proj = math.cos(th) if projected else 1.0
        load += weights[i] * depth * p_over_depth * proj
        slope += weights[i] * n * p_over_depth * r * sin_s * proj
    scale = 2.0 * bekker * r * b * half
    return scale * load, scale * slope


@njit(cache=True)
def static_contact_angle(load_N, bekker, r, b, n, projected, nodes, weights):
    """Solve eq. (10) for θs (Newton from the small-angle closed form, bisection-safe)."""
    if load_N <= 0.0:
        return 0.0
    # Small angles, cos θ − cos θs ≈ (θs² − θ²)/2, give W ≈ K·b·r^(n+1)·C(n)·θs^(2n+1) with
    # C(n) = 2^(−n)·√π·Γ(n+1)/Γ(n+3/2). The first guess takes C(1.38) = 0.4650662 (the
    # paper's n) scaled by 1.38/n, within 20 % of C(n) for 0.5 ≤ n ≤ 2; Newton does the
    # rest. Every array evaluation depends on this start to its last bit (the loop stops
    # at a relative 1e-10), and so do the recorded reference results: keep it exactly.
    coeff = bekker * r ** (n + 1.0) * b * 0.4650662 * (1.38 / n)
    theta = (load_N / coeff) ** (1.0 / (2.0 * n + 1.0))
    lo, hi = 0.0, 0.5 * math.pi
    if theta >= hi:
        theta = 0.5 * (lo + hi)
    for _ in range(60):
        w, dw = _static_load_and_slope(theta, bekker, r, b, n, projected, nodes, weights)
        if w > load_N:
            hi = theta
        else:
            lo = theta
        if abs(w - load_N) <= 1e-10 * load_N:
            break
        step_ok = dw > 0.0
        if step_ok:
            new = theta - (w - load_N) / dw
            step_ok = lo < new < hi
        theta = new if step_ok else 0.5 * (lo + hi)
        if hi - lo < 1e-13:
            break
    return theta


# Static sinkage table for hot loops: load against θs on a log grid of θs, up to 86°.
# θs ∝ W^(1/(2n+1)) for small angles, so linear interpolation in (log W, log θs) is
# nearly exact; the tests bound its error against the solver.
_TABLE_THETA_S = np.geomspace(1e-3, 1.5, 600)


@njit(cache=True)
def static_table(bekker, r, b, n, projected, nodes, weights):
    """(log W, log θs, log hs) sampled on ``_TABLE_THETA_S``; strictly increasing."""
    thetas = _TABLE_THETA_S
    log_load = np.empty(thetas.size)
    for i in range(thetas.size):
        log_load[i] = math.log(
            _static_load_and_slope(thetas[i], bekker, r, b, n, projected, nodes, weights)[0])
    return log_load, np.log(thetas), np.log(r * (1.0 - np.cos(thetas)))


@njit(cache=True)
def table_contact_angle(load_N, log_loads, log_theta):
    if load_N <= 0.0:
        return 0.0
    return math.exp(np.interp(math.log(load_N), log_loads, log_theta))


@njit(cache=True)
def _angles(theta_f, s, c1, c3, exit_mode):
    if exit_mode == 0:
        theta_r = c3 * theta_f
    elif exit_mode == 1:
        theta_r = -c3 * theta_f
    else:
        theta_r = -(c3 - 1.0) * theta_f
    theta_m = c1 * s * theta_f
    low = min(theta_r, theta_f)
    if theta_m < low:
        theta_m = low
    if theta_m > theta_f:
        theta_m = theta_f
    return theta_r, theta_m


@njit(cache=True)
def _add_node(totals, th, sigma, w, theta_f, sin_f, velocity_ratio, ratio_slope, r_shear,
              cohesion_Pa, tan_phi, k, shear_gain):
    """Adds one quadrature node's share of eqs. (3)–(5) and of their slip slopes into
    ``totals`` (vertical force, drawbar pull, shear, and the slopes of the last two)."""
    sin_th = math.sin(th)
    cos_th = math.cos(th)
    j = r_shear * ((theta_f - th) - velocity_ratio * (sin_f - sin_th))
    strength = cohesion_Pa + sigma * tan_phi
    decay = math.exp(-abs(j) / k)
    tau = strength * (1.0 - decay)
    if j < 0.0:
        tau = -tau
    tau_slope = strength * decay / k * (-r_shear * ratio_slope * (sin_f - sin_th))
    tau_g = tau * shear_gain
    totals[0] += w * (sigma * cos_th + tau_g * sin_th)
    totals[1] += w * (tau_g * cos_th - sigma * sin_th)
    totals[2] += w * tau
    totals[3] += w * tau_slope * cos_th
    totals[4] += w * tau_slope


@njit(cache=True)
def contact_forces(
    s, theta_f, theta_r, theta_m, r, b, r_shear, cohesion_Pa, tan_phi, k, bekker, n,
    rear_mode, nodes, weights, shear_gain=1.0,
):
    """Eqs. (2)–(6): vertical force, drawbar pull and torque for given contact angles,
    and the slip derivatives of drawbar pull and torque through the shear displacement
    (the rover's implicit step needs them; the smaller term through θm is left out).

    ``nodes``, ``weights``: Gauss–Legendre on [−1, 1], symmetric about 0 (the rear piece
    reuses the front piece's σ node by node).

    ``shear_gain`` g = r_s/r scales the shear integrals as the ``grouser`` effect does
    (Ding et al. 2011): τ·g in eqs. (3) and (4), g² on the torque (5) and likewise on the
    slip derivatives. At g = 1 every product is exact, so the result is bit for bit the
    smooth-wheel one."""
    if s >= 0.0:
        velocity_ratio = 1.0 - s
        ratio_slope = -1.0
    else:
        velocity_ratio = 1.0 / max(1.0 + s, 1e-9)
        ratio_slope = -velocity_ratio * velocity_ratio
    cos_f = math.cos(theta_f)
    sin_f = math.sin(theta_f)
    bekker_rn = bekker * r**n
    front_mid, front_half = 0.5 * (theta_f + theta_m), 0.5 * (theta_f - theta_m)
    rear_mid, rear_half = 0.5 * (theta_m + theta_r), 0.5 * (theta_m - theta_r)
    totals = np.zeros(5)
    last = nodes.size - 1
    for i in range(nodes.size):
        th = front_mid + front_half * nodes[i]
        depth = math.cos(th) - cos_f
        sigma = bekker_rn * depth**n if depth > 0.0 else 0.0
        if front_half != 0.0:
            _add_node(totals, th, sigma, front_half * weights[i], theta_f, sin_f,
                      velocity_ratio, ratio_slope, r_shear, cohesion_Pa, tan_phi, k, shear_gain)
        if rear_half == 0.0:
            continue
        # The rear node that sees this σ: Wong–Reece maps the rear piece linearly onto the
        # front one, which with symmetric nodes sends rear node N−1−i to front node i.
        # The mirror reading reflects about θm instead and needs its own σ.
        j = last - i
        th_rear = rear_mid + rear_half * nodes[j]
        if rear_mode != 0:
            depth = math.cos(2.0 * theta_m - th_rear) - cos_f
            sigma = bekker_rn * depth**n if depth > 0.0 else 0.0
        _add_node(totals, th_rear, sigma, rear_half * weights[j], theta_f, sin_f,
                  velocity_ratio, ratio_slope, r_shear, cohesion_Pa, tan_phi, k, shear_gain)
    normal_z, drawbar, shear, drawbar_slope, shear_slope = totals
    gain2 = shear_gain * shear_gain
    return (r * b * normal_z, r * b * drawbar, r * r * b * shear * gain2,
            r * b * drawbar_slope * shear_gain, r * r * b * shear_slope * gain2)


@njit(cache=True)
def wheel_point(
    s, load_N, hk_state, r, b, r_shear, cohesion_Pa, phi, k, kc, kphi, n, c1, c2, c3,
    exit_mode, rear_mode, balance, projected, nodes, weights, snodes, sweights,
    theta_s_known=-1.0, shear_gain=1.0, bulldozing=0.0, n1=0.0,
):
    """One wheel, one operating point. ``hk_state`` < 0 means steady state c2·|s|;
    ``theta_s_known`` ≥ 0 skips the eq. (10) solve (hot loops pass a tabulated value).

    The physical effects of ``rover_hil.wheel.effects`` that are not a change of
    ``r_shear`` or ``c3`` alone (see ``kernel_terms``) enter through the last three
    arguments, each neutral at its default: ``shear_gain`` (grouser, g = 1 + Δr/r, see
    :func:`contact_forces`), ``bulldozing`` (K_b: DP − K_b·b·(hs + hk)², no torque) and
    ``n1`` (slip sinkage: n → n + n1·|s| wherever n enters, eqs. 6, 8 and 10; with
    n1 ≠ 0 a tabulated ``theta_s_known``, built for one n, is ignored and eq. (10) is
    solved). The array evaluation and the rover's step both reach the effects this way.

    Returns (drawbar_pull_N, torque_Nm, vertical_force_N, hs, hk, theta_s, theta_f,
    theta_r, theta_m, d(drawbar pull)/ds, d(torque)/ds). The slip derivatives are those
    through the shear displacement, scaled by the shear gain; the bulldozing resistance
    depends on s only through the kinetic sinkage, a state of the rover's step, and the
    derivative through n1·|s| is left out (the stalled-rover tests check the rover step
    stays quiet without it)."""
    if n1 != 0.0:
        n = n + n1 * abs(s)
        theta_s_known = -1.0
    bekker = kc / b + kphi
    tan_phi = math.tan(phi)
    if theta_s_known >= 0.0:
        theta_s = theta_s_known
    else:
        theta_s = static_contact_angle(load_N, bekker, r, b, n, projected, snodes, sweights)
    hs = r * (1.0 - math.cos(theta_s))
    hk = c2 * abs(s) if hk_state < 0.0 else hk_state
    if balance == 0:
        ratio = 1.0 - (hs + hk) / r
        theta_f = math.acos(max(-1.0, min(1.0, ratio)))
        theta_r, theta_m = _angles(theta_f, s, c1, c3, exit_mode)
        fz, dp, tq, dp_ds, tq_ds = contact_forces(
            s, theta_f, theta_r, theta_m, r, b, r_shear, cohesion_Pa, tan_phi, k, bekker, n,
            rear_mode, nodes, weights, shear_gain,
        )
        if bulldozing != 0.0:
            h = hs + hk
            dp = dp - bulldozing * b * (h * h)
        return dp, tq, fz, hs, hk, theta_s, theta_f, theta_r, theta_m, dp_ds, tq_ds
    # Vertical balance: the entry angle at which eq. (3) carries the load. Fz grows
    # monotonically with θf over the physical range; Illinois false position on it.
    lo, hi = 1e-6, 0.5 * math.pi
    theta_r, theta_m = _angles(lo, s, c1, c3, exit_mode)
    f_lo = contact_forces(s, lo, theta_r, theta_m, r, b, r_shear, cohesion_Pa, tan_phi, k,
                          bekker, n, rear_mode, nodes, weights)[0] - load_N
    theta_r, theta_m = _angles(hi, s, c1, c3, exit_mode)
    f_hi = contact_forces(s, hi, theta_r, theta_m, r, b, r_shear, cohesion_Pa, tan_phi, k,
                          bekker, n, rear_mode, nodes, weights)[0] - load_N
    theta_f = hi
    if f_lo * f_hi < 0.0:
        side = 0
        for _ in range(100):
            theta_f = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
            theta_r, theta_m = _angles(theta_f, s, c1, c3, exit_mode)
            f_mid = contact_forces(s, theta_f, theta_r, theta_m, r, b, r_shear, cohesion_Pa,
                                   tan_phi, k, bekker, n, rear_mode, nodes, weights)[0] - load_N
            if abs(f_mid) <= _BALANCE_TOLERANCE * load_N:
                break
            if f_mid * f_hi > 0.0:
                hi, f_hi = theta_f, f_mid
                if side == -1:
                    f_lo *= 0.5
                side = -1
            else:
                lo, f_lo = theta_f, f_mid
                if side == 1:
                    f_hi *= 0.5
                side = 1
    elif f_lo >= 0.0:
        theta_f = lo
    # The balance is solved on the unscaled eq. (3), as the grouser effect defines it;
    # the forces at the balanced θf then carry the shear gain.
    theta_r, theta_m = _angles(theta_f, s, c1, c3, exit_mode)
    fz, dp, tq, dp_ds, tq_ds = contact_forces(
        s, theta_f, theta_r, theta_m, r, b, r_shear, cohesion_Pa, tan_phi, k, bekker, n,
        rear_mode, nodes, weights, shear_gain,
    )
    hk = r * (1.0 - math.cos(theta_f)) - hs
    if bulldozing != 0.0:
        h = hs + hk
        dp = dp - bulldozing * b * (h * h)
    return dp, tq, fz, hs, hk, theta_s, theta_f, theta_r, theta_m, dp_ds, tq_ds


@njit(cache=True)
def _wheel_many(inputs, codes, out, nodes, weights, snodes, sweights):
    exit_mode, rear_mode, balance, projected = codes[0], codes[1], codes[2], codes[3]
    for i in range(inputs.shape[1]):
        col = inputs[:, i]
        res = wheel_point(
            col[0], col[1], col[2], col[3], col[4], col[5], col[6], col[7], col[8], col[9],
            col[10], col[11], col[12], col[13], col[14], exit_mode, rear_mode, balance,
            projected, nodes, weights, snodes, sweights, -1.0, col[15], col[16], col[17],
        )
        for j in range(9):
            out[j, i] = res[j]
