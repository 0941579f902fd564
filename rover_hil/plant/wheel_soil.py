"""Rigid wheel on deformable soil: equations (1)–(14) of Yoshida et al. (2003).

Procedure (paper section 2.5): load W and slip s → static contact angle θs and sinkage
hs from (10)–(11) → kinetic sinkage hk = c2·|s| (12) → entry angle θf (13) and exit
angle θr (14) → θm (7) → σ(θ) (6, 8) → τ(θ) (2) → vertical force (3), drawbar pull (4)
and torque (5).

Every point the printed equations leave open is a field of :class:`ModelOptions`, so
the literal reading (``LITERAL``) and this project's reading (``DEFAULT``) run side by
side:

- ``exit_angle``: ``"literal"`` θr = +c3·θf, as printed (with c3 = 1.1 the exit lies
  beyond the entry and the contact patch folds over itself, so almost nothing is left);
  ``"negated"`` θr = −c3·θf, the sign flipped so the exit lies behind the axle, which
  makes the rear contact longer than the front one; ``"rebound"`` (the default)
  θr = −(c3 − 1)·θf, c3 read as the ratio of the soil's rebound to its deformation, so
  the exit lies a little behind the lowest point, as soil rebound behind a rigid wheel
  on sand is small (Wong 2008, ch. 5).
- ``rear_stress``: ``"wong_reece"`` maps the rear region linearly onto the front one so
  that σ falls to zero at θr (Wong & Reece 1967, the default); ``"mirror"`` reflects
  the front profile about θm, the literal "symmetric".
- ``cohesion_unit``: the printed 0.005 read as ``"Pa"`` (literal) or ``"kPa"`` (default).
- ``vertical_balance``: ``False`` follows the paper's procedure (θf from hs + hk; eq. (3)
  is only reported, in ``vertical_force_N``, and generally differs from the load);
  ``True`` instead solves θf so that eq. (3) equals the given load, and the
  kinetic sinkage reported is whatever the balance implies beyond hs.
- ``static_sinkage``: ``"printed"`` integrand of (10) as printed; ``"projected"`` with
  the cos θ that projects the pressure on the vertical, as in (3).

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .parameters import PAPER_DRY_SAND, ParameterSet
from .slip import STANDSTILL_SPEED_M_S, slip_ratio  # noqa: F401 - part of this module's API

EXIT_ANGLE_MODES = ("literal", "negated", "rebound")
REAR_STRESS_MODES = ("wong_reece", "mirror")
COHESION_UNITS = {"Pa": 1.0, "kPa": 1000.0}
STATIC_SINKAGE_MODES = ("printed", "projected")

QUADRATURE_NODES = 16
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(QUADRATURE_NODES)
# contact_forces pairs node i with node N−1−i: numpy makes the nodes exactly symmetric.
assert np.array_equal(_GL_NODES, -_GL_NODES[::-1]) and np.array_equal(_GL_WEIGHTS, _GL_WEIGHTS[::-1])
# Static sinkage integrand (cos θ − cos θs)^n on [0, θs]: one smooth piece.
_GL_STATIC_NODES, _GL_STATIC_WEIGHTS = np.polynomial.legendre.leggauss(24)

_BALANCE_TOLERANCE = 1e-7  # relative, on the vertical force


@dataclass(frozen=True)
class ModelOptions:
    exit_angle: str = "rebound"
    rear_stress: str = "wong_reece"
    cohesion_unit: str = "kPa"
    vertical_balance: bool = False
    static_sinkage: str = "printed"

    def __post_init__(self):
        for name, allowed in (
            ("exit_angle", EXIT_ANGLE_MODES),
            ("rear_stress", REAR_STRESS_MODES),
            ("cohesion_unit", tuple(COHESION_UNITS)),
            ("static_sinkage", STATIC_SINKAGE_MODES),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"model option {name}={getattr(self, name)!r}; choose one of {', '.join(allowed)}"
                )

    def codes(self) -> tuple[int, int, int, int]:
        """Integer flags for the compiled kernel."""
        return (
            EXIT_ANGLE_MODES.index(self.exit_angle),
            REAR_STRESS_MODES.index(self.rear_stress),
            int(self.vertical_balance),
            STATIC_SINKAGE_MODES.index(self.static_sinkage),
        )


DEFAULT = ModelOptions()
LITERAL = ModelOptions(
    exit_angle="literal",
    rear_stress="mirror",
    cohesion_unit="Pa",
    vertical_balance=False,
    static_sinkage="printed",
)


# ---------------------------------------------------------------------------------
# Compiled kernel. Scalars in, scalars out, so that the rover's step can call it too.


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
    return scale * load, scale * slope + 0.0 * half


@njit(cache=True)
def static_contact_angle(load_N, bekker, r, b, n, projected, nodes, weights):
    """Solve eq. (10) for θs (Newton from the small-angle closed form, bisection-safe)."""
    if load_N <= 0.0:
        return 0.0
    # Small-angle form: W ≈ K r^(n+1) b 2^(1−n)... ∝ θs^(2n+1); a good first guess.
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

    The physical effects of ``rover_hil.discrepancy.effects`` that are not a change of
    ``r_shear`` or ``c3`` alone (see :func:`effect_terms`) enter through the last three
    arguments, each neutral at its default: ``shear_gain`` (grouser, g = 1 + Δr/r, see
    :func:`contact_forces`), ``bulldozing`` (K_b: DP − K_b·b·(hs + hk)², no torque) and
    ``n1`` (slip sinkage: n → n + n1·|s| wherever n enters, eqs. 6, 8 and 10; with
    n1 ≠ 0 a tabulated ``theta_s_known``, built for one n, is ignored and eq. (10) is
    solved). These reproduce ``WheelModel.evaluate`` of the same effects.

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
            projected, nodes, weights, snodes, sweights,
        )
        for j in range(9):
            out[j, i] = res[j]


# ---------------------------------------------------------------------------------
# Vectorised interface.

_INPUT_ORDER = (
    "slip", "load_N", "sinkage_kinetic_m", "radius_m", "width_m", "shear_radius_m",
    "cohesion_Pa", "friction_angle_rad", "shear_deformation_m", "kc_N_m_n1", "kphi_N_m_n2",
    "n", "c1", "c2_m", "c3",
)
_OUTPUT_ORDER = (
    "drawbar_pull_N", "torque_Nm", "vertical_force_N", "sinkage_static_m",
    "sinkage_kinetic_m", "theta_s_rad", "theta_f_rad", "theta_r_rad", "theta_m_rad",
)


@dataclass(frozen=True)
class WheelSoilResult:
    """Arrays broadcast to the shape of the inputs."""

    slip: np.ndarray
    load_N: np.ndarray
    drawbar_pull_N: np.ndarray
    torque_Nm: np.ndarray
    vertical_force_N: np.ndarray
    sinkage_static_m: np.ndarray
    sinkage_kinetic_m: np.ndarray
    theta_s_rad: np.ndarray
    theta_f_rad: np.ndarray
    theta_r_rad: np.ndarray
    theta_m_rad: np.ndarray

    @property
    def sinkage_m(self) -> np.ndarray:
        return self.sinkage_static_m + self.sinkage_kinetic_m

    def records(self) -> list[dict]:
        keys = ("slip", "load_N", *_OUTPUT_ORDER)
        flat = {k: np.ravel(getattr(self, k)) for k in keys}
        total = np.ravel(self.sinkage_m)
        return [
            {**{k: float(flat[k][i]) for k in keys}, "sinkage_m": float(total[i])}
            for i in range(total.size)
        ]


def evaluate_arrays(options: ModelOptions = DEFAULT, **inputs) -> WheelSoilResult:
    """The kernel on broadcastable arrays, one keyword per name in ``_INPUT_ORDER``.

    Every soil and wheel parameter may vary per point, which is how model effects (a
    sinkage exponent that grows with slip, say) plug in without touching the kernel.
    ``sinkage_kinetic_m`` = NaN (or absent) means the steady state c2·|s|."""
    missing = [k for k in _INPUT_ORDER if k not in inputs and k != "sinkage_kinetic_m"]
    if missing:
        raise TypeError(f"evaluate_arrays: missing inputs {missing}")
    hk = inputs.get("sinkage_kinetic_m")
    inputs = dict(inputs, sinkage_kinetic_m=np.nan if hk is None else hk)
    arrays = np.broadcast_arrays(*(np.asarray(inputs[k], dtype=float) for k in _INPUT_ORDER))
    shape = arrays[0].shape
    stacked = np.stack([a.ravel() for a in arrays])
    stacked[2] = np.where(np.isnan(stacked[2]), -1.0, stacked[2])
    if np.any(stacked[1] < 0.0):
        raise ValueError("load_N must be non-negative")
    out = np.empty((len(_OUTPUT_ORDER), stacked.shape[1]))
    _wheel_many(
        stacked, np.array(options.codes(), dtype=np.int64), out,
        _GL_NODES, _GL_WEIGHTS, _GL_STATIC_NODES, _GL_STATIC_WEIGHTS,
    )
    values = {k: out[i].reshape(shape) for i, k in enumerate(_OUTPUT_ORDER)}
    return WheelSoilResult(slip=arrays[0].copy(), load_N=arrays[1].copy(), **values)


# ---------------------------------------------------------------------------------
# Named model effects (``rover_hil.discrepancy.effects``) as kernel parameters, for
# callers of ``wheel_point`` that cannot post-process its outputs (the rover's step).

PLANT_EFFECTS = ("grouser", "slip_sinkage", "bulldozing", "exit_angle")
INSTRUMENT_EFFECTS = ("dp_sensor_offset", "sinkage_sensor_offset", "torque_sensor_offset")


@dataclass(frozen=True)
class EffectTerms:
    """What the physical effects of a fitted model change in ``wheel_point``'s arguments.

    ``grouser`` (Δr): ``shear_radius_m`` + Δr in j and ``shear_gain`` = 1 + Δr/r on the
    shear integrals; ``exit_angle`` (Δ): ``c3`` ± Δ (− for the literal reading of eq. 14);
    ``bulldozing`` (K_b) and ``slip_sinkage`` (n1) as they are. With no effects every field
    is the parameter set's own value or the kernel's neutral default."""

    shear_radius_m: float
    c3: float
    shear_gain: float = 1.0
    bulldozing_N_m3: float = 0.0
    n1: float = 0.0


def effect_terms(parameters: ParameterSet, options: ModelOptions,
                 effects=()) -> EffectTerms:
    """Map ``(name, value)`` effects onto kernel parameters, exactly as each effect's
    ``transform_inputs``/``transform_outputs`` defines it. Instrument effects (sensor
    offsets) are not physics: pass ``WheelModel.physical().effects``."""
    wheel, soil = parameters.wheel, parameters.soil
    terms = {"shear_radius_m": wheel.effective_shear_radius_m, "c3": soil.c3}
    seen = set()
    for name, value in effects:
        value = float(value)
        if name in seen:
            raise ValueError(f"effect {name} is given more than once")
        seen.add(name)
        if not math.isfinite(value):
            raise ValueError(f"effect {name}: value must be a finite number, got {value!r}")
        if name == "grouser":
            terms["shear_radius_m"] = terms["shear_radius_m"] + value
            terms["shear_gain"] = 1.0 + value / wheel.radius_m
        elif name == "exit_angle":
            sign = -1.0 if options.exit_angle == "literal" else 1.0
            terms["c3"] = terms["c3"] + sign * value
        elif name == "bulldozing":
            terms["bulldozing_N_m3"] = value
        elif name == "slip_sinkage":
            terms["n1"] = value
        elif name in INSTRUMENT_EFFECTS:
            raise ValueError(f"effect {name} is an instrument effect, not physics: the plant "
                             f"runs the model's physical part (WheelModel.physical())")
        else:
            raise ValueError(f"effect {name!r} has no plant mapping; the plant runs "
                             f"{', '.join(PLANT_EFFECTS)}")
    return EffectTerms(**terms)


@dataclass(frozen=True)
class WheelSoilModel:
    """A parameter set with model options: the single-wheel test bed in software."""

    parameters: ParameterSet = PAPER_DRY_SAND
    options: ModelOptions = field(default_factory=ModelOptions)

    def parameter_arrays(self) -> dict:
        soil, wheel = self.parameters.soil, self.parameters.wheel
        return {
            "radius_m": wheel.radius_m,
            "width_m": wheel.width_m,
            "shear_radius_m": wheel.effective_shear_radius_m,
            "cohesion_Pa": soil.cohesion * COHESION_UNITS[self.options.cohesion_unit],
            "friction_angle_rad": soil.friction_angle_rad,
            "shear_deformation_m": soil.shear_deformation_m,
            "kc_N_m_n1": soil.kc_N_m_n1,
            "kphi_N_m_n2": soil.kphi_N_m_n2,
            "n": soil.n,
            "c1": soil.c1,
            "c2_m": soil.c2_m,
            "c3": soil.c3,
        }

    def evaluate(self, slip, load_N, sinkage_kinetic_m=None) -> WheelSoilResult:
        return evaluate_arrays(
            self.options, slip=slip, load_N=load_N, sinkage_kinetic_m=sinkage_kinetic_m,
            **self.parameter_arrays(),
        )

    def static_sinkage_m(self, load_N) -> np.ndarray:
        return self.evaluate(0.0, load_N).sinkage_static_m
