"""The discrepancy workflow: calibrate, detect, localise, name, and show the gap shrink.

1. Calibrate the baseline's soil parameters (bounded weighted least squares, several
   starts) with noise estimated from the data (:mod:`.noise`).
2. Detect misfit: lack of fit against the noise, cross-validation by experiment or load
   (:mod:`.diagnostics`), soil parameters pressed against implausible bounds.
3. Localise the residuals by channel, slip band and load.
4. Name: refit with each library effect in turn. An effect is accepted only if all of
   these hold (the evidence is kept for every candidate):
   - BIC falls by at least :attr:`Settings.accept_delta_bic` (10: "very strong" on
     Kass & Raftery's 1995 scale, J. Am. Stat. Assoc. 90:773–795);
   - its 95 % confidence interval excludes the effect's neutral value;
   - its value is not pressed against a bound of its physically plausible range;
   - it explains what is wrong, not just some of it: at least 80 % of the excess
     misfit, or enough that the lack-of-fit test no longer detects misfit (two effects
     that only together explain it are accepted as a pair, each strong given the other);
   - the cross-validated held-out χ² falls.
   Two that pass and explain the data equally well are "ambiguous", and the measurement
   that best tells them apart is proposed. "Equally well" means: their BICs lie within
   :attr:`Settings.ambiguity_delta_bic` (2, "not worth more than a bare mention"), or
   within :attr:`Settings.strong_delta_bic` (6, below "strong") while the two change the
   model's predictions in the same way (cosine of the noise-weighted prediction changes
   ≥ :attr:`Settings.same_signature_cosine`), so that what separates them is the model's
   other errors, not the effects; and their joint fit is no better than the best alone
   (two effects that add up are both kept, one per round). The search repeats for a
   second effect on top of the first.
5. Before/after: error on held-out points never used in fitting (explicit ``holdout``
   rows, or each group held out in turn), and the soil parameters' shift.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from rover_hil.wheel.effects import LIBRARY, get_effect
from rover_hil.wheel.model import WheelModel

from .calibrate import (
    SOIL_PARAMETERS,
    FitParameter,
    FitProblem,
    FitResult,
    Prior,
    calibrate,
    channel_values,
    default_soil_parameters,
    effect_parameter,
    fit_parameter,
    get_value,
)
from .dataset import CHANNEL_UNITS, CHANNELS, Dataset
from .diagnostics import (
    CrossValidation,
    Grouping,
    cross_validate,
    describe_cell,
    holdout_groups,
    lack_of_fit,
    localise,
)
from .errors import DiscrepancyError
from .noise import NoiseEstimate, difference_sigma, estimate_noise, full_length, load_groups

VERDICTS = ("named", "none", "ambiguous", "unexplained")
# Soil parameters for which the lower bound 0 is a physical possibility (dry sand has no
# cohesion), not the edge of plausibility.
NATURAL_ZERO = ("cohesion_Pa", "c2_m", "c1")
# Beyond this entry angle the rim above the axle would be in the soil: the contact model
# of eqs. (2)–(13) no longer describes the wheel, so a fit that needs it is implausible.
MAX_ENTRY_DEG = 89.0
# Resolution assumed for a channel the dataset does not measure, when proposing one.
NOMINAL_RESOLUTION = {"drawbar_pull_N": 0.2, "torque_Nm": 0.01, "sinkage_m": 0.0005}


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
    accept_delta_bic: float = 10.0
    ambiguity_delta_bic: float = 2.0
    strong_delta_bic: float = 6.0
    same_signature_cosine: float = 0.95
    min_explained_fraction: float = 0.8
    detection_alpha: float = 1e-3
    max_cross_validated: int = 3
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


@dataclass
class Candidate:
    name: str
    round: int
    fit: FitResult
    reference: FitResult
    value: float
    ci: tuple[float, float]
    delta_chi2: float
    delta_bic: float
    explained_fraction: float
    at_bound: bool
    ci_excludes_default: bool
    cv: CrossValidation | None = None
    reference_cv: CrossValidation | None = None
    remaining_misfit_p: float | None = None  # lack-of-fit p of the model with the effect
    max_entry_angle_deg: float | None = None  # largest θf the fit needs at a measured point
    accepted: bool = False
    reasons: list[str] = field(default_factory=list)
    partner: str | None = None  # accepted together with this effect, as a pair
    # A soil effect's estimate from the reference run (same soil, another wheel), which
    # this fit had to agree with.
    reference_estimate: dict | None = None

    @property
    def bic(self) -> float:
        return self.fit.bic

    @property
    def holdout_improves(self) -> bool | None:
        if self.cv is None or self.reference_cv is None:
            return None
        return self.cv.chi2 < self.reference_cv.chi2

    def explains(self, settings: Settings) -> bool:
        """Most of the excess misfit, or all that the noise lets one see: the model with
        the effect passes the lack-of-fit test (which, being a ratio of misfit to pure
        error, does not care if the noise estimate came out a little low)."""
        return (self.explained_fraction >= settings.min_explained_fraction
                or (self.remaining_misfit_p is not None
                    and self.remaining_misfit_p >= settings.detection_alpha))

    def only_partial(self, settings: Settings) -> bool:
        """Strong, plausible and significant, but explains too little on its own."""
        return (self.delta_bic >= settings.accept_delta_bic and self.ci_excludes_default
                and not self.at_bound and not self.explains(settings))

    def preliminary_reasons(self, settings: Settings) -> list[str]:
        out = []
        if self.delta_bic < settings.accept_delta_bic:
            out.append(f"BIC falls by {self.delta_bic:.1f} < {settings.accept_delta_bic:g}")
        if not self.ci_excludes_default:
            out.append("95% CI includes the neutral value")
        if self.at_bound:
            out.append("value pressed against its plausible range")
        if self.max_entry_angle_deg is not None and self.max_entry_angle_deg >= MAX_ENTRY_DEG:
            out.append(f"needs the wheel sunk past its axle (θf up to "
                       f"{self.max_entry_angle_deg:.0f}°)")
        if not self.explains(settings):
            out.append(f"explains {100 * self.explained_fraction:.0f}% of the excess misfit "
                       f"(< {100 * settings.min_explained_fraction:.0f}%) and leaves misfit "
                       f"beyond the noise (p = {self.remaining_misfit_p:.2g})")
        return out

    def to_dict(self) -> dict:
        effect = get_effect(self.name)
        return {
            "name": self.name,
            "round": self.round,
            "parameter": effect.parameter,
            "unit": effect.unit,
            "value": self.value,
            "ci": list(self.ci),
            "range": list(effect.range),
            "delta_chi2": self.delta_chi2,
            "delta_bic": self.delta_bic,
            "explained_fraction": self.explained_fraction,
            "remaining_misfit_p": self.remaining_misfit_p,
            "ci_excludes_default": self.ci_excludes_default,
            "at_bound": self.at_bound,
            "max_entry_angle_deg": self.max_entry_angle_deg,
            "holdout_chi2": None if self.cv is None else self.cv.chi2,
            "reference_holdout_chi2": (None if self.reference_cv is None
                                       else self.reference_cv.chi2),
            "holdout_rmse": None if self.cv is None else self.cv.rmse(),
            "holdout_improves": self.holdout_improves,
            "accepted": self.accepted,
            "reasons": list(self.reasons),
            "reference_estimate": self.reference_estimate,
            "accepted_with": self.partner,
        }


@dataclass
class DiscrepancyResult:
    verdict: str
    dataset: Dataset
    held_out: Dataset | None
    start_model: WheelModel
    baseline: FitResult
    baseline_cv: CrossValidation
    final: FitResult
    final_cv: CrossValidation
    accepted: list[Candidate]
    candidates: list[Candidate]
    noise: dict[str, NoiseEstimate]
    grouping: Grouping
    detection: dict
    localisation: dict
    final_localisation: dict
    final_detection: dict
    ambiguity: dict | None
    unexplained: dict | None
    settings: Settings
    timings: dict
    messages: list[str] = field(default_factory=list)

    @property
    def final_model(self) -> WheelModel:
        """The improved model, carrying its calibration (for use as a prior) and, for
        every soil effect tested and not added, what these data said about its value."""
        record = self.final.calibration_record()
        estimates = {}
        for c in sorted(self.candidates, key=lambda c: c.round):
            if c.accepted or get_effect(c.name).scope != "soil" or c.partner:
                continue
            # The joint record (soil and effect together): on the same soil, a later run
            # must agree with the combination these data pinned down, not just the effect.
            estimates[c.name] = c.fit.calibration_record()
        accepted = {n for n, _ in self.final.model.effects}
        record["effect_estimates"] = {k: v for k, v in estimates.items() if k not in accepted}
        start = self.start_model.parameters.name
        parameters = replace(
            self.final.model.parameters,
            name=start if start.startswith("calibrated") else f"calibrated from {start}",
            description=(f"soil calibrated by rover-hil discrepancy on {self.dataset.source} "
                         f"({self.dataset.n_points} points), starting from {start}; verdict "
                         f"{self.verdict}"),
        )
        return replace(self.final.model, parameters=parameters, calibration=record)

    def held_out_rmse(self, model: WheelModel) -> dict[str, float] | None:
        if self.held_out is None:
            return None
        return _rmse(model, self.held_out, self.baseline.problem.channels)

    def parameter_shifts(self) -> list[dict]:
        rows = []
        base_values = self.baseline.values()
        final_values = self.final.values()
        for name, before in base_values.items():
            if name in LIBRARY or name not in final_values:
                continue
            after = final_values[name]
            se = self.baseline.standard_error(name)
            se_after = self.final.standard_error(name)
            combined = math.hypot(se, se_after) if np.isfinite(se) and np.isfinite(se_after) \
                else math.nan
            rows.append({
                "name": name,
                "unit": fit_parameter(name).unit,
                "start": get_value(self.start_model, name),
                "baseline": before,
                "baseline_ci": list(self.baseline.confidence_interval(name)),
                "final": after,
                "final_ci": list(self.final.confidence_interval(name)),
                "shift": after - before,
                "relative_shift": (after - before) / before if before else None,
                "shift_in_sigma": ((after - before) / combined
                                   if combined and np.isfinite(combined) else None),
            })
        return rows

    def summary(self) -> dict:
        channels = self.baseline.problem.channels
        start_fit = _rmse(self.start_model, self.dataset, channels)
        start_holdout = (self.held_out_rmse(self.start_model) if self.held_out is not None
                         else start_fit)
        holdout_kind = ("rows" if self.held_out is not None
                        else f"cross-validation by {self.grouping.kind}")

        def block(fit: FitResult, cv: CrossValidation, detection: dict) -> dict:
            return {
                "effects": [{"name": n, "value": v} for n, v in fit.model.effects],
                "rmse": fit.rmse(),
                "holdout_rmse": (self.held_out_rmse(fit.model) if self.held_out is not None
                                 else cv.rmse()),
                "cv_rmse": cv.rmse(),
                "cv_holdout_chi2": cv.chi2,
                "chi2": fit.chi2,
                "dof": fit.dof,
                "reduced_chi2": fit.reduced_chi2,
                "bic": fit.bic,
                "lack_of_fit_p": detection["lack_of_fit"]["p_value"],
                "cv_p": detection["cross_validation_p"],
                "parameters": fit.parameter_table(),
                "at_bounds": list(fit.at_bounds),
            }

        return {
            "verdict": self.verdict,
            "effects": [
                {"name": c.name, "parameter": get_effect(c.name).parameter,
                 "unit": get_effect(c.name).unit, "value": c.value, "ci": list(c.ci),
                 "delta_bic": c.delta_bic}
                for c in self.accepted
            ],
            "candidates": [c.to_dict() for c in _ranked(self.candidates)],
            "start": {"name": self.start_model.parameters.name, "rmse": start_fit,
                      "holdout_rmse": start_holdout},
            "baseline": block(self.baseline, self.baseline_cv, self.detection),
            "final": block(self.final, self.final_cv, self.final_detection),
            "holdout": {"kind": holdout_kind,
                        "n_points": (self.held_out.n_points if self.held_out is not None
                                     else self.dataset.n_points),
                        "groups": [self.grouping.names[k] for k in sorted(self.grouping.names)]},
            "parameter_shifts": self.parameter_shifts(),
            "noise": [self.noise[c].to_dict(c) for c in channels],
            "detection": self.detection,
            "localisation": self.localisation["flagged"][:12],
            "final_localisation": self.final_localisation["flagged"][:12],
            "ambiguous": self.ambiguity,
            "unexplained": self.unexplained,
            "data": {"source": self.dataset.source, "n_points": self.dataset.n_points,
                     "channels": list(channels),
                     "slip_range": [float(self.dataset.slip.min()), float(self.dataset.slip.max())],
                     "load_range_N": [float(self.dataset.load_N.min()),
                                      float(self.dataset.load_N.max())]},
            "settings": {"soil_parameters": list(self.baseline.problem.names),
                         "soil_mode": self.settings.soil_mode,
                         "library": [c for c in (self.settings.library or LIBRARY)],
                         "accept_delta_bic": self.settings.accept_delta_bic,
                         "ambiguity_delta_bic": self.settings.ambiguity_delta_bic,
                         "strong_delta_bic": self.settings.strong_delta_bic,
                         "same_signature_cosine": self.settings.same_signature_cosine,
                         "min_explained_fraction": self.settings.min_explained_fraction,
                         "detection_alpha": self.settings.detection_alpha,
                         "options": asdict(self.start_model.options)},
            "messages": self.messages,
            "timings_s": self.timings,
        }


def _ranked(candidates: list[Candidate]) -> list[Candidate]:
    return sorted(candidates, key=lambda c: (c.round, not c.accepted, -c.delta_bic))


def _rmse(model: WheelModel, dataset: Dataset, channels) -> dict[str, float]:
    predicted = channel_values(model, dataset)
    out = {}
    for c in channels:
        mask = np.isfinite(dataset.channels.get(c, np.full(dataset.n_points, np.nan)))
        if mask.any():
            out[c] = float(np.sqrt(np.mean((predicted[c][mask] - dataset.channels[c][mask]) ** 2)))
    return out


def provisional_sigma(dataset: Dataset) -> dict[str, float]:
    """First weights, from successive differences of the raw measurements."""
    groups = load_groups(dataset.load_N)
    out = {}
    for c in dataset.measured_channels:
        sigma, _ = difference_sigma(dataset.channels[c], dataset.slip, groups)
        scale = float(np.nanmax(np.abs(dataset.channels[c])))
        out[c] = sigma if math.isfinite(sigma) and sigma > 1e-3 * scale else max(0.05 * scale,
                                                                                   1e-12)
    return out


def max_entry_angle_deg(fit: FitResult) -> float:
    dataset = fit.problem.dataset
    theta_f = fit.model.evaluate(dataset.slip, dataset.load_N).theta_f_rad
    return float(np.degrees(np.nanmax(theta_f))) if theta_f.size else 0.0


def _at_natural_zero(fit: FitResult, name: str) -> bool:
    if name not in NATURAL_ZERO:
        return False
    p = fit_parameter(name)
    return abs(get_value(fit.model, name) - p.lower) <= 1e-4 * (p.upper - p.lower)


def _detection(fit: FitResult, cv: CrossValidation, noise, settings: Settings) -> dict:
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


def _effect_starts(reference: FitResult, name: str) -> list[np.ndarray]:
    effect = get_effect(name)
    param = effect_parameter(name)
    lo, hi = effect.range
    neutral = effect.default
    # From the reference optimum with the effect a little way into its range, on each
    # side of neutral that the range allows; the soil is already near its optimum, so
    # one start per side finds the effect's.
    values = [neutral + 0.1 * (hi - neutral)] if hi > neutral else []
    if lo < neutral:
        values.append(neutral + 0.1 * (lo - neutral))
    return [np.append(reference.u, param.to_internal(v)) for v in values if lo <= v <= hi]


def _fit_with(reference: FitResult, names: list[str], starts=None,
              estimates: dict[str, Prior] | None = None) -> FitResult:
    """The reference refitted with effects ``names`` added. A soil effect that a run on
    the same soil (another wheel) already tested brings that run's joint prior on soil
    and effect, in place of the soil-only prior."""
    params = list(reference.problem.parameters) + [effect_parameter(n) for n in names]
    prior = reference.problem.prior
    estimates = estimates or {}
    joint = [n for n in names if n in estimates]
    if prior is not None and joint:
        prior = estimates[joint[0]]
        for n in joint[1:]:
            other = estimates[n]
            i = other.names.index(n)
            prior = prior.extended(n, other.mean[i], math.sqrt(other.covariance[i, i]))
    problem = reference.problem.with_parameters(params, prior=prior)
    if starts is None:
        effects = [get_effect(n) for n in names]
        starts = [np.append(reference.u, [
            effect_parameter(e.name).to_internal(e.default + 0.1 * (e.range[1] - e.default))
            for e in effects])]
    return calibrate(problem, starts=starts)


def _candidate(reference: FitResult, name: str, round_no: int, noise,
               estimates: dict | None = None) -> Candidate:
    fit = _fit_with(reference, [name], starts=_effect_starts(reference, name),
                    estimates=estimates)
    effect = get_effect(name)
    value = fit.values()[name]
    ci = fit.confidence_interval(name)
    delta_chi2 = reference.objective - fit.objective
    excess = reference.chi2 - reference.dof
    explained = 1.0 if delta_chi2 >= excess else max(delta_chi2, 0.0) / excess
    reference_prior = (estimates or {}).get(name)
    reference_estimate = None
    if reference_prior is not None:
        i = reference_prior.names.index(name)
        reference_estimate = (reference_prior.mean[i],
                              math.sqrt(reference_prior.covariance[i, i]))
    return Candidate(
        name=name, round=round_no, fit=fit, reference=reference, value=value, ci=ci,
        delta_chi2=delta_chi2, delta_bic=reference.bic - fit.bic,
        explained_fraction=explained, at_bound=name in fit.at_bounds,
        ci_excludes_default=not (ci[0] <= effect.default <= ci[1]),
        reference_estimate=None if reference_estimate is None else {
            "value": effect_parameter(name).from_internal(reference_estimate[0]),
            "se": reference_estimate[1]},
        remaining_misfit_p=lack_of_fit(fit, noise)["p_value"],
        max_entry_angle_deg=max_entry_angle_deg(fit),
    )


def _best_pair(current: FitResult, current_cv: CrossValidation, tried: list[Candidate],
               round_no: int, estimates: dict, grouping: Grouping, noise,
               settings: Settings,
               must_beat: float = math.inf) -> tuple[Candidate, Candidate] | None:
    """Two effects that together explain what neither explains alone: each must be
    strong given the other, both plausible, the pair must explain enough and predict
    held-out points better."""
    partial = [c for c in tried if c.delta_bic >= settings.accept_delta_bic
               and c.ci_excludes_default and not c.at_bound][:3]
    excess = current.chi2 - current.dof
    best = None
    for i, a in enumerate(partial):
        for b in partial[i + 1:]:
            joint = _fit_with(current, [a.name, b.name],
                              starts=[np.append(a.fit.u, b.fit.u[-1])], estimates=estimates)
            delta = current.objective - joint.objective
            explained = 1.0 if delta >= excess else max(delta, 0.0) / excess
            members = []
            remaining_p = lack_of_fit(joint, noise)["p_value"]
            for member, other in ((a, b), (b, a)):
                effect = get_effect(member.name)
                ci = joint.confidence_interval(member.name)
                members.append(Candidate(
                    name=member.name, round=round_no, fit=joint, reference=current,
                    value=joint.values()[member.name], ci=ci,
                    delta_chi2=other.fit.objective - joint.objective,
                    delta_bic=other.fit.bic - joint.bic, explained_fraction=explained,
                    at_bound=member.name in joint.at_bounds,
                    ci_excludes_default=not (ci[0] <= effect.default <= ci[1]),
                    partner=other.name, reference_estimate=member.reference_estimate,
                    remaining_misfit_p=remaining_p,
                    max_entry_angle_deg=max_entry_angle_deg(joint),
                ))
            if all(not m.preliminary_reasons(settings) for m in members) and (
                    joint.bic < must_beat) and (best is None or joint.bic < best[0].fit.bic):
                best = tuple(members)
    if best is None:
        return None
    cv = cross_validate(best[0].fit, grouping)
    for m in best:
        m.cv, m.reference_cv = cv, current_cv
    if not best[0].holdout_improves:
        return None
    return best


def _ambiguity(current: FitResult, passing: list[Candidate], round_no: int, estimates: dict,
               dataset: Dataset, settings: Settings) -> dict | None:
    """The best two passing candidates, if they explain the data equally well and do not
    add up; with the measurement that would tell them apart."""
    if len(passing) < 2:
        return None
    best, rival = passing[0], passing[1]
    gap = rival.bic - best.bic
    cosine = signature_cosine(current, best.fit, rival.fit)
    if not (gap < settings.ambiguity_delta_bic
            or (gap < settings.strong_delta_bic and cosine >= settings.same_signature_cosine)):
        return None
    joint = _fit_with(current, [best.name, rival.name],
                      starts=[np.append(best.fit.u, rival.fit.u[-1])], estimates=estimates)
    if best.bic - joint.bic >= settings.accept_delta_bic:
        return None  # they add up: the next round takes the second
    best.reasons.append(f"ambiguous with {rival.name}")
    rival.reasons.append(f"ambiguous with {best.name}")
    return {
        "round": round_no,
        "between": [best.name, rival.name],
        "delta_bic_between": gap,
        "signature_cosine": cosine,
        "joint_delta_bic": best.bic - joint.bic,
        "proposal": propose_measurement(best.fit, rival.fit, dataset, current.problem.sigma),
    }


def _refine(reference: FitResult, candidates: list[Candidate]) -> FitResult | None:
    """A candidate whose effect came back near neutral yet fits better shows that the
    reference calibration missed its optimum; refit the reference from there."""
    best = None
    for c in candidates:
        if c.ci_excludes_default or c.fit.objective >= reference.objective - 1.0:
            continue
        start = c.fit.u[:-1]
        refit = calibrate(reference.problem, starts=[start])
        if refit.objective < reference.objective - 0.5 and (best is None
                                                            or refit.objective < best.objective):
            best = refit
    return best


def signature_cosine(reference: FitResult, a: FitResult, b: FitResult) -> float:
    """How alike two refits change the reference's predictions on the measured points
    (noise-weighted): 1 means the data see the same change, whatever its name."""
    base = np.concatenate(list(reference.residuals(weighted=True).values()))
    da = np.concatenate(list(a.residuals(weighted=True).values())) - base
    db = np.concatenate(list(b.residuals(weighted=True).values())) - base
    norm = float(np.linalg.norm(da) * np.linalg.norm(db))
    return float(da @ db / norm) if norm > 0 else 0.0


def propose_measurement(a: FitResult, b: FitResult, dataset: Dataset,
                        sigma: dict[str, float]) -> dict:
    """Where the two fitted models disagree most, in units of the channel's noise."""
    slip_lo = max(-1.0, float(dataset.slip.min()) - 0.2)
    slips = np.round(np.arange(slip_lo, 1.0 + 1e-9, 0.05), 3)
    load_lo, load_hi = float(dataset.load_N.min()), float(dataset.load_N.max())
    loads = np.unique(np.round(np.linspace(0.7 * load_lo, 1.3 * load_hi, 7), 2))
    s_grid, w_grid = np.meshgrid(slips, loads, indexing="ij")
    pa = a.model.evaluate(s_grid, w_grid)
    pb = b.model.evaluate(s_grid, w_grid)
    values_a = {"drawbar_pull_N": pa.drawbar_pull_N, "torque_Nm": pa.torque_Nm,
                "sinkage_m": pa.sinkage_m}
    values_b = {"drawbar_pull_N": pb.drawbar_pull_N, "torque_Nm": pb.torque_Nm,
                "sinkage_m": pb.sinkage_m}
    in_range = ((s_grid >= dataset.slip.min() - 1e-9) & (s_grid <= dataset.slip.max() + 1e-9)
                & (w_grid >= load_lo - 1e-9) & (w_grid <= load_hi + 1e-9))
    options = []
    for c in CHANNELS:
        scale = sigma.get(c, NOMINAL_RESOLUTION[c])
        score = np.abs(values_a[c] - values_b[c]) / scale
        score = np.where(np.isfinite(score), score, 0.0)
        for restrict in (True, False):
            masked = np.where(in_range, score, -1.0) if restrict else score
            i, j = np.unravel_index(int(np.argmax(masked)), masked.shape)
            options.append({
                "channel": c, "measured_already": c in sigma,
                "within_measured_range": bool(in_range[i, j]),
                "slip": float(s_grid[i, j]), "load_N": float(w_grid[i, j]),
                "predictions": {"a": float(values_a[c][i, j]), "b": float(values_b[c][i, j])},
                "separation_sigma": float(score[i, j]),
                "sigma": scale,
            })
    options.sort(key=lambda o: -o["separation_sigma"])
    return {"best": options[0], "options": options[:4]}


