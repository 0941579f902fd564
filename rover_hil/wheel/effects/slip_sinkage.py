"""Slip sinkage: the sinkage exponent grows with slip, n = n0 + n1·|s|.

Model form: Ding, Gao, Deng et al. 2010, "Wheel slip-sinkage and its prediction model of
lunar rover", J. Cent. South Univ. Technol. 17:129–135, and Ding et al. 2011,
J. Terramechanics 48:27–45, where n = n0 + n1·s fitted single-wheel tests on lunar soil
simulant; |s| here because the kernel's kinetic sinkage uses |s| for braking too. The
exponent enters the static sinkage (10), the peak stress (8) and σ(θ) (6), so a wheel that
digs in with slip sinks deeper and meets more compaction resistance. Lyasko 2010
(J. Terramechanics 47:21–31) reviews why sinkage grows with slip. In the kernel:
``n1``, with n → n + n1·|s| wherever n enters.
"""

from __future__ import annotations

from dataclasses import replace

from .base import Effect


class SlipSinkage(Effect):
    def to_kernel(self, value, terms, parameters, options):
        return replace(terms, n1=value)


SLIP_SINKAGE = SlipSinkage(
    name="slip_sinkage",
    parameter="n1",
    unit="1",
    default=0.0,
    range=(0.0, 1.0),
    channels=("sinkage_m", "drawbar_pull_N", "torque_Nm"),
    description="Sinkage exponent grows with slip, n = n0 + n1·|s|: more sinkage and "
                "compaction resistance at high slip.",
    source="Ding et al. 2010, J. Cent. South Univ. Technol. 17:129–135; "
           "Ding et al. 2011, J. Terramechanics 48:27–45",
)
