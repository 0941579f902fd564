"""The discrepancy workflow on whole run logs: replay, calibrate, detect, localise, name,
and show the gap shrink, with the acceptance rules of the single-wheel workflow
(`rover_hil.discrepancy.workflow`) on one noise scale.

1. Replay every log open loop (`replay`), estimate each channel's noise and its
   correlation from the residuals' successive differences (`diagnostics.noise_of`).
2. Calibrate the soil (friction angle and shear modulus: what a rover's traction
   identifies) by least squares over every log's fitted samples (`fit`).
3. Screen (`screen`): every effect of the library, one Gauss–Newton step with the soil
   held, from the calibrated soil and from the start model's, on one finite-difference
   Jacobian per soil for the whole library.
4. Detect: lack of fit (χ² against its degrees of freedom, on effective counts),
   residual autocorrelation and residual–input cross-correlation per channel, and
   localise per channel and terrain segment and in time.
5. Name: the ``REFINED`` screened effects that remove the most misfit are fitted with the
   soil by DFO-LS (`candidates.refine`). One is accepted only if
   ΔBIC ≥ ``accept_delta_bic``, it is not pressed against its range, it explains at
   least ``min_explained_fraction`` of the excess misfit (or leaves none the lack-of-fit
   test detects), its 95 % interval excludes its neutral value, and the error on the
   held-out samples falls by more than ``holdout_gain_se`` standard errors of the paired
   gain, the standard error that the measurement noise gives it
   (`candidates.held_out_gain`); the interval and the held-out replay are computed only
   while the candidate can still pass. Two that pass within ``ambiguity_delta_bic`` of
   each other are ``ambiguous``.
6. Held out: the last third of every log (by time), or whole held-out logs. A fit sees
   only the fitted samples, so its replays stop at each log's last fitted sample
   (`replay.Replay.run`'s ``rows``); the calibration and the candidates that can still
   pass are replayed over the whole logs once.

With ``workers`` > 1 the replays that do not depend on each other run in worker
processes side by side: the screen from the start model's soil while the calibration
runs, the screen's replays, the refits, the intervals' and held-out replays.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

import numpy as np

from rover_hil.link.lifeline import die_with
from rover_hil.plant.effects import LIBRARY as ROVER_EFFECTS
from rover_hil.wheel.model import WheelModel

from ..settings import Settings
from . import diagnostics as D
from .candidates import Judging, RunCandidate, bic, judge_all, lack_of_fit, refine, take_held_out
from .fit import (
    RunData,
    RunFit,
    chi2,
    effective_count,
    fit,
    predict,
    predict_job,
    residuals,
    soil_param,
)
from .localise import detect, telling_apart
from .log import CHANNELS
from .replay import Replay
from .screen import linear_steps, screen, soil_screen, trial_jobs

RUN_SOIL_PARAMETERS = ("friction_angle_deg", "shear_deformation_m")
# What is tested unless the user names effects: the rover effects. The wheel's physical
# effects (grouser, slip_sinkage, bulldozing, exit_angle) can be named with them.
DEFAULT_LIBRARY = tuple(ROVER_EFFECTS)
HOLDOUT_FRACTION = 1.0 / 3.0
REFINED = 2  # how many of the best screened are then fitted with the soil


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


def run_log_discrepancy(replays: list[Replay], start_model: WheelModel,
                        held_out: list[Replay] | None = None,
                        settings: Settings | None = None, workers: int = 1) -> RunResult:
    """The workflow on ``replays`` (logs on their terrains). ``workers`` > 1 fits the
    candidates in that many processes at once (the result is the same)."""
    settings = settings or Settings()
    if workers > 1:
        # The workers die with this process, however it ends, and the fork server with its
        # last worker: a killed analysis leaves no process behind.
        with ProcessPoolExecutor(workers, mp_context=get_context("forkserver"),
                                 initializer=die_with, initargs=(os.getpid(),)) as pool:
            return _run(replays, start_model, held_out, settings, pool)
    return _run(replays, start_model, held_out, settings, _InOrder())


class _InOrder:
    """The executor's two calls, for one worker: each job runs here, when it is given."""

    @staticmethod
    def map(fn, jobs):
        return [fn(job) for job in jobs]

    @staticmethod
    def submit(fn, *args):
        future = Future()
        future.set_result(fn(*args))
        return future


