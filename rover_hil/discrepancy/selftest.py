"""The workflow's self-test: data with a known effect hidden in it, made on several data
designs (:mod:`.designs`); the workflow sees only the data, and a confusion matrix per
design counts what it named (:mod:`.confusion`).

Each design runs every library effect hidden (``seeds`` noise seeds each) and clean data
(``clean_seeds``), through the workflow's public entry point with the default
:class:`.settings.Settings` (or the given overrides, for a threshold sweep). Whether an
effect is *detectable* in a design is a property of the design, not of the workflow: the
noise-free data with the effect are fitted by the baseline model and the χ² left over,
weighted by the design's true noise (the non-centrality λ of the test the workflow has
to make), must reach :data:`.confusion.DETECTABLE_CHI2`. In the ``transfer`` design λ is
that of the second run with its soil free, which undercounts what the carried soil adds.

The work (workflow runs, the transfer design's reference calibrations, λ fits) is spread
over up to two processes, longest first, and ``progress(done, total, text)`` is called as
each piece finishes.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, fields, replace

import numpy as np

from rover_hil.wheel.effects import get_effect
from rover_hil.wheel.model import WheelModel

from .calibrate import FitProblem, calibrate
from .confusion import DETECTABLE_CHI2, FALSE_NAME, classify, confusion, outcome_label
from .designs import DESIGNS, Design
from .parameters import default_soil_parameters, fit_parameter
from .settings import Settings
from .workflow import run_discrepancy

__all__ = ["DETECTABLE_CHI2", "Case", "plan", "run_cases", "run_selftest", "sweep"]

Progress = Callable[[int, int, str], None]
REFERENCE_SEED = 5000  # the transfer design's clean reference runs use other noise


@dataclass(frozen=True)
class Case:
    design: str
    hidden: tuple[tuple[str, float], ...]
    seed: int

    @property
    def truth(self) -> str:
        """The hidden effects' names, each with its value when it is not the design's
        own strength."""
        own = DESIGNS[self.design].strengths
        return "+".join(name if len(self.hidden) > 1 or own.get(name) == value
                        else f"{name}={value:g}" for name, value in self.hidden) or "none"


def _settings(overrides: dict | None, **more) -> Settings:
    return replace(Settings(), **{**(overrides or {}), **more})


def reference_model(design_name: str, carried: tuple[tuple[str, float], ...], seed: int,
                    overrides: dict | None = None) -> WheelModel:
    """The transfer design's starting model: the workflow's model calibrated on a run of
    the reference design with the ``carried`` effects (what a researcher carries to the
    next run on the same soil and rig)."""
    reference = DESIGNS[design_name].reference
    data = reference.dataset(dict(carried), seed=REFERENCE_SEED + seed)
    return run_discrepancy(data, reference.start, settings=_settings(overrides)).final_model


def _reference_key(case: Case) -> tuple | None:
    design = DESIGNS[case.design]
    if design.reference is None:
        return None
    return ("reference", case.design, tuple(design.carried(dict(case.hidden)).items()),
            case.seed)


def run_case(case: Case, overrides: dict | None = None,
             reference: WheelModel | None = None) -> dict:
    design = DESIGNS[case.design]
    dataset = design.dataset(dict(case.hidden), seed=case.seed)
    start = time.perf_counter()
    if design.reference is not None:
        result = run_discrepancy(dataset, reference, settings=_settings(overrides,
                                                                        soil_mode="prior"))
        # The chain's answer: what the first run named and carried, and what this adds.
        named = [n for n, _ in reference.effects] + [c.name for c in result.accepted]
    else:
        result = run_discrepancy(dataset, design.start, settings=_settings(overrides))
        named = [c.name for c in result.accepted]
    hidden = dict(case.hidden)
    return {
        "design": case.design, "hidden": hidden, "truth": case.truth, "seed": case.seed,
        "n_points": dataset.n_points, "verdict": result.verdict, "named": named,
        "added": [c.name for c in result.accepted],
        "values": {c.name: c.value for c in result.accepted},
        "outcome": outcome_label(named, result.verdict),
        "class": classify(hidden, named, result.verdict),
        "seconds": time.perf_counter() - start,
    }


def detectability(design_name: str, hidden: tuple[tuple[str, float], ...]) -> float:
    """χ² that the baseline calibrated on the noise-free data with ``hidden`` in it leaves,
    weighted by the design's true noise; 0 when no measured channel sees the effect. A
    design whose points are drawn at random is judged on seed 0's points."""
    design = DESIGNS[design_name]
    if not any(set(get_effect(n).channels) & set(design.channels) for n, _ in hidden):
        return 0.0
    clean = design.dataset(dict(hidden), noiseless=True)
    names = default_soil_parameters(clean.measured_channels)
    parameters = tuple(fit_parameter(n) for n in names)
    # Per-point σ (an array per channel), so that noise growing with slip weighs as it is.
    problem = FitProblem(clean, design.start, parameters, design.sigma())
    # The true soil is next to the optimum, the workflow's start is where it begins.
    starts = [problem.internal(design.truth()), problem.internal(design.start)]
    return float(calibrate(problem, starts=starts).chi2)


