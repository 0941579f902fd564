"""Grousers (lugs, paddles): the soil is sheared at the grouser tips, not at the rim.

Model form (Ding et al. 2011, J. Terramechanics 48(1):27–45, "Experimental study and
analysis on driving wheels' performance for planetary exploration rovers moving in
deformable soil"; the same tip-shear assumption in Jia, Smith & Peng 2012, Robotica
30:491–503): an equivalent shearing radius r_s = r + λ·h, with h the grouser height and λ
the grouser effect coefficient, used both in the shear displacement of eq. (2),
j = r_s·[θf − θ − (1 − s)(sin θf − sin θ)], and in the shear-stress integrals,

    DP = r_s·b·∫τ cos θ dθ − r·b·∫σ sin θ dθ,   T = r_s²·b·∫τ dθ,
    W  = r·b·∫σ cos θ dθ + r_s·b·∫τ sin θ dθ.

In the kernel: ``shear_radius_m`` r_s in j, and ``shear_gain`` g = r_s/r on τ in eqs. (3)
and (4) and g² on the torque (5). Under vertical balance the entry angle is balanced on
the unscaled eq. (3): the scaled vertical force is reported, not re-balanced.
"""

from __future__ import annotations

from dataclasses import replace

from .base import Effect


class Grouser(Effect):
    def to_kernel(self, value, terms, parameters, options):
        return replace(terms, shear_radius_m=terms.shear_radius_m + value,
                       shear_gain=1.0 + value / parameters.wheel.radius_m)


GROUSER = Grouser(
    name="grouser",
    parameter="shear_radius_gain_m",
    unit="m",
    default=0.0,
    range=(0.0, 0.03),
    channels=("drawbar_pull_N", "torque_Nm"),
    description="Lugs shear the soil at their tips: shearing radius r_s = r + λ·h in eq. (2) "
                "and in the shear integrals of (3)–(5).",
    source="Ding et al. 2011, J. Terramechanics 48:27–45 (r_s = r + λh); "
           "Jia, Smith & Peng 2012, Robotica 30:491–503",
    scope="wheel",
)
