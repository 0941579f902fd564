"""The run-log workflow's time-series checks on series whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from rover_hil.discrepancy.runs.diagnostics import cross_correlation, noise_of, segments

PERIOD_S = 0.01


def _smooth(rng, n):
    return np.convolve(rng.standard_normal(n + 50), np.ones(50) / 50, mode="valid")[:n]


def test_the_lag_tells_unmodelled_dynamics_from_feedback():
    rng = np.random.default_rng(1)
    dynamics = feedback = 0
    for _ in range(30):
        u = _smooth(rng, 800)
        follows = np.concatenate((np.zeros(20), u[:-20])) + 0.1 * rng.standard_normal(800)
        leads = np.concatenate((u[20:], np.zeros(20))) + 0.1 * rng.standard_normal(800)
        dynamics += "dynamics" in cross_correlation(follows, u, PERIOD_S)["reading"]
        feedback += "feedback" in cross_correlation(leads, u, PERIOD_S)["reading"]
    assert dynamics >= 28 and feedback >= 28


def test_unrelated_series_show_no_cross_correlation_however_smooth():
    rng = np.random.default_rng(2)
    false = sum(not cross_correlation(np.cumsum(rng.standard_normal(800)), _smooth(rng, 800),
                                      PERIOD_S)["reading"].startswith("none")
                for _ in range(100))
    assert false <= 5  # a 95 % band


@pytest.mark.parametrize("rho", [0.0, 0.5])
def test_noise_and_its_correlation_come_from_the_residuals_beneath_a_smooth_misfit(rho):
    rng = np.random.default_rng(3)
    e = np.zeros(20000)
    innovations = rng.standard_normal(e.size) * 0.01 * np.sqrt(1 - rho**2)
    for k in range(1, e.size):
        e[k] = rho * e[k - 1] + innovations[k]
    misfit = 0.05 * np.sin(np.linspace(0, 6, e.size))  # slow next to the noise
    estimate = noise_of(misfit + e, "current_fl_a")
    assert estimate["sigma"] == pytest.approx(0.01, rel=0.05)
    assert estimate["rho"] == pytest.approx(rho, abs=0.05)
    assert estimate["share"] == pytest.approx((1 - rho) / (1 + rho), abs=0.05)


def test_terrain_segments_under_the_rover():
    x = np.array([0.0, 0.9, 2.0, 5.0])  # the body centre; the wheels are 0.35 m either side
    assert list(segments({"kind": "slope", "angle_deg": 4.3, "start_x_m": 1.1}, x)) == [
        "flat", "slope", "slope", "slope"]
    assert list(segments({"kind": "hump", "height_m": 0.1, "length_m": 1.0, "center_x_m": 2.0},
                         x)) == ["flat", "flat", "hump", "flat"]