def plan(designs: list[str], seeds: int, clean_seeds: int, first_seed: int = 0,
         strength_scale: float = 1.0) -> list[Case]:
    """Per design: ``clean_seeds`` clean runs, ``seeds`` runs of each effect alone and one
    of each of the design's pairs (none if ``seeds`` is 0), every strength times
    ``strength_scale`` (below 1, to put effects near the edge of detectability)."""
    unknown = [d for d in designs if d not in DESIGNS]
    if unknown:
        raise ValueError(f"unknown self-test design(s) {', '.join(unknown)}; designs: "
                         f"{', '.join(DESIGNS)}")
    out = []
    for name in designs:
        out += [Case(name, (), first_seed + s) for s in range(clean_seeds)]
        for hidden in DESIGNS[name].hidden_cases():
            n = seeds if len(hidden) == 1 else min(seeds, 1)
            scaled = tuple((k, float(f"{v * strength_scale:.6g}")) for k, v in hidden.items())
            out += [Case(name, scaled, first_seed + s) for s in range(n)]
    return out


def _cost(design: Design) -> float:
    """Rough relative cost of a run, to start the longest first."""
    n = design.points(0)[0].size
    return n * (1.0 + 0.5 * len(design.channels)) * (2.0 if design.reference else 1.0)


def _tasks(cases: list[Case], overrides: dict | None):
    """(key, function, arguments, depends-on key) for every piece of work."""
    tasks = []
    references = sorted({_reference_key(c) for c in cases} - {None})
    for key in references:
        tasks.append((key, reference_model, (*key[1:], overrides), None))
    singles = sorted({(c.design, c.hidden) for c in cases if len(c.hidden) == 1})
    for design, hidden in singles:
        tasks.append((("lambda", design, hidden), detectability, (design, hidden), None))
    ordered = sorted(cases, key=lambda c: -_cost(DESIGNS[c.design]))
    for case in ordered:
        tasks.append((("case", case), run_case, (case, overrides), _reference_key(case)))
    return tasks


def _describe(key, value) -> str:
    if key[0] == "case":
        case = key[1]
        return f"{case.design}, {case.truth}, seed {case.seed}: {value['outcome']}"
    if key[0] == "lambda":
        return f"{key[1]}, {key[2][0][0]}: λ = {value:.0f}"
    carried = "+".join(n for n, _ in key[2]) or "clean"
    return (f"{key[1]}, seed {key[3]}: first run ({carried}) named "
            f"{'+'.join(n for n, _ in value.effects) or 'nothing'}")


def _execute(tasks, workers: int, progress: Progress | None) -> dict:
    total = len(tasks)
    done: dict = {}

    def report(key, value):
        done[key] = value
        if progress is not None:
            progress(len(done), total, _describe(key, value))

    def arguments(args, dep):
        return args if dep is None else (*args, done[dep])

    if workers <= 1:
        for key, fn, args, dep in tasks:
            report(key, fn(*arguments(args, dep)))
        return done
    waiting = [t for t in tasks if t[3] is not None]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        running = {pool.submit(fn, *args): key for key, fn, args, dep in tasks if dep is None}
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                report(running.pop(future), future.result())
            ready = [t for t in waiting if t[3] in done]
            waiting = [t for t in waiting if t[3] not in done]
            for key, fn, args, dep in ready:
                running[pool.submit(fn, *arguments(args, dep))] = key
    return done


def run_selftest(designs: list[str] | None = None, seeds: int = 2, clean_seeds: int = 3,
                 first_seed: int = 0, workers: int | None = None,
                 progress: Progress | None = None, overrides: dict | None = None,
                 strength_scale: float = 1.0) -> dict:
    """Every design's runs, their confusion matrices and counts (:func:`.confusion.confusion`).

    ``designs`` default to all of :data:`.designs.DESIGNS`; ``seeds`` per hidden effect,
    ``clean_seeds`` clean runs, seeds counted from ``first_seed``; ``overrides`` replace
    fields of the default :class:`Settings` (for a threshold sweep)."""
    designs = list(designs or DESIGNS)
    return run_cases(plan(designs, seeds, clean_seeds, first_seed, strength_scale), workers,
                     progress, overrides)


