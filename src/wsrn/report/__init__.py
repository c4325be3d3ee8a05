"""Report: plots (maps, errors), the mission log as MCAP and the HTML report."""

from wsrn.report._html import write_report_html
from wsrn.report._mcap import write_mcap
from wsrn.report._plots import (
    covariance_ellipse,
    draw_errors,
    draw_floor_plan,
    draw_map,
    map_title,
    plot_errors,
    plot_map,
)

__all__ = [
    "covariance_ellipse",
    "draw_errors",
    "draw_floor_plan",
    "draw_map",
    "map_title",
    "plot_errors",
    "plot_map",
    "write_mcap",
    "write_report_html",
]
