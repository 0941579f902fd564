"""The discrepancy workflow on whole run logs: replay, calibrate, detect, localise, name,
and show the gap shrink, with the acceptance rules of the single-wheel workflow
(`rover_hil.discrepancy.workflow`) on one noise scale.

1. Replay every log open loop (`replay`), estimate each channel's noise and its
   correlation from the residuals' successive differences (`diagnostics.noise_of`).
2. Calibrate the soil (friction angle and shear modulus: what a rover's traction
   identifies) by least squares over every log's fitted samples (`fit`).
3. Detect: lack of fit (χ² against its degrees of freedom, on effective counts),
   residual autocorrelation and residual–input cross-correlation per channel, and
   localise per channel and terrain segment and in time.
4. Name: each rover effect of the library is fitted alone on the calibrated soil (a few
   DFO-LS iterations each); the three that remove the most misfit are then fitted with
   the soil until they settle. One is accepted only if
   ΔBIC ≥ ``accept_delta_bic``, its 95 % interval excludes its neutral value, it is not
   pressed against its range, it explains at least ``min_explained_fraction`` of the
   excess misfit (or leaves none the lack-of-fit test detects), and the error on the
   held-out samples falls by more than ``holdout_gain_se`` standard errors of the paired
   gain, the standard error that the measurement noise gives it (`_gain`). Two that pass
   within ``ambiguity_delta_bic`` of each other are ``ambiguous``.
5. Held out: the last third of every log (by time), or whole held-out logs.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing import get_context

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from rover_hil.link.lifeline import die_with_parent
from rover_hil.plant.effects import LIBRARY as ROVER_EFFECTS
from rover_hil.wheel.model import WheelModel

from ..parameters import set_values
from ..settings import Settings
from . import diagnostics as D
from .fit import (
    RunData,
    RunFit,
    effect_params,
    effective_count,
    fit,
    predict,
    refresh_jacobian,
    residuals,
    soil_param,
    weighted,
)
from .log import CHANNELS
from .replay import Replay

RUN_SOIL_PARAMETERS = ("friction_angle_deg", "shear_deformation_m")
HOLDOUT_FRACTION = 1.0 / 3.0
MIN_HELD_OUT = 20  # held-out samples a gain is judged on
FIRST_PASS = 5  # DFO-LS iterations of every effect alone, on the calibrated soil
REFINED = 3  # how many of the best are then fitted with the soil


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
        effect = ROVER_EFFECTS[self.name]
        return {"name": self.name, "parameters": [p.name for p in effect.parameters],
                "units": [p.unit for p in effect.parameters], "values": self.values,
                "ci": [list(c) for c in self.ci], "delta_bic": self.delta_bic,
                "explained_fraction": self.explained, "lack_of_fit_p": self.lack_of_fit_p,
                "holdout_gain": self.holdout_gain,
                "accepted": self.accepted, "reasons": self.reasons}


@dataclass
class RunResult:
    verdict: str
    data: RunData
    held_out: RunData | None
    start_model: WheelModel
    baseline: RunFit
    final: RunFit
    candidates: list[RunCandidate]
    accepted: list[RunCandidate]
    noise: dict[str, dict]
    detection: dict
    ambiguous: dict | None  # between, and where their predictions differ most
    unexplained: dict | None
    settings: Settings
    timings: dict
    messages: list[str]
    held_out_predictions: dict = field(default_factory=dict)  # "baseline"/"final" → per log


def _lack_of_fit(data: RunData, result: RunFit) -> tuple[float, float]:
    n = effective_count(data, result.raw)
    dof = max(1.0, n - len(result.params))
    return float(chi2_distribution.sf(result.chi2, dof)), dof


def _bic(data: RunData, result: RunFit) -> float:
    return result.chi2 + len(result.params) * math.log(max(2.0, effective_count(data, result.raw)))


def _gain(data: RunData, base_raw: dict, final_raw: dict, se_factor: float) -> dict:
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


def _held_out_raw(data: RunData, held_out: RunData | None, fitted: RunFit,
                  model: WheelModel) -> dict:
    """Residuals on the held-out samples: the rest of each fitted log's replay, or the
    held-out logs replayed with the fit's values."""
    if held_out is None:
        complement = [~m for m in data.fit_masks]
        return residuals(data, fitted.predicted, complement)
    predicted = predict(held_out, model, fitted.params, fitted.values)
    return residuals(held_out, predicted)


