"""The settings of a discrepancy run: what is fitted, what is tested, and the evidence
thresholds that decide (each defined, with its source, in :mod:`.thresholds`; what they
decide is set out in :mod:`.workflow`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

from . import thresholds as T
from .errors import DiscrepancyError
from .parameters import FitParameter, fit_parameter


@dataclass
class Settings:
    soil_parameters: tuple[str, ...] | None = None  # None: what the channels identify
    # Soil parameter bounds that replace the library's generic ones (what is plausible for
    # the soil measured: a dry sand has next to no cohesion), name -> (lower, upper).
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    library: tuple[str, ...] | None = None  # None: every effect
    soil_mode: str = "free"  # free | prior | fixed
    noise: dict[str, float] = field(default_factory=dict)
    starts: int = 6
    max_effects: int = 2
    accept_delta_bic: float = T.ACCEPT_DELTA_BIC
    ambiguity_delta_bic: float = T.AMBIGUITY_DELTA_BIC
    strong_delta_bic: float = T.STRONG_DELTA_BIC
    same_signature_cosine: float = T.SAME_SIGNATURE_COSINE
    min_explained_fraction: float = T.MIN_EXPLAINED_FRACTION
    detection_alpha: float = T.DETECTION_ALPHA
    holdout_gain_se: float = T.HOLDOUT_GAIN_SE
    max_cross_validated: int = 3
    # Instrument effects estimated on an earlier run on the same rig (rig.json):
    # effect name -> (value, standard error); they bound the effect here.
    rig: dict[str, tuple[float, float]] = field(default_factory=dict)
    seed: int = 0
    progress: Callable[[str], None] | None = None

    def say(self, message: str) -> None:
        if self.progress is not None:
            self.progress(message)

    def soil_parameter(self, name: str) -> FitParameter:
        p = fit_parameter(name)
        if name not in self.bounds:
            return p
        lower, upper = self.bounds[name]
        if not lower < upper or (p.log and lower <= 0):
            raise DiscrepancyError(f"bounds of {name} must be {'0 < ' if p.log else ''}lower < "
                                   f"upper, not {lower:g}:{upper:g}")
        return replace(p, lower=float(lower), upper=float(upper))
