"""Synthetic single-wheel test-bed data with effects hidden in it, for the self-test.

The "true" soil differs from the paper's dry sand that the workflow starts from, so that
calibration has work to do; the design is a typical test-bed campaign: braking and driving
slips, three loads, two replicates, drawbar pull, torque and sinkage measured, Gaussian
noise of a plausible size (:data:`NOMINAL_NOISE`).
"""

from __future__ import annotations

import numpy as np

from rover_hil.wheel.model import WheelModel

from .dataset import Dataset, from_arrays
from .parameters import set_values

TRUE_SOIL = {
    "friction_angle_deg": 31.0,
    "shear_deformation_m": 0.015,
    "cohesion_Pa": 200.0,
    "c2_m": 0.03,
    "bekker_modulus_N_m_n2": 1.6e6,
    "n": 1.25,
}
NOMINAL_NOISE = {"drawbar_pull_N": 0.3, "torque_Nm": 0.015, "sinkage_m": 0.0005}
SLIPS = (-0.4, -0.2, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
LOADS_N = (20.0, 30.0, 40.0)
REPLICATES = 2


def true_model(hidden: dict[str, float] | None = None,
               start: WheelModel | None = None) -> WheelModel:
    model = set_values(start or WheelModel(), TRUE_SOIL)
    for name, value in (hidden or {}).items():
        model = model.with_effect(name, value)
    return model


def design(slips=SLIPS, loads=LOADS_N, replicates: int = REPLICATES):
    slip, load = np.meshgrid(np.asarray(slips, float), np.asarray(loads, float))
    return np.tile(slip.ravel(), replicates), np.tile(load.ravel(), replicates)


def make_dataset(hidden: dict[str, float] | None = None, seed: int = 0,
                 noise: dict[str, float] | None = None, model: WheelModel | None = None,
                 slips=SLIPS, loads=LOADS_N, replicates: int = REPLICATES,
                 channels=("drawbar_pull_N", "torque_Nm", "sinkage_m"),
                 distortion=None) -> Dataset:
    """Noisy measurements of ``model`` (default: :func:`true_model` with ``hidden``).

    ``distortion(slip, load_N, values) -> values`` may alter the clean channel values
    before noise is added, to hide an effect that is not in the library."""
    noise = NOMINAL_NOISE if noise is None else noise
    model = model or true_model(hidden)
    slip, load = design(slips, loads, replicates)
    result = model.evaluate(slip, load)
    clean = {"drawbar_pull_N": result.drawbar_pull_N, "torque_Nm": result.torque_Nm,
             "sinkage_m": result.sinkage_m}
    if distortion is not None:
        clean = distortion(slip, load, dict(clean))
    rng = np.random.default_rng(seed)
    measured = {c: clean[c] + rng.normal(0.0, noise[c], slip.size) for c in channels}
    label = ",".join(f"{k}={v:g}" for k, v in (hidden or {}).items()) or "no effect"
    return from_arrays(slip, load, source=f"synthetic ({label}, seed {seed})", **measured)
