"""Fitting run logs: the soil's parameters and rover effects, jointly over several logs.

A parameter vector holds soil parameters (`rover_hil.discrepancy.parameters`, in the
units users read, moduli in log space) and rover-effect parameters
(`rover_hil.plant.effects`, within their physical ranges). Residuals are
(replayed − measured)/σ per channel over every log's fitted samples, times
√(n_eff/n), the channel's effective share of independent samples (Bartlett's lag-one
correction, from the baseline's residuals): autocorrelated residuals carry fewer
independent values than samples, and the information criterion counts only those.

The accelerometer's power-up bias is a nuisance offset per axis, fitted in closed form
per log, bounded by three times the boards' documented bias
(``SensorConfig.accel_bias_m_s2``): an offset beyond that is not the sensor's power-up
bias but an effect (``imu_bias`` on the forward axis).

Each replay costs a whole run of the plant, so a fit works with few of them: DFO-LS's
derivative-free least squares (one replay per iteration once it has n + 1 points), and a
finite-difference Jacobian at the optimum only where an interval is needed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from firmware_sim.config import SensorConfig
from protocol import MESSAGES
from rover_hil.plant.effects import LIBRARY as ROVER_EFFECTS
from rover_hil.wheel.effects import LIBRARY as WHEEL_EFFECTS
from rover_hil.wheel.effects import PHYSICAL_EFFECTS
from rover_hil.wheel.model import WheelModel

from ..parameters import SOIL_PARAMETERS, FitParameter, get_value, set_values
from .log import CHANNELS
from .replay import Replay

ACCEL_OFFSET_BOUND_M_S2 = 3.0 * SensorConfig.accel_bias_m_s2
OFFSET_CHANNELS = ("accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")
_RESOLUTION = {f.name: float(f.scale) / math.sqrt(12.0) if f.scale else 0.0
               for f in MESSAGES["TELEMETRY"].fields}
# DFO-LS's trust region, as a share of each parameter's (internal) range: its first
# steps, and where it stops. The Jacobian for intervals is by finite differences of
# FD_STEP of the range.
INITIAL_STEP = 0.02
FINAL_STEP = 1e-4
FD_STEP = 1e-3
EXTRA_EVALUATIONS = 12


@dataclass(frozen=True)
class Param(FitParameter):
    """A free parameter of a run fit: a soil parameter by name, or ``effect.parameter``,
    with the value at which it is neutral (the start model's soil; an effect's default)
    and, for an effect, which of its parameters it is."""

    neutral: float = 0.0
    index: int = 0


def soil_param(name: str, model: WheelModel) -> Param:
    return Param(**asdict(SOIL_PARAMETERS[name]), neutral=get_value(model, name))


def effect_params(effect_name: str) -> list[Param]:
    """The free parameters of a candidate: a rover effect's (`rover_hil.plant.effects`), or
    the main parameter of a physical wheel effect (`rover_hil.wheel.effects`, the
    single-wheel library's soil and wheel effects, which the plant runs through the wheel
    model)."""
    if effect_name in ROVER_EFFECTS:
        effect = ROVER_EFFECTS[effect_name]
        # a scale over a decade or more (a time constant of 0.2–20 s) as its logarithm:
        # what it does goes with its ratio to the neutral value, not its difference
        return [Param(f"{effect_name}.{p.name}", p.unit, p.range[0], p.range[1],
                      log=p.range[0] > 0 and p.range[1] >= 10 * p.range[0],
                      neutral=p.default, effect=effect_name, index=k)
                for k, p in enumerate(effect.parameters)]
    effect = WHEEL_EFFECTS[effect_name]
    return [Param(f"{effect_name}.{effect.parameter}", effect.unit, *effect.range,
                  neutral=effect.default, effect=effect_name)]


def candidate_names() -> tuple[str, ...]:
    """Every effect a run fit can test: the rover effects, then the wheel's physical ones."""
    return (*ROVER_EFFECTS, *PHYSICAL_EFFECTS)


