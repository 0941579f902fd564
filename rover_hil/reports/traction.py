"""What a traction-control run did, from the plant's ground-truth log: metrics, the
paper's Fig. 12 picture, the other panels and a summary table.

The truth log (``rover_hil.plant.truth.TRUTH_COLUMNS``) is written by the plant and
never crosses the host link, so these numbers judge the controller, not its estimator.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rover_hil.outputs import atomic_path
from rover_hil.units import WHEELS
from rover_hil.wheel.motor import MotorParameters

SPIN_SLIP = 0.9  # above this a wheel is spinning: it turns, the rover hardly moves


def load_truth(path: Path) -> np.ndarray:
    data = np.genfromtxt(path, delimiter=",", names=True)
    if data.size < 2:
        raise ValueError(f"{path}: the truth log has fewer than two rows")
    return data


def _wheels(truth: np.ndarray, name: str) -> np.ndarray:
    return np.column_stack([truth[f"{name}_{w}"] for w in WHEELS])


def run_metrics(truth: np.ndarray, supply_voltage_V: float | None = None) -> dict:
    """The Fig. 12 comparison in numbers. ``energy_J`` is drawn from the supply by the
    four H-bridges (duty·V·I, regenerated energy counted back)."""
    volts = MotorParameters().supply_voltage_V if supply_voltage_V is None else supply_voltage_V
    time_s = truth["time_s"]
    dt = np.diff(time_s, prepend=time_s[0])
    slip = _wheels(truth, "slip")
    spinning = slip.max(axis=1) > SPIN_SLIP
    power = (volts * _wheels(truth, "duty") * _wheels(truth, "current_A")).sum(axis=1)
    return {
        "duration_s": float(time_s[-1] - time_s[0]),
        "max_slip": float(slip.max()),
        "time_slip_above_0_9_s": float(dt[spinning].sum()),
        "distance_m": float(truth["x_m"][-1] - truth["x_m"][0]),
        "final_velocity_m_s": float(truth["velocity_m_s"][-1]),
        "max_velocity_m_s": float(truth["velocity_m_s"].max()),
        "final_sinkage_m": float(_wheels(truth, "sinkage_m")[-1].mean()),
        "max_sinkage_m": float(_wheels(truth, "sinkage_m").max()),
        "energy_J": float(np.sum(power * dt)),
    }


TABLE_COLUMNS = (
    ("max_slip", "max slip", "{:.2f}"),
    ("time_slip_above_0_9_s", "time s>0.9 (s)", "{:.2f}"),
    ("distance_m", "distance (m)", "{:.2f}"),
    ("final_velocity_m_s", "final speed (m/s)", "{:.3f}"),
    ("final_sinkage_m", "final sinkage (mm)", "{:.1f}"),
    ("energy_J", "energy (J)", "{:.0f}"),
)


def format_table(results: dict[str, dict]) -> str:
    """A Markdown table, one row per controller."""
    head = "| controller | " + " | ".join(title for _, title, _ in TABLE_COLUMNS) + " |"
    rule = "|---|" + "---:|" * len(TABLE_COLUMNS)
    rows = []
    for name, metrics in results.items():
        cells = []
        for key, _, fmt in TABLE_COLUMNS:
            value = metrics[key] * (1e3 if key == "final_sinkage_m" else 1.0)
            cells.append(fmt.format(value))
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join([head, rule, *rows])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, figure, png: Path, dpi: int) -> None:
    """``figure`` to ``png`` atomically (`rover_hil.outputs`), then closed."""
    try:
        with atomic_path(png, "plot") as temporary:
            figure.savefig(temporary, dpi=dpi)
    finally:
        plt.close(figure)


def plot_fig12(truths: dict[str, np.ndarray], png: Path, title: str,
               slope_start_x_m: float | None = None) -> None:
    """`draw_fig12` written to ``png`` atomically."""
    _save(_pyplot(), draw_fig12(truths, title, slope_start_x_m), png, 110)


def draw_fig12(truths: dict[str, np.ndarray], title: str, slope_start_x_m: float | None = None):
    """The paper's Fig. 12: slip of one wheel (front-left) against time, per controller.
    With ``slope_start_x_m``, a marker where each run's front wheels reach the slope, in
    that run's colour: the runs travel at different speeds and get there at different
    times (a run that never does gets none). The caller closes the figure."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(7, 4))
    for name, truth in truths.items():
        (line,) = axis.plot(truth["time_s"], truth["slip_fl"], label=f"{name} control")
        onset = None if slope_start_x_m is None else slope_start_time_s(truth, slope_start_x_m)
        if onset is not None:
            axis.axvline(onset, color=line.get_color(), ls=":", lw=1,
                         label=f"{name}: front wheels reach the slope ({onset:.1f} s)")
    axis.set_xlabel("Time [s]")
    axis.set_ylabel("Slip ratio (front-left wheel)")
    axis.set_ylim(0.0, 1.1)
    axis.set_xlim(left=0.0)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    axis.set_title(title)
    figure.tight_layout()
    return figure