def run_log_discrepancy(replays: list[Replay], start_model: WheelModel,
                        held_out: list[Replay] | None = None,
                        settings: Settings | None = None, workers: int = 1) -> RunResult:
    """The workflow on ``replays`` (logs on their terrains). ``workers`` > 1 fits the
    candidates in that many processes at once (the result is the same)."""
    settings = settings or Settings()
    if workers > 1:
        # The workers die with the fork server, which dies with this process, however it
        # ends: a killed analysis leaves no process behind.
        with ProcessPoolExecutor(workers, mp_context=get_context("forkserver"),
                                 initializer=die_with_parent()) as pool:
            return _run(replays, start_model, held_out, settings, pool.map)
    return _run(replays, start_model, held_out, settings, map)


def _run(replays, start_model, held_out, settings, mapper) -> RunResult:
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    messages: list[str] = []
    if held_out:
        masks = [np.ones(r.log.time_s.size, dtype=bool) for r in replays]
    else:
        masks = [r.log.time_s <= r.log.time_s[0] + (1 - HOLDOUT_FRACTION) * r.log.duration_s
                 for r in replays]
    data = RunData(replays, masks)
    held = None
    if held_out:
        held = RunData(held_out, [np.ones(r.log.time_s.size, dtype=bool) for r in held_out])

    # 1. Replay and noise.
    library = [n for n in (settings.library or ROVER_EFFECTS) if n in ROVER_EFFECTS]
    soil = [soil_param(n, start_model) for n in RUN_SOIL_PARAMETERS]
    start_values = [p.neutral for p in soil]
    first = predict(data, start_model, soil, start_values)
    raw0 = residuals(data, first)
    period_s = float(np.median(np.diff(replays[0].log.time_s)))
    noise = _set_noise(data, held, raw0, period_s, settings)
    timings["replay"] = time.perf_counter() - t_start

    # 2. Calibrate; the noise again from the calibrated model's residuals, which have
    # less misfit in their differences than the start model's.
    settings.say("calibrating the soil on the replayed logs")
    start_fit = RunFit(soil, start_values, float(np.sum(weighted(data, raw0) ** 2)), raw0, first)
    baseline = fit(data, start_model, soil, start_values, base=start_fit)
    noise = _set_noise(data, held, baseline.raw, period_s, settings)
    baseline.chi2 = float(np.sum(weighted(data, baseline.raw) ** 2))
    timings["calibrate"] = time.perf_counter() - t_start
    base_p, base_dof = _lack_of_fit(data, baseline)
    misfit = base_p < settings.detection_alpha
    excess = max(baseline.chi2 - base_dof, 0.0)

    # 3. Detect and localise.
    detection = detect(data, baseline, base_p, base_dof)
    timings["detect"] = time.perf_counter() - t_start

    # 4. Name: fit every effect with the soil; continue the most promising.
    base_bic = _bic(data, baseline)
    base_held = _held_out_raw(data, held, baseline, start_model)
    quiet = replace(settings, progress=None)  # what goes to the workers
    settings.say(f"fitting {', '.join(library)}")
    calibrated = set_values(start_model, dict(zip(RUN_SOIL_PARAMETERS, baseline.values,
                                                  strict=True)))
    first_pass = list(mapper(_first_pass, [(data, calibrated, baseline, name)
                                           for name in library]))
    timings["probe"] = time.perf_counter() - t_start
    first_pass.sort(key=lambda item: item[1].chi2)
    promising = [k for k, (_, result) in enumerate(first_pass[:REFINED])
                 if base_bic - _bic(data, result) >= settings.accept_delta_bic]
    if promising:
        settings.say(f"fitting {', '.join(first_pass[k][0] for k in promising)} with the soil")
    refined = list(mapper(_refine, [(data, start_model, soil, baseline, first_pass[k][1])
                                    for k in promising]))
    # every candidate is judged as a fit with the soil
    first_pass = [(name, refined[promising.index(k)] if k in promising
                   else _with_soil(soil, baseline, result))
                  for k, (name, result) in enumerate(first_pass)]
    candidates = list(mapper(_judge, [(data, held, start_model, baseline, base_held, base_bic,
                                       excess, base_p, name, result, len(soil), quiet)
                                      for name, result in first_pass]))
    timings["name"] = time.perf_counter() - t_start

    # 5. Verdict.
    passing = sorted((c for c in candidates if c.accepted), key=lambda c: -c.delta_bic)
    ambiguous = None
    if len(passing) >= 2 and passing[0].delta_bic - passing[1].delta_bic < settings.ambiguity_delta_bic:
        verdict, accepted, final = "ambiguous", [], baseline
        ambiguous = _telling_apart(data, passing[0], passing[1])
    elif passing:
        verdict, accepted, final = "named", passing[:1], passing[0].fit
    elif misfit:
        verdict, accepted, final = "unexplained", [], baseline
    else:
        verdict, accepted, final = "none", [], baseline
    unexplained = None
    if verdict == "unexplained":
        best = max(candidates, key=lambda c: c.explained, default=None)
        unexplained = {"lack_of_fit_p": base_p,
                       "strongest": None if best is None else best.name,
                       "explained_fraction": None if best is None else best.explained,
                       "text": "misfit beyond the noise that no rover effect of the library "
                               "explains" + (f" (strongest: {best.name}, "
                                             f"{100 * best.explained:.0f} % of the excess)"
                                             if best is not None else "")}
    held_predictions = {}
    if held is not None:
        held_predictions = {"baseline": predict(held, start_model, baseline.params, baseline.values),
                            "final": predict(held, start_model, final.params, final.values)}
    timings["total"] = time.perf_counter() - t_start
    return RunResult(verdict, data, held, start_model, baseline, final, candidates, accepted,
                     noise, detection, ambiguous, unexplained, settings, timings, messages,
                     held_predictions)


