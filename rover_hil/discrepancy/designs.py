"""The self-test's data designs: how a campaign was measured, not what the soil hides.

The workflow was developed on :data:`FRIENDLY` (the paper's wheel, three channels, three
loads, two replicates, Gaussian noise of a fixed size). The others each change one thing a
real campaign changes (:data:`DESIGNS`):

- ``one-replicate``: every slip and load measured once, so the noise comes from
  successive differences, not from pure error;
- ``no-torque``: drawbar pull and sinkage only (the torque offset is then invisible);
- ``irregular-loads``: 40 points at slips and loads drawn at random (a test bed that sets
  the load only roughly), no replicates;
- ``small-12``, ``small-24``: 12 and 24 points, one replicate;
- ``slip-noise``: noise that grows with slip, σ·(1 + 2|s|), while the workflow assumes one
  σ per channel;
- ``other-wheel``: a wider, larger wheel (r = 0.13 m, b = 0.16 m) on a cohesive loam,
  heavier loads, starting from the paper's soil on that wheel;
- ``transfer``: the soil calibrated on a first run (``one-replicate``), then carried (soil
  mode ``prior``, with the first run's model and its effects) to a second run on the same
  soil and rig at other loads (25, 35, 45 N), measured once. A wheel effect (``grouser``)
  is hidden in the second run only, the case of a smooth wheel calibrated first and a
  grousered one tested next: the first run is clean. A soil or instrument effect belongs
  to the soil or the rig, so it is hidden in both runs (the first run may name it and carry
  it); the answer judged is the chain's, the effects of the second run's final model.

Each design hides every library effect at one strength (:data:`STRENGTHS`, or the
design's own); whether the data can show it is measured, not assumed (:mod:`.selftest`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from rover_hil.wheel.effects import get_effect
from rover_hil.wheel.model import WheelModel
from rover_hil.wheel.parameters import PAPER_DRY_SAND, WheelGeometry

from .dataset import Dataset
from .synthetic import (
    ALL_CHANNELS,
    LOADS_N,
    NOMINAL_NOISE,
    SLIPS,
    TRUE_SOIL,
    NoiseShape,
    design,
    make_dataset,
    true_model,
)

# One strength per effect: a strength a campaign like the friendly one sees clearly.
STRENGTHS = {
    "grouser": 0.01,
    "slip_sinkage": 0.3,
    "bulldozing": 1e5,
    "exit_angle": 0.2,
    "dp_sensor_offset": 1.5,
    "sinkage_sensor_offset": 0.003,
    "torque_sensor_offset": 0.06,
}
# Two hidden at once, on the friendly design only.
PAIRS = (
    {"grouser": 0.01, "dp_sensor_offset": 1.0},
    {"slip_sinkage": 0.2, "torque_sensor_offset": 0.05},
    {"bulldozing": 1e5, "sinkage_sensor_offset": 0.003},
)

LOAM = {
    "friction_angle_deg": 24.0,
    "shear_deformation_m": 0.025,
    "cohesion_Pa": 1500.0,
    "c2_m": 0.02,
    "bekker_modulus_N_m_n2": 6e5,
    "n": 0.95,
}
LOAM_NOISE = {"drawbar_pull_N": 0.6, "torque_Nm": 0.04, "sinkage_m": 0.0008}
BIG_WHEEL = replace(PAPER_DRY_SAND, name="paper-dry-sand on a 0.13 m wheel",
                    wheel=WheelGeometry(radius_m=0.13, width_m=0.16))


def _slip_growth(slip: np.ndarray) -> np.ndarray:
    return 1.0 + 2.0 * np.abs(slip)


@dataclass(frozen=True)
class Design:
    name: str
    description: str
    slips: tuple[float, ...] = SLIPS
    loads_N: tuple[float, ...] = LOADS_N
    replicates: int = 2
    # Points drawn at random instead of a grid: (count, slip range, load range).
    random_points: tuple[int, tuple[float, float], tuple[float, float]] | None = None
    channels: tuple[str, ...] = ALL_CHANNELS
    noise: dict[str, float] = field(default_factory=lambda: dict(NOMINAL_NOISE))
    noise_shape: NoiseShape | None = None
    start: WheelModel = field(default_factory=WheelModel)
    soil: dict[str, float] = field(default_factory=lambda: dict(TRUE_SOIL))
    strengths: dict[str, float] = field(default_factory=lambda: dict(STRENGTHS))
    pairs: tuple[dict[str, float], ...] = ()
    # The soil is first calibrated on a clean run of this design, then carried.
    reference: Design | None = None

    def points(self, seed: int) -> tuple[np.ndarray, np.ndarray]:
        if self.random_points is None:
            return design(self.slips, self.loads_N, self.replicates)
        count, (s_lo, s_hi), (l_lo, l_hi) = self.random_points
        # Drawn apart from the noise, so that the same seed gives the same points for
        # every hidden effect.
        rng = np.random.default_rng([7919, seed])
        return (np.round(rng.uniform(s_lo, s_hi, count), 3),
                np.round(rng.uniform(l_lo, l_hi, count), 2))

    def truth(self, hidden: dict[str, float] | None = None) -> WheelModel:
        return true_model(hidden, start=self.start, soil=self.soil)

    def dataset(self, hidden: dict[str, float] | None = None, seed: int = 0,
                noiseless: bool = False) -> Dataset:
        noise = {c: 0.0 for c in self.noise} if noiseless else self.noise
        return make_dataset(hidden, seed=seed, noise=noise, model=self.truth(hidden),
                            channels=self.channels, points=self.points(seed),
                            noise_shape=self.noise_shape)

    def sigma(self, seed: int = 0) -> dict[str, np.ndarray]:
        """The true σ of every point, per measured channel."""
        slip, _ = self.points(seed)
        factor = np.ones_like(slip) if self.noise_shape is None else self.noise_shape(slip)
        return {c: self.noise[c] * factor for c in self.channels}

    def carried(self, hidden: dict[str, float]) -> dict[str, float]:
        """Of ``hidden``, what the reference run (same soil, same rig) also has: every
        effect but the wheel's."""
        return {n: v for n, v in hidden.items() if get_effect(n).scope != "wheel"}

    def hidden_cases(self) -> list[dict[str, float]]:
        """Every library effect alone at its strength, then the design's pairs."""
        return [{name: value} for name, value in self.strengths.items()] + list(self.pairs)