def noise_floor(column: str, period_s: float = 0.01) -> float:
    """What a reading is not known better than: the wire's step, and for a wheel speed from
    encoder counts one count per period (uniform quantisation, step/√12)."""
    floor = _RESOLUTION.get(column, 0.0)
    if column.startswith("omega_"):
        count_rad = 2.0 * math.pi / SensorConfig.encoder_counts_per_rev
        floor = max(floor, count_rad / period_s / math.sqrt(12.0))
    return floor


@dataclass
class RunData:
    """The logs, their replays, what is fitted (``fit_mask`` per log: samples the fit
    sees), the channels' σ and effective-sample factors."""

    replays: list[Replay]
    fit_masks: list[np.ndarray]
    sigma: dict[str, float] = field(default_factory=dict)
    share: dict[str, float] = field(default_factory=dict)  # n_eff / n per channel

    def channels(self) -> list[str]:
        return [c for c in CHANNELS if c in self.sigma]

    def fit_rows(self) -> list[int]:
        """Per log, the rows a fit needs replayed: up to its last fitted sample."""
        return [int(np.flatnonzero(m)[-1]) + 1 if m.any() else 1 for m in self.fit_masks]


def predict(data: RunData, model: WheelModel, params: list[Param], values,
            full: bool = False) -> list[dict]:
    """Every log's replayed channels with ``params`` at ``values``: over the whole of
    every log if ``full``, else up to each log's last fitted sample (NaN after it)."""
    wheel = {p.name if p.effect is None else p.effect: v
             for p, v in zip(params, values, strict=True)
             if p.effect is None or p.effect not in ROVER_EFFECTS}  # soil, wheel effects
    effects: dict[str, list[float]] = {}
    for p, v in zip(params, values, strict=True):
        if p.effect in ROVER_EFFECTS:
            effects.setdefault(p.effect, list(ROVER_EFFECTS[p.effect].defaults))[p.index] = v
    m = set_values(model, wheel) if wheel else model
    rover_effects = tuple((name, tuple(vals)) for name, vals in effects.items())
    rows = [None] * len(data.replays) if full else data.fit_rows()
    return [replay.run(m, rover_effects, n) for replay, n in zip(data.replays, rows, strict=True)]


def offsets(data: RunData, predicted: list[dict]) -> list[dict[str, float]]:
    """Per log, the accelerometer axes' nuisance offsets: the mean residual over the fitted
    samples, clipped to ±``ACCEL_OFFSET_BOUND_M_S2``."""
    out = []
    for replay, pred, fitted in zip(data.replays, predicted, data.fit_masks, strict=True):
        log_offsets = {}
        for c in OFFSET_CHANNELS:
            r = pred[c] - replay.log.measured[c]
            finite = np.isfinite(r) & fitted
            log_offsets[c] = (float(np.clip(np.mean(r[finite]), -ACCEL_OFFSET_BOUND_M_S2,
                                            ACCEL_OFFSET_BOUND_M_S2)) if finite.any() else 0.0)
        out.append(log_offsets)
    return out


def residuals(data: RunData, predicted: list[dict], masks=None,
              fixed_offsets=None) -> dict[str, np.ndarray]:
    """Raw residuals (replayed − measured) per channel over the masked samples of every
    log, the accelerometer's nuisance offsets removed (fitted, or ``fixed_offsets``), NaN
    where nothing was measured."""
    masks = data.fit_masks if masks is None else masks
    nuisance = offsets(data, predicted) if fixed_offsets is None else fixed_offsets
    out: dict[str, list[np.ndarray]] = {c: [] for c in CHANNELS}
    for replay, pred, mask, log_offsets in zip(data.replays, predicted, masks, nuisance,
                                               strict=True):
        for c in CHANNELS:
            r = pred[c] - replay.log.measured[c] - log_offsets.get(c, 0.0)
            out[c].append(np.where(mask, r, np.nan))
    return {c: np.concatenate(v) for c, v in out.items()}


