"""Plots a researcher can put in a paper: maps (Fig. 5a style) and per-object errors (Fig. 5b/c).

Drawing functions take a matplotlib ``ax``; ``plot_*`` wrappers make a figure and save it
(PNG or SVG by the file suffix). matplotlib is imported here only, with the Agg backend.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["draw_map", "plot_map", "draw_errors", "plot_errors", "covariance_ellipse", "save_figure", "draw_floor_plan",
           "map_title", "ellipse_mass"]

#: Editable SVG text (fonts as text, not paths) and element ids that do not change between runs.
SVG_RC = {"svg.fonttype": "none", "svg.hashsalt": "wsrn"}


def save_figure(fig, path_or_buf, fmt: str | None = None, rc: Mapping | None = None, **kwargs) -> None:
    """Save a figure so that the same figure gives the same bytes: no date or software version
    in the metadata (PNG, SVG, PDF), fixed SVG ids, SVG text kept as editable text (``rc``
    overrides those settings, e.g. text as paths for a page that must look the same anywhere)."""
    import matplotlib

    fmt = fmt or Path(path_or_buf).suffix.lstrip(".").lower() or "png"
    meta = {"png": {"Software": None}, "svg": {"Date": None, "Creator": None},
            "pdf": {"CreationDate": None, "Producer": None, "Creator": None}}.get(fmt, {})
    with matplotlib.rc_context({**SVG_RC, **(rc or {})}):
        fig.savefig(path_or_buf, format=fmt, metadata=meta, **kwargs)


def covariance_ellipse(mean: np.ndarray, cov: np.ndarray, n_sigma: float = 2.0, points: int = 64) -> np.ndarray:
    """(points, 2) outline of the ``n_sigma`` ellipse of a 2-D Gaussian."""
    vals, vecs = np.linalg.eigh(np.asarray(cov, float))
    vals = np.maximum(vals, 0.0)
    t = np.linspace(0, 2 * np.pi, points)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (np.asarray(mean, float)[:, None] + vecs @ (n_sigma * np.sqrt(vals)[:, None] * circle)).T


def ellipse_mass(n_sigma: float) -> float:
    """Probability inside the ``n_sigma`` ellipse of a 2-D Gaussian: ``1 - exp(-n^2 / 2)``."""
    return float(1.0 - np.exp(-0.5 * n_sigma ** 2))


def draw_floor_plan(ax, scenario) -> None:
    """The scenario's walls (a room) or explored area (open ground) and its obstacles, by name."""
    from matplotlib.patches import Rectangle

    lx, ly = scenario.environment.size_m[:2]
    room = scenario.environment.kind == "room"
    ax.add_patch(Rectangle((0, 0), lx, ly, fill=False, ec="0.2", lw=2.0 if room else 0.8,
                           ls="-" if room else ":", label="walls" if room else "explored area", zorder=0))
    for k, ob in enumerate(scenario.obstacles):
        (x0, y0), (x1, y1) = ob.lo[:2], ob.hi[:2]
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fc="0.85", ec="0.5", lw=0.6,
                               label="obstacles" if k == 0 else None, zorder=0))
        ax.annotate(ob.name, ((x0 + x1) / 2, (y0 + y1) / 2), fontsize=6, color="0.35", ha="center", va="center")


def map_title(result, truth=None, scenario: str | None = None, seed: int | None = None) -> str:
    """``indoor, seed 3: graph, mean error 0.84 m``: where, which seed, which mapper, the headline error."""
    head = ", ".join(x for x in (scenario, None if seed is None else f"seed {seed}") if x)
    title = f"{head}: {result.algorithm}" if head else result.algorithm
    if truth is not None:
        err = result.errors(truth)
        if np.any(np.isfinite(err)):
            title += f", mean error {float(np.nanmean(err)):.2f} m"
    return title