def run_cases(cases: list[Case], workers: int | None = None, progress: Progress | None = None,
              overrides: dict | None = None, detectabilities: dict | None = None) -> dict:
    """:func:`run_selftest` on the given cases (see :func:`plan`). ``detectabilities``
    (a report's own, which no setting changes) are reused instead of refitted."""
    start = time.perf_counter()
    _check_overrides(overrides)
    workers = workers or min(2, os.cpu_count() or 1)
    known = dict(detectabilities or {})
    tasks = [t for t in _tasks(cases, overrides) if t[0] not in known]
    done = {**known, **_execute(tasks, workers, progress)}
    results = [done[("case", c)] for c in cases]
    for r, c in zip(results, cases, strict=True):
        lam = done.get(("lambda", c.design, c.hidden))
        r["detectability_chi2"] = lam
        r["detectable"] = None if lam is None else bool(lam >= DETECTABLE_CHI2)
    designs = list(dict.fromkeys(c.design for c in cases))
    return {
        "cases": results,
        "confusion": confusion(results),
        "descriptions": {d: DESIGNS[d].description for d in designs},
        "false_names": sum(r["class"] == FALSE_NAME for r in results),
        "clean_false_names": sum(r["class"] == FALSE_NAME for r in results if not r["hidden"]),
        "runs": len(results),
        "work_items": len(tasks),
        "detectabilities": {k: v for k, v in done.items() if k[0] == "lambda"},
        "seconds": time.perf_counter() - start,
        "run_seconds": float(np.sum([r["seconds"] for r in results])),
        "workers": workers,
        "settings": overrides or {},
    }


def _check_overrides(overrides: dict | None) -> None:
    known = {f.name for f in fields(Settings)}
    bad = sorted(set(overrides or {}) - known)
    if bad:
        raise ValueError(f"unknown setting(s) {', '.join(bad)}; settings: {', '.join(sorted(known))}")


def sweep(name: str, values: list[float] | None = None, **kwargs) -> list[dict]:
    """The self-test at several values of one threshold of :class:`Settings` (default:
    its default value and 0.6× and 1.4× it): per value, false names, misses and right
    names over all designs, and the per-design summaries."""
    _check_overrides({name: None})
    default = getattr(Settings(), name)
    if not isinstance(default, (int, float)) or isinstance(default, bool):
        raise ValueError(f"setting {name} is not a number threshold; sweep one of "
                         + ", ".join(f.name for f in fields(Settings)
                                     if type(getattr(Settings(), f.name)) in (int, float)))
    values = values or [0.6 * default, default, 1.4 * default]
    base = kwargs.pop("overrides", None) or {}
    designs = list(kwargs.pop("designs", None) or DESIGNS)
    cases = plan(designs, kwargs.pop("seeds", 2), kwargs.pop("clean_seeds", 3),
                 kwargs.pop("first_seed", 0), kwargs.pop("strength_scale", 1.0))
    out = []
    known = None
    for value in values:
        report = run_cases(cases, overrides={**base, name: value}, detectabilities=known,
                           **kwargs)
        known = report["detectabilities"]
        summaries = {d: b["summary"] for d, b in report["confusion"].items()}
        out.append({
            "setting": name, "value": value, "default": value == default,
            "false_names": report["false_names"],
            "clean_false_names": report["clean_false_names"],
            "right_detectable": sum(s["right_detectable"] for s in summaries.values()),
            "detectable_runs": sum(s["detectable_runs"] for s in summaries.values()),
            "misses": sum(s["misses"] for s in summaries.values()),
            "right": sum(s["right"] for s in summaries.values()),
            "effect_runs": sum(s["effect_runs"] for s in summaries.values()),
            "designs": summaries, "seconds": report["seconds"],
        })
    return out


def format_sweep(rows: list[dict]) -> str:
    lines = [f"{rows[0]['setting']:>18s}  false names (on clean)  right/detectable  "
             "right/all  misses"]
    for r in rows:
        mark = " (default)" if r["default"] else ""
        lines.append(f"{r['value']:>18.4g}  {r['false_names']:>11d} ({r['clean_false_names']:>3d})"
                     f"  {r['right_detectable']:>10d}/{r['detectable_runs']:<4d}"
                     f"  {r['right']:>4d}/{r['effect_runs']:<4d}  {r['misses']:>6d}{mark}")
    return "\n".join(lines)
