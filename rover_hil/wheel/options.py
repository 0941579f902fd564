"""How the printed equations are read: every point they leave open is a model option.

The literal reading (``LITERAL``) and this project's reading (``DEFAULT``) run side by
side, so that what an open point costs can be shown rather than argued:

- ``exit_angle``: ``"literal"`` θr = +c3·θf, as printed (with c3 = 1.1 the exit lies
  beyond the entry and the contact patch folds over itself, so almost nothing is left);
  ``"negated"`` θr = −c3·θf, the sign flipped so the exit lies behind the axle, which
  makes the rear contact longer than the front one; ``"rebound"`` (the default)
  θr = −(c3 − 1)·θf, c3 read as the ratio of the soil's rebound to its deformation, so
  the exit lies a little behind the lowest point, as soil rebound behind a rigid wheel
  on sand is small (Wong 2008, ch. 5).
- ``rear_stress``: ``"wong_reece"`` maps the rear region linearly onto the front one so
  that σ falls to zero at θr (Wong & Reece 1967, the default); ``"mirror"`` reflects
  the front profile about θm, the literal "symmetric".
- ``cohesion_unit``: the printed 0.005 read as ``"Pa"`` (literal) or ``"kPa"`` (default).
- ``vertical_balance``: ``False`` follows the paper's procedure (θf from hs + hk; eq. (3)
  is only reported, in ``vertical_force_N``, and generally differs from the load);
  ``True`` instead solves θf so that eq. (3) equals the given load, and the
  kinetic sinkage reported is whatever the balance implies beyond hs.
- ``static_sinkage``: ``"printed"`` integrand of (10) as printed; ``"projected"`` with
  the cos θ that projects the pressure on the vertical, as in (3).
"""

from __future__ import annotations

from dataclasses import dataclass

EXIT_ANGLE_MODES = ("literal", "negated", "rebound")
REAR_STRESS_MODES = ("wong_reece", "mirror")
COHESION_UNITS = {"Pa": 1.0, "kPa": 1000.0}
STATIC_SINKAGE_MODES = ("printed", "projected")


@dataclass(frozen=True)
class ModelOptions:
    exit_angle: str = "rebound"
    rear_stress: str = "wong_reece"
    cohesion_unit: str = "kPa"
    vertical_balance: bool = False
    static_sinkage: str = "printed"

    def __post_init__(self):
        for name, allowed in (
            ("exit_angle", EXIT_ANGLE_MODES),
            ("rear_stress", REAR_STRESS_MODES),
            ("cohesion_unit", tuple(COHESION_UNITS)),
            ("static_sinkage", STATIC_SINKAGE_MODES),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"model option {name}={getattr(self, name)!r}; choose one of {', '.join(allowed)}"
                )

    def codes(self) -> tuple[int, int, int, int]:
        """Integer flags for the compiled kernel."""
        return (
            EXIT_ANGLE_MODES.index(self.exit_angle),
            REAR_STRESS_MODES.index(self.rear_stress),
            int(self.vertical_balance),
            STATIC_SINKAGE_MODES.index(self.static_sinkage),
        )


DEFAULT = ModelOptions()
LITERAL = ModelOptions(
    exit_angle="literal",
    rear_stress="mirror",
    cohesion_unit="Pa",
    vertical_balance=False,
    static_sinkage="printed",
)

__all__ = ["COHESION_UNITS", "DEFAULT", "EXIT_ANGLE_MODES", "LITERAL", "REAR_STRESS_MODES",
           "STATIC_SINKAGE_MODES", "ModelOptions"]
