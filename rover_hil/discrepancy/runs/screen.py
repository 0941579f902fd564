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
from .fit import (
    INITIAL_STEP,
    Param,
    RunData,
    RunFit,
    difference_jobs,
    effect_params,
    predict_job,
    residuals,
    weighted,
)

BACKTRACK = 0.25  # of the step, where the full step made the fit worse


def _internal(params: list[Param], values) -> np.ndarray:
    return np.array([p.to_internal(v) for p, v in zip(params, values, strict=True)])


def _external(params: list[Param], u) -> list[float]:
    return [p.from_internal(x) for p, x in zip(params, u, strict=True)]


@dataclass
class SoilScreen:
    """The screen from one soil (its ``fit``, every effect neutral): the Jacobian's
    replays (``jobs``, their ``steps`` in internal units, once replayed ``predicted``),
    then the linearised steps worth replaying (``trials``: name and step, in internal
    units) and the replays at them (``tried``)."""

    fit: RunFit
    model: WheelModel
    own: dict[str, list[Param]]
    jobs: list
    steps: list[float]
    predicted: list | None = None
    trials: list | None = None
    tried: list | None = None


def soil_screen(data: RunData, model: WheelModel, soil: list[Param], soil_fit: RunFit,
                library: list[str]) -> SoilScreen:
    """The screen from ``soil_fit``'s soil, its Jacobian's replays to hand to a mapper."""
    m = set_values(model, {p.name: v for p, v in zip(soil, soil_fit.values, strict=True)})
    own = {name: effect_params(name) for name in library}
    effects = [p for name in library for p in own[name]]
    jobs, steps = difference_jobs(data, m, effects, [p.neutral for p in effects], INITIAL_STEP)
    return SoilScreen(soil_fit, m, own, jobs, steps)


def linear_steps(data: RunData, screen: SoilScreen, target_chi2: float, needed) -> None:
    """Every candidate's step from the replayed Jacobian, on the channels' present σ: the
    bounded least-squares minimum of its linearised residuals, kept only if that
    promises χ² below ``target_chi2 − needed(k)`` (k: the candidate's parameters)."""
    r0 = weighted(data, screen.fit.raw)
    J = np.column_stack([(weighted(data, residuals(data, predicted)) - r0) / h
                         for predicted, h in zip(screen.predicted, screen.steps, strict=True)])
    screen.trials, first = [], 0
    for name, params in screen.own.items():
        cols = list(range(first, first + len(params)))
        first += len(params)
        u0, lower, upper = _box(params)
        solution = lsq_linear(J[:, cols], -r0, method="bvls", bounds=(lower - u0, upper - u0))
        if 2.0 * solution.cost < target_chi2 - needed(len(cols)):
            screen.trials.append((name, solution.x))


def _box(params: list[Param]):
    u0 = _internal(params, [p.neutral for p in params])
    return (u0, np.array([p.to_internal(p.lower) for p in params]),
            np.array([p.to_internal(p.upper) for p in params]))


def trial_jobs(data: RunData, screen: SoilScreen, scale: float = 1.0, trials=None) -> list:
    """The replays at ``scale`` of the steps (of ``trials``, by default all)."""
    jobs = []
    for name, step in screen.trials if trials is None else trials:
        params = screen.own[name]
        u0, lower, upper = _box(params)
        jobs.append((data, screen.model, params,
                     _external(params, np.clip(u0 + scale * step, lower, upper)), False))
    return jobs


def screen(data: RunData, soil: list[Param], screens: list[SoilScreen],
           mapper) -> list[tuple[str, RunFit]]:
    """Every candidate's screened fit (module docstring) from the ``screens`` (the first
    from the calibration, each with its steps, `linear_steps`), as a fit of the soil and
    the effect, in the library's order; the full steps not yet replayed are replayed,
    then a quarter step where the full one made the fit worse than its soil's."""
    missing = [k for k, sc in enumerate(screens) if sc.tried is None]
    jobs = [trial_jobs(data, screens[k]) for k in missing]
    done = iter(mapper(predict_job, [job for part in jobs for job in part]))
    for k, part in zip(missing, jobs, strict=True):
        screens[k].tried = [next(done) for _ in part]

    def as_fit(sc: SoilScreen, name: str, job, predicted) -> RunFit:
        raw = residuals(data, predicted)
        return RunFit([*soil, *sc.own[name]], [*sc.fit.values, *job[3]],
                      float(np.sum(weighted(data, raw) ** 2)), raw, predicted, evaluations=1)

    tried = [(sc, name, as_fit(sc, name, job, predicted))
             for sc in screens
             for (name, _), job, predicted in zip(sc.trials, trial_jobs(data, sc), sc.tried,
                                                  strict=True)]
    worse = [k for k, (sc, _, f) in enumerate(tried) if f.chi2 >= sc.fit.chi2]
    again = [job for k in worse
             for job in trial_jobs(data, tried[k][0], BACKTRACK,
                                   [t for t in tried[k][0].trials if t[0] == tried[k][1]])]
    for k, job, predicted in zip(worse, again, mapper(predict_job, again), strict=True):
        sc, name, first = tried[k]
        backtracked = as_fit(sc, name, job, predicted)
        backtracked.evaluations = 2
        if backtracked.chi2 < first.chi2:
            tried[k] = (sc, name, backtracked)
        else:
            first.evaluations = 2
    calibrated = screens[0].fit
    result = []
    for name, params in screens[0].own.items():
        mine = [f for _, n, f in tried if n == name]
        best = min(mine, key=lambda f: f.chi2, default=calibrated)
        if best.chi2 >= calibrated.chi2:  # no better than the calibration: neutral there
            best = RunFit([*soil, *params], [*calibrated.values, *(p.neutral for p in params)],
                          calibrated.chi2, calibrated.raw, calibrated.predicted)
        best.evaluations = sum(f.evaluations for f in mine)  # its own, besides the Jacobians'
        result.append((name, best))
    return result


__all__ = ["BACKTRACK", "SoilScreen", "linear_steps", "screen", "soil_screen", "trial_jobs"]
