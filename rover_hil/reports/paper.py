"""Reproductions of the paper's figures 4, 5, 6 and 10, as data and as plots.

Each ``figN`` function returns a :class:`Figure`: named columns of equal length (what
goes into the CSV) plus notes; ``plot`` draws it with matplotlib. The CLI writes both.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from rover_hil.outputs import atomic_path
from rover_hil.plant.rover import Rover, RoverGeometry
from rover_hil.plant.terrain import hump
from rover_hil.wheel.model import WheelModel
from rover_hil.wheel.options import DEFAULT, LITERAL, ModelOptions
from rover_hil.wheel.parameters import PAPER_DRY_SAND, ParameterSet
from rover_hil.wheel.sinkage import KineticSinkageLag

PAPER_LOADS_N = (24.5, 34.3)
FIG4_WIDTHS_M = (0.116, 0.060)
FIG5_SLIPS = (0.561, 0.763)


@dataclass
class Figure:
    name: str
    title: str
    columns: dict[str, np.ndarray]
    notes: list[str] = field(default_factory=list)
    tables: dict[str, list[dict]] = field(default_factory=dict)

    def write_csv(self, path: Path) -> None:
        """The columns as CSV, written atomically (`rover_hil.outputs`)."""
        names = list(self.columns)
        rows = zip(*(np.asarray(self.columns[n]) for n in names), strict=True)
        with atomic_path(path, "CSV file") as temporary, temporary.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(names)
            for row in rows:
                writer.writerow([f"{v:.6g}" if isinstance(v, (float, np.floating)) else v
                                 for v in row])


# ------------------------------------------------------------------------- data

@dataclass(frozen=True)
class DrawbarPullPoint:
    source: str
    load_N: float
    slip: float
    drawbar_pull_N: float


def paper_dp_points() -> list[DrawbarPullPoint]:
    """The paper's Fig. 6, digitised (measured points and the authors' theory curve)."""
    text = resources.files("rover_hil").joinpath("data/yoshida-dp-vs-slip.csv").read_text()
    return [
        DrawbarPullPoint(row["source"], float(row["load_N"]), float(row["slip"]),
                         float(row["drawbar_pull_N"]))
        for row in csv.DictReader(io.StringIO(text))
    ]


# ------------------------------------------------------------------ model variants

def model_variants() -> dict[str, ModelOptions]:
    """The literal reading, ours, and ours with each open point switched alone."""
    return {
        "literal (as printed)": LITERAL,
        "default (this project)": DEFAULT,
        "exit angle negated": replace(DEFAULT, exit_angle="negated"),
        "exit angle literal": replace(DEFAULT, exit_angle="literal"),
        "rear stress mirrored": replace(DEFAULT, rear_stress="mirror"),
        "cohesion in Pa": replace(DEFAULT, cohesion_unit="Pa"),
        "vertical balance": replace(DEFAULT, vertical_balance=True),
        "static sinkage projected": replace(DEFAULT, static_sinkage="projected"),
        "negated exit + balance": replace(DEFAULT, exit_angle="negated", vertical_balance=True),
    }


def rmse(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


# ---------------------------------------------------------------------- figures

def fig4(parameters: ParameterSet = PAPER_DRY_SAND) -> Figure:
    """Static sinkage of a flat plate vs pressure, eq. (9), for the two plate widths."""
    soil = parameters.soil
    pressure = np.linspace(0.0, 3000.0, 61)
    columns = {"pressure_Pa": pressure}
    notes = []
    for width in FIG4_WIDTHS_M:
        modulus = soil.bekker_modulus_N_m_n2(width)
        sinkage = (pressure / modulus) ** (1.0 / soil.n)
        columns[f"sinkage_m_b{width * 1000:.0f}mm"] = sinkage
        notes.append(f"b = {width * 1000:.0f} mm: {sinkage[-1] * 1000:.1f} mm at 3000 Pa")
    notes.append("the paper's Fig. 4 axis ends at about 3.5 mm: with the printed kc, kφ, n "
                 "eq. (9) sinks the plates several times deeper (see README).")
    return Figure("fig4", "Static sinkage vs plate pressure (eq. 9)", columns, notes)


def fig5(parameters: ParameterSet = PAPER_DRY_SAND, time_constant_s: float | None = None
         ) -> Figure:
    """Kinetic sinkage time histories at the paper's two slips: the Fig. 5 lag."""
    lag = KineticSinkageLag(parameters.soil.c2_m) if time_constant_s is None else \
        KineticSinkageLag(parameters.soil.c2_m, time_constant_s)
    times = np.linspace(0.0, 25.0, 251)
    columns = {"time_s": times}
    notes = [f"time constant {lag.time_constant_s:g} s"]
    for slip in FIG5_SLIPS:
        history = lag.history(slip, times)
        columns[f"sinkage_kinetic_m_s{slip:.3f}"] = history
        notes.append(f"s = {slip:.3f}: settles to c2·s = {lag.steady_state_m(slip) * 1000:.1f} mm")
    return Figure("fig5", "Kinetic sinkage vs time (eq. 12 with a first-order lag)", columns,
                  notes)


