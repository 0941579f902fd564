"""Synthetic single-wheel test-bed data with effects hidden in it, for the self-test.

The "true" soil differs from the paper's dry sand that the workflow starts from, so that
calibration has work to do; the default design is a typical test-bed campaign: braking
and driving slips, three loads, two replicates, drawbar pull, torque and sinkage
measured, Gaussian noise of a plausible size (:data:`NOMINAL_NOISE`). The self-test's
other designs (:mod:`.designs`) pass their own points, channels, wheel, soil and noise.
"""

from __future__ import annotations

from collections.abc import Callable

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
ALL_CHANNELS = ("drawbar_pull_N", "torque_Nm", "sinkage_m")

# σ of a point as a multiple of the channel's nominal σ, from its slip.
NoiseShape = Callable[[np.ndarray], np.ndarray]


def true_model(hidden: dict[str, float] | None = None, start: WheelModel | None = None,
               soil: dict[str, float] | None = None) -> WheelModel:
    """``start`` (default: the paper's wheel and soil) with the true ``soil`` (default
    :data:`TRUE_SOIL`) and the ``hidden`` effects."""
    model = set_values(start or WheelModel(), TRUE_SOIL if soil is None else soil)
    for name, value in (hidden or {}).items():
        model = model.with_effect(name, value)
    return model


def design(slips=SLIPS, loads=LOADS_N, replicates: int = REPLICATES):
    """Every slip at every load, ``replicates`` times: (slip, load_N) arrays."""
    slip, load = np.meshgrid(np.asarray(slips, float), np.asarray(loads, float))
    return np.tile(slip.ravel(), replicates), np.tile(load.ravel(), replicates)


def clean_channels(model: WheelModel, slip: np.ndarray, load_N: np.ndarray) -> dict:
    result = model.evaluate(slip, load_N)
    return {"drawbar_pull_N": result.drawbar_pull_N, "torque_Nm": result.torque_Nm,
            "sinkage_m": result.sinkage_m}


def point_sigma(noise: dict[str, float], slip: np.ndarray,
                shape: NoiseShape | None = None) -> dict[str, np.ndarray]:
    """σ of every point per channel: the channel's σ times ``shape(slip)``."""
    factor = np.ones_like(slip) if shape is None else np.asarray(shape(slip), float)
    return {c: s * factor for c, s in noise.items()}


def make_dataset(hidden: dict[str, float] | None = None, seed: int = 0,
                 noise: dict[str, float] | None = None, model: WheelModel | None = None,
                 slips=SLIPS, loads=LOADS_N, replicates: int = REPLICATES,
                 channels=ALL_CHANNELS, distortion=None,
                 points: tuple[np.ndarray, np.ndarray] | None = None,
                 noise_shape: NoiseShape | None = None) -> Dataset:
    """Noisy measurements of ``model`` (default: :func:`true_model` with ``hidden``).

    The points are every slip at every load (``replicates`` times), or ``points`` =
    (slip, load_N) as given. Each channel's noise is Gaussian with σ = ``noise[c]``
    (default :data:`NOMINAL_NOISE`) times ``noise_shape(slip)`` when given.
    ``distortion(slip, load_N, values) -> values`` may alter the clean channel values
    before noise is added, to hide an effect that is not in the library."""
    noise = NOMINAL_NOISE if noise is None else noise
    model = model or true_model(hidden)
    if points is None:
        slip, load = design(slips, loads, replicates)
    else:
        slip, load = (np.asarray(a, float) for a in points)
    clean = clean_channels(model, slip, load)
    if distortion is not None:
        clean = distortion(slip, load, dict(clean))
    sigma = point_sigma(noise, slip, noise_shape)
    rng = np.random.default_rng(seed)
    measured = {c: clean[c] + rng.normal(0.0, 1.0, slip.size) * sigma[c] for c in channels}
    label = ",".join(f"{k}={v:g}" for k, v in (hidden or {}).items()) or "no effect"
    return from_arrays(slip, load, source=f"synthetic ({label}, seed {seed})", **measured)
