"""The plant's ground-truth log: what the plant knows and the host link never carries.

CSV, one header line, then one row at t = 0 and one per plant request that advanced the
plant (one per control period in lockstep), written after the plant has answered the
request, so that it costs the control loop nothing. Columns are `TRUTH_COLUMNS`: time,
total steps, travel distance and velocity, acceleration, attitude, and per wheel (the
names end in fl, fr, rl, rr) the duty and steering set-point the request held last, wheel
speed, slip, load, drawbar pull, soil and motor torque, motor current and whether it was
limited, sinkage (total, static, kinetic) and steering angle.

Injected faults (`rover_hil.fault_catalog`), whatever their layer, are in the truth log's
fault file beside it, ``<truth stem>-faults.csv`` (`fault_log_path`; a ``truth.csv``
gives ``truth-faults.csv``), one row per event (`FAULT_COLUMNS`): the plant time and step
it happened at (the boards tell the plant over the channel, `OP_FAULT`, as it happens),
``scheduled`` for every fault the run was given (at t = 0), then ``start`` and ``end``
(an instant fault has both at once; one still on when the run stops ends then), its kind,
layer and spec, and on ``end`` rows what the injector did (``counts``, JSON: bytes lost,
frames repeated...). It exists only when the run was given faults.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from rover_hil.outputs import open_stream
from rover_hil.units import WHEELS

_TRUTH_WHEEL = ("duty", "steer_setpoint_rad", "omega_rad_s", "slip", "load_N", "drawbar_pull_N",
                "soil_torque_Nm", "motor_torque_Nm", "current_A", "current_limited",
                "sinkage_m", "sinkage_static_m", "sinkage_kinetic_m", "steering_rad")
TRUTH_COLUMNS = (
    "time_s", "steps", "x_m", "velocity_m_s", "accel_m_s2", "pitch_rad", "roll_rad",
    *(f"{name}_{wheel}" for name in _TRUTH_WHEEL for wheel in WHEELS),
)
# 17 significant digits give back the very double (and the same text for the same bits,
# so two identical runs give identical files), at about half the cost of repr, which
# searches for the shortest such text; counts and flags are integers.
_TRUTH_ROW = ",".join("%d" if name == "steps" or name.startswith("current_limited_") else "%.17g"
                      for name in TRUTH_COLUMNS) + "\n"


FAULT_COLUMNS = ("time_s", "steps", "event", "kind", "layer", "spec", "counts")


def fault_log_path(truth_path) -> Path:
    """Where the fault events of the truth log at ``truth_path`` go."""
    path = Path(truth_path)
    return path.with_name(f"{path.stem}-faults.csv")


class TruthLog:
    """Rows of `TRUTH_COLUMNS` to ``stream`` (text, owned by the caller); fault events to
    ``fault_stream``, or, if None and ``stream`` is a named file, to `fault_log_path` of it
    (opened at the first event, line-buffered: events are few). ``events`` keeps them too."""

    def __init__(self, stream, fault_stream=None):
        self.stream = stream
        stream.write(",".join(TRUTH_COLUMNS) + "\n")
        self.events: list[dict] = []
        self._fault_stream = fault_stream
        self._fault_writer = None

    def fault_event(self, time_s: float, steps: int, event: str, record: dict) -> None:
        """One fault event (`FAULT_COLUMNS`) from the boards' ``record``."""
        row = {"time_s": f"{time_s:.17g}", "steps": steps, "event": event,
               "kind": str(record.get("kind", "")), "layer": str(record.get("layer", "")),
               "spec": str(record.get("spec", "")),
               "counts": json.dumps(record["counts"], sort_keys=True) if "counts" in record else ""}
        self.events.append(row)
        if self._fault_writer is None:
            if self._fault_stream is None:
                name = getattr(self.stream, "name", None)
                if not isinstance(name, str):
                    return
                self._fault_stream = open_stream(fault_log_path(name), "fault log",
                                                 force=True, buffering=1)
            self._fault_writer = csv.DictWriter(self._fault_stream, FAULT_COLUMNS, lineterminator="\n")
            self._fault_writer.writeheader()
        self._fault_writer.writerow(row)

    def write(self, rover, steps: int, duty, steering) -> None:
        """One row: a `rover_hil.plant.rover.Rover` after ``steps`` plant steps, with the
        duties and steering set-points that were held last."""
        v = rover.truth_vector()  # time, x, v, accel, pitch, roll, then 4 per wheel quantity
        static, kinetic = v[34:38], v[38:42]
        self.stream.write(_TRUTH_ROW % (
            v[0], steps, *v[1:6], *duty, *steering, *v[6:34],
            *rover.motor.at_current_limit(v[30:34]), *[a + b for a, b in zip(static, kinetic, strict=True)],
            *v[34:46]))


__all__ = ["FAULT_COLUMNS", "TRUTH_COLUMNS", "TruthLog", "fault_log_path"]
