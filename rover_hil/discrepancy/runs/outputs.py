"""What a run-log discrepancy writes: ``summary.json`` (the single-wheel workflow's keys,
`rover_hil.discrepancy.result`), ``report.md``, plots over time and ``model.json`` (the
calibrated soil, and the named rover effects under ``rover_effects``, which
``rover-hil emulate --model`` runs)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from rover_hil.outputs import OutputError, atomic_path, prepare_folder, write_atomically
from rover_hil.plant.effects import LIBRARY as ROVER_EFFECTS

from ..errors import DiscrepancyError
from ..parameters import set_values
from ..report import _fmt, jsonable
from .candidates import take_held_out
from .fit import effective_count, offsets, residuals
from .log import CHANNELS

PLOTTED = ("external_velocity_m_s", "omega_fl_rad_s", "current_fl_a", "accel_x_m_s2",
           "incline_pitch_rad")


def _rmse(data, raw) -> dict[str, float]:
    out = {}
    for c in data.channels():
        r = raw[c][np.isfinite(raw[c])]
        if r.size:
            out[c] = float(np.sqrt(np.mean(r ** 2)))
    return out


def _held_raw(result, fitted):
    return take_held_out(result.data, result.held_out, fitted, result.start_model)


def final_model(result):
    """The start model with the calibrated soil and any named wheel effect."""
    wheel = {p.name if p.effect is None else p.effect: v
             for p, v in zip(result.final.params, result.final.values, strict=True)
             if p.effect is None or p.effect not in ROVER_EFFECTS}
    return set_values(result.start_model, wheel)


def rover_effects_of(result) -> list[dict]:
    return [{"name": c.name, "values": list(c.values),
             "parameters": [p.name for p in ROVER_EFFECTS[c.name].parameters]}
            for c in result.accepted if c.name in ROVER_EFFECTS]


def summary(result) -> dict:
    data = result.data

    def block(fit) -> dict:
        held = _held_raw(result, fit)
        n = effective_count(data, fit.raw)
        return {"effects": [{"name": p.effect, "parameter": p.name, "value": v}
                            for p, v in zip(fit.params, fit.values, strict=True) if p.effect],
                "rmse": _rmse(data, fit.raw), "holdout_rmse": _rmse(result.held_out or data, held),
                "chi2": fit.chi2, "dof": max(1.0, n - len(fit.params)),
                "reduced_chi2": fit.chi2 / max(1.0, n - len(fit.params)),
                "bic": fit.chi2 + len(fit.params) * math.log(max(2.0, n)),
                "parameters": [{"name": p.name, "unit": p.unit, "value": v}
                               for p, v in zip(fit.params, fit.values, strict=True)],
                "evaluations": fit.evaluations}

    base, final = block(result.baseline), block(result.final)
    shifts = [{"name": p.name, "unit": p.unit, "baseline": b, "final": f, "shift": f - b}
              for p, b, f in zip(result.baseline.params, result.baseline.values,
                                 result.final.values, strict=False) if p.effect is None]
    accepted = []
    for c in result.accepted:
        described = c.to_dict()
        accepted.append({"name": c.name, "parameter": described["parameters"][0],
                         "unit": described["units"][0], "value": c.values[0],
                         "values": c.values, "ci": list(c.ci[0]), "delta_bic": c.delta_bic})
    logs = [r.log for r in data.replays]
    return {
        "verdict": result.verdict,
        "effects": accepted,
        "candidates": [c.to_dict() for c in sorted(result.candidates, key=lambda c: -c.delta_bic)],
        "start": {"name": result.start_model.parameters.name},
        "baseline": base,
        "final": final,
        "holdout": {"kind": "logs" if result.held_out is not None else "last third of each log",
                    "logs": [r.log.path for r in (result.held_out.replays if result.held_out else [])],
                    "gain": result.accepted[0].holdout_gain if result.accepted else None},
        "parameter_shifts": shifts,
        "noise": [{"channel": c, **v} for c, v in result.noise.items()],
        "detection": result.detection,
        "findings": [],
        "notes": result.messages,
        "held_out_rows_check": None,
        "noise_scale": ("one σ per channel for every test, from the residuals' successive "
                        "differences, samples counted by their effective number"),
        "rig_estimates": {},
        "localisation": result.detection["flagged"],
        "final_localisation": [],
        "ambiguous": result.ambiguous,
        "unexplained": result.unexplained,
        "data": {"kind": "run", "source": ", ".join(log.path for log in logs),
                 "logs": [{"path": log.path, "duration_s": log.duration_s,
                           "samples": int(log.time_s.size), "skipped_rows": log.skipped_rows,
                           "terrain": r.terrain} for log, r in zip(logs, data.replays, strict=True)],
                 "n_points": int(sum(log.time_s.size for log in logs)),
                 "channels": data.channels()},
        "settings": {"soil_parameters": [p.name for p in result.baseline.params],
                     "library": [c.name for c in result.candidates],
                     "accept_delta_bic": result.settings.accept_delta_bic,
                     "ambiguity_delta_bic": result.settings.ambiguity_delta_bic,
                     "min_explained_fraction": result.settings.min_explained_fraction,
                     "detection_alpha": result.settings.detection_alpha,
                     "holdout_gain_se": result.settings.holdout_gain_se},
        "messages": result.messages,
        "timings_s": result.timings,
    }


def headline(s: dict) -> str:
    if s["verdict"] == "named":
        e = s["effects"][0]
        lo, hi = e["ci"]
        return (f"named: {e['name']} {e['parameter']} = {_fmt(e['value'])} {e['unit']} "
                f"(95% CI {_fmt(lo)} … {_fmt(hi)}, ΔBIC {_fmt(e['delta_bic'], 3)})")
    if s["verdict"] == "ambiguous":
        a = s["ambiguous"]
        lo, hi = a["window_s"]
        return (f"ambiguous between {' and '.join(a['between'])}: their predictions differ "
                f"most in {a['channel']} at {lo:.1f}–{hi:.1f} s of {Path(a['log']).name}; a run "
                f"that exercises that more would tell them apart")
    if s["verdict"] == "unexplained":
        return "unexplained: " + s["unexplained"]["text"]
    return "none: the replayed model fits the log within the measurement noise; nothing added"


def _plot(result, out_dir: Path) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = {}
    offset = 0
    data = result.data
    everywhere = [np.ones_like(m) for m in data.fit_masks]
    shown = {}  # fit → (residuals over whole logs, the nuisance offsets)
    for fit in (result.baseline, result.final):
        shown[id(fit)] = (residuals(data, fit.predicted, everywhere),
                          offsets(data, fit.predicted))
    for k, replay in enumerate(data.replays):
        log, n = replay.log, replay.log.time_s.size
        t = log.time_s
        window = result.detection["windows_s"][k]
        fig, axes = plt.subplots(len(PLOTTED), 2, figsize=(12, 2.2 * len(PLOTTED)), sharex=True)
        for row, c in enumerate(PLOTTED):
            ax, ax_r = axes[row]
            ax.plot(t, log.measured[c], ".", ms=1.5, color="0.5", label="measured")
            for fit, color, style, label in ((result.baseline, "tab:blue", "-", "baseline"),
                                             (result.final, "tab:red", "--", "final")):
                raw, nuisance = shown[id(fit)]
                # as the sensor would read it: with the offset the fit gave the sensor
                ax.plot(t, fit.predicted[k][c] - nuisance[k].get(c, 0.0), color=color, lw=1,
                        ls=style, label=label)
                ax_r.plot(t, raw[c][offset:offset + n], color=color, lw=0.8)
            ax.set_ylabel(c, fontsize=8)
            ax_r.axhline(0, color="k", lw=0.5)
            ax_r.set_ylabel("residual", fontsize=8)
            for a in (ax, ax_r):
                a.axvspan(*window, color="orange", alpha=0.15)
                # the held-out part of the log (not fitted)
                held = ~result.data.fit_masks[k]
                if held.any():
                    a.axvspan(t[held][0], t[held][-1], color="0.85", alpha=0.4)
        axes[0][0].legend(fontsize=7)
        axes[-1][0].set_xlabel("board time [s]")
        axes[-1][1].set_xlabel("board time [s]")
        fig.suptitle(f"{Path(log.path).name}: measured, baseline, final; shaded: localised "
                     f"window (orange), held out (grey)", fontsize=9)
        fig.tight_layout()
        name = f"run-{k + 1}.png"
        with atomic_path(out_dir / name, "plot") as tmp:
            fig.savefig(tmp, format="png", dpi=90)
        plt.close(fig)
        files[f"run_{k + 1}"] = name
        offset += n
    return files


def report(result, s: dict, figures: dict | None) -> str:
    lines = [f"# Discrepancy on run logs: {s['verdict']}", "", headline(s), "",
             "## Data", ""]
    for log in s["data"]["logs"]:
        lines.append(f"- {log['path']}: {log['samples']} telemetry samples over "
                     f"{log['duration_s']:.1f} s, terrain {json.dumps(log['terrain'])}"
                     f" ({log['skipped_rows']} other rows)")
    lines += ["", f"Held out: {s['holdout']['kind']}.", "", "## Noise and detection", "",
              "| channel | σ | noise lag-1 ρ | χ²/sample (baseline) | residual lag-1 | "
              "residual–input peak | reading |", "|---|---:|---:|---:|---:|---:|---|"]
    for c, entry in s["detection"]["channels"].items():
        nz = result.noise[c]
        cc = entry["cross_correlation"]
        lines.append(f"| {c} | {_fmt(nz['sigma'])} | {_fmt(nz['rho'], 2)} | "
                     f"{_fmt(entry['chi2_per_sample'], 3)} | "
                     f"{_fmt(entry['autocorrelation']['lag1'], 2)} | {_fmt(cc['peak'], 2)} at "
                     f"{_fmt(cc['lag_s'], 2)} s | {cc['reading']} |")
    lof = s["detection"]["lack_of_fit"]
    lines += ["", f"Lack of fit (baseline): χ² {_fmt(lof['chi2'])} on {_fmt(lof['dof'])} "
              f"effective degrees of freedom, p = {_fmt(lof['p_value'], 3)}.", "",
              "Per terrain segment (χ² per sample): " + ", ".join(
                  f"{k} {_fmt(v['chi2_per_sample'], 3)} ({v['samples']} samples)"
                  for k, v in s["detection"]["segments"].items()) + ".", "",
              "Localised window (board time): " + ", ".join(
                  f"{a:.2f}–{b:.2f} s" for a, b in s["detection"]["windows_s"]) + ".", "",
              "## Candidates", "",
              "| effect | values | ΔBIC | explained | held-out χ² gain ± se | accepted | why not |",
              "|---|---|---:|---:|---:|---|---|"]
    for c in s["candidates"]:
        g = c["holdout_gain"] or {}
        lines.append(f"| {c['name']} | {', '.join(_fmt(v) for v in c['values'])} | "
                     f"{_fmt(c['delta_bic'], 4)} | {_fmt(100 * c['explained_fraction'], 3)} % | "
                     f"{_fmt(g.get('chi2_gain'), 3)} ± {_fmt(g.get('se'), 2)} | "
                     f"{'yes' if c['accepted'] else 'no'} | {'; '.join(c['reasons'])} |")
    lines += ["", "## Before and after (held-out RMSE)", "", "| channel | baseline | final |",
              "|---|---:|---:|"]
    for c in s["data"]["channels"]:
        lines.append(f"| {c} | {_fmt(s['baseline']['holdout_rmse'].get(c))} | "
                     f"{_fmt(s['final']['holdout_rmse'].get(c))} |")
    lines += ["", "Soil: " + ", ".join(f"{p['name']} {_fmt(p['baseline'])} → {_fmt(p['final'])} "
                                       f"{p['unit']}" for p in s["parameter_shifts"]) + "."]
    for name, file in (figures or {}).items():
        lines += ["", f"![{name}]({file})"]
    return "\n".join(lines) + "\n"


def write_run_outputs(result, out_dir, plots: bool = True, extra: dict | None = None) -> dict:
    try:
        out_dir = prepare_folder(out_dir, force=True)
        s = jsonable({**summary(result), **(extra or {})})
        model = final_model(result).to_dict()
        model["rover_effects"] = rover_effects_of(result)
        write_atomically(out_dir / "model.json", json.dumps(jsonable(model), indent=1) + "\n",
                         "model file")
        figures = _plot(result, out_dir) if plots else None
        s["files"] = {"report": "report.md", "model": "model.json", "summary": "summary.json",
                      **(figures or {})}
        write_atomically(out_dir / "report.md", report(result, s, figures), "report")
        write_atomically(out_dir / "summary.json", json.dumps(s, indent=1) + "\n", "summary")
    except OutputError as exc:
        raise DiscrepancyError(str(exc)) from None
    return s


__all__ = ["CHANNELS", "headline", "write_run_outputs"]
