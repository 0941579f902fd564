"""Constants that more than one layer needs, one copy each. Units are SI throughout.

The wheel order is the one of the wire protocol and the paper: its wheels 1–4 are
front-left, front-right, rear-left, rear-right, so that (1, 4) and (2, 3) are the diagonal
pairs of its Fig. 10. Per-wheel names everywhere (message fields, truth-log columns,
diagnostics) end in these suffixes, in this order.
"""

from __future__ import annotations

GRAVITY_M_S2 = 9.81
WHEELS: tuple[str, ...] = ("fl", "fr", "rl", "rr")

__all__ = ["GRAVITY_M_S2", "WHEELS"]
