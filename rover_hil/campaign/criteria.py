"""What a run must meet: ``METRIC OP NUMBER`` (``max_slip < 0.9``, ``distance_m > 1.5``,
``watchdog_trips == 0``), over the metrics of `rover_hil.campaign.metrics.METRICS`.

A run that could not finish (``error`` in its row) meets no criterion.
"""

from __future__ import annotations

import math
import operator
import re
from dataclasses import dataclass

from .axes import CampaignError
from .metrics import METRICS

OPERATORS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge,
             "==": operator.eq, "!=": operator.ne}
_FORM = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|==|!=|<|>)\s*(\S+)\s*$")


@dataclass(frozen=True)
class Criterion:
    metric: str
    op: str
    bound: float

    @property
    def text(self) -> str:
        return f"{self.metric} {self.op} {self.bound:g}"

    @property
    def column(self) -> str:
        """The table's pass/fail column of this criterion."""
        return f"pass[{self.text}]"

    def met(self, metrics: dict) -> bool:
        value = metrics.get(self.metric)
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return False
        return bool(OPERATORS[self.op](value, self.bound))

    def margin(self, metrics: dict) -> float:
        """How far inside the bound the run is (negative: how far outside), in the metric's
        unit; -inf for a run without the metric."""
        value = metrics.get(self.metric)
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return -math.inf
        if self.op in ("<", "<="):
            return self.bound - value
        if self.op in (">", ">="):
            return value - self.bound
        return -abs(value - self.bound) if self.op == "==" else abs(value - self.bound)


def parse_criterion(text: str, where: str) -> Criterion:
    match = _FORM.match(text)
    if match is None:
        raise CampaignError(f"{where} {text!r} is not METRIC OP NUMBER (OP one of "
                            f"{' '.join(OPERATORS)}), e.g. \"max_slip < 0.9\"")
    metric, op, bound_text = match.groups()
    if metric not in METRICS:
        raise CampaignError(f"{where} {text!r}: unknown metric {metric!r}; the metrics are "
                            f"{', '.join(METRICS)}")
    try:
        bound = float(bound_text)
    except ValueError:
        raise CampaignError(f"{where} {text!r}: {bound_text!r} is not a number") from None
    if not math.isfinite(bound):
        raise CampaignError(f"{where} {text!r}: the bound must be a finite number")
    return Criterion(metric, op, bound)


__all__ = ["OPERATORS", "Criterion", "parse_criterion"]
