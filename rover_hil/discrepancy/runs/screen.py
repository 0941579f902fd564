"""Screening the candidates of a run fit: one Gauss–Newton step of every effect of the
library, the soil held, from the calibrated soil and from the start model's.

Every replay costs a run of the plant over the fitted part of the logs, so the screen asks
for few: at each soil, one per free parameter of the whole library (the residuals'
finite-difference Jacobian with every effect neutral, a secant of `fit.INITIAL_STEP` of
each range, the first model a derivative-free solver would build), then one per
candidate at the minimum of its linearised residuals within its parameters' ranges
(bounded linear least squares on its columns), and, where that step made the fit worse
than the soil it started from (the residuals are far from linear over it), one more at
``BACKTRACK`` of it. A step is not replayed when its linear model does not promise the
fall of χ² below the calibration's that acceptance needs. Each candidate's screened fit is the
best of those, as a fit of the soil and the effect, or the calibration with the effect
neutral when none is better.

The soil is held because the residuals are not linear in it at the scale of one step:
an open-loop replay that loses a little traction falls behind the logged run on every
channel after it, and a soil step the linear model proposes can cost far more than it
promised. Starting from the start model's soil too covers an effect that the calibration
compensated by leaning the soil while it had to do without it. The candidates that screen
best are then fitted with the soil (`candidates.refine`).

The replays are independent, so they are handed to the mapper all at once (the
workflow's worker processes)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from rover_hil.wheel.model import WheelModel

from ..parameters import set_values
from .fit import INITIAL_STEP, Param, RunData, RunFit, effect_params, predict, residuals, weighted

BACKTRACK = 0.25  # of the step, where the full step made the fit worse


def predict_job(job) -> list[dict]:
    """``predict`` on one tuple (data, model, params, values, full), for a mapper."""
    return predict(*job)


def _internal(params: list[Param], values) -> np.ndarray:
    return np.array([p.to_internal(v) for p, v in zip(params, values, strict=True)])


def _external(params: list[Param], u) -> list[float]:
    return [p.from_internal(x) for p, x in zip(params, u, strict=True)]


@dataclass
class Columns:
    """The replays of one soil's Jacobian of the library's effects (forward differences
    of ``INITIAL_STEP`` of each range, inwards from a bound, effects neutral): ``jobs``
    for `predict_job`, their ``steps`` in internal units, and, once replayed, their
    ``predicted``."""

    model: WheelModel
    jobs: list
    steps: list[float]
    predicted: list | None = None


def _library(library: list[str]):
    own = {name: effect_params(name) for name in library}
    return own, [p for name in library for p in own[name]]


def columns(data: RunData, model: WheelModel, soil: list[Param], soil_values,
            library: list[str]) -> Columns:
    """The Jacobian's replays at the soil ``soil_values`` (to hand to a mapper)."""
    m = set_values(model, {p.name: v for p, v in zip(soil, soil_values, strict=True)})
    _, effects = _library(library)
    u0 = _internal(effects, [p.neutral for p in effects])
    jobs, steps = [], []
    for k, p in enumerate(effects):
        lo, hi = p.to_internal(p.lower), p.to_internal(p.upper)
        h = INITIAL_STEP * (hi - lo) * (1.0 if u0[k] + INITIAL_STEP * (hi - lo) <= hi else -1.0)
        u = u0.copy()
        u[k] += h
        jobs.append((data, m, effects, _external(effects, u), False))
        steps.append(h)
    return Columns(m, jobs, steps)


def screen(data: RunData, soil: list[Param], soil_fits: list[RunFit], replayed: list[Columns],
           library: list[str], mapper, needed) -> list[tuple[str, RunFit]]:
    """Every candidate's screened fit (module docstring), as a fit of the soil and the
    effect, in the order of ``library``, from each soil fit and its replayed Jacobian
    (`columns`; the first soil fit is the calibration). ``needed(k)`` is the fall in χ²
    below the calibration's that a candidate with k parameters must reach to be accepted:
    a step its linear model says falls short of it is not replayed."""
    own, effects = _library(library)
    neutral = [p.neutral for p in effects]
    u0 = _internal(effects, neutral)
    lower = np.array([p.to_internal(p.lower) for p in effects])
    upper = np.array([p.to_internal(p.upper) for p in effects])
    trials = []  # (soil index, name, its columns of the Jacobian, step)
    for s, (soil_fit, jac) in enumerate(zip(soil_fits, replayed, strict=True)):
        r0 = weighted(data, soil_fit.raw)
        J = np.column_stack([(weighted(data, residuals(data, predicted)) - r0) / h
                             for predicted, h in zip(jac.predicted, jac.steps, strict=True)])
        first = 0
        for name in library:
            cols = list(range(first, first + len(own[name])))
            first += len(own[name])
            solution = lsq_linear(J[:, cols], -r0, method="bvls",
                                  bounds=(lower[cols] - u0[cols], upper[cols] - u0[cols]))
            if 2.0 * solution.cost < soil_fits[0].chi2 - needed(len(cols)):
                trials.append((s, name, cols, solution.x))

    def fits_at(scale: float, chosen) -> list[RunFit]:
        batch = []
        for s, name, cols, step in chosen:
            u = np.clip(u0[cols] + scale * step, lower[cols], upper[cols])
            batch.append((data, replayed[s].model, own[name], _external(own[name], u), False))
        fits = []
        for (s, name, _, _), job, predicted in zip(chosen, batch, mapper(predict_job, batch),
                                                   strict=True):
            raw = residuals(data, predicted)
            fits.append(RunFit([*soil, *own[name]], [*soil_fits[s].values, *job[3]],
                               float(np.sum(weighted(data, raw) ** 2)), raw, predicted))
        return fits

    tried = fits_at(1.0, trials)
    worse = [k for k, (s, *_) in enumerate(trials) if tried[k].chi2 >= soil_fits[s].chi2]
    for k, backtracked in zip(worse, fits_at(BACKTRACK, [trials[k] for k in worse]),
                              strict=True):
        if backtracked.chi2 < tried[k].chi2:
            tried[k] = backtracked
    result = []
    for name in library:
        mine = [k for k, trial in enumerate(trials) if trial[1] == name]
        calibrated = soil_fits[0]
        best = min((tried[k] for k in mine), key=lambda f: f.chi2, default=calibrated)
        if best.chi2 >= calibrated.chi2:  # no better than the calibration: neutral there
            best = RunFit([*soil, *own[name]],
                          [*calibrated.values, *(p.neutral for p in own[name])],
                          calibrated.chi2, calibrated.raw, calibrated.predicted)
        best.evaluations = len(mine) + sum(1 for j in worse if j in mine)
        result.append((name, best))
    return result


__all__ = ["BACKTRACK", "Columns", "columns", "predict_job", "screen"]
