"""The candidates of the run-log workflow: each rover effect fitted, and judged by the
acceptance rules of `rover_hil.discrepancy.runs.workflow` (its docstring states them).

`refine` takes one tuple, so that the workflow can map it over the candidates in worker
processes; `judge_all` hands the replays it needs to the workflow's mapper."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from rover_hil.wheel.model import WheelModel

from .fit import (
    ACCEL_OFFSET_BOUND_M_S2,
    RunData,
    RunFit,
    completed,
    completion_job,
    effect_params,
    effective_count,
    fit,
    jacobian_jobs,
    offsets,
    predict,
    predict_job,
    residuals,
    take_jacobian,
    weighted,
)

MIN_HELD_OUT = 20  # held-out samples a gain is judged on
REFINE_EVALUATIONS = 5  # DFO-LS iterations of a screened candidate with the soil


@dataclass
class RunCandidate:
    name: str
    fit: RunFit
    delta_bic: float
    explained: float
    lack_of_fit_p: float
    values: list[float]
    ci: list[tuple[float, float]]
    holdout_gain: dict
    reasons: list[str] = field(default_factory=list)

    @property
    def accepted(self) -> bool:
        return not self.reasons

    def to_dict(self) -> dict:
        params = effect_params(self.name)
        return {"name": self.name, "parameters": [p.name.split(".", 1)[1] for p in params],
                "units": [p.unit for p in params], "values": self.values,
                "ci": [list(c) for c in self.ci], "delta_bic": self.delta_bic,
                "explained_fraction": self.explained, "lack_of_fit_p": self.lack_of_fit_p,
                "holdout_gain": self.holdout_gain,
                "accepted": self.accepted, "reasons": self.reasons}


def lack_of_fit(data: RunData, result: RunFit) -> tuple[float, float]:
    n = effective_count(data, result.raw)
    dof = max(1.0, n - len(result.params))
    return float(chi2_distribution.sf(result.chi2, dof)), dof


def bic(data: RunData, result: RunFit) -> float:
    return result.chi2 + len(result.params) * math.log(max(2.0, effective_count(data, result.raw)))


def held_out_gain(data: RunData, base_raw: dict, final_raw: dict, se_factor: float) -> dict:
    """Paired held-out gain: Σ (baseline residual² − final residual²)/σ² over the held-out
    samples of every channel, and its standard error from the measurement noise. Both
    models predict the same measurement, so with b = m_b + e and f = m_f + e the gain of a
    sample is (m_b² − m_f² + 2·(b − f)·e)/σ²: its noise part has variance 4·(b − f)²/σ²,
    known from the two predictions alone, and samples count by their effective number
    (the noise's correlation). The gain passes when it exceeds ``se_factor`` of those
    standard errors."""
    gain = variance = 0.0
    n = 0
    for c in data.channels():
        b, f = base_raw[c], final_raw[c]
        ok = np.isfinite(b) & np.isfinite(f)
        s2 = data.sigma[c] ** 2
        gain += float(np.sum(b[ok] ** 2 - f[ok] ** 2)) / s2 * data.share[c]
        variance += 4.0 * float(np.sum((b[ok] - f[ok]) ** 2)) / s2 * data.share[c]
        n += int(ok.sum())
    if n < MIN_HELD_OUT:
        return {"chi2_gain": math.nan, "se": math.nan, "n": n, "passes": False}
    se = math.sqrt(variance)
    return {"chi2_gain": gain, "se": se, "n": n, "passes": bool(gain > 0 and gain > se_factor * se)}


def held_out_job(data: RunData, held_out: RunData | None, fitted: RunFit, model: WheelModel):
    """The replay `take_held_out` needs for ``fitted`` (a `predict_job` tuple), or None:
    the fitted logs over their whole length, or the held-out logs."""
    if fitted.held_raw is not None:
        return None
    if held_out is None:
        return completion_job(data, model, fitted)
    return (held_out, model, fitted.params, fitted.values, True)


def take_held_out(data: RunData, held_out: RunData | None, fitted: RunFit, model: WheelModel,
                  predicted=None) -> dict:
    """Residuals on the held-out samples from `held_out_job`'s replay (replayed here if
    not given): the rest of each fitted log's replay (``fitted`` completed over the whole
    logs), or the held-out logs replayed with the fit's values. Kept in
    ``fitted.held_raw``: computed once."""
    if fitted.held_raw is None:
        if held_out is None:
            completed(data, model, fitted, predicted)
            fitted.held_raw = residuals(data, fitted.predicted, [~m for m in data.fit_masks])
        else:
            if predicted is None:
                predicted = predict_job(held_out_job(data, held_out, fitted, model))
            fitted.held_raw = residuals(held_out, predicted)
            fitted.evaluations += 1
    return fitted.held_raw


def refine(job) -> RunFit:
    """The effect and the soil together, from the screened fit (`screen`), until DFO-LS
    settles or has spent ``REFINE_EVALUATIONS`` replays beyond its first model."""
    data, start_model, result = job
    refined = fit(data, start_model, result.params, result.values, base=result,
                  extra_evaluations=REFINE_EVALUATIONS)
    refined.evaluations += result.evaluations
    return refined if refined.chi2 <= result.chi2 else result


def least_bias(data: RunData, start_model: WheelModel, result: RunFit) -> RunFit:
    """``result`` with its accelerometer bias (``imu_bias``) at the least value that
    explains the logs as well: between the bias and the bounded nuisance offset only their
    sum is measured, so any bias that leaves the offset within its bound fits the same. The
    least one is what the power-up bias cannot explain. One replay if it moves."""
    names = [p.name for p in result.params]
    if "imu_bias.accel_x_bias_m_s2" not in names:
        return result
    k = names.index("imu_bias.accel_x_bias_m_s2")
    total = result.values[k] + float(np.mean([o["accel_x_m_s2"]
                                              for o in offsets(data, result.predicted)]))
    least = total - float(np.clip(total, -ACCEL_OFFSET_BOUND_M_S2, ACCEL_OFFSET_BOUND_M_S2))
    if abs(least - result.values[k]) < 1e-9:
        return result
    values = list(result.values)
    values[k] = least
    predicted = predict(data, start_model, result.params, values)
    raw = residuals(data, predicted)
    chi2 = float(np.sum(weighted(data, raw) ** 2))
    if chi2 > result.chi2 * (1.0 + 1e-6) + 1e-6:  # the offsets of the logs disagree
        return result
    return RunFit(result.params, values, chi2, raw, predicted, None, result.evaluations + 1)


@dataclass
class Judging:
    """What every candidate is judged against: the logs, the held-out logs (or None), the
    start model, the calibration and its held-out residuals, BIC and excess misfit, the
    number of soil parameters, the settings."""

    data: RunData
    held: RunData | None
    start_model: WheelModel
    baseline: RunFit
    base_held: dict
    base_bic: float
    excess: float
    n_soil: int
    settings: object


def _rules(context: Judging, name: str, result: RunFit) -> RunCandidate:
    """A candidate judged by the rules that need no more replays (ΔBIC, range, share of
    the excess explained); its interval and held-out gain not yet known (NaN)."""
    data, settings, n_soil = context.data, context.settings, context.n_soil
    result = least_bias(data, context.start_model, result)
    params = effect_params(name)
    delta_bic = context.base_bic - bic(data, result)
    p_value, _ = lack_of_fit(data, result)
    excess = context.excess
    explained = (context.baseline.chi2 - result.chi2) / excess if excess > 0 else 0.0
    values = result.values[n_soil:]
    reasons: list[str] = []
    if delta_bic < settings.accept_delta_bic:
        reasons.append(f"ΔBIC {delta_bic:.1f} < {settings.accept_delta_bic:g}")
    else:
        for p, v in zip(params, values, strict=True):
            # at a bound that is not where the parameter is absent (a secondary parameter
            # at its neutral bound only says that part of the effect is not there)
            near = 1e-3 * (p.upper - p.lower)
            pressed = [bound for bound in (p.lower, p.upper)
                       if abs(v - bound) < near and abs(bound - p.neutral) >= near]
            if pressed:
                reasons.append(f"{p.name} pressed against its range [{p.lower:g}, {p.upper:g}]")
        if explained < settings.min_explained_fraction and p_value < settings.detection_alpha:
            reasons.append(f"explains {100 * explained:.0f} % of the excess misfit and "
                           f"leaves misfit the test detects")
    return RunCandidate(name, result, delta_bic, explained, p_value, values,
                        [(math.nan, math.nan)] * len(params),
                        {"chi2_gain": math.nan, "se": math.nan, "n": 0, "passes": False}, reasons)


def judge_all(context: Judging, fitted: list[tuple[str, RunFit]], mapper) -> list[RunCandidate]:
    """The acceptance rules (the workflow's docstring, step 5) for every candidate, in the order
    given: first those that need no replay; for each candidate they leave standing, its
    interval (a Jacobian at the optimum, one replay a parameter) and its held-out error
    (one replay over the whole logs), all of them handed to ``mapper`` at once."""
    data, held, model = context.data, context.held, context.start_model
    judged = [_rules(context, name, result) for name, result in fitted]
    standing = [c for c in judged if not c.reasons]
    jobs, parts = [], []
    for c in standing:
        more = jacobian_jobs(data, model, c.fit)
        held_job = held_out_job(data, held, c.fit, model)
        parts.append((len(jobs), len(more), held_job is not None))
        jobs += [*more, *([held_job] if held_job else [])]
    out = list(mapper(predict_job, jobs))
    for c, (first, n, has_held) in zip(standing, parts, strict=True):
        take_jacobian(data, c.fit, out[first:first + n])
        se = c.fit.standard_errors()[context.n_soil:]
        c.ci = [(v - 1.96 * s, v + 1.96 * s) for v, s in zip(c.values, se, strict=True)]
        params = effect_params(c.name)
        if not any(not lo <= p.neutral <= hi for p, (lo, hi) in zip(params, c.ci, strict=True)):
            c.reasons.append("its 95 % interval includes the neutral value")
        take_held_out(data, held, c.fit, model, out[first + n] if has_held else None)
        c.holdout_gain = held_out_gain(held or data, context.base_held, c.fit.held_raw,
                                       context.settings.holdout_gain_se)
        if not c.reasons and not c.holdout_gain["passes"]:
            c.reasons.append("the held-out error does not fall beyond its spread")
    return judged


__all__ = ["MIN_HELD_OUT", "REFINE_EVALUATIONS", "Judging", "RunCandidate", "bic",
           "held_out_gain", "held_out_job", "judge_all", "lack_of_fit",
           "least_bias", "refine", "take_held_out"]
