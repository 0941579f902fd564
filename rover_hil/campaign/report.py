"""report.md of a finished campaign: the pass rate over each pair of axes (heat maps), the
distribution of each metric, and the worst runs with the command that replays one alone.

An axis with more than `MAX_LEVELS` distinct numbers (random sampling) is shown in
`MAX_LEVELS` equal bins. The worst runs are those meeting fewest criteria, then the
furthest outside their bounds; each gets its inputs in ``replay/KEY/`` and one shell line
(``rover-hil emulate`` and ``rover-hil drive``) that runs it over a pty and writes a
``truth.csv`` equal, bit for bit, to the campaign run's.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from rover_hil.outputs import write_atomically
from rover_hil.reports.traction import _pyplot, _save

from .metrics import METRICS

MAX_LEVELS = 8
WORST = 5


def _levels(rows: list[dict], axis: str) -> tuple[list, list[str], list]:
    """(the level of each row, the levels' labels, the distinct levels in order)."""
    values = [row.get(axis) for row in rows]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    distinct = sorted(set(values), key=(float if numeric else str))
    if numeric and len(distinct) > MAX_LEVELS:
        edges = np.linspace(min(distinct), max(distinct), MAX_LEVELS + 1)
        index = [min(int(np.searchsorted(edges, v, side="right")) - 1, MAX_LEVELS - 1)
                 for v in values]
        labels = [f"{(a + b) / 2:.3g}" for a, b in itertools.pairwise(edges)]
        return index, labels, list(range(MAX_LEVELS))
    labels = [f"{v:g}" if numeric else str(v) for v in distinct]
    return values, labels, distinct


def varied_axes(rows: list[dict], axes: tuple[str, ...]) -> list[str]:
    return [axis for axis in axes if len({str(row.get(axis)) for row in rows}) > 1]


def _heat_maps(rows: list[dict], axes: list[str], png: Path) -> bool:
    pairs = list(itertools.combinations(axes, 2))
    if not pairs:
        return False
    plt = _pyplot()
    columns = min(3, len(pairs))
    lines = math.ceil(len(pairs) / columns)
    figure, grid = plt.subplots(lines, columns, figsize=(5.6 * columns, 3.8 * lines),
                                squeeze=False)
    for frame in grid.flat[len(pairs):]:
        frame.set_visible(False)
    passed = np.array([bool(row["passed"]) for row in rows])
    for frame, (x_axis, y_axis) in zip(grid.flat, pairs, strict=False):
        x_of, x_labels, x_levels = _levels(rows, x_axis)
        y_of, y_labels, y_levels = _levels(rows, y_axis)
        x_index = {level: i for i, level in enumerate(x_levels)}
        y_index = {level: j for j, level in enumerate(y_levels)}
        cells = (np.array([y_index[v] for v in y_of]), np.array([x_index[v] for v in x_of]))
        runs = np.zeros((len(y_levels), len(x_levels)))
        passes = np.zeros_like(runs)
        np.add.at(runs, cells, 1.0)
        np.add.at(passes, cells, passed)
        with np.errstate(invalid="ignore", divide="ignore"):
            rate = np.where(runs > 0, passes / runs, np.nan)
        image = frame.imshow(rate, vmin=0.0, vmax=1.0, cmap="RdYlGn", origin="lower",
                             aspect="auto")
        for (j, i), value in np.ndenumerate(rate):
            if not np.isnan(value):
                frame.text(i, j, f"{value:.0%}", ha="center", va="center", fontsize=8)
        frame.set_xticks(range(len(x_labels)), x_labels, rotation=30, fontsize=7)
        frame.set_yticks(range(len(y_labels)), y_labels, fontsize=7)
        frame.set_xlabel(x_axis)
        frame.set_ylabel(y_axis)
        figure.colorbar(image, ax=frame, label="pass rate")
    figure.tight_layout()
    _save(plt, figure, png, 100)
    return True


def _distributions(rows: list[dict], png: Path) -> list[str]:
    shown = [m for m in METRICS if any(_finite(row.get(m)) for row in rows)]
    if not shown:
        return []
    plt = _pyplot()
    columns = 4
    lines = math.ceil(len(shown) / columns)
    figure, grid = plt.subplots(lines, columns, figsize=(3.6 * columns, 2.8 * lines),
                                squeeze=False)
    for frame in grid.flat[len(shown):]:
        frame.set_visible(False)
    for frame, metric in zip(grid.flat, shown, strict=False):
        split = [[float(row[metric]) for row in rows if _finite(row.get(metric))
                  and bool(row["passed"]) is verdict] for verdict in (True, False)]
        count = len(split[0]) + len(split[1])
        frame.hist(split, bins=min(30, max(5, count // 3)), stacked=True,
                   color=("seagreen", "firebrick"), label=("passed", "failed"))
        frame.set_title(metric, fontsize=9)
    grid.flat[0].legend(fontsize=7)
    figure.tight_layout()
    _save(plt, figure, png, 100)
    return shown


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def worst_runs(rows: list[dict], criteria, count: int = WORST) -> list[dict]:
    """The failing runs meeting fewest criteria, then furthest outside their bounds."""
    def badness(row):
        met = sum(bool(row.get(c.column)) for c in criteria)
        margin = min((c.margin(row) for c in criteria), default=0.0)
        return (row.get("error") is None, met, margin)

    return sorted((row for row in rows if not row["passed"]), key=badness)[:count]


def write_report(out_dir: Path, campaign, runs, rows: list[dict], link: str) -> Path:
    """report.md (and its PNGs) in ``out_dir`` for the campaign's ``rows``."""
    by_key = {run.key: run for run in runs}
    rows = [row for row in rows if row["key"] in by_key]
    axes = varied_axes(rows, campaign.axis_names + ("replicate",))
    passed = sum(bool(row["passed"]) for row in rows)
    errors = sum(row.get("error") is not None for row in rows)
    lines = [f"# Campaign {campaign.name}", ""]
    if campaign.description:
        lines += [campaign.description, ""]
    lines += [f"{len(rows)} runs of {len(runs)} over `{link}` (base `{campaign.base}`, "
              f"{campaign.sampling} sampling, campaign seed {campaign.seed}): **{passed} "
              f"passed**, {len(rows) - passed} failed ({errors} could not run).", "",
              "| criterion | runs meeting it |", "|---|---:|"]
    lines += [f"| `{c.text}` | {sum(bool(r.get(c.column)) for r in rows)} |"
              for c in campaign.criteria]
    if _heat_maps(rows, axes, out_dir / "pass-rate.png"):
        lines += ["", "## Pass rate over each pair of axes", "", "![pass rate](pass-rate.png)"]
    elif axes:
        lines += ["", f"## Pass rate over {axes[0]}", "", "| value | runs | pass rate |",
                  "|---|---:|---:|"]
        of, labels, levels = _levels(rows, axes[0])
        for label, level in zip(labels, levels, strict=True):
            chosen = [r for r, v in zip(rows, of, strict=True) if v == level]
            rate = sum(bool(r["passed"]) for r in chosen) / len(chosen) if chosen else math.nan
            lines.append(f"| {label} | {len(chosen)} | {rate:.0%} |")
    if _distributions(rows, out_dir / "metrics.png"):
        lines += ["", "## Distribution of each metric", "", "![metrics](metrics.png)"]
    worst = worst_runs(rows, campaign.criteria)
    if worst:
        lines += ["", "## Worst runs", "",
                  "Each line replays the run alone over a pty (boards and plant in `rover-hil "
                  "emulate`, the station in `rover-hil drive`); its `truth.csv` is the "
                  "campaign run's, bit for bit.", ""]
    for row in worst:
        run = by_key[row["key"]]
        folder = (out_dir / "replay" / run.key).resolve()
        folder.mkdir(parents=True, exist_ok=True)
        run.write_inputs(folder)
        failing = [c.text for c in campaign.criteria if not row.get(c.column)]
        values = ", ".join(f"{k} = {v}" for k, v in run.point) or "the base scenario"
        lines += [f"### `{run.key}` — {values}, replicate {run.replicate}", "",
                  f"Fails: {', '.join(f'`{t}`' for t in failing) or 'no criterion'}"
                  + (f"; error: {row['error']}" if row.get("error") else "") + ".",
                  "", " ".join(f"{m} = {row[m]:.4g}" for m in METRICS if _finite(row.get(m))),
                  "", "```sh", run.replay_command(folder, link), "```", ""]
    report = out_dir / "report.md"
    write_atomically(report, "\n".join(lines).rstrip() + "\n", "report")
    return report


__all__ = ["worst_runs", "write_report"]