def run_discrepancy(dataset: Dataset, start_model: WheelModel,
                    held_out: Dataset | None = None,
                    settings: Settings | None = None) -> DiscrepancyResult:
    settings = settings or Settings()
    timings = {}
    t_start = time.perf_counter()
    channels = dataset.measured_channels
    if dataset.n_points < 3:
        raise DiscrepancyError(f"{dataset.source}: {dataset.n_points} points are too few to "
                               "calibrate a model (need at least 3)")
    library = tuple(settings.library) if settings.library is not None else tuple(LIBRARY)
    for name in library:
        get_effect(name)
    if settings.soil_mode not in ("free", "prior", "fixed"):
        raise DiscrepancyError(f"soil mode {settings.soil_mode!r}: choose free, prior or fixed")
    soil = (() if settings.soil_mode == "fixed"
            else tuple(settings.soil_parameters or default_soil_parameters(channels)))
    existing = [n for n, _ in start_model.effects]
    unknown = sorted(set(settings.bounds) - set(SOIL_PARAMETERS))
    if unknown:
        raise DiscrepancyError(f"bounds for unknown soil parameters {unknown}; known: "
                               f"{', '.join(SOIL_PARAMETERS)}")
    free = [settings.soil_parameter(n) for n in soil] + [effect_parameter(n) for n in existing]
    prior = None
    if settings.soil_mode == "prior":
        prior = Prior.from_calibration(start_model.calibration)
        if prior is None:
            raise DiscrepancyError(
                "soil mode 'prior' needs a starting model.json that carries a calibration "
                "(the model.json of an earlier discrepancy run)")
    messages = []
    if "sinkage_m" not in channels and settings.soil_mode != "fixed" and not (
            {"bekker_modulus_N_m_n2", "n"} & set(soil)):
        messages.append(
            "no sinkage channel: the pressure–sinkage law (bekker_modulus_N_m_n2, n) is kept "
            "at the starting set's values, since drawbar pull alone cannot identify it; if "
            "it is wrong, sinkage-dependent effects (bulldozing, slip_sinkage) also stand for "
            "that error")
    # Soil effects the reference run (same soil, another wheel) tested and did not add:
    # a fit here must agree with what that wheel saw.
    estimates: dict[str, Prior] = {}
    if prior is not None:
        for name, record in (start_model.calibration or {}).get("effect_estimates", {}).items():
            joint = Prior.from_calibration(record) if isinstance(record, dict) else None
            if (joint is not None and name in LIBRARY and get_effect(name).scope == "soil"
                    and name in joint.names):
                estimates[name] = joint

    def candidates_for(model_effects) -> list[str]:
        out = []
        for name in library:
            effect = get_effect(name)
            if name in model_effects:
                continue
            if not set(effect.channels) & set(channels):
                continue
            if set(effect.conflicts_with) & set(soil):
                continue
            out.append(name)
        return out

    # 1. Calibrate.
    settings.say(f"calibrating {len(free)} parameters on {dataset.n_points} points "
                 f"({', '.join(channels)}), {settings.starts} starts")
    sigma0 = {**provisional_sigma(dataset), **settings.noise}
    problem = FitProblem(dataset, start_model, tuple(free), sigma0, prior)
    first = calibrate(problem, starts=settings.starts, seed=settings.seed)
    residuals = {c: full_length(dataset, c, r) for c, r in first.residuals().items()}
    noise = estimate_noise(dataset, residuals, settings.noise)
    problem = FitProblem(dataset, start_model, tuple(free), {c: n.sigma for c, n in noise.items()},
                         prior)
    baseline = calibrate(problem, starts=[first.u])
    timings["calibrate"] = time.perf_counter() - t_start
    settings.say("noise: " + ", ".join(f"{c} σ = {n.sigma:.3g} {CHANNEL_UNITS[c]} ({n.method})"
                                       for c, n in noise.items()))

    # 2–3. Detect, localise.
    t0 = time.perf_counter()
    grouping = holdout_groups(dataset)
    settings.say(f"cross-validating the baseline by {grouping.kind} "
                 f"({len(grouping.names)} groups)")
    baseline_cv = cross_validate(baseline, grouping)
    detection = _detection(baseline, baseline_cv, noise, settings)
    local = localise(baseline, grouping)
    timings["detect"] = time.perf_counter() - t0
    if detection["misfit"]:
        settings.say("misfit detected: " + "; ".join(detection["reasons"]))
    else:
        settings.say("baseline fits within the noise")

    # 4. Name.
    t0 = time.perf_counter()
    current, current_cv = baseline, baseline_cv
    accepted: list[Candidate] = []
    all_candidates: list[Candidate] = []
    ambiguity = None
    refinements = 0
    round_no = 1
    first_round: list[Candidate] = []
    while round_no <= settings.max_effects:
        names = candidates_for({n for n, _ in current.model.effects})
        if not names:
            break
        settings.say(f"round {round_no}: testing {len(names)} effects: {', '.join(names)}")
        tried = [_candidate(current, n, round_no, noise, estimates) for n in names]
        refined = _refine(current, tried) if refinements < 2 else None
        if refined is not None:
            refinements += 1
            settings.say(f"a better optimum of the current model was found (χ² "
                         f"{current.chi2:.1f} → {refined.chi2:.1f}); testing again")
            messages.append("the calibration was refined from a candidate fit that came back "
                            "near neutral")
            current = refined
            current_cv = cross_validate(current, grouping)
            if round_no == 1:
                baseline, baseline_cv = current, current_cv
                detection = _detection(baseline, baseline_cv, noise, settings)
                local = localise(baseline, grouping)
            continue
        tried.sort(key=lambda c: -c.delta_bic)
        for c in tried:
            c.reasons = c.preliminary_reasons(settings)
        preliminary = [c for c in tried if not c.reasons]
        for c in preliminary[: settings.max_cross_validated]:
            settings.say(f"  cross-validating {c.name} (ΔBIC {c.delta_bic:.1f})")
            c.cv = cross_validate(c.fit, grouping)
            c.reference_cv = current_cv
            if not c.holdout_improves:
                c.reasons.append(f"held-out χ² does not fall ({current_cv.chi2:.1f} → "
                                 f"{c.cv.chi2:.1f})")
        for c in preliminary[settings.max_cross_validated:]:
            c.reasons.append("not cross-validated: a stronger candidate passed")
        passing = [c for c in preliminary if not c.reasons]
        all_candidates.extend(tried)
        for c in tried:
            settings.say(f"  {c.name:22s} ΔBIC {c.delta_bic:9.1f}  value {c.value:.4g}  "
                         + ("passes" if not c.reasons else "; ".join(c.reasons)))
        if round_no == 1:
            first_round = tried
        # Two effects at once, when none explains the misfit alone.
        pair = None
        if not passing and len(accepted) + 2 <= settings.max_effects:
            pair = _best_pair(current, current_cv, tried, round_no, estimates, grouping,
                              noise, settings)
        if pair is not None:
            for c in pair:
                c.accepted = True
                accepted.append(c)
                all_candidates.append(c)
            settings.say(f"accepted together: {pair[0].name} = {pair[0].value:.4g}, "
                         f"{pair[1].name} = {pair[1].value:.4g} (each strong given the "
                         "other, and together they explain what one alone does not)")
            current, current_cv = pair[0].fit, pair[0].cv
            round_no += 2
            continue
        if not passing:
            break
        best = passing[0]
        ambiguity = _ambiguity(current, passing, round_no, estimates, dataset, settings)
        if ambiguity is not None:
            settings.say(f"ambiguous: {' and '.join(ambiguity['between'])} explain the data "
                         "equally well")
            break
        best.accepted = True
        accepted.append(best)
        settings.say(f"accepted {best.name} = {best.value:.4g} "
                     f"[{best.ci[0]:.4g}, {best.ci[1]:.4g}] {get_effect(best.name).unit}")
        current, current_cv = best.fit, best.cv
        round_no += 1
    # One of two hidden effects can be stood in for by a third that the first round
    # prefers, leaving misfit behind; the best pair of the first round's strong
    # candidates then replaces what the rounds chose when it is better by very strong
    # evidence.
    if (first_round and ambiguity is None and settings.max_effects >= 2
            and lack_of_fit(current, noise)["p_value"] < settings.detection_alpha):
        pair = _best_pair(baseline, baseline_cv, first_round, 1, estimates, grouping, noise,
                          settings, must_beat=current.bic - settings.accept_delta_bic)
        if pair is not None and {c.name for c in pair} != {c.name for c in accepted}:
            settings.say(f"replaced by the pair {pair[0].name} + {pair[1].name}: better by "
                         f"ΔBIC {current.bic - pair[0].fit.bic:.1f}")
            for c in accepted:
                c.accepted = False
                c.reasons.append(f"replaced by the pair {pair[0].name} + {pair[1].name}")
            for c in pair:
                c.accepted = True
                all_candidates.append(c)
            accepted = list(pair)
            current, current_cv = pair[0].fit, pair[0].cv
    timings["name"] = time.perf_counter() - t0

    final, final_cv = current, current_cv
    final_detection = _detection(final, final_cv, noise, settings)
    final_local = localise(final, grouping)
    if accepted:
        verdict = "named"
    elif ambiguity is not None:
        verdict = "ambiguous"
    elif detection["misfit"]:
        verdict = "unexplained"
    else:
        verdict = "none"
    unexplained = None
    if verdict == "unexplained" or (verdict == "named" and final_detection["misfit"]):
        best_rejected = next((c for c in sorted(all_candidates, key=lambda c: -c.delta_bic)
                              if not c.accepted), None)
        unexplained = {
            "remaining_after": [c.name for c in accepted],
            "reasons": final_detection["reasons"],
            "where": [describe_cell(cell, CHANNEL_UNITS[cell["channel"]])
                      for cell in final_local["flagged"][:6]],
            "closest_candidate": None if best_rejected is None else {
                "name": best_rejected.name, "delta_bic": best_rejected.delta_bic,
                "why_not": best_rejected.reasons},
        }
    timings["total"] = time.perf_counter() - t_start
    return DiscrepancyResult(
        verdict=verdict, dataset=dataset, held_out=held_out, start_model=start_model,
        baseline=baseline, baseline_cv=baseline_cv, final=final, final_cv=final_cv,
        accepted=accepted, candidates=all_candidates, noise=noise, grouping=grouping,
        detection=detection, localisation=local, final_localisation=final_local,
        final_detection=final_detection, ambiguity=ambiguity, unexplained=unexplained,
        settings=settings, timings=timings, messages=messages,
    )
