"""Step 5 of the workflow: the verdict, and what is left unexplained.

The verdict is ``named`` when effects were accepted, else ``ambiguous`` when two explain
the data equally well, else ``unexplained`` when the baseline misfits and no library
effect passes, else ``none``. A parameter at a bound of its range is a finding reported
beside the verdict, never a verdict (:func:`.detect.bound_findings`). The final model is
judged as the baseline was (:mod:`.detect`); when misfit remains (verdict
``unexplained``, or ``named`` with misfit left after the effects), the "unexplained"
block says what remains, where, and why the closest candidate was not accepted.
"""

from __future__ import annotations

from .dataset import CHANNEL_UNITS
from .detect import Assessment, assess
from .diagnostics import Grouping, describe_cell
from .naming import Naming
from .settings import Settings

VERDICTS = ("named", "none", "ambiguous", "unexplained")


def conclude(naming: Naming, grouping: Grouping, noise, settings: Settings,
             held_out=None) -> tuple[str, Assessment, dict | None]:
    """The verdict, the final model judged against the noise, and the unexplained block."""
    final = assess(naming.final, naming.final_cv, grouping, noise, settings, held_out)
    if naming.accepted:
        verdict = "named"
    elif naming.ambiguity is not None:
        verdict = "ambiguous"
    elif naming.baseline.detection["misfit"]:
        verdict = "unexplained"
    else:
        verdict = "none"
    unexplained = None
    if verdict == "unexplained" or (verdict == "named" and final.detection["misfit"]):
        unexplained = _unexplained(naming, final)
    return verdict, final, unexplained


def _unexplained(naming: Naming, final: Assessment) -> dict:
    best_rejected = next((c for c in sorted(naming.candidates, key=lambda c: -c.delta_bic)
                          if not c.accepted), None)
    return {
        "remaining_after": [c.name for c in naming.accepted],
        "reasons": final.detection["reasons"],
        "where": [describe_cell(cell, CHANNEL_UNITS[cell["channel"]])
                  for cell in final.localisation["flagged"][:6]],
        "closest_candidate": None if best_rejected is None else {
            "name": best_rejected.name, "delta_bic": best_rejected.delta_bic,
            "why_not": best_rejected.reasons},
    }