def fig6(parameters: ParameterSet = PAPER_DRY_SAND, model=None) -> Figure:
    """Drawbar pull vs slip at the paper's two loads, every model variant, with the
    digitised measured points and the authors' own curve; RMSE per load and variant.

    ``model`` (anything with ``evaluate(slip, load_N)``, e.g. a fitted model) is
    added as one more variant."""
    slips = np.round(np.linspace(0.0, 1.0, 41), 6)
    points = paper_dp_points()
    variants = {name: WheelModel(parameters, opts) for name, opts in model_variants().items()}
    if model is not None:
        variants["fitted model"] = model
    columns = {"slip": slips}
    table = []
    for name, variant in variants.items():
        row = {"variant": name}
        for load in PAPER_LOADS_N:
            columns[f"dp_N_{load:g}N_{_slug(name)}"] = variant.evaluate(slips, load).drawbar_pull_N
            for source in ("experiment", "theory_curve"):
                sel = [p for p in points if p.source == source and p.load_N == load]
                predicted = variant.evaluate(np.array([p.slip for p in sel]), load).drawbar_pull_N
                row[f"rmse_{source}_{load:g}N"] = rmse(predicted, [p.drawbar_pull_N for p in sel])
            row[f"peak_dp_{load:g}N"] = float(np.max(columns[f"dp_N_{load:g}N_{_slug(name)}"]))
        table.append(row)
    default_peak = [r for r in table if r["variant"].startswith("default")][0]
    measured = {load: max(p.drawbar_pull_N for p in points
                          if p.source == "theory_curve" and p.load_N == load)
                for load in PAPER_LOADS_N}
    notes = [
        f"W = {load:g} N: default model peaks at {default_peak[f'peak_dp_{load:g}N']:.1f} N, "
        f"the paper's curve at {measured[load]:.1f} N "
        f"({measured[load] / default_peak[f'peak_dp_{load:g}N']:.1f}× more)"
        for load in PAPER_LOADS_N
    ]
    return Figure("fig6", "Drawbar pull vs slip (eqs. 1–14)", columns, notes, {"rmse": table})


def fig10(parameters: ParameterSet = PAPER_DRY_SAND, options: ModelOptions = DEFAULT,
          hump_height_m: float = 0.2) -> Figure:
    """Vertical load on each wheel along a hump under the left wheels (Figs. 9–10),
    rigid chassis vs bogie, quasi-static, x from 2 to 10 m."""
    terrain = hump(height_m=hump_height_m, length_m=2.0, center_x_m=6.0, side="left")
    xs = np.round(np.linspace(2.0, 10.0, 401), 6)
    columns = {"x_m": xs}
    notes = []
    for suspension in ("rigid", "bogie"):
        rover = Rover(parameters, options, geometry=RoverGeometry(suspension=suspension),
                      terrain=terrain)
        loads = np.array([rover.static_loads(x) for x in xs])
        for wheel in range(4):
            columns[f"load_N_{suspension}_wheel{wheel + 1}"] = loads[:, wheel]
        spread = loads.max(axis=1) / np.maximum(loads.min(axis=1), 1e-9)
        notes.append(
            f"{suspension}: wheel loads {loads.min():.1f}–{loads.max():.1f} N, "
            f"worst max/min ratio {'∞ (a wheel lifts off)' if loads.min() <= 1e-6 else f'{spread.max():.2f}'}"
        )
    notes.append(f"hump {hump_height_m:g} m tall under the left wheels (1 and 3), "
                 f"centred at x = 6 m, 2 m long; wheel diameter {2 * parameters.wheel.radius_m:g} m")
    return Figure("fig10", "Vertical load on each wheel over a hump", columns, notes)


