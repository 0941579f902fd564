"""Benchmark of the plant's hot path: the four-wheel rover stepped at 1 kHz.

    python benchmarks/plant.py [--seconds S] [--json]

Each step evaluates the full wheel–soil model (eqs. 1–14) for all four wheels, the
suspension, the motors and the integrator, in one compiled loop (``Rover.advance``). The
baseline, run in the same process, is the straightforward way to write the same wheel
model: ``scipy.optimize.brentq`` on eq. (10) and ``scipy.integrate.quad`` for each of
eqs. (3)–(5), four wheels per step. Only a few baseline steps are timed (it is slow);
the ratio is per step.

Accuracy of the fast path: 16-point Gauss–Legendre per contact segment is within 0.1 %
of adaptive quadrature (tests/plant/test_wheel_soil.py), and the static sinkage table is
within 1e-5 of the solver; the baseline's forces are compared against the fast path here
and the largest relative difference is printed.

Run by hand; the tests never assert on timings.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time

import numpy as np
from scipy.integrate import quad
from scipy.optimize import brentq

from rover_hil.plant.rover import Rover
from rover_hil.plant.terrain import hump
from rover_hil.wheel.model import WheelModel

RATE_HZ = 1000.0


def quad_wheel(model: WheelModel, slip: float, load: float, sinkage_kinetic_m: float):
    """Eqs. (1)–(14) the textbook way: a root finder and adaptive quadrature."""
    p = model.kernel_inputs()
    r, b, n = p["radius_m"], p["width_m"], p["n"]
    bekker = p["kc_N_m_n1"] / b + p["kphi_N_m_n2"]
    tan_phi = math.tan(p["friction_angle_rad"])

    def static_load(theta_s):
        return quad(lambda t: bekker * (r * (math.cos(t) - math.cos(theta_s))) ** n * r * b,
                    -theta_s, theta_s)[0] - load

    theta_s = brentq(static_load, 1e-6, 0.5 * math.pi)
    hs = r * (1 - math.cos(theta_s))
    theta_f = math.acos(1 - (hs + sinkage_kinetic_m) / r)
    theta_r = -(p["c3"] - 1.0) * theta_f
    theta_m = min(max(p["c1"] * slip * theta_f, theta_r), theta_f)
    ratio = 1 - slip if slip >= 0 else 1 / (1 + slip)

    def sigma(th):
        equiv = th if th >= theta_m else (
            theta_f - (th - theta_r) / (theta_m - theta_r) * (theta_f - theta_m))
        depth = math.cos(equiv) - math.cos(theta_f)
        return bekker * (r * depth) ** n if depth > 0 else 0.0

    def tau(th):
        j = p["shear_radius_m"] * ((theta_f - th) - ratio * (math.sin(theta_f) - math.sin(th)))
        mag = (p["cohesion_Pa"] + sigma(th) * tan_phi) * (1 - math.exp(-abs(j) / p["shear_deformation_m"]))
        return math.copysign(mag, j)

    def integral(f):
        return quad(f, theta_r, theta_f, points=[theta_m])[0]

    dp = r * b * (integral(lambda t: tau(t) * math.cos(t)) - integral(lambda t: sigma(t) * math.sin(t)))
    torque = r * r * b * integral(tau)
    return dp, torque


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated time to step")
    parser.add_argument("--baseline-steps", type=int, default=20)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    rover = Rover(terrain=hump())
    duty = np.full(4, 0.7)
    rover.advance(10, duty)  # compile outside the timing
    steps = int(args.seconds * RATE_HZ)
    best = math.inf
    for _ in range(3):
        rover.reset()
        start = time.perf_counter()
        rover.advance(steps, duty)
        best = min(best, time.perf_counter() - start)
    step_s = best / steps

    # Baseline: the same four wheel evaluations per step with scipy, at this state.
    truth = rover.truth()
    model = WheelModel(rover.parameters, rover.options)
    start = time.perf_counter()
    for _ in range(args.baseline_steps):
        baseline = [quad_wheel(model, float(truth.slip[i]), float(truth.load_N[i]),
                               float(truth.sinkage_kinetic_m[i])) for i in range(4)]
    baseline_step_s = (time.perf_counter() - start) / args.baseline_steps
    fast = model.evaluate(truth.slip, truth.load_N, truth.sinkage_kinetic_m)
    # DP is a small difference of large terms (zero in steady travel): compare it with
    # the thrust scale T/r.
    radius = rover.parameters.wheel.radius_m
    deviation = max(
        max(abs(bq[0] - f) / (abs(t) / radius), abs(bq[1] - t) / abs(t))
        for bq, f, t in zip(baseline, fast.drawbar_pull_N, fast.torque_Nm, strict=True)
    )

    result = {
        "steps_per_s": 1.0 / step_s,
        "us_per_step": step_s * 1e6,
        "realtime_factor_1kHz": 1.0 / (step_s * RATE_HZ),
        "speedup_vs_quad": baseline_step_s / step_s,
        "quad_us_per_step": baseline_step_s * 1e6,
        "max_relative_difference_vs_quad": deviation,
        "simulated_s": args.seconds,
        "python": platform.python_version(),
    }
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print(f"rover plant, 4 wheels, full wheel–soil model per step, {args.seconds:g} s simulated")
    print(f"  compiled step      {result['us_per_step']:8.2f} µs   "
          f"{result['steps_per_s']:10.0f} steps/s   "
          f"{result['realtime_factor_1kHz']:6.1f}× real time at 1 kHz")
    print(f"  scipy quad step    {result['quad_us_per_step']:8.0f} µs")
    print(f"  speed-up vs quad   {result['speedup_vs_quad']:8.0f}×   "
          f"(forces agree to {deviation:.1e} relative)")


if __name__ == "__main__":
    main()