def draw_map(ax, result, truth=None, obs=None, title: str | None = None, names: Mapping[str, str] | None = None,
             scenario=None, n_sigma: float = 2.0) -> None:
    """True and estimated object positions, robot path, stations, ``n_sigma`` ellipses.

    ``names``: object id -> name for the labels (default the id's last four digits);
    ``scenario``: draw its walls and obstacles; ``title``: default :func:`map_title`.
    """
    if scenario is not None:
        draw_floor_plan(ax, scenario)
    if truth is not None and truth.path_xy is not None:
        ax.plot(truth.path_xy[:, 0], truth.path_xy[:, 1], "-", color="0.6", lw=1, label="true path")
    ax.plot(result.robot_path[:, 0], result.robot_path[:, 1], "--", color="tab:blue", lw=1, label="estimated path")
    if obs is not None and len(obs.station_times_s):
        st = obs.poses_at(obs.station_times_s)
        ax.plot(st[:, 0], st[:, 1], "s", ms=4, mfc="none", color="tab:blue", label="stations (odometry)")
    first = True
    for i, oid in enumerate(result.object_ids):
        p = result.positions[i]
        if not np.all(np.isfinite(p)):
            continue
        e = covariance_ellipse(p, result.covariances[i], n_sigma=n_sigma)
        ax.plot(e[:, 0], e[:, 1], "-", color="tab:red", lw=0.8, alpha=0.7,
                label=f"{n_sigma:g}\u03c3 ellipse ({100 * ellipse_mass(n_sigma):.0f} %)" if first else None)
        ax.plot(*p, "x", color="tab:red", ms=7, label="estimated" if first else None)
        if truth is not None:
            q = truth.object_xy[i]
            ax.plot(*q, "o", color="k", ms=5, label="true" if first else None)
            ax.plot([p[0], q[0]], [p[1], q[1]], ":", color="k", lw=0.7)
        label = names.get(oid, str(oid)[-4:]) if names else str(oid)[-4:]
        ax.annotate(label, p, fontsize=7, xytext=(3, 3), textcoords="offset points")
        first = False
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or map_title(result, truth))
    ax.legend(fontsize=7, loc="best")


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_map(result, truth, obs, path: str | Path, title: str | None = None, names: Mapping[str, str] | None = None,
             scenario=None) -> Path:
    """:func:`draw_map` on a new figure, saved by :func:`save_figure` (PNG or SVG by the suffix)."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    draw_map(ax, result, truth, obs, title, names=names, scenario=scenario)
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path)
    plt.close(fig)
    return path


def draw_errors(ax, errors: Mapping[str, np.ndarray], object_labels: list[str], title: str = "",
                intervals: Mapping[str, np.ndarray] | None = None) -> None:
    """Grouped bars: per-object error (m) for each algorithm (the paper's Fig. 5b/c).

    ``intervals``: per algorithm, the half-width of each bar's interval (e.g. the 95 % confidence
    interval of a mean over seeds), drawn as error bars; NaN or missing: no bar.
    """
    names = list(errors)
    width = 0.8 / max(1, len(names))
    x = np.arange(len(object_labels))
    for k, name in enumerate(names):
        yerr = None
        if intervals is not None and name in intervals and np.any(np.isfinite(intervals[name])):
            yerr = np.nan_to_num(np.asarray(intervals[name], float), nan=0.0)
        ax.bar(x + (k - (len(names) - 1) / 2) * width, errors[name], width, label=name, yerr=yerr,
               capsize=2 if yerr is not None else 0, error_kw={"lw": 0.8})
    ax.set_xticks(x, object_labels, rotation=30, fontsize=7)
    ax.set_ylabel("localisation error (m)")
    ax.set_title(title)
    ax.legend(fontsize=7)


def plot_errors(errors: Mapping[str, np.ndarray], object_labels: list[str], path: str | Path, title: str = "",
                intervals: Mapping[str, np.ndarray] | None = None) -> Path:
    """:func:`draw_errors` on a new figure, saved by :func:`save_figure`."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 4), dpi=120)
    draw_errors(ax, errors, object_labels, title, intervals)
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path)
    plt.close(fig)
    return path
