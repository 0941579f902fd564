"""A run's metrics: the ground truth's (`rover_hil.reports.traction.run_metrics`; its
``duration_s`` is ``simulated_s`` here, beside the ``duration_s`` axis a campaign may set)
and what the boards and the station counted (watchdog trips, board faults, reply
timeouts, control cycles)."""

from __future__ import annotations

from rover_hil.reports.traction import run_metrics

_RENAMED = {"duration_s": "simulated_s"}
TRUTH_METRICS = ("simulated_s", "max_slip", "time_slip_above_0_9_s", "distance_m",
                 "final_velocity_m_s", "max_velocity_m_s", "final_sinkage_m", "max_sinkage_m",
                 "energy_J")
COUNT_METRICS = ("watchdog_trips", "board_faults", "reply_timeouts", "control_cycles")
METRICS = TRUTH_METRICS + COUNT_METRICS


def run_row_metrics(summary: dict, truth, board_counters: dict) -> dict:
    """The metrics of one finished run: ``truth`` the plant's log (None for none), the
    station's ``summary``, the boards' ``board_counters``."""
    found = {_RENAMED.get(name, name): value
             for name, value in (run_metrics(truth) if truth is not None else {}).items()}
    if truth is not None and set(found) != set(TRUTH_METRICS):
        raise RuntimeError(f"the truth metrics changed: {sorted(found)}")  # keep METRICS in step
    metrics = {name: float(found.get(name, float("nan"))) for name in TRUTH_METRICS}
    metrics.update(watchdog_trips=int(board_counters.get("watchdog_trips", 0)),
                   board_faults=int(summary.get("faults", 0)),
                   reply_timeouts=int(summary.get("reply_timeouts", 0)),
                   control_cycles=int(summary.get("control_cycles", 0)))
    return metrics


__all__ = ["COUNT_METRICS", "METRICS", "TRUTH_METRICS", "run_row_metrics"]
