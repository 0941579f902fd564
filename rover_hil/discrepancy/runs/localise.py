"""Where a run's residuals are: per channel (χ² per sample, autocorrelation,
cross-correlation with the input), per terrain segment, and the worst window in time; and
where two candidates that explain the logs equally well predict differently."""

from __future__ import annotations

import math

import numpy as np

from . import diagnostics as D
from .candidates import RunCandidate
from .fit import RunData, RunFit


def detect(data: RunData, result: RunFit, p_value: float, dof: float) -> dict:
    """Lack of fit, autocorrelation and cross-correlation per channel, localisation."""
    per_channel, offset = {}, 0
    segment_chi2: dict[str, list[float]] = {}  # label → [χ², samples] (per channel)
    score_by_log = []
    for replay in data.replays:
        n = replay.log.time_s.size
        period = float(np.median(np.diff(replay.log.time_s)))
        u = replay.log.duty.mean(axis=1)
        x = np.concatenate(([0.0], np.cumsum(0.5 * (result.predicted[len(score_by_log)]
                            ["external_velocity_m_s"][1:] + result.predicted[len(score_by_log)]
                            ["external_velocity_m_s"][:-1]) * np.diff(replay.log.time_s))))
        labels = D.segments(replay.terrain, x)
        score = np.zeros(n)
        channels = max(1, len(data.channels()))
        for c in data.channels():
            r = result.raw[c][offset:offset + n]
            z2 = np.where(np.isfinite(r), (r / data.sigma[c]) ** 2, 0.0)
            score += z2
            entry = per_channel.setdefault(c, {"chi2_per_sample": 0.0, "n": 0})
            entry["chi2_per_sample"] += float(z2.sum())
            entry["n"] += int(np.isfinite(r).sum())
            entry.setdefault("autocorrelation", D.autocorrelation(r, period))
            entry.setdefault("cross_correlation", D.cross_correlation(r, u, period))
            for label in ("flat", "slope", "hump"):
                sel = (labels == label) & np.isfinite(r)
                if sel.any():
                    total = segment_chi2.setdefault(label, [0.0, 0.0])
                    total[0] += float(z2[sel].sum()) / channels
                    total[1] += float(sel.sum()) / channels
        score_by_log.append((replay.log.time_s, score / channels))
        offset += n
    for entry in per_channel.values():
        entry["chi2_per_sample"] /= max(1, entry["n"])
    segments = {label: {"chi2_per_sample": chi2 / max(1.0, count), "samples": int(count)}
                for label, (chi2, count) in segment_chi2.items()}
    windows = [D.worst_window(t, s) for t, s in score_by_log]
    flagged = sorted(per_channel, key=lambda c: -per_channel[c]["chi2_per_sample"])
    return {"lack_of_fit": {"chi2": result.chi2, "dof": dof, "p_value": p_value},
            "channels": per_channel, "segments": segments, "windows_s": windows,
            "flagged": [c for c in flagged if per_channel[c]["chi2_per_sample"] > 2.0]}


def telling_apart(data: RunData, a: RunCandidate, b: RunCandidate) -> dict:
    """Where two candidates that explain the logs equally well predict differently: the
    channel and time window with the largest noise-weighted difference, which a run that
    exercises it more would measure."""
    best = (0.0, None, 0, None)
    for k in range(len(data.replays)):
        for c in data.channels():
            z2 = ((a.fit.predicted[k][c] - b.fit.predicted[k][c]) / data.sigma[c]) ** 2
            if float(z2.sum()) > best[0]:
                best = (float(z2.sum()), c, k, z2)
    total, channel, k, z2 = best
    window = (D.worst_window(data.replays[k].log.time_s, z2) if channel is not None
              else (math.nan, math.nan))
    return {"between": [a.name, b.name], "channel": channel, "log": data.replays[k].log.path,
            "window_s": list(window), "difference_chi2": total}


__all__ = ["detect", "telling_apart"]
