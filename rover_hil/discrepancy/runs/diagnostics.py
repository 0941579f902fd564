"""Time-series diagnostics of a run's residuals: the noise and its correlation, lack of
fit, residual autocorrelation, residual–input cross-correlation, and where the residuals
are (per channel, per terrain segment, the worst window in time).

The noise of a channel comes from the successive differences of the residuals (the
model's misfit is smooth at the telemetry rate, the noise is not): for noise with lag-one
correlation ρ the differences have variance 2σ²(1 − ρ) and lag-one correlation
−(1 − ρ)/2, which give σ and ρ. Each channel's samples then count as n·(1 − ρ)/(1 + ρ)
independent values (Bartlett 1946).

Cross-correlation of a residual with the input (the mean commanded duty): a peak at a
positive lag (the residual follows the input) is dynamics the model lacks between duty
and measurement; at a negative lag (the input follows the residual) it is the controller
reacting to what the model got wrong, i.e. feedback through the closed loop. A peak only
counts beyond what two unrelated series with the same autocorrelations would show.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import norm

from rover_hil.plant.terrain import terrain_from_spec

from .fit import noise_floor

MAX_LAG_S = 2.0
WINDOW_S = 1.0


def noise_of(raw: np.ndarray, column: str, period_s: float = 0.01) -> dict:
    r = raw[np.isfinite(raw)]
    d = np.diff(r)
    if d.size < 3:
        return {"sigma": noise_floor(column, period_s) or 1.0, "rho": 0.0, "share": 1.0, "n": int(r.size)}
    var = float(np.var(d))
    corr = float(np.corrcoef(d[:-1], d[1:])[0, 1]) if np.std(d) > 0 else -0.5
    rho = min(0.95, max(0.0, 1.0 + 2.0 * corr)) if math.isfinite(corr) else 0.0
    sigma = math.sqrt(var / (2.0 * (1.0 - rho))) if var > 0 else 0.0
    sigma = max(sigma, noise_floor(column, period_s), 1e-12)
    return {"sigma": sigma, "rho": rho, "share": (1.0 - rho) / (1.0 + rho), "n": int(r.size)}


def autocorrelation(r: np.ndarray, period_s: float) -> dict:
    r = r[np.isfinite(r)]
    r = r - r.mean()
    if r.size < 4 or not np.any(r):
        return {"lag1": 0.0, "decorrelation_s": 0.0}
    full = np.correlate(r, r, mode="full")[r.size - 1:]
    acf = full / full[0]
    below = np.nonzero(acf < 1.0 / math.e)[0]
    return {"lag1": float(acf[1]), "decorrelation_s": float(below[0] * period_s) if below.size
            else float(r.size * period_s)}


def _acf(x: np.ndarray, max_lag: int) -> np.ndarray:
    full = np.correlate(x, x, mode="full")[x.size - 1:x.size + max_lag]
    return full / full[0]


def cross_correlation(r: np.ndarray, u: np.ndarray, period_s: float) -> dict:
    """Peak of corr(residual(t + lag), input(t)) over |lag| ≤ MAX_LAG_S, against the band
    that two unrelated series with these autocorrelations would stay within: Bartlett's
    variance of a cross-correlation, Σ_k ρ_r(k)·ρ_u(k)/n, at the 95 % level for the
    largest of the 2L + 1 lags looked at (Bonferroni)."""
    ok = np.isfinite(r) & np.isfinite(u)
    r, u = r[ok] - r[ok].mean(), u[ok] - u[ok].mean()
    if r.size < 8 or not np.any(r) or not np.any(u):
        return {"peak": 0.0, "lag_s": 0.0, "band": math.nan, "reading": "no input variation"}
    max_lag = min(int(MAX_LAG_S / period_s), r.size // 4)
    scale = math.sqrt(float(np.dot(r, r)) * float(np.dot(u, u)))
    best, best_lag = 0.0, 0
    for lag in range(-max_lag, max_lag + 1):
        c = (np.dot(r[lag:], u[:u.size - lag]) if lag >= 0 else np.dot(r[:lag], u[-lag:])) / scale
        if abs(c) > abs(best):
            best, best_lag = float(c), lag
    rho_r, rho_u = _acf(r, max_lag), _acf(u, max_lag)
    variance = max(float(rho_r[0] * rho_u[0] + 2.0 * np.dot(rho_r[1:], rho_u[1:])), 1.0) / r.size
    bound = float(norm.isf(0.025 / (2 * max_lag + 1))) * math.sqrt(variance)
    if abs(best) < bound:
        reading = "none beyond what unrelated series would show"
    elif best_lag > 0:
        reading = "the residual follows the input: unmodelled dynamics"
    elif best_lag < 0:
        reading = "the input follows the residual: feedback of the model's error"
    else:
        reading = "simultaneous: a static (gain) error"
    return {"peak": best, "lag_s": best_lag * period_s, "band": bound, "reading": reading}


def segments(terrain_spec: dict, x_m: np.ndarray, wheelbase_m: float = 0.70) -> np.ndarray:
    """The terrain segment under the rover at each sample: flat, slope or hump."""
    terrain = terrain_from_spec(terrain_spec)
    kind = terrain_spec.get("kind", "flat")
    labels = np.full(x_m.size, "flat", dtype=object)
    for offset in (0.5 * wheelbase_m, -0.5 * wheelbase_m):
        x = x_m + offset
        for side in ("left", "right"):
            z = terrain.height_m(x, side)
            grade = (terrain.height_m(x + 0.01, side) - terrain.height_m(x - 0.01, side)) / 0.02
            if kind == "hump":
                labels[np.abs(z) > 1e-3] = "hump"
            else:
                labels[(np.abs(grade) > math.tan(math.radians(0.1))) & (labels == "flat")] = "slope"
    return labels


def worst_window(time_s: np.ndarray, score: np.ndarray) -> tuple[float, float]:
    """The time span where the windowed mean of ``score`` (χ² per sample) exceeds half
    its maximum around the worst window: what the plots shade."""
    if time_s.size < 2 or not np.any(score > 0):
        return (float(time_s[0]), float(time_s[-1])) if time_s.size else (0.0, 0.0)
    period = float(np.median(np.diff(time_s))) or 0.01
    width = max(1, int(WINDOW_S / period))
    smooth = np.convolve(np.nan_to_num(score), np.ones(width) / width, mode="same")
    peak = int(np.argmax(smooth))
    high = smooth >= 0.5 * smooth[peak]
    lo = peak
    while lo > 0 and high[lo - 1]:
        lo -= 1
    hi = peak
    while hi < high.size - 1 and high[hi + 1]:
        hi += 1
    return float(time_s[lo]), float(time_s[hi])


__all__ = ["autocorrelation", "cross_correlation", "noise_of", "segments", "worst_window"]