def weighted(data: RunData, raw: dict[str, np.ndarray]) -> np.ndarray:
    parts = []
    for c in data.channels():
        r = raw[c]
        r = r[np.isfinite(r)]
        parts.append(r / data.sigma[c] * math.sqrt(data.share[c]))
    return np.concatenate(parts)


def chi2(data: RunData, raw) -> float:
    return float(np.sum(weighted(data, raw) ** 2))


def effective_count(data: RunData, raw) -> float:
    return float(sum(np.isfinite(raw[c]).sum() * data.share[c] for c in data.channels()))


@dataclass
class RunFit:
    params: list[Param]
    values: list[float]
    chi2: float
    raw: dict[str, np.ndarray]
    predicted: list[dict]
    jacobian: np.ndarray | None = None
    evaluations: int = 0
    full: bool = False  # ``predicted`` covers the whole of every log, not just the fit
    held_raw: dict | None = None  # residuals on the held-out samples, once computed

    def value(self, name: str) -> float:
        return self.values[[p.name for p in self.params].index(name)]

    def standard_errors(self) -> list[float]:
        if self.jacobian is None:
            return [math.nan] * len(self.params)
        try:
            cov = np.linalg.pinv(self.jacobian.T @ self.jacobian)
        except np.linalg.LinAlgError:
            return [math.nan] * len(self.params)
        se_internal = np.sqrt(np.maximum(np.diag(cov), 0.0))
        # back to user units (log parameters: SE ≈ value · SE of the log)
        return [float(s * v) if p.log else float(s)
                for p, v, s in zip(self.params, self.values, se_internal, strict=True)]


def fit(data: RunData, model: WheelModel, params: list[Param], start: list[float],
        base: RunFit | None = None, extra_evaluations: int = EXTRA_EVALUATIONS) -> RunFit:
    """Least squares over ``params`` from ``start`` with DFO-LS (Cartis, Fiala, Marteau &
    Roberts 2019, ACM Trans. Math. Softw. 45:32): a derivative-free trust-region method
    for expensive least squares that builds a linear model of the residuals from
    n + 1 evaluations and then needs one replay per iteration, at most
    ``extra_evaluations`` of them. ``base`` is the fit already evaluated at ``start``."""
    import dfols

    evaluations = 0
    cache: dict[tuple, tuple] = {}

    def evaluate(u):
        nonlocal evaluations
        u = np.clip(u, lower, upper)
        key = tuple(np.round(u, 12))
        if key not in cache:
            values = [p.from_internal(x) for p, x in zip(params, u, strict=True)]
            predicted = predict(data, model, params, values)
            raw = residuals(data, predicted)
            evaluations += 1
            cache[key] = (weighted(data, raw), raw, predicted)
        return cache[key]

    lower = np.array([p.to_internal(p.lower) for p in params])
    upper = np.array([p.to_internal(p.upper) for p in params])
    u0 = np.clip([p.to_internal(v) for p, v in zip(params, start, strict=True)], lower, upper)
    if base is not None:
        cache[tuple(np.round(u0, 12))] = (weighted(data, base.raw), base.raw, base.predicted)
    best = u0
    if params and extra_evaluations > 0:
        solution = dfols.solve(lambda u: evaluate(u)[0], u0, bounds=(lower, upper),
                               maxfun=len(params) + 1 + extra_evaluations,
                               rhobeg=INITIAL_STEP, rhoend=FINAL_STEP,
                               scaling_within_bounds=True, do_logging=False)
        best = np.clip(solution.x, lower, upper)
        # the best point evaluated, whatever the solver reports
        best_key = min(cache, key=lambda k: float(np.sum(cache[k][0] ** 2)))
        if float(np.sum(cache[best_key][0] ** 2)) < float(np.sum(evaluate(best)[0] ** 2)):
            best = np.array(best_key)
    r, raw, predicted = evaluate(best)
    values = [p.from_internal(x) for p, x in zip(params, best, strict=True)]
    return RunFit(params, values, float(np.sum(r ** 2)), raw, predicted, None, evaluations)