def figure_name(scenario_name: str) -> str:
    """The slip-against-time plot of a scenario's run: named after the scenario (fig12.png
    for fig12, hump.png for hump), a file name even for a scenario given as a path."""
    stem = Path(scenario_name).name.removesuffix(".toml")
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in stem).strip(".") + ".png"


def plot_panels(truths: dict[str, np.ndarray], png: Path, title: str) -> None:
    """Duty, wheel speed, travel speed, sinkage and position against time."""
    plt = _pyplot()
    panels = (("duty_fl", "PWM duty (fl)", 1.0), ("omega_rad_s_fl", "wheel speed (fl), rad/s", 1.0),
              ("velocity_m_s", "travel speed, m/s", 1.0), ("sinkage_m_fl", "sinkage (fl), mm", 1e3),
              ("x_m", "position, m", 1.0))
    figure, axes = plt.subplots(len(panels), 1, figsize=(7, 10), sharex=True)
    for axis, (column, label, scale) in zip(axes, panels, strict=True):
        for name, truth in truths.items():
            axis.plot(truth["time_s"], truth[column] * scale, label=name)
        axis.set_ylabel(label, fontsize=9)
        axis.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("Time [s]")
    figure.tight_layout()
    _save(plt, figure, png, 100)


def slope_start_time_s(truth: np.ndarray, start_x_m: float, half_wheelbase_m: float = 0.35):
    """When the front wheels reached x = ``start_x_m`` (None if they never did)."""
    reached = np.nonzero(truth["x_m"] + half_wheelbase_m >= start_x_m)[0]
    return float(truth["time_s"][reached[0]]) if reached.size else None


def estimates_against_truth(link_csv: Path, truth_csv: Path, after_s: float = 1.0) -> dict:
    """The slip controller's estimates, logged as diagnostics on each SET_DUTY, against
    the plant's truth at the board time of the telemetry they were computed from.
    Samples before ``after_s`` (start-up: bias learning, spin-up) are left out."""
    import csv

    with open(link_csv, newline="") as stream:
        rows = list(csv.DictReader(stream))
    truth = load_truth(truth_csv)
    telemetry_time, samples = None, []
    for row in rows:
        if row["direction"] == "rx" and row["msg_type"] == "TELEMETRY":
            telemetry_time = float(row["time_s"])
        elif (row["direction"] == "tx" and row["msg_type"] == "SET_DUTY"
              and row.get("diag_slip_estimate_fl") and telemetry_time is not None):
            samples.append((telemetry_time, float(row["diag_velocity_estimate_m_s"]),
                            *(float(row[f"diag_slip_estimate_{w}"]) for w in WHEELS)))
    data = np.array(samples).reshape(-1, 2 + len(WHEELS))
    data = data[data[:, 0] > after_s]
    times = data[:, 0]
    return {
        "time_s": times,
        "velocity_estimate_m_s": data[:, 1],
        "velocity_true_m_s": np.interp(times, truth["time_s"], truth["velocity_m_s"]),
        "slip_estimate": data[:, 2:],
        "slip_true": np.column_stack([np.interp(times, truth["time_s"], truth[f"slip_{w}"])
                                      for w in WHEELS]),
    }