def _set_noise(data: RunData, held: RunData | None, raw: dict, period_s: float,
               settings: Settings) -> dict[str, dict]:
    """Each channel's noise from ``raw`` residuals (`diagnostics.noise_of`; a σ given in
    ``settings.noise`` wins), set on the fitted and the held-out data."""
    noise = {}
    for c in CHANNELS:
        if np.isfinite(raw[c]).sum() >= 10:
            noise[c] = D.noise_of(raw[c], c, period_s)
            if c in settings.noise:
                noise[c]["sigma"] = settings.noise[c]
    data.sigma = {c: v["sigma"] for c, v in noise.items()}
    data.share = {c: v["share"] for c, v in noise.items()}
    if held is not None:
        held.sigma, held.share = data.sigma, data.share
    return noise


def _telling_apart(data: RunData, a: RunCandidate, b: RunCandidate) -> dict:
    """Where two candidates that explain the logs equally well predict differently: the
    channel and time window with the largest noise-weighted difference, which a run that
    exercises it more would measure."""
    best = (0.0, None, 0, None)
    for k in range(len(data.replays)):
        for c in data.channels():
            z2 = ((a.fit.predicted[k][c] - b.fit.predicted[k][c]) / data.sigma[c]) ** 2
            if float(z2.sum()) > best[0]:
                best = (float(z2.sum()), c, k, z2)
    total, channel, k, z2 = best
    window = (D.worst_window(data.replays[k].log.time_s, z2) if channel is not None
              else (math.nan, math.nan))
    return {"between": [a.name, b.name], "channel": channel, "log": data.replays[k].log.path,
            "window_s": list(window), "difference_chi2": total}


def _first_pass(job) -> tuple[str, RunFit]:
    """The effect alone on the calibrated soil: a cheap fit that ranks the candidates."""
    data, calibrated, baseline, name = job
    params = effect_params(name)
    return name, fit(data, calibrated, params, [p.neutral for p in params], base=baseline,
                     extra_evaluations=FIRST_PASS)


def _with_soil(soil, baseline: RunFit, result: RunFit) -> RunFit:
    """A first-pass fit as a fit of soil and effect, the soil where the baseline left it."""
    return RunFit([*soil, *result.params], [*baseline.values, *result.values], result.chi2,
                  result.raw, result.predicted, None, result.evaluations)


def _refine(job) -> RunFit:
    """The effect and the soil together, from the first pass's effect value, starting the
    soil both where the calibration left it (which leaned it towards the missing effect)
    and where the start model has it; the better fit."""
    data, start_model, soil, baseline, result = job
    starts = [list(baseline.values)]
    if any(abs(p.to_internal(p.neutral) - p.to_internal(v)) > 1e-9
           for p, v in zip(soil, baseline.values, strict=True)):
        starts.append([p.neutral for p in soil])
    fits = []
    for soil_start in starts:
        base = _with_soil(soil, baseline, result) if soil_start is starts[0] else None
        fits.append(fit(data, start_model, [*soil, *result.params], [*soil_start, *result.values],
                        base=base))
    best = min(fits, key=lambda f: f.chi2)
    best.evaluations = result.evaluations + sum(f.evaluations for f in fits)
    return best


