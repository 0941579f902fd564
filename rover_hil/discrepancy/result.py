"""The outcome of a discrepancy run: the baseline and final fits with their evidence, every
candidate tested, and the verdict; and what is written from it: the improved model
(:attr:`DiscrepancyResult.final_model`, carrying its calibration for use as a prior), the
soil parameters' shift, and the summary that ``summary.json`` and the report are made
from (:mod:`.report`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from rover_hil.wheel.effects import LIBRARY, get_effect
from rover_hil.wheel.model import WheelModel

from .calibrate import channel_values
from .candidates import Candidate
from .dataset import Dataset
from .detect import Assessment
from .diagnostics import Grouping
from .noise import NoiseEstimate
from .parameters import fit_parameter, get_value
from .settings import Settings


@dataclass
class DiscrepancyResult:
    verdict: str
    dataset: Dataset
    held_out: Dataset | None
    start_model: WheelModel
    # The baseline and final fits, each with its cross-validation, misfit detection and
    # localised residuals.
    baseline: Assessment
    final: Assessment
    accepted: list[Candidate]
    candidates: list[Candidate]
    noise: dict[str, NoiseEstimate]
    grouping: Grouping
    ambiguity: dict | None
    unexplained: dict | None
    settings: Settings
    timings: dict
    messages: list[str] = field(default_factory=list)
    # Explicit held-out rows: the final model against the baseline on them (None without).
    rows_check: dict | None = None

    @property
    def final_model(self) -> WheelModel:
        """The improved model, carrying its calibration (for use as a prior) and, for
        every soil effect tested and not added, what these data said about its value."""
        record = self.final.fit.calibration_record()
        estimates = {}
        for c in sorted(self.candidates, key=lambda c: c.round):
            if c.accepted or get_effect(c.name).scope != "soil" or c.partner:
                continue
            # The joint record (soil and effect together): on the same soil, a later run
            # must agree with the combination these data pinned down, not just the effect.
            estimates[c.name] = c.fit.calibration_record()
        accepted = {n for n, _ in self.final.fit.model.effects}
        record["effect_estimates"] = {k: v for k, v in estimates.items() if k not in accepted}
        start = self.start_model.parameters.name
        parameters = replace(
            self.final.fit.model.parameters,
            name=start if start.startswith("calibrated") else f"calibrated from {start}",
            description=(f"soil calibrated by rover-hil discrepancy on {self.dataset.source} "
                         f"({self.dataset.n_points} points), starting from {start}; verdict "
                         f"{self.verdict}"),
        )
        return replace(self.final.fit.model, parameters=parameters, calibration=record)

    def rig_estimates(self) -> dict[str, dict]:
        """What these data say about each instrument effect of the test bed (value and
        standard error), for a later run on the same rig (``rig.json``, ``--rig``): the
        accepted value, else the first-round fit's; estimates passed in and not tested
        here are carried on unchanged."""
        out = {name: {"value": value, "se": se, "from": "carried over (not tested here)"}
               for name, (value, se) in self.settings.rig.items()}
        final = self.final.fit
        for name, value in final.model.effects:
            if get_effect(name).scope == "instrument" and name in final.problem.names:
                out[name] = {"value": value, "se": final.standard_error(name),
                             "from": f"{self.dataset.source} (accepted)"}
        accepted = {n for n, _ in final.model.effects}
        for c in sorted(self.candidates, key=lambda c: c.round):
            if (get_effect(c.name).scope != "instrument" or c.name in accepted or c.partner
                    or c.round != 1):
                continue
            se = c.fit.standard_error(c.name)
            if math.isfinite(se) and se > 0:
                out[c.name] = {"value": c.value, "se": se,
                               "from": f"{self.dataset.source} (tested, not added)"}
        return out

    def held_out_rmse(self, model: WheelModel) -> dict[str, float] | None:
        if self.held_out is None:
            return None
        return _rmse(model, self.held_out, self.baseline.fit.problem.channels)

    def parameter_shifts(self) -> list[dict]:
        rows = []
        baseline, final = self.baseline.fit, self.final.fit
        base_values = baseline.values()
        final_values = final.values()
        for name, before in base_values.items():
            if name in LIBRARY or name not in final_values:
                continue
            after = final_values[name]
            se = baseline.standard_error(name)
            se_after = final.standard_error(name)
            combined = math.hypot(se, se_after) if np.isfinite(se) and np.isfinite(se_after) \
                else math.nan
            rows.append({
                "name": name,
                "unit": fit_parameter(name).unit,
                "start": get_value(self.start_model, name),
                "baseline": before,
                "baseline_ci": list(baseline.confidence_interval(name)),
                "final": after,
                "final_ci": list(final.confidence_interval(name)),
                "shift": after - before,
                "relative_shift": (after - before) / before if before else None,
                "shift_in_sigma": ((after - before) / combined
                                   if combined and np.isfinite(combined) else None),
            })
        return rows

    def summary(self) -> dict:
        channels = self.baseline.fit.problem.channels
        start_fit = _rmse(self.start_model, self.dataset, channels)
        start_holdout = (self.held_out_rmse(self.start_model) if self.held_out is not None
                         else start_fit)
        holdout_kind = ("rows" if self.held_out is not None
                        else f"cross-validation by {self.grouping.kind}")

        def block(assessment: Assessment) -> dict:
            fit, cv, detection = assessment.fit, assessment.cv, assessment.detection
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
                "bound_findings": detection["bound_findings"],
                # Per point, model − measured when its group was held out (null where
                # the point was not scored), in the order of the fitted data.
                "cv_residuals": {c: [float(x) for x in r] for c, r in cv.residuals.items()},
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
            "baseline": block(self.baseline),
            "final": block(self.final),
            "holdout": {"kind": holdout_kind,
                        "n_points": (self.held_out.n_points if self.held_out is not None
                                     else self.dataset.n_points),
                        "groups": [self.grouping.names[k] for k in sorted(self.grouping.names)]},
            "parameter_shifts": self.parameter_shifts(),
            "noise": [self.noise[c].to_dict(c) for c in channels],
            "detection": self.baseline.detection,
            "findings": [f["text"] for f in self.final.detection["bound_findings"]],
            "notes": self.baseline.detection["notes"],
            "held_out_rows_check": self.rows_check,
            "noise_scale": ("one σ per channel for every test (CIs, BIC, lack of fit, "
                            "held-out comparisons), never rescaled by a fit's reduced χ²"),
            "rig_estimates": self.rig_estimates(),
            "localisation": self.baseline.localisation["flagged"][:12],
            "final_localisation": self.final.localisation["flagged"][:12],
            "ambiguous": self.ambiguity,
            "unexplained": self.unexplained,
            "data": {"source": self.dataset.source, "n_points": self.dataset.n_points,
                     "channels": list(channels),
                     "slip_range": [float(self.dataset.slip.min()), float(self.dataset.slip.max())],
                     "load_range_N": [float(self.dataset.load_N.min()),
                                      float(self.dataset.load_N.max())]},
            "settings": {"soil_parameters": list(self.baseline.fit.problem.names),
                         "soil_mode": self.settings.soil_mode,
                         "library": [c for c in (self.settings.library or LIBRARY)],
                         "accept_delta_bic": self.settings.accept_delta_bic,
                         "ambiguity_delta_bic": self.settings.ambiguity_delta_bic,
                         "strong_delta_bic": self.settings.strong_delta_bic,
                         "same_signature_cosine": self.settings.same_signature_cosine,
                         "min_explained_fraction": self.settings.min_explained_fraction,
                         "detection_alpha": self.settings.detection_alpha,
                         "holdout_gain_se": self.settings.holdout_gain_se,
                         "rig": {k: list(v) for k, v in self.settings.rig.items()},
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