def _run(replays, start_model, held_out, settings, pool) -> RunResult:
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
    library = list(settings.library or DEFAULT_LIBRARY)
    soil = [soil_param(n, start_model) for n in RUN_SOIL_PARAMETERS]
    start_values = [p.neutral for p in soil]
    first = predict(data, start_model, soil, start_values)
    raw0 = residuals(data, first)
    period_s = float(np.median(np.diff(replays[0].log.time_s)))
    noise = _set_noise(data, held, raw0, period_s, settings)
    timings["replay"] = time.perf_counter() - t_start

    # 2. Calibrate (in a worker); meanwhile the other replays the screen from the start
    # model's soil (its Jacobian, then its steps). Then the noise again from the
    # calibrated model's residuals, which have less misfit in their differences than the
    # start model's.
    settings.say("calibrating the soil on the replayed logs")
    start_fit = RunFit(soil, start_values, chi2(data, raw0), raw0, first)
    calibration = pool.submit(fit, data, start_model, soil, start_values, start_fit)
    at_start = soil_screen(data, start_model, soil, start_fit, library)
    at_start.predicted = list(pool.map(predict_job, at_start.jobs))
    linear_steps(data, at_start, start_fit.chi2, _needed(data, raw0, settings))
    at_start.tried = list(pool.map(predict_job, trial_jobs(data, at_start)))
    baseline = calibration.result()
    noise = _set_noise(data, held, baseline.raw, period_s, settings)
    baseline.chi2, start_fit.chi2 = chi2(data, baseline.raw), chi2(data, raw0)
    timings["calibrate"] = time.perf_counter() - t_start
    base_p, base_dof = lack_of_fit(data, baseline)
    misfit = base_p < settings.detection_alpha
    excess = max(baseline.chi2 - base_dof, 0.0)

    # 3. Screen every effect from the calibrated soil and from the start model's (the
    # calibration may have leaned the soil towards what an effect does; that part ran
    # beside the calibration, its steps on the start model's noise); the calibrated
    # model over the whole logs is replayed with the Jacobian.
    settings.say(f"screening {', '.join(library)}")
    at_calibrated = soil_screen(data, start_model, soil, baseline, library)
    whole, *at_calibrated.predicted = pool.map(
        predict_job, [(data, start_model, soil, baseline.values, True), *at_calibrated.jobs])
    baseline.predicted, baseline.full = whole, True
    linear_steps(data, at_calibrated, baseline.chi2, _needed(data, baseline.raw, settings))
    fitted = screen(data, soil, [at_calibrated, at_start], pool.map)
    timings["screen"] = time.perf_counter() - t_start

    # 4. Detect and localise.
    detection = detect(data, baseline, base_p, base_dof)
    timings["detect"] = time.perf_counter() - t_start

    # 5. Name: the most promising are fitted with the soil (a few DFO-LS iterations), then all
    # are judged.
    base_bic = bic(data, baseline)
    base_held = take_held_out(data, held, baseline, start_model)
    ranked = sorted(range(len(fitted)), key=lambda k: fitted[k][1].chi2)
    promising = [k for k in ranked[:REFINED]
                 if base_bic - bic(data, fitted[k][1]) >= settings.accept_delta_bic]
    if promising:
        settings.say(f"fitting {', '.join(fitted[k][0] for k in promising)} with the soil")
    refined = pool.map(refine, [(data, start_model, fitted[k][1]) for k in promising])
    for k, result in zip(promising, refined, strict=True):
        fitted[k] = (fitted[k][0], result)
    context = Judging(data, held, start_model, baseline, base_held, base_bic, excess, len(soil),
                      settings)
    candidates = judge_all(context, fitted, pool.map)
    timings["name"] = time.perf_counter() - t_start

    # 6. Verdict.
    passing = sorted((c for c in candidates if c.accepted), key=lambda c: -c.delta_bic)
    ambiguous = None
    if len(passing) >= 2 and passing[0].delta_bic - passing[1].delta_bic < settings.ambiguity_delta_bic:
        verdict, accepted, final = "ambiguous", [], baseline
        ambiguous = telling_apart(data, passing[0], passing[1])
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
    timings["total"] = time.perf_counter() - t_start
    return RunResult(verdict, data, held, start_model, baseline, final, candidates, accepted,
                     noise, detection, ambiguous, unexplained, settings, timings, messages)


def _needed(data: RunData, raw: dict, settings: Settings):
    """The fall of χ² below a fit's that a candidate of k parameters must reach to pass
    ``accept_delta_bic``: the threshold plus k·ln(effective samples)."""
    log_n = math.log(max(2.0, effective_count(data, raw)))
    return lambda k: settings.accept_delta_bic + k * log_n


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


__all__ = ["HOLDOUT_FRACTION", "RUN_SOIL_PARAMETERS", "RunCandidate", "RunResult",
           "run_log_discrepancy"]
