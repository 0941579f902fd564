"""The discrepancy workflow: calibrate, detect, localise, name, and show the gap shrink.

1. Calibrate (:mod:`.baseline`) the baseline's soil parameters (bounded weighted least
   squares, several starts) with noise estimated from the data (:mod:`.noise`); refused
   when there are no more measured values than free parameters.
2. Detect (:mod:`.detect`) misfit: lack of fit against the noise, cross-validation by
   experiment or load (:mod:`.diagnostics`), explicit held-out rows against the noise.
   Soil parameters pressed against a bound are findings reported beside the verdict
   (with the ``--bound`` that would widen them), not misfit.
3. Localise the residuals by channel, slip band and load.
4. Name (:mod:`.naming`): refit with each library effect in turn. An effect is accepted
   only if all of these hold (the evidence is kept for every candidate, :mod:`.candidates`);
   every threshold is defined with its source in :mod:`.thresholds`, and every test
   uses the data χ² alone (a prior's penalty relieved is not evidence) on one noise
   scale, the channels' σ:
   - BIC falls by at least :attr:`Settings.accept_delta_bic` (10: "very strong" on
     Kass & Raftery's 1995 scale, J. Am. Stat. Assoc. 90:773–795);
   - its 95 % confidence interval (clipped to the range) excludes the effect's neutral
     value;
   - its value is not pressed against a bound of its physically plausible range;
   - it explains what is wrong, not just some of it: at least 80 % of the excess data
     misfit, or enough that the lack-of-fit test no longer detects misfit (two effects
     that only together explain it are accepted as a pair, each strong given the other);
   - the cross-validated held-out error falls by more than its spread
     (:attr:`Settings.holdout_gain_se` standard errors of the paired gain), with fold
     fits that never saw their held-out points;
   - a design with no degree of freedom left for it is "too few points to tell".
   Two that pass and explain the data equally well are "ambiguous", and the measurement
   that best tells them apart is proposed (:mod:`.ambiguity`). "Equally well" means:
   their BICs lie within :attr:`Settings.ambiguity_delta_bic` (2, "not worth more than a
   bare mention"), or within :attr:`Settings.strong_delta_bic` (6, below "strong") while
   the two change the model's predictions in the same way (cosine of the noise-weighted
   prediction changes ≥ :attr:`Settings.same_signature_cosine`), so that what separates
   them is the model's other errors, not the effects; and their joint fit is no better
   than the best alone (two effects that add up are both kept, one per round). The
   search repeats for a second effect on top of the first.
5. Before/after: error on held-out points never used in fitting (explicit ``holdout``
   rows, or each group held out in turn), and the soil parameters' shift (:mod:`.result`).
   Explicit held-out rows that the named effects predict worse, beyond the spread of
   that loss, withdraw them; a gain within its spread is flagged as not confirmed.

The verdict (:mod:`.verdict`) is one of :data:`VERDICTS`: ``named`` (effects accepted),
``ambiguous``, ``unexplained`` (misfit that no library effect explains) or ``none``.
"""

from __future__ import annotations

import time

from rover_hil.wheel.model import WheelModel

from .baseline import calibrate_baseline, prepare
from .candidates import Candidate
from .dataset import Dataset
from .detect import detect
from .naming import name_effects
from .plausibility import check_against_model
from .result import DiscrepancyResult
from .settings import Settings
from .verdict import VERDICTS, conclude

__all__ = ["VERDICTS", "Candidate", "DiscrepancyResult", "Settings", "run_discrepancy"]


def run_discrepancy(dataset: Dataset, start_model: WheelModel,
                    held_out: Dataset | None = None,
                    settings: Settings | None = None) -> DiscrepancyResult:
    settings = settings or Settings()
    timings = {}
    t_start = time.perf_counter()
    setup = prepare(dataset, start_model, settings)
    checked = check_against_model(dataset, start_model, held_out)

    # 1. Calibrate.
    fit, noise = calibrate_baseline(dataset, start_model, setup, settings)
    timings["calibrate"] = time.perf_counter() - t_start

    # 2–3. Detect, localise.
    t0 = time.perf_counter()
    grouping, baseline = detect(dataset, fit, noise, settings, held_out)
    timings["detect"] = time.perf_counter() - t0

    # 4. Name.
    t0 = time.perf_counter()
    naming = name_effects(dataset, setup, baseline, grouping, noise, settings, held_out)
    timings["name"] = time.perf_counter() - t0
    baseline = naming.baseline  # refined, if a first-round candidate found a better optimum

    # 5. Verdict.
    verdict, final, unexplained = conclude(naming, grouping, noise, settings, held_out)
    timings["total"] = time.perf_counter() - t_start
    return DiscrepancyResult(
        verdict=verdict, dataset=dataset, held_out=held_out, start_model=start_model,
        baseline=baseline, final=final, accepted=naming.accepted, candidates=naming.candidates,
        noise=noise, grouping=grouping, ambiguity=naming.ambiguity, unexplained=unexplained,
        settings=settings, timings=timings, messages=checked + setup.messages + naming.messages,
        rows_check=naming.rows_check,
    )