FIGURES = {"fig4": fig4, "fig5": fig5, "fig6": fig6, "fig10": fig10}


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.split(" (")[0]).strip("_")


# ------------------------------------------------------------------------ plots

def plot(figure: Figure, path: Path) -> None:
    """``figure`` drawn (`draw`) and written to ``path`` atomically."""
    import matplotlib.pyplot as plt

    drawn = draw(figure)
    try:
        with atomic_path(path, "plot") as temporary:
            drawn.savefig(temporary, dpi=110)
    finally:
        plt.close(drawn)


def draw(figure: Figure):
    """``figure`` as a matplotlib figure (the caller closes it). Legends sit where they
    hide no data: beside the axes when there are many entries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = figure.columns
    if figure.name == "fig10":
        fig, axes = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
        panels = (("rigid", "no suspension (rigid)"), ("bogie", "bogie suspension"))
        top = max(float(np.max(v)) for k, v in cols.items() if k.startswith("load_N"))
        for ax, (suspension, label) in zip(axes, panels, strict=True):
            for wheel in range(4):
                ax.plot(cols["x_m"], cols[f"load_N_{suspension}_wheel{wheel + 1}"],
                        label=f"Wheel{wheel + 1}")
            ax.set_ylabel("Vertical load [N]")
            ax.set_title(label)
            ax.set_ylim(0, 1.3 * top)  # headroom for the legend, above every curve
            ax.legend(ncol=4, fontsize=8, loc="upper center")
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("X [m]")
        fig.suptitle(figure.title)
        fig.tight_layout()
        return fig
    if figure.name == "fig6":
        fig, ax = plt.subplots(figsize=(10.5, 5.2))
        _plot_fig6(ax, figure)
        ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    else:
        fig, ax = plt.subplots(figsize=(7, 4.8))
        if figure.name == "fig4":
            for name, values in cols.items():
                if name.startswith("sinkage"):
                    ax.plot(cols["pressure_Pa"], -values * 1000, label="theory, " + name[10:])
            ax.set_xlabel("Pressure [N/m²]")
            ax.set_ylabel("h [mm]")
        elif figure.name == "fig5":
            for name, values in cols.items():
                if name.startswith("sinkage"):
                    ax.plot(cols["time_s"], -values * 1000, label=f"theory, slip {name[-5:]}")
            ax.set_xlabel("time [s]")
            ax.set_ylabel("h [mm]")
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(figure.title)
    fig.tight_layout()
    return fig


def _plot_fig6(ax, figure: Figure) -> None:
    cols = figure.columns
    points = paper_dp_points()
    colours = {24.5: "tab:blue", 34.3: "tab:red"}
    shown = ("default", "literal", "vertical_balance", "negated_exit___balance", "fitted_model")
    styles = {"default": "-", "literal": ":", "vertical_balance": "--",
              "negated_exit___balance": "-.", "fitted_model": "-"}
    for load in PAPER_LOADS_N:
        c = colours[load]
        for slug in shown:
            key = f"dp_N_{load:g}N_{slug}"
            if key in cols:
                ax.plot(cols["slip"], cols[key], styles[slug], color=c, lw=2.2 if slug ==
                        "fitted_model" else 1.3, alpha=1.0 if slug in ("default", "fitted_model")
                        else 0.7, label=f"{slug.replace('___', ' + ').replace('_', ' ')}, {load:g} N")
        theory = [p for p in points if p.source == "theory_curve" and p.load_N == load]
        ax.plot([p.slip for p in theory], [p.drawbar_pull_N for p in theory], color=c, lw=4,
                alpha=0.25, label=f"paper's curve, {load:g} N")
        exp = [p for p in points if p.source == "experiment" and p.load_N == load]
        ax.plot([p.slip for p in exp], [p.drawbar_pull_N for p in exp], "o", color=c,
                label=f"paper's measurements, {load:g} N")
    ax.set_xlabel("Slip ratio")
    ax.set_ylabel("Drawbar Pull [N]")
    ax.set_xlim(0, 1)
