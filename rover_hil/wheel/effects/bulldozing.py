"""Bulldozing: the soil wedge pushed ahead of a sunken wheel resists its travel.

Model form: Bekker's bulldozing resistance (Bekker 1956, Theory of Land Locomotion; Wong,
Theory of Ground Vehicles, 4th ed. 2008, §2.4 and §4.1),

    R_b = b·(0.67·c·h·Kc + 0.5·γ·h²·Kγ),

with h the sinkage at the wheel front. For dry, nearly cohesionless sand the cohesive term
is negligible and the frictional one is kept, with its constants lumped into one
bulldozing modulus K_b = 0.5·γ·Kγ: R_b = K_b·b·h². With γ ≈ 15–17 kN/m³ and Kγ from
Hegedus' bulldozing factors, K_b lies between 0 and about 1.2e6 N/m³ for φ up to ≈40°.
The wheel travels forwards whether driving or braking, so R_b always reduces the drawbar
pull; it acts on the rim's front face and is taken as a pure resistance, as in Wong, so
the torque is unchanged. In the kernel: ``bulldozing_N_m3`` = K_b, with h = hs + hk.
"""

from __future__ import annotations

from dataclasses import replace

from .base import Effect


class Bulldozing(Effect):
    def to_kernel(self, value, terms, parameters, options):
        return replace(terms, bulldozing_N_m3=value)


BULLDOZING = Bulldozing(
    name="bulldozing",
    parameter="bulldozing_modulus_N_m3",
    unit="N/m^3",
    default=0.0,
    range=(0.0, 1.2e6),
    channels=("drawbar_pull_N",),
    description="Frontal soil wedge resists travel: R_b = K_b·b·h² subtracted from the "
                "drawbar pull (Bekker's frictional bulldozing term).",
    source="Bekker 1956, Theory of Land Locomotion; Wong 2008, Theory of Ground Vehicles, "
           "4th ed., §2.4",
)