def predict_job(job) -> list[dict]:
    """``predict`` on one tuple (data, model, params, values, full), for a mapper."""
    return predict(*job)


def whole(data: RunData, result: RunFit) -> bool:
    """Whether ``result``'s prediction covers every log to its end."""
    return result.full or all(n == r.log.time_s.size
                              for n, r in zip(data.fit_rows(), data.replays, strict=True))


def completion_job(data: RunData, model: WheelModel, result: RunFit):
    """The replay that predicts ``result`` over the whole logs, or None if it does."""
    return None if whole(data, result) else (data, model, result.params, result.values, True)


def completed(data: RunData, model: WheelModel, result: RunFit, predicted=None) -> RunFit:
    """``result`` with its prediction over the whole of every log (``predicted``, the
    `completion_job`'s replay, or replayed here unless it has it already); its residuals
    on the fitted samples are the same."""
    if not whole(data, result):
        result.predicted = predicted or predict_job(completion_job(data, model, result))
        result.evaluations += 1
    result.full = True
    return result


def difference_steps(params: list[Param], values, share: float) -> list[float]:
    """Forward-difference steps in internal units at ``values``: ``share`` of each
    parameter's range, inwards from its upper bound."""
    steps = []
    for p, v in zip(params, values, strict=True):
        lo, hi = p.to_internal(p.lower), p.to_internal(p.upper)
        h = share * (hi - lo)
        steps.append(h if p.to_internal(v) + h <= hi else -h)
    return steps


def difference_jobs(data: RunData, model: WheelModel, params: list[Param], values,
                    share: float) -> tuple[list, list[float]]:
    """The replays (`predict_job` tuples) of a forward-difference Jacobian at ``values``,
    one per parameter moved by its `difference_steps`, and those steps."""
    u0 = [p.to_internal(v) for p, v in zip(params, values, strict=True)]
    steps = difference_steps(params, values, share)
    jobs = []
    for k, h in enumerate(steps):
        u = list(u0)
        u[k] += h
        jobs.append((data, model, params,
                     [q.from_internal(x) for q, x in zip(params, u, strict=True)], False))
    return jobs, steps


def jacobian_jobs(data: RunData, model: WheelModel, result: RunFit) -> list:
    """The replays of the Jacobian at the optimum (for intervals): one per parameter,
    a forward difference of ``FD_STEP`` of its range."""
    return difference_jobs(data, model, result.params, result.values, FD_STEP)[0]


def take_jacobian(data: RunData, result: RunFit, predicted: list) -> RunFit:
    """``result`` with the Jacobian from its `jacobian_jobs`' replays, the nuisance offsets
    held where the optimum has them (an accelerometer bias moves the reading, not the
    offset a refit would move along with it)."""
    held = offsets(data, result.predicted)
    r0 = weighted(data, residuals(data, result.predicted, fixed_offsets=held))
    columns = [(weighted(data, residuals(data, p, fixed_offsets=held)) - r0) / h
               for p, h in zip(predicted, difference_steps(result.params, result.values,
                                                            FD_STEP), strict=True)]
    result.jacobian = np.column_stack(columns) if columns else result.jacobian
    result.evaluations += len(columns)
    return result


__all__ = ["ACCEL_OFFSET_BOUND_M_S2", "OFFSET_CHANNELS", "Param", "RunData", "RunFit",
           "candidate_names", "chi2", "completed", "completion_job", "difference_jobs",
           "difference_steps", "effect_params",
           "effective_count", "fit", "jacobian_jobs", "noise_floor", "offsets", "predict",
           "predict_job", "residuals", "soil_param", "take_jacobian", "weighted", "whole"]
