"""The workflow's self-test: data with a known effect hidden in it, the workflow sees only
the data, and a confusion matrix counts what it named.

Cases: each library effect at a weak and a strong strength, no effect, and pairs of
effects, each with several noise seeds (:mod:`.synthetic` makes the data). Whether a
strength is *detectable* is a property of the data design, not of the workflow: the
noise-free data with the effect are fitted by the baseline model, and the χ² left over
(the non-centrality λ of the test the workflow has to make) must reach
:data:`DETECTABLE_CHI2`. Only detectable cases count towards the required rate of correct
names.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

from rover_hil.wheel.model import WheelModel

from .calibrate import FitProblem, calibrate
from .parameters import default_soil_parameters, fit_parameter
from .synthetic import NOMINAL_NOISE, make_dataset
from .workflow import Settings, run_discrepancy

# Weak strengths sit near the edge of detectability with the synthetic design; strong
# ones well beyond it.
STRENGTHS = {
    "grouser": (0.003, 0.01),
    "slip_sinkage": (0.05, 0.3),
    "bulldozing": (3e4, 1e5),
    "exit_angle": (0.05, 0.2),
    "dp_sensor_offset": (0.5, 1.5),
    "sinkage_sensor_offset": (0.001, 0.003),
    "torque_sensor_offset": (0.02, 0.06),
}
PAIRS = (
    {"grouser": 0.01, "dp_sensor_offset": 1.0},
    {"slip_sinkage": 0.2, "torque_sensor_offset": 0.05},
    {"bulldozing": 1e5, "sinkage_sensor_offset": 0.003},
)
# λ of a 1-parameter test whose threshold is ΔBIC ≥ 10 (Δχ² ≥ 10 + ln N ≈ 14) is met
# at least 9 times in 10 from λ ≈ 40; 60 leaves room for the noise estimate's own error.
DETECTABLE_CHI2 = 60.0


@dataclass(frozen=True)
class Case:
    hidden: tuple[tuple[str, float], ...]
    seed: int

    @property
    def label(self) -> str:
        return "+".join(name for name, _ in self.hidden) or "none"


def outcome_label(summary_effects: list[str], verdict: str) -> str:
    if verdict == "named":
        return "+".join(sorted(summary_effects))
    return verdict


def run_case(case: Case) -> dict:
    dataset = make_dataset(dict(case.hidden), seed=case.seed)
    start = time.perf_counter()
    result = run_discrepancy(dataset, WheelModel(), settings=Settings())
    named = [c.name for c in result.accepted]
    return {
        "hidden": dict(case.hidden), "label": case.label, "seed": case.seed,
        "verdict": result.verdict, "named": named,
        "values": {c.name: c.value for c in result.accepted},
        "outcome": outcome_label(named, result.verdict),
        "seconds": time.perf_counter() - start,
    }


def detectability(hidden: dict[str, float]) -> float:
    """χ² the calibrated baseline leaves on noise-free data with ``hidden`` in it."""
    clean = make_dataset(hidden, noise={c: 0.0 for c in NOMINAL_NOISE})
    names = default_soil_parameters(clean.measured_channels)
    problem = FitProblem(clean, WheelModel(), tuple(fit_parameter(n) for n in names),
                         dict(NOMINAL_NOISE))
    return calibrate(problem, starts=6).chi2


def cases(seeds: int = 5, none_seeds: int = 10, pair_seeds: int = 3) -> list[Case]:
    out = [Case((), seed) for seed in range(none_seeds)]
    for name, strengths in STRENGTHS.items():
        for value in strengths:
            out += [Case(((name, value),), 100 + seed) for seed in range(seeds)]
    for pair in PAIRS:
        out += [Case(tuple(pair.items()), 200 + seed) for seed in range(pair_seeds)]
    return out


def run_selftest(seeds: int = 5, none_seeds: int = 10, pair_seeds: int = 3,
                 workers: int | None = None) -> dict:
    """Every case, the confusion matrix, and per-effect rates of correct names."""
    start = time.perf_counter()
    all_cases = cases(seeds, none_seeds, pair_seeds)
    workers = workers or min(2, os.cpu_count() or 1)
    strengths = sorted({c.hidden for c in all_cases if len(c.hidden) == 1})
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(run_case, all_cases, chunksize=2))
            lambdas = dict(zip(strengths, pool.map(detectability,
                                                   [dict(h) for h in strengths]), strict=True))
    else:
        results = [run_case(c) for c in all_cases]
        lambdas = {h: detectability(dict(h)) for h in strengths}
    for r in results:
        key = tuple(r["hidden"].items())
        r["detectability_chi2"] = lambdas.get(key)
        r["detectable"] = None if key not in lambdas else lambdas[key] >= DETECTABLE_CHI2
    matrix: dict[str, Counter] = {}
    for r in results:
        row = r["label"] if len(r["hidden"]) != 1 else (
            f"{r['label']}={next(iter(r['hidden'].values())):g}")
        matrix.setdefault(row, Counter())[r["outcome"]] += 1
    rates = {}
    for name in STRENGTHS:
        relevant = [r for r in results if list(r["hidden"]) == [name] and r["detectable"]]
        correct = sum(r["outcome"] == name for r in relevant)
        rates[name] = {"correct": correct, "detectable_cases": len(relevant),
                       "rate": correct / len(relevant) if relevant else None}
    none_cases = [r for r in results if not r["hidden"]]
    return {
        "cases": results,
        "matrix": {row: dict(counts) for row, counts in matrix.items()},
        "rates": rates,
        "none_added": sum(bool(r["named"]) for r in none_cases),
        "none_cases": len(none_cases),
        "detectability": {f"{h[0][0]}={h[0][1]:g}": lam for h, lam in lambdas.items()},
        "seconds": time.perf_counter() - start,
        "workers": workers,
    }


_SHORT = {"grouser": "grou", "slip_sinkage": "slsk", "bulldozing": "bull",
          "exit_angle": "exit", "dp_sensor_offset": "dpo", "sinkage_sensor_offset": "sko",
          "torque_sensor_offset": "tqo", "none": "none", "unexplained": "unexp",
          "ambiguous": "ambig"}


def _short(label: str) -> str:
    return "+".join(_SHORT.get(part, part) for part in label.split("+"))


def format_matrix(report: dict) -> str:
    """The confusion matrix as a text table: hidden effect (rows) × outcome (columns),
    with short column names and a legend."""
    columns = sorted({o for counts in report["matrix"].values() for o in counts},
                     key=lambda o: (o.count("+"), o))
    width = max(5, *(len(_short(c)) for c in columns))
    rows = list(report["matrix"])
    row_width = max(len(r) for r in rows) + 2
    lines = [" " * row_width + " ".join(f"{_short(c):>{width}}" for c in columns)]
    for row in rows:
        lam = report["detectability"].get(row)
        below = "" if lam is None or lam >= DETECTABLE_CHI2 else ", below detectable"
        tag = "" if lam is None else f"  (λ = {lam:.0f}{below})"
        lines.append(f"{row:<{row_width}}" + " ".join(
            f"{report['matrix'][row].get(c, 0) or '.':>{width}}" for c in columns) + tag)
    used = sorted({part for c in columns for part in c.split("+")})
    lines.append("columns: " + ", ".join(f"{_SHORT.get(u, u)} = {u}" for u in used))
    return "\n".join(lines)
