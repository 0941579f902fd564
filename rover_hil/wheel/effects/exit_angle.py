"""Exit angle: how far behind the lowest point the soil stays in contact with the rim.

Model form: the rear contact angle θr of Wong & Reece 1967 (J. Terramechanics 4(1):81–98,
"Prediction of rigid wheel performance based on the analysis of soil–wheel stresses,
Part I"), where elastic rebound of the soil behind the wheel keeps a rear contact; Wong
2008 (Theory of Ground Vehicles, ch. 5) treats it as a rebound ratio. The paper writes
θr = c3·θf (14). This effect moves the exit further back by a fraction Δ of the entry
angle, θr → θr − Δ·θf, by changing c3 in the way the chosen reading of (14) needs:
c3 + Δ for the ``rebound`` and ``negated`` readings, c3 − Δ for the ``literal`` one. A
longer rear contact adds rear normal stress that pushes the wheel forwards and more rim
to shear on, so it raises both drawbar pull and torque.
"""

from __future__ import annotations

from dataclasses import replace

from .base import Effect


class ExitAngle(Effect):
    def to_kernel(self, value, terms, parameters, options):
        sign = -1.0 if options.exit_angle == "literal" else 1.0
        return replace(terms, c3=terms.c3 + sign * value)


EXIT_ANGLE = ExitAngle(
    name="exit_angle",
    parameter="rear_contact_gain",
    unit="1",
    default=0.0,
    range=(-0.1, 0.5),
    channels=("drawbar_pull_N", "torque_Nm"),
    description="Rear contact / soil rebound: exit angle θr → θr − Δ·θf, a longer rear "
                "contact behind the lowest point.",
    source="Wong & Reece 1967, J. Terramechanics 4(1):81–98; Wong 2008, Theory of Ground "
           "Vehicles, ch. 5",
    conflicts_with=("c3",),
)