FRIENDLY = Design("friendly", "the paper's wheel, 3 channels, 3 loads, 2 replicates, 72 points",
                  pairs=PAIRS)
ONE_REPLICATE = Design("one-replicate", "as friendly, each point measured once (36 points)",
                       replicates=1)
DESIGNS: dict[str, Design] = {d.name: d for d in (
    FRIENDLY,
    ONE_REPLICATE,
    Design("no-torque", "as friendly, drawbar pull and sinkage only",
           channels=("drawbar_pull_N", "sinkage_m")),
    Design("irregular-loads", "40 points at random slips in [-0.4, 0.9] and loads in "
           "[15, 45] N, no replicates", random_points=(40, (-0.4, 0.9), (15.0, 45.0))),
    Design("small-12", "6 slips × 2 loads, once (12 points)",
           slips=(-0.2, 0.1, 0.3, 0.5, 0.7, 0.9), loads_N=(20.0, 40.0), replicates=1),
    Design("small-24", "8 slips × 3 loads, once (24 points)",
           slips=(-0.3, 0.0, 0.1, 0.2, 0.4, 0.6, 0.75, 0.9), replicates=1),
    Design("slip-noise", "as friendly, noise σ·(1 + 2|s|) growing with slip",
           noise_shape=_slip_growth),
    Design("other-wheel", "r = 0.13 m, b = 0.16 m wheel on a cohesive loam, loads 60–120 N, "
           "2 replicates", loads_N=(60.0, 90.0, 120.0), noise=dict(LOAM_NOISE),
           start=WheelModel(parameters=BIG_WHEEL), soil=dict(LOAM)),
    Design("transfer", "soil calibrated on a one-replicate run (clean, or with the soil's or "
           "rig's effect), carried as prior to a second run at loads 25, 35, 45 N measured "
           "once (36 points)", loads_N=(25.0, 35.0, 45.0), replicates=1,
           reference=ONE_REPLICATE),
)}
