"""The plots show what they claim: legends hide no data, each run's slope marker is its
own, and a scenario's plot is named after it."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from rover_hil.reports import paper  # noqa: E402
from rover_hil.reports.traction import draw_fig12, figure_name  # noqa: E402


def points_under_legends(figure) -> int:
    """Data points (of every line) drawn inside a legend's box."""
    figure.canvas.draw()
    hidden = 0
    for axis in figure.axes:
        legend = axis.get_legend()
        if legend is None:
            continue
        box = legend.get_window_extent()
        for line in axis.get_lines():
            for x, y in axis.transData.transform(line.get_xydata()):
                hidden += bool(box.x0 <= x <= box.x1 and box.y0 <= y <= box.y1)
    return hidden


@pytest.mark.parametrize("name", sorted(paper.FIGURES))
def test_no_legend_of_the_paper_figures_covers_data(name):
    figure = paper.draw(paper.FIGURES[name]())
    try:
        assert points_under_legends(figure) == 0
    finally:
        plt.close(figure)


def _run(speed_m_s: float, duration_s: float = 8.0) -> np.ndarray:
    time_s = np.linspace(0.0, duration_s, 81)
    truth = np.zeros(time_s.size, dtype=[("time_s", float), ("slip_fl", float), ("x_m", float)])
    truth["time_s"], truth["x_m"], truth["slip_fl"] = time_s, speed_m_s * time_s, 0.2
    return truth


def test_each_run_gets_its_own_slope_marker_where_its_front_wheels_reach_the_slope():
    # Front wheels 0.35 m ahead of x: at 0.25 m/s they reach x = 1.1 m after 3 s, at
    # 0.125 m/s after 6 s; at 0.05 m/s never within 8 s.
    truths = {"speed": _run(0.25), "slip": _run(0.125), "stuck": _run(0.05)}
    figure = draw_fig12(truths, "test", slope_start_x_m=1.1)
    try:
        axis = figure.axes[0]
        curves = {line.get_label(): line for line in axis.get_lines()}
        markers = {label: line for label, line in curves.items() if "slope" in label}
        assert len(markers) == 2
        speed = next(line for label, line in markers.items() if label.startswith("speed"))
        slip = next(line for label, line in markers.items() if label.startswith("slip"))
        assert speed.get_xdata()[0] == pytest.approx(3.0, abs=0.1)
        assert slip.get_xdata()[0] == pytest.approx(6.0, abs=0.1)
        assert speed.get_color() == curves["speed control"].get_color()
        assert slip.get_color() == curves["slip control"].get_color()
    finally:
        plt.close(figure)


def test_no_slope_no_marker():
    figure = draw_fig12({"speed": _run(0.25)}, "flat")
    try:
        assert [line.get_label() for line in figure.axes[0].get_lines()] == ["speed control"]
    finally:
        plt.close(figure)


@pytest.mark.parametrize("scenario, png", [("fig12", "fig12.png"), ("hump", "hump.png"),
                                           ("fig12-steep", "fig12-steep.png"),
                                           ("/home/me/runs/my run.toml", "my_run.png")])
def test_a_scenarios_plot_is_named_after_it(scenario, png):
    assert figure_name(scenario) == png