def _judge(job) -> RunCandidate:
    """The acceptance rules for one fitted candidate (module docstring, step 4)."""
    (data, held, start_model, baseline, base_held, base_bic, excess, base_p, name, result,
     n_soil, settings) = job
    params = effect_params(name)
    delta_bic = base_bic - _bic(data, result)
    p_value, _ = _lack_of_fit(data, result)
    explained = (baseline.chi2 - result.chi2) / excess if excess > 0 else 0.0
    values = result.values[n_soil:]
    reasons: list[str] = []
    ci = [(math.nan, math.nan)] * len(params)
    if delta_bic < settings.accept_delta_bic:
        reasons.append(f"ΔBIC {delta_bic:.1f} < {settings.accept_delta_bic:g}")
    else:
        refresh_jacobian(data, start_model, result)
        se = result.standard_errors()[n_soil:]
        ci = [(v - 1.96 * s, v + 1.96 * s) for v, s in zip(values, se, strict=True)]
        if not any(not lo <= p.neutral <= hi for p, (lo, hi) in zip(params, ci, strict=True)):
            reasons.append("its 95 % interval includes the neutral value")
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
    gain = _gain(held or data, base_held, _held_out_raw(data, held, result, start_model),
                 settings.holdout_gain_se)
    if not reasons and not gain["passes"]:
        reasons.append("the held-out error does not fall beyond its spread")
    return RunCandidate(name, result, delta_bic, explained, p_value, values, ci, gain, reasons)


def detect(data: RunData, result: RunFit, p_value: float, dof: float) -> dict:
    """Lack of fit, autocorrelation and cross-correlation per channel, localisation."""
    per_channel, offset = {}, 0
    segment_chi2: dict[str, list[float]] = {}  # label → [χ², samples] (per channel)
    score_by_log = []
    for replay in data.replays:
        n = replay.log.time_s.size
        period = float(np.median(np.diff(replay.log.time_s)))
        u = replay.log.duty.mean(axis=1)
        x = np.concatenate(([0.0], np.cumsum(0.5 * (result.predicted[len(score_by_log)]
                            ["external_velocity_m_s"][1:] + result.predicted[len(score_by_log)]
                            ["external_velocity_m_s"][:-1]) * np.diff(replay.log.time_s))))
        labels = D.segments(replay.terrain, x)
        score = np.zeros(n)
        channels = max(1, len(data.channels()))
        for c in data.channels():
            r = result.raw[c][offset:offset + n]
            z2 = np.where(np.isfinite(r), (r / data.sigma[c]) ** 2, 0.0)
            score += z2
            entry = per_channel.setdefault(c, {"chi2_per_sample": 0.0, "n": 0})
            entry["chi2_per_sample"] += float(z2.sum())
            entry["n"] += int(np.isfinite(r).sum())
            entry.setdefault("autocorrelation", D.autocorrelation(r, period))
            entry.setdefault("cross_correlation", D.cross_correlation(r, u, period))
            for label in ("flat", "slope", "hump"):
                sel = (labels == label) & np.isfinite(r)
                if sel.any():
                    total = segment_chi2.setdefault(label, [0.0, 0.0])
                    total[0] += float(z2[sel].sum()) / channels
                    total[1] += float(sel.sum()) / channels
        score_by_log.append((replay.log.time_s, score / channels))
        offset += n
    for entry in per_channel.values():
        entry["chi2_per_sample"] /= max(1, entry["n"])
    segments = {label: {"chi2_per_sample": chi2 / max(1.0, count), "samples": int(count)}
                for label, (chi2, count) in segment_chi2.items()}
    windows = [D.worst_window(t, s) for t, s in score_by_log]
    flagged = sorted(per_channel, key=lambda c: -per_channel[c]["chi2_per_sample"])
    return {"lack_of_fit": {"chi2": result.chi2, "dof": dof, "p_value": p_value},
            "channels": per_channel, "segments": segments, "windows_s": windows,
            "flagged": [c for c in flagged if per_channel[c]["chi2_per_sample"] > 2.0]}


__all__ = ["HOLDOUT_FRACTION", "RUN_SOIL_PARAMETERS", "RunCandidate", "RunResult",
           "run_log_discrepancy"]
