"""Steps 2–3 of the workflow: does a calibrated model miss the data, and where?

A fit is judged misfitting when any of these holds: the lack-of-fit test finds misfit
beyond the noise; cross-validation (by experiment or load, :mod:`.diagnostics`) predicts
held-out groups worse than the noise; a soil parameter is pressed against a bound of its
plausible range (other than a lower bound 0 that is a physical possibility); or the
calibrated wheel would need to sink past its axle. The residuals are then localised by
channel, slip band and load. The same judgement is made of the final model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rover_hil.wheel.effects import LIBRARY

from .calibrate import FitResult
from .dataset import Dataset
from .diagnostics import CrossValidation, Grouping, cross_validate, holdout_groups, lack_of_fit, localise
from .noise import NoiseEstimate
from .parameters import fit_parameter, get_value
from .settings import Settings

# Soil parameters for which the lower bound 0 is a physical possibility (dry sand has no
# cohesion), not the edge of plausibility.
NATURAL_ZERO = ("cohesion_Pa", "c2_m", "c1")
# Beyond this entry angle the rim above the axle would be in the soil: the contact model
# of eqs. (2)–(13) no longer describes the wheel, so a fit that needs it is implausible.
MAX_ENTRY_DEG = 89.0


def max_entry_angle_deg(fit: FitResult) -> float:
    dataset = fit.problem.dataset
    theta_f = fit.model.evaluate(dataset.slip, dataset.load_N).theta_f_rad
    return float(np.degrees(np.nanmax(theta_f))) if theta_f.size else 0.0


def _at_natural_zero(fit: FitResult, name: str) -> bool:
    if name not in NATURAL_ZERO:
        return False
    p = fit_parameter(name)
    return abs(get_value(fit.model, name) - p.lower) <= 1e-4 * (p.upper - p.lower)


def detect_misfit(fit: FitResult, cv: CrossValidation, noise: dict[str, NoiseEstimate],
                  settings: Settings) -> dict:
    lof = lack_of_fit(fit, noise)
    implausible = [n for n in fit.at_bounds if n not in LIBRARY and not _at_natural_zero(fit, n)]
    reasons = []
    if lof["p_value"] < settings.detection_alpha:
        reasons.append(f"misfit beyond the noise ({lof['test']}, p = {lof['p_value']:.2g})")
    if cv.p_value < settings.detection_alpha:
        reasons.append(f"held-out {cv.grouping.kind}s predicted worse than the noise "
                       f"(χ² = {cv.chi2:.1f} on {cv.n_values} values, p = {cv.p_value:.2g})")
    if implausible:
        reasons.append("soil parameters pressed against plausible bounds: "
                       + ", ".join(implausible))
    entry = max_entry_angle_deg(fit)
    if entry >= MAX_ENTRY_DEG:
        reasons.append(f"the calibrated wheel sinks past its axle (θf up to {entry:.0f}°)")
    return {
        "misfit": bool(reasons),
        "reasons": reasons,
        "lack_of_fit": lof,
        "cross_validation_p": cv.p_value,
        "cross_validation": cv.to_dict(),
        "parameters_at_implausible_bounds": implausible,
        "max_entry_angle_deg": entry,
    }


@dataclass
class Assessment:
    """A fit with its cross-validation, its misfit detection and its localised residuals."""

    fit: FitResult
    cv: CrossValidation
    detection: dict
    localisation: dict


def assess(fit: FitResult, cv: CrossValidation, grouping: Grouping,
           noise: dict[str, NoiseEstimate], settings: Settings) -> Assessment:
    return Assessment(fit, cv, detect_misfit(fit, cv, noise, settings), localise(fit, grouping))


def detect(dataset: Dataset, baseline: FitResult, noise: dict[str, NoiseEstimate],
           settings: Settings) -> tuple[Grouping, Assessment]:
    """The held-out groups of ``dataset``, and the baseline judged by them."""
    grouping = holdout_groups(dataset)
    settings.say(f"cross-validating the baseline by {grouping.kind} "
                 f"({len(grouping.names)} groups)")
    assessment = assess(baseline, cross_validate(baseline, grouping), grouping, noise, settings)
    if assessment.detection["misfit"]:
        settings.say("misfit detected: " + "; ".join(assessment.detection["reasons"]))
    else:
        settings.say("baseline fits within the noise")
    return grouping, assessment
