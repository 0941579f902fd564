"""Every threshold the discrepancy workflow decides by, in one place, each with its source
or, where it is a heuristic, said so (docs/discrepancy.md explains them).

Evidence for an effect (the naming step):

- :data:`ACCEPT_DELTA_BIC` = 10: BIC, twice the log Bayes factor in Schwarz's
  approximation, must fall by at least 10, "very strong" evidence on Kass & Raftery's
  scale (Kass & Raftery 1995, J. Am. Stat. Assoc. 90:773–795, §3.2).
- :data:`STRONG_DELTA_BIC` = 6: the lower edge of "strong" on the same scale (6–10).
- :data:`AMBIGUITY_DELTA_BIC` = 2: two candidates closer than this are "not worth more
  than a bare mention" apart on the same scale (0–2).
- :data:`CI_LEVEL` = 0.95: the confidence level of every interval (convention).
- :data:`HOLDOUT_GAIN_SE` = 2: a held-out gain counts only when it is at least two
  standard errors of the paired per-point differences (with at least
  :data:`MIN_GROUPS_FOR_GROUP_SPREAD` = 5 held-out groups, of their per-group sums if
  that is larger). Heuristic: for normal differences about a one-sided 2.3 % level; the
  5 because a spread from fewer groups is itself too uncertain to judge by.
- :data:`MIN_EXPLAINED_FRACTION` = 0.8: an effect must explain most of the excess data
  χ² (or leave none the lack-of-fit test detects). Heuristic.
- :data:`SAME_SIGNATURE_COSINE` = 0.95: two refits whose noise-weighted prediction changes
  have at least this cosine change the model the same way. Heuristic.

Detection:

- :data:`DETECTION_ALPHA` = 1e-3: the level of the lack-of-fit, cross-validation and
  held-out-rows tests. Heuristic: small, because several tests are made on every run and
  a false alarm sends the workflow looking for an effect that is not there.
- :data:`MAX_ENTRY_DEG` = 89°: beyond it the rim above the axle would be in the soil and
  eqs. (2)–(13) no longer describe the wheel (geometry, not a tuning).
- :data:`LOCAL_T_THRESHOLD` = 3: a slip band × load cell whose mean noise-weighted
  residual is 3 standard errors from 0 is reported as a place the model misses.
  Heuristic (a reporting aid, never a verdict).
- :data:`BOUND_TOLERANCE` = 1e-4: a parameter within this fraction of its range from a
  bound is "at the bound" (numerical: the optimiser's tolerances are 1e-6).

Designs and noise:

- :data:`MIN_PURE_ERROR_DOF` = 5: replicates give the noise only with at least 5 degrees
  of freedom of pure error (heuristic; below it the F test has almost no power and σ is
  uncertain by more than ±30 %).
- :data:`REPLICATE_SLIP_TOLERANCE` = 0.01, :data:`REPLICATE_LOAD_TOLERANCE` = 10 %,
  :data:`LOAD_GROUP_GAP` = 10 %: what counts as the same slip, the same load, and where a
  new load group starts. Heuristics for test beds that set slip and load approximately.
- :data:`MIN_GROUP_POINTS` = 3: a load group with fewer points is not held out on its own
  (the groups become load bands of equal count). Heuristic.
Fitting:

- :data:`AGREEING_STARTS` = 2, :data:`SAME_OPTIMUM_RTOL` = 1e-5: a calibration tries its
  starts in order and stops once two of them end at the same best optimum (costs within
  1e-5 of each other; least squares stops at ftol 1e-6). Heuristic: the remaining starts
  guard against a local optimum, which two starts from different places agreeing on
  makes unlikely; on the self-test's baselines the extra starts never lowered it.
- A cross-validation fold whose training set has no more measured values than free
  parameters is refused (it cannot be fitted), and a candidate that leaves no degree of
  freedom is not tested ("too few points to tell"): arithmetic, not thresholds.
"""

from __future__ import annotations

ACCEPT_DELTA_BIC = 10.0
STRONG_DELTA_BIC = 6.0
AMBIGUITY_DELTA_BIC = 2.0
CI_LEVEL = 0.95
HOLDOUT_GAIN_SE = 2.0
MIN_GROUPS_FOR_GROUP_SPREAD = 5
MIN_EXPLAINED_FRACTION = 0.8
SAME_SIGNATURE_COSINE = 0.95

DETECTION_ALPHA = 1e-3
MAX_ENTRY_DEG = 89.0
LOCAL_T_THRESHOLD = 3.0
BOUND_TOLERANCE = 1e-4

MIN_PURE_ERROR_DOF = 5
REPLICATE_SLIP_TOLERANCE = 0.01
REPLICATE_LOAD_TOLERANCE = 0.10
LOAD_GROUP_GAP = 0.10
MIN_GROUP_POINTS = 3

AGREEING_STARTS = 2
SAME_OPTIMUM_RTOL = 1e-5
