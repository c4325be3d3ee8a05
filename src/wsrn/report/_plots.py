"""Plots a researcher can put in a paper: maps (Fig. 5a style) and per-object errors (Fig. 5b/c).

Drawing functions take a matplotlib ``ax``; ``plot_*`` wrappers make a figure and save it
(PNG or SVG by the file suffix). matplotlib is imported here only, with the Agg backend.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["draw_map", "plot_map", "draw_errors", "plot_errors", "covariance_ellipse", "save_figure"]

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


def draw_map(ax, result, truth=None, obs=None, title: str | None = None) -> None:
    """True and estimated object positions, robot path, stations, 2-sigma ellipses."""
    if truth is not None and truth.path_xy is not None:
        ax.plot(truth.path_xy[:, 0], truth.path_xy[:, 1], "-", color="0.6", lw=1, label="true path")
    ax.plot(result.robot_path[:, 0], result.robot_path[:, 1], "--", color="tab:blue", lw=1, label="estimated path")
    if obs is not None and len(obs.station_times_s):
        st = obs.poses_at(obs.station_times_s)
        ax.plot(st[:, 0], st[:, 1], "s", ms=4, mfc="none", color="tab:blue", label="stations (odometry)")
    for i, oid in enumerate(result.object_ids):
        p = result.positions[i]
        if not np.all(np.isfinite(p)):
            continue
        e = covariance_ellipse(p, result.covariances[i])
        ax.plot(e[:, 0], e[:, 1], "-", color="tab:red", lw=0.8, alpha=0.7)
        ax.plot(*p, "x", color="tab:red", ms=7, label="estimated" if i == 0 else None)
        if truth is not None:
            q = truth.object_xy[i]
            ax.plot(*q, "o", color="k", ms=5, label="true" if i == 0 else None)
            ax.plot([p[0], q[0]], [p[1], q[1]], ":", color="k", lw=0.7)
        ax.annotate(str(oid)[-4:], p, fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or result.algorithm)
    ax.legend(fontsize=7, loc="best")


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_map(result, truth, obs, path: str | Path, title: str | None = None) -> Path:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    draw_map(ax, result, truth, obs, title)
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path)
    plt.close(fig)
    return path


def draw_errors(ax, errors: Mapping[str, np.ndarray], object_labels: list[str], title: str = "") -> None:
    """Grouped bars: per-object error (m) for each algorithm (the paper's Fig. 5b/c)."""
    names = list(errors)
    width = 0.8 / max(1, len(names))
    x = np.arange(len(object_labels))
    for k, name in enumerate(names):
        ax.bar(x + (k - (len(names) - 1) / 2) * width, errors[name], width, label=name)
    ax.set_xticks(x, object_labels, rotation=30, fontsize=7)
    ax.set_ylabel("localisation error (m)")
    ax.set_title(title)
    ax.legend(fontsize=7)


def plot_errors(errors: Mapping[str, np.ndarray], object_labels: list[str], path: str | Path, title: str = "") -> Path:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 4), dpi=120)
    draw_errors(ax, errors, object_labels, title)
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path)
    plt.close(fig)
    return path
