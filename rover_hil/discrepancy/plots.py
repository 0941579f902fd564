"""Figures of a discrepancy run: measured vs model, residuals, candidate ranking."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rover_hil.outputs import atomic_path  # noqa: E402

from .calibrate import channels_of  # noqa: E402
from .noise import load_groups  # noqa: E402

_SCALE = {"sinkage_m": (1e3, "sinkage [mm]"), "drawbar_pull_N": (1.0, "drawbar pull [N]"),
          "torque_Nm": (1.0, "torque [N·m]")}


def _groups(result):
    dataset = result.dataset
    grouping = result.grouping
    if grouping.kind in ("load", "load band", "experiment"):
        return grouping.labels, grouping.names
    labels = load_groups(dataset.load_N)
    names = {int(g): f"load {dataset.load_N[labels == g].mean():.3g} N" for g in np.unique(labels)}
    return labels, names


def measured_vs_model(result, path: Path) -> Path:
    dataset = result.dataset
    channels = result.baseline.fit.problem.channels
    labels, names = _groups(result)
    fig, axes = plt.subplots(1, len(channels), figsize=(5.2 * len(channels), 4.2), squeeze=False)
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, max(len(names), 1)))
    slip_grid = np.linspace(dataset.slip.min(), dataset.slip.max(), 80)
    held = result.held_out
    for ax, channel in zip(axes[0], channels, strict=True):
        scale, label = _SCALE[channel]
        for color, group in zip(colors, sorted(names), strict=False):
            sel = (labels == group) & np.isfinite(dataset.channels[channel])
            if not sel.any():
                continue
            load = float(np.mean(dataset.load_N[labels == group]))
            ax.scatter(dataset.slip[sel], dataset.channels[channel][sel] * scale, s=16,
                       color=color, label=f"measured, {names[group]}")
            for model, style in ((result.baseline.fit.model, ":"), (result.final.fit.model, "-")):
                values = channels_of(model.evaluate(slip_grid, load))[channel]
                ax.plot(slip_grid, values * scale, style, color=color, lw=1.4)
        if held is not None and channel in held.channels:
            sel = np.isfinite(held.channels[channel])
            ax.scatter(held.slip[sel], held.channels[channel][sel] * scale, s=26,
                       marker="x", color="crimson", label="held out (never fitted)")
            for load in np.unique(np.round(held.load_N, 3)):
                for model, style in ((result.baseline.fit.model, ":"), (result.final.fit.model, "-")):
                    values = channels_of(model.evaluate(slip_grid, load))[channel]
                    ax.plot(slip_grid, values * scale, style, color="crimson", lw=1.2)
        ax.set_xlabel("slip")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0][0].plot([], [], "k:", label="baseline (calibrated)")
    axes[0][0].plot([], [], "k-", label="final (with effects)")
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(f"measured vs model — verdict: {result.verdict}")
    fig.tight_layout()
    with atomic_path(path, "plot") as temporary:
        fig.savefig(temporary, dpi=110)
    plt.close(fig)
    return path


def residuals(result, path: Path) -> Path:
    dataset = result.dataset
    channels = result.baseline.fit.problem.channels
    fig, axes = plt.subplots(len(channels), 2, figsize=(10, 3.0 * len(channels)), squeeze=False)
    for row, channel in enumerate(channels):
        scale, label = _SCALE[channel]
        mask = np.isfinite(dataset.channels[channel])
        for fit, color, name in ((result.baseline.fit, "tab:gray", "baseline"),
                                 (result.final.fit, "tab:blue", "final")):
            r = fit.residuals()[channel] * scale
            axes[row][0].scatter(dataset.slip[mask], r, s=14, color=color, alpha=0.8, label=name)
            axes[row][1].scatter(dataset.load_N[mask], r, s=14, color=color, alpha=0.8, label=name)
        sigma = result.noise[channel].sigma * scale
        for ax, xlabel in ((axes[row][0], "slip"), (axes[row][1], "load [N]")):
            ax.axhline(0.0, color="k", lw=0.8)
            ax.axhspan(-2 * sigma, 2 * sigma, color="tab:green", alpha=0.12, label="±2σ noise")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"model − measured, {label}")
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path, "plot") as temporary:
        fig.savefig(temporary, dpi=110)
    plt.close(fig)
    return path


# What a candidate's bar colour says, in legend order.
CANDIDATE_CLASSES = (
    ("tab:green", "accepted"),
    ("tab:orange", "passed every test, not accepted (ambiguous, or a stronger one was)"),
    ("tab:gray", "rejected (see the report for why)"),
)


def candidate_class(candidate) -> str:
    """The colour of a candidate's bar (:data:`CANDIDATE_CLASSES`)."""
    if candidate.accepted:
        return "tab:green"
    if not candidate.reasons or any("ambiguous" in r for r in candidate.reasons):
        return "tab:orange"
    return "tab:gray"


def legend_entries(colors: list[str]) -> list[tuple[str, str]]:
    """(colour, meaning) for the colours that ``colors`` (the bars') actually use."""
    return [(color, label) for color, label in CANDIDATE_CLASSES if color in colors]


def candidate_ranking(result, path: Path) -> Path:
    from matplotlib.patches import Patch

    candidates = sorted(result.candidates, key=lambda c: (c.round, -c.delta_bic))
    fig, ax = plt.subplots(figsize=(8, 0.42 * max(len(candidates), 3) + 1.2))
    labels = [f"round {c.round}: {c.name}" for c in candidates]
    values = [c.delta_bic for c in candidates]
    colors = [candidate_class(c) for c in candidates]
    y = np.arange(len(candidates))[::-1]
    ax.barh(y, values, color=colors)
    ax.set_yticks(y, labels, fontsize=8)
    line = ax.axvline(result.settings.accept_delta_bic, color="k", ls="--", lw=0.8,
                      label=f"ΔBIC = {result.settings.accept_delta_bic:g} (very strong)")
    ax.set_xscale("symlog", linthresh=10.0)
    ax.set_xlabel("ΔBIC against the model without it (larger is better)")
    ax.set_title(f"candidate effects — verdict: {result.verdict}")
    # The legend names only the colours the bars have.
    handles = [Patch(color=color, label=label) for color, label in legend_entries(colors)]
    ax.legend(handles=[*handles, line], fontsize=7)
    fig.tight_layout()
    with atomic_path(path, "plot") as temporary:
        fig.savefig(temporary, dpi=110)
    plt.close(fig)
    return path


def write_all(result, out_dir: Path) -> dict[str, str]:
    out_dir = Path(out_dir)
    files = {
        "measured_vs_model": measured_vs_model(result, out_dir / "measured_vs_model.png"),
        "residuals": residuals(result, out_dir / "residuals.png"),
        "candidates": candidate_ranking(result, out_dir / "candidates.png"),
    }
    return {k: v.name for k, v in files.items()}

