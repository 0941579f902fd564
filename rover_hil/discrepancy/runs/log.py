"""A run log as the replay needs it: the duties the host commanded, in force over each
telemetry period, and what the boards measured at the end of it.

The log is the station's ``drive --log`` CSV (`rover_hil.host.recorder`), or a CAN log
turned into one by ``rover-hil can-decode``. Each TELEMETRY row ends a period of board
time; the duties and steering set-points in force over it are those of the last SET_DUTY
row before it. Error and event rows are skipped (and counted); a repeated TELEMETRY (a
lockstep resend's answer, the same board time) adds nothing. A board reset (board time
going back) ends what can be replayed as one run: the log is refused, naming the row.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from protocol import CURRENT_FIELDS, OMEGA_FIELDS, ExternalVelocityFlags
from rover_hil import checks

from ..errors import DiscrepancyError

DUTY_COLUMNS = ("duty_fl", "duty_fr", "duty_rl", "duty_rr")
STEER_COLUMNS = tuple(f"steer_setpoint_{w}_rad" for w in ("fl", "fr", "rl", "rr"))
# The measured channels a run is compared on: log column → channel group (the rover
# effects' ``channels``).
CHANNELS: dict[str, str] = {
    **{name: "omega_rad_s" for name in OMEGA_FIELDS},
    **{name: "current_A" for name in CURRENT_FIELDS},
    "external_velocity_m_s": "velocity_m_s",
    "accel_x_m_s2": "accel_x_m_s2",
    "accel_y_m_s2": "accel_y_m_s2",
    "accel_z_m_s2": "accel_z_m_s2",
    "incline_pitch_rad": "pitch_rad",
}
MAX_ROWS = 5_000_000
VELOCITY_VALID = int(ExternalVelocityFlags.VALID)


@dataclass
class RunLog:
    """``time_s`` (board time at each telemetry), ``duty``/``steer`` (n × 4, in force over
    the period ending there; the first row's are zero), ``measured`` (column → n values,
    NaN where a reading is missing or invalid, or the log has no such column: a rover
    without current sense, say)."""

    path: str
    time_s: np.ndarray
    duty: np.ndarray
    steer: np.ndarray
    measured: dict[str, np.ndarray]
    skipped_rows: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0]) if self.time_s.size else 0.0

    def window(self, start_s: float, end_s: float) -> np.ndarray:
        return (self.time_s >= start_s) & (self.time_s <= end_s)


def _number(row: dict, column: str, where: str) -> float:
    """The column's number in ``row``; NaN where it is blank (a message without it)."""
    text = row.get(column)
    if text in (None, ""):
        return math.nan
    try:
        value = float(text)
    except ValueError:
        raise DiscrepancyError(f"{where}: {column} {text!r} is not a number") from None
    return checks.number(value, f"{where}: {column}", DiscrepancyError)


def read_run_log(path) -> RunLog:
    """The log at ``path``; `DiscrepancyError` (one sentence) if it is not a run log."""
    path = Path(path)
    try:
        handle = open(path, newline="", encoding="utf-8")  # noqa: SIM115 - closed by `with` below
    except OSError as exc:
        raise DiscrepancyError(f"cannot read run log {path}: {exc.strerror}") from None
    times, duties, steers = [], [], []
    measured: dict[str, list[float]] = {c: [] for c in CHANNELS}
    duty, steer = [0.0] * 4, [0.0] * 4
    skipped = 0
    with handle:
        reader = csv.DictReader(handle)
        header = reader.fieldnames or []
        missing = [c for c in ("direction", "msg_type", "time_s", *DUTY_COLUMNS)
                   if c not in header]
        if missing:
            raise DiscrepancyError(f"{path} is not a run log (drive --log or can-decode CSV): "
                                   f"no column {', '.join(missing[:4])}")
        if not any(c in header for c in CHANNELS):
            raise DiscrepancyError(f"{path} has no measured channel to compare "
                                   f"({', '.join(CHANNELS)})")
        try:
            for number, row in enumerate(reader, start=2):
                if number > MAX_ROWS:
                    raise DiscrepancyError(f"{path}: more than {MAX_ROWS} rows")
                where = f"{path} line {number}"
                kind, direction = row.get("msg_type"), row.get("direction")
                if direction == "tx" and kind == "SET_DUTY":
                    duty = [_number(row, c, where) for c in DUTY_COLUMNS]
                    steer = [_number(row, c, where) for c in STEER_COLUMNS]
                    steer = [0.0 if math.isnan(s) else s for s in steer]
                    if any(math.isnan(d) or abs(d) > 1.0 for d in duty):
                        raise DiscrepancyError(f"{where}: a SET_DUTY duty is missing or "
                                               f"outside [-1, 1]")
                elif direction == "rx" and kind == "TELEMETRY":
                    time_s = _number(row, "time_s", where)
                    if math.isnan(time_s):
                        raise DiscrepancyError(f"{where}: a TELEMETRY row has no time_s")
                    if times and time_s < times[-1]:
                        raise DiscrepancyError(
                            f"{where}: board time goes back ({times[-1]:.3f} → {time_s:.3f} s, "
                            f"a board reset); replay one run at a time")
                    if times and time_s == times[-1]:
                        continue  # the same answer again
                    times.append(time_s)
                    duties.append(duty if times[:-1] else [0.0] * 4)
                    steers.append(steer if times[:-1] else [0.0] * 4)
                    flags = _number(row, "external_velocity_flags", where)
                    invalid = math.isfinite(flags) and not int(flags) & VELOCITY_VALID
                    for column in CHANNELS:
                        value = _number(row, column, where)
                        if column == "external_velocity_m_s" and invalid:
                            value = math.nan
                        measured[column].append(value)
                else:
                    skipped += 1
        except csv.Error as exc:
            raise DiscrepancyError(f"{path} is not a readable CSV file ({exc})") from None
        except UnicodeDecodeError:
            raise DiscrepancyError(f"{path} is not a text CSV file") from None
    if len(times) < 10:
        raise DiscrepancyError(f"{path}: {len(times)} TELEMETRY rows; a run log needs at least 10")
    return RunLog(str(path), np.array(times), np.array(duties), np.array(steers),
                  {c: np.array(v) for c, v in measured.items()}, skipped)


__all__ = ["CHANNELS", "RunLog", "read_run_log"]
