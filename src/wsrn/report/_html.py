"""``report.html``: one standalone page that says what a mission did and how well.

The page holds the headline numbers, the map as in the paper's Fig. 5a (room, obstacles,
true and estimated objects with 95 % ellipses, true and estimated paths, numbered stations),
a table of per-object outcomes and errors, the timeline of the phases, the radio work, the
visual detections and the recognised stereo frames with their keypoints coloured as in the
paper's Fig. 9 (green both cameras, blue left only, red right only, yellow background).
Figures are drawn with matplotlib (Agg, no pyplot state) and embedded as base64 SVG or PNG,
so the page loads nothing from anywhere; the SVGs carry no date and fixed ids, so the same
mission writes the same bytes.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from wsrn.config import atomic_write
from wsrn.report._mcap import CHI2_2D_95, KEYPOINT_COLOURS
from wsrn.report._plots import covariance_ellipse, save_figure

__all__ = ["write_report_html", "draw_mission_map", "draw_timeline", "draw_stereo_matches"]

#: Outcomes shown in green in the table; neutral ones (and a missing one) in grey, any other in amber.
GOOD_OUTCOMES = frozenset({"approached", "recognised", "reached", "ok", "success", "done", "completed"})
NEUTRAL_OUTCOMES = frozenset({"not-attempted", "not_attempted", "not-targeted", "not_targeted"})
_SVG_RC = {"svg.hashsalt": "wsrn-report", "svg.fonttype": "path"}
_KEYPOINT_LABELS = {"both": "object, both cameras", "left": "object, left only", "right": "object, right only",
                    "background": "not the object"}  # fmt: skip
_ERROR_COLUMNS = (("map_error_m", "map error (m)"), ("fused_error_m", "fused error (m)"),
                  ("approach_error_m", "approach error (m)"))  # fmt: skip


# --- figures -----------------------------------------------------------------------------------
def _new_figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=100)


def _svg_uri(fig) -> str:
    buf = io.BytesIO()
    save_figure(fig, buf, "svg", rc=_SVG_RC)
    return "data:image/svg+xml;base64," + base64.b64encode(buf.getvalue()).decode()


def _png_uri(fig) -> str:
    buf = io.BytesIO()
    save_figure(fig, buf, "png")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _truth_by_id(scenario) -> dict[str, tuple[str, np.ndarray]]:
    if scenario is None:
        return {}
    return {o.id: (o.name, np.asarray(o.position[:2], float)) for o in scenario.objects}


def draw_mission_map(ax, log, scenario=None, objects=None) -> None:
    """The mission on the floor plan, as in the paper's Fig. 5a.

    Parameters
    ----------
    ax : matplotlib Axes
    log : wsrn.mission.MissionLog
        Its true and estimated paths, stations, recognised visual fixes and last map snapshot
        (means with their 95 % ellipses, dotted to the true position of the same id).
    scenario : wsrn.world.Scenario, optional
        Room outline (``environment.size_m``), obstacles (lo/hi boxes) and true objects.
    objects : list of dict, optional
        ``summary["objects"]``: their ``fused_xy`` (map after the visual fix) and ``stop_pose``
        (where the approach ended) are drawn when present.
    """
    from matplotlib.patches import Rectangle

    if scenario is not None:
        lx, ly = (float(v) for v in scenario.environment.size_m[:2])
        room = scenario.environment.kind == "room"
        ax.add_patch(Rectangle((0, 0), lx, ly, fill=False, ec="k", lw=1.6 if room else 0.8, ls="-" if room else "--"))
        for k, ob in enumerate(scenario.obstacles):
            w, h = ob.hi[0] - ob.lo[0], ob.hi[1] - ob.lo[1]
            ax.add_patch(
                Rectangle(
                    ob.lo[:2], w, h, fc="0.82", ec="0.45", lw=0.8, hatch="//", label="obstacle" if k == 0 else None
                )
            )
            ax.annotate(
                ob.name,
                ob.lo[:2],
                xytext=(2, 2),
                textcoords="offset points",
                fontsize=6.5,
                color="0.3",
                fontstyle="italic",
                ha="left",
                va="bottom",
                clip_on=True,
            )
    truth = _truth_by_id(scenario)
    for k, (name, xy) in enumerate(truth.values()):
        ax.plot(*xy, "o", color="k", ms=6, label="true object" if k == 0 else None, zorder=4)
        ax.annotate(name, xy, fontsize=7, xytext=(4, -9), textcoords="offset points")
    tp, ep = log.true_path(), log.estimated_path()
    if len(tp):
        ax.plot(tp[:, 1], tp[:, 2], "-", color="0.45", lw=1.2, label="true path", zorder=2)
        ax.plot(tp[0, 1], tp[0, 2], ">", color="0.45", ms=7, label="start", zorder=3)
    if len(ep):
        ax.plot(ep[:, 1], ep[:, 2], "--", color="tab:blue", lw=1.0, label="estimated path", zorder=2)
    for k, st in enumerate(sorted(log.stations, key=lambda s: s.t)):
        ax.plot(*st.xy, "+", color="tab:blue", ms=11, mew=2, label="station" if k == 0 else None, zorder=5)
        ax.annotate(
            str(st.index),
            st.xy,
            fontsize=8,
            color="tab:blue",
            fontweight="bold",
            xytext=(5, 4),
            textcoords="offset points",
        )
    fixes = [d.fix_xy for d in log.detections if d.recognised and d.fix_xy is not None]
    if fixes:
        f = np.asarray(fixes)
        ax.plot(f[:, 0], f[:, 1], "D", color="tab:green", ms=5, mfc="none", label="visual fix", zorder=5)
    objects = [o for o in objects or [] if isinstance(o, Mapping)]
    fused = [o["fused_xy"] for o in objects if _xy(o.get("fused_xy")) is not None]
    if fused:
        f = np.asarray(fused, float)[:, :2]
        ax.plot(f[:, 0], f[:, 1], "*", color="tab:purple", ms=9, label="fused estimate", zorder=6)
    stops = [o["stop_pose"] for o in objects if _xy(o.get("stop_pose")) is not None]
    if stops:
        f = np.asarray([p[:2] for p in stops], float)
        ax.plot(f[:, 0], f[:, 1], "^", color="tab:green", ms=7, label="approach stop", zorder=6)
    est = log.last_estimates()
    if est is not None:
        placed = est.placed()
        first = True
        for i, oid in enumerate(est.ids):
            if not placed[i]:
                continue
            p = est.means[i]
            e = covariance_ellipse(p, est.covs[i], n_sigma=math.sqrt(CHI2_2D_95))
            ax.plot(e[:, 0], e[:, 1], "-", color="tab:red", lw=0.9, alpha=0.8, label="95 % ellipse" if first else None)
            ax.plot(*p, "x", color="tab:red", ms=8, mew=2, label="estimate" if first else None, zorder=6)
            if oid in truth:
                q = truth[oid][1]
                ax.plot([p[0], q[0]], [p[1], q[1]], ":", color="k", lw=0.8)
            else:
                ax.annotate(est.names[i], p, fontsize=7, color="tab:red", xytext=(4, 4), textcoords="offset points")
            first = False
    _frame_limits(ax, scenario, truth, log, est, objects)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, color="0.85")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _frame_limits(ax, scenario, truth, log, est, objects) -> None:
    """Limits around the floor plan and every drawn point (not the ellipses: a wide one is clipped)."""
    pts = [xy for _, xy in truth.values()]
    if scenario is not None:
        pts += [np.zeros(2), np.asarray(scenario.environment.size_m[:2], float)]
    pts += [r[1:3] for r in log.true_path()] + [r[1:3] for r in log.estimated_path()]
    pts += [np.asarray(st.xy) for st in log.stations]
    pts += [np.asarray(d.fix_xy) for d in log.detections if d.fix_xy is not None]
    pts += [np.asarray(xy) for o in objects for xy in (_xy(o.get("fused_xy")), _xy(o.get("stop_pose"))) if xy]
    if est is not None:
        pts += list(est.means[est.placed()])
    if not pts:
        ax.set_aspect("equal", adjustable="datalim")
        return
    a = np.asarray(pts, float)
    lo, hi = a.min(axis=0), a.max(axis=0)
    margin = max(0.5, 0.08 * float(np.max(hi - lo)))
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(lo[1] - margin, hi[1] + margin)
    ax.set_aspect("equal", adjustable="box")


def _xy(v) -> tuple[float, float] | None:
    """The first two numbers of ``v`` when both are finite, else None."""
    try:
        x, y = float(v[0]), float(v[1])
    except (TypeError, ValueError, IndexError, KeyError):
        return None
    return (x, y) if math.isfinite(x) and math.isfinite(y) else None


def _map_uri(log, scenario, objects) -> str:
    aspect = 0.6
    if scenario is not None:
        lx, ly = (float(v) for v in scenario.environment.size_m[:2])
        aspect = min(1.2, max(0.3, ly / lx))
    fig = _new_figure(10.0, 1.2 + 7.4 * aspect)
    ax = fig.add_subplot()
    draw_mission_map(ax, log, scenario, objects)
    fig.tight_layout()
    return _svg_uri(fig)


def draw_timeline(ax, log, labels: Mapping[str, str] | None = None) -> None:
    """The phases as bars, one row per phase name, plus a row of radio-event ticks.

    ``labels`` maps a target id to the name written in its bars (default: the id's tail).
    """
    from matplotlib import colormaps

    phases = sorted(log.phases, key=lambda p: (p.t_start, p.t_end))
    names = list(dict.fromkeys(p.name for p in phases))
    cmap = colormaps["tab10"]
    rows = [*names, "radio"] if log.radio_events else names
    end = max(log.end_time(), 1e-9)
    for p in phases:
        r = names.index(p.name)
        colour = cmap(r % 10)
        ax.broken_barh(
            [(p.t_start, max(p.duration_s, end * 1e-3))],
            (r - 0.38, 0.76),
            facecolors=colour,
            edgecolors="k",
            linewidth=0.4,
            hatch=None if _good(p.outcome) or p.outcome is None else "//",
        )
        label = "" if p.target is None else (labels or {}).get(p.target, p.target[-6:])
        if p.duration_s > 0.06 * end and label:
            ax.text(
                p.t_start + p.duration_s / 2, r, label, ha="center", va="center", fontsize=6.5, color="w", clip_on=True
            )
    if log.radio_events:
        kinds = list(dict.fromkeys(e.kind for e in sorted(log.radio_events, key=lambda e: e.t)))
        r = len(names)
        for k, kind in enumerate(kinds):
            ts = [e.t for e in log.radio_events if e.kind == kind]
            ax.plot(ts, np.full(len(ts), r), "|", ms=12, mew=1.2, color=cmap((k + 3) % 10), label=kind)
        ax.legend(
            fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, title="radio", title_fontsize=7
        )
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set_ylim(len(rows) - 0.5, -0.5)
    ax.set_xlim(0, end * 1.01)
    ax.set_xlabel("simulated time (s)")
    ax.grid(True, axis="x", lw=0.3, color="0.85")


def _timeline_uri(log, labels: Mapping[str, str]) -> str:
    n = len({p.name for p in log.phases}) + (1 if log.radio_events else 0)
    fig = _new_figure(10.0, 1.0 + 0.38 * max(n, 1))
    ax = fig.add_subplot()
    draw_timeline(ax, log, labels)
    fig.tight_layout()
    return _svg_uri(fig)


def draw_stereo_matches(ax_left, ax_right, rec) -> None:
    """A recognised stereo pair with its keypoints coloured as in the paper's Fig. 9."""
    for ax, img, kp, cls, side in (
        (ax_left, rec.left_image(), rec.kp_left, rec.class_left, "left"),
        (ax_right, rec.right_image(), rec.kp_right, rec.class_right, "right"),
    ):
        ax.imshow(img[:, :, ::-1], interpolation="nearest")
        cls_arr = np.asarray(cls, dtype=object)
        for c in ("background", "left", "right", "both"):  # the object's points drawn last, on top
            if c not in KEYPOINT_COLOURS or (side == "left" and c == "right") or (side == "right" and c == "left"):
                continue
            sel = cls_arr == c
            ax.scatter(
                kp[sel, 0],
                kp[sel, 1],
                s=8 if c == "background" else 30,
                c=[KEYPOINT_COLOURS[c]],
                edgecolors="k",
                linewidths=0.2 if c == "background" else 0.6,
                label=f"{_KEYPOINT_LABELS[c]} ({int(sel.sum())})",
            )
        ax.set_xlim(-0.5, img.shape[1] - 0.5)
        ax.set_ylim(img.shape[0] - 0.5, -0.5)
        ax.set_title(f"{side} camera", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, frameon=False)


def _matches_uri(rec) -> str:
    h, w = rec.left_image().shape[:2]
    width = 12.0
    fig = _new_figure(width, width / 2 * h / w + 0.9)
    ax_l, ax_r = fig.subplots(1, 2)
    draw_stereo_matches(ax_l, ax_r, rec)
    fig.tight_layout()
    return _png_uri(fig)


# --- text --------------------------------------------------------------------------------------
def _good(outcome: str | None) -> bool:
    return outcome is not None and outcome.lower() in GOOD_OUTCOMES


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return f"{float(v):.{digits}f}" if math.isfinite(v) else "—"
    if isinstance(v, list | tuple) and all(isinstance(x, int | float) for x in v):
        return "(" + ", ".join(_fmt(x, digits) for x in v) + ")"
    if isinstance(v, dict | list | tuple):
        return json.dumps(v, default=str)
    return str(v)


def _e(v: Any, digits: int = 2) -> str:
    return html.escape(_fmt(v, digits))


def _label(key: str) -> str:
    for suffix, unit in (("_m", "m"), ("_s", "s"), ("_pct", "%"), ("_db", "dB"), ("_dbm", "dBm")):
        if key.endswith(suffix):
            return f"{key[: -len(suffix)].replace('_', ' ')} ({unit})"
    return key.replace("_", " ")


def _nanmean(values: list) -> float | None:
    v = [float(x) for x in values if isinstance(x, int | float) and math.isfinite(x)]
    return sum(v) / len(v) if v else None


def _headline(summary: Mapping, log) -> dict[str, Any]:
    head = summary.get("headline")
    if isinstance(head, Mapping) and head:
        return dict(head)
    objects = [o for o in summary.get("objects", []) or [] if isinstance(o, Mapping)]
    out: dict[str, Any] = {"objects": len(objects) or (len(log.last_estimates().ids) if log.last_estimates() else 0)}
    out["objects_approached"] = sum(1 for o in objects if str(o.get("outcome", "")).lower() == "approached")
    for key, _ in _ERROR_COLUMNS:
        out[f"mean_{key}"] = _nanmean([o.get(key) for o in objects])
    out["mission_time_s"] = log.end_time()
    return out


def _table(header: list[str], rows: list[list[str]], cls: str = "", row_classes: list[str] | None = None) -> str:
    head = "".join(f"<th>{h}</th>" for h in header)
    body = []
    for i, r in enumerate(rows):
        rc = f' class="{row_classes[i]}"' if row_classes and row_classes[i] else ""
        body.append(f"<tr{rc}>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>")
    c = f' class="{cls}"' if cls else ""
    return f"<table{c}><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _objects_section(summary: Mapping, scenario) -> str:
    objects = [o for o in summary.get("objects", []) or [] if isinstance(o, Mapping)]
    if not objects:
        return "<p class='empty'>No per-object results in the summary.</p>"
    truth = _truth_by_id(scenario)
    phase_names = list(dict.fromkeys(k for o in objects for k in (o.get("phase_s") or {})))
    header = ["id", "name", "true x, y (m)", "outcome", "reason"] + [h for _, h in _ERROR_COLUMNS]
    header += [f"{html.escape(p)} (s)" for p in phase_names]
    rows, classes = [], []
    for o in objects:
        oid = str(o.get("id", ""))
        txy = o.get("true_xy")
        if txy is None and oid in truth:
            txy = [float(v) for v in truth[oid][1]]
        name = o.get("name", truth.get(oid, ("",))[0])
        outcome = o.get("outcome")
        phase_s = o.get("phase_s") or {}
        rows.append(
            [f"<code>{html.escape(oid)}</code>", _e(name), _e(txy), _e(outcome), _e(o.get("reason"))]
            + [_e(o.get(k)) for k, _ in _ERROR_COLUMNS]
            + [_e(phase_s.get(p), 1) for p in phase_names]
        )
        neutral = outcome is None or str(outcome).lower() in NEUTRAL_OUTCOMES
        classes.append("none" if neutral else ("good" if _good(str(outcome)) else "bad"))
    return _table(header, rows, "objects", classes)


def _compact(v: Any) -> Any:
    """A list of ids as its length and the ids' tails (a HARVEST's members)."""
    if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        return f"{len(v)}: " + ", ".join(x[-4:] for x in v)
    return v


#: The radio events shown as tables, with their leading columns (other fields follow).
_RADIO_TABLES = {
    "HARVEST": ("station", "members", "rounds", "samples"),
    "TRANSFER": ("object", "ok", "reason", "bytes", "duration", "seconds", "requests"),
}


def _radio_section(log) -> str:
    if not log.radio_events:
        return "<p class='empty'>No radio events recorded.</p>"
    counts = Counter(e.kind for e in log.radio_events)
    parts = [_table(["event", "count"], [[html.escape(k), str(n)] for k, n in counts.items()], "narrow")]
    for kind, keys in _RADIO_TABLES.items():
        events = sorted((e for e in log.radio_events if e.kind == kind), key=lambda e: e.t)
        if not events:
            continue
        extra = list(dict.fromkeys(k for e in events for k in e.fields if k not in keys))
        cols = [k for k in keys if any(k in e.fields for e in events)] + extra
        rows = [[_e(e.t, 3)] + [_e(_compact(e.fields.get(k)), 3) for k in cols] for e in events]
        parts.append(f"<h3>{kind}</h3>" + _table(["t (s)", *map(html.escape, cols)], rows))
    return "".join(parts)


def _detections_section(log, names: Mapping[str, str]) -> str:
    if not log.detections:
        return "<p class='empty'>No visual detections recorded.</p>"
    rows = []
    for tid in dict.fromkeys(d.target_id for d in log.detections):
        ds = sorted((d for d in log.detections if d.target_id == tid), key=lambda d: d.t)
        hits = [d for d in ds if d.recognised]
        last = hits[-1] if hits else None
        rows.append(
            [
                f"{_e(names.get(tid, ''))} <code>{html.escape(tid)}</code>",
                str(len(ds)),
                str(len(hits)),
                _e(max(d.score for d in ds), 3),
                _e(max(d.inliers for d in ds)),
                _e(None if last is None else last.t, 2),
                _e(None if last is None else last.distance_m, 3),
                _e(None if last is None or last.bearing_rad is None else math.degrees(last.bearing_rad), 1),
                _e(None if last is None else last.fix_xy),
            ]
        )
    header = ["target", "attempts", "recognised", "best score", "most inliers", "last hit t (s)",
              "stereo distance (m)", "bearing (°)", "fix x, y (m)"]  # fmt: skip
    return _table(header, rows)


def _matches_section(log, names: dict[str, str]) -> str:
    if not log.stereo_matches:
        return "<p class='empty'>No recognised stereo frame recorded.</p>"
    parts = []
    for rec in log.stereo_matches:
        c = rec.counts()
        label = names.get(rec.target_id, rec.target_id)
        table = _table(
            ["camera", "object, both (green)", "object, this camera only (blue/red)", "not the object (yellow)"],
            [
                ["left", str(c["left"]["both"]), str(c["left"]["left"]), str(c["left"]["background"])],
                ["right", str(c["right"]["both"]), str(c["right"]["right"]), str(c["right"]["background"])],
            ],
            "narrow",
        )
        parts.append(
            f"<figure><img alt='stereo matches of {html.escape(label)}' src='{_matches_uri(rec)}'>"
            f"<figcaption>{html.escape(label)} (<code>{html.escape(rec.target_id)}</code>) at t = {rec.t:.2f} s: "
            "keypoints matched to the object's cloud, as in the paper's Fig. 9.</figcaption></figure>" + table
        )
    return "".join(parts)


_CSS = """
body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1200px;color:#222;padding:0 16px}
h1{font-size:24px;margin-bottom:4px}h2{font-size:18px;border-bottom:1px solid #ccc;padding-bottom:3px;margin-top:28px}
h3{font-size:14px;margin:14px 0 4px}.sub{color:#666;margin-top:0}
.cards{display:flex;flex-wrap:wrap;gap:10px}.card{background:#f2f5f9;border:1px solid #d5dde8;border-radius:6px;
padding:8px 14px;min-width:130px}.card .v{font-size:22px;font-weight:bold;color:#1f4e8c}
.card .k{font-size:12px;color:#555}
table{border-collapse:collapse;font-size:13px;margin:6px 0}th,td{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#eef1f5}tr.good td{background:#e7f6e7}tr.bad td{background:#fdf1dc}table.narrow{width:auto}
img{max-width:100%;height:auto}figure{margin:8px 0}figcaption{font-size:12px;color:#555}
.empty{color:#777;font-style:italic}
code{font-size:12px}.warn{background:#fdecea;border:1px solid #f5c2bd;padding:6px 10px;border-radius:4px}
"""


def write_report_html(path: str | Path, summary: Mapping | None, log, scenario=None) -> Path:
    """Write ``report.html``: one standalone page about a mission, atomically.

    Parameters
    ----------
    path : str or Path
        The file to write (its folder must exist).
    summary : dict
        The mission summary. Used keys, all optional: ``"headline"`` (name → number, e.g.
        ``objects_approached``, ``mean_map_error_m``, ``mission_time_s``; computed from the
        objects and the log when absent), ``"objects"`` (list of dicts with ``id``, ``name``,
        ``true_xy``, ``outcome``, ``reason``, ``map_error_m``, ``fused_error_m``,
        ``approach_error_m``, ``phase_s`` as phase name → seconds), ``"scenario"``, ``"seed"``.
    log : wsrn.mission.MissionLog
        The mission log (may be empty: a mission stopped after discovery).
    scenario : wsrn.world.Scenario, optional
        The floor plan and the true objects for the map.

    Returns
    -------
    Path
        ``path``.
    """
    from wsrn import __version__

    summary = summary or {}
    title = "wsrn mission report"
    sc_name = summary.get("scenario") or (scenario.name if scenario is not None else None)
    if isinstance(sc_name, Mapping):
        sc_name = sc_name.get("name")
    sub = []
    if sc_name:
        sub.append(f"scenario <b>{html.escape(str(sc_name))}</b>")
    if summary.get("seed") is not None:
        sub.append(f"seed {_e(summary.get('seed'))}")
    mission = summary.get("mission")
    if isinstance(mission, Mapping):
        sub += [f"{html.escape(k)} {_e(mission[k])}" for k in ("explore", "until") if mission.get(k) is not None]
    if scenario is not None and scenario.description:
        sub.append(html.escape(scenario.description))
    cards = "".join(
        f"<div class='card'><div class='v'>{_e(v)}</div><div class='k'>{html.escape(_label(str(k)))}</div></div>"
        for k, v in _headline(summary, log).items()
    )
    names = {oid: name for oid, (name, _) in _truth_by_id(scenario).items()}
    names.update(
        {
            str(o.get("id")): str(o.get("name"))
            for o in summary.get("objects", []) or []
            if isinstance(o, Mapping) and o.get("name")
        }
    )
    if log.phases or log.radio_events:
        timeline = f"<img alt='timeline of the phases' src='{_timeline_uri(log, names)}'>"
    else:
        timeline = "<p class='empty'>No phases recorded.</p>"
    body = [
        f"<h1>{title}</h1><p class='sub'>{' · '.join(sub)}</p>",
        "<p class='warn'>The mission did not finish: the results below are partial.</p>"
        if summary.get("complete") is False
        else "",
        f"<div class='cards'>{cards}</div>",
        "<h2>Map</h2><p class='sub'>Floor plan (outline, obstacles), true objects (black), last map estimates "
        "(red ×) with 95 % ellipses, true and estimated robot paths, harvesting stations (blue +, numbered), "
        "visual fixes, fused estimates and approach stops.</p>",
        f"<img alt='mission map' src='{_map_uri(log, scenario, summary.get('objects'))}'>",
        "<h2>Objects</h2>",
        _objects_section(summary, scenario),
        "<h2>Timeline</h2>",
        timeline,
        "<h2>Radio</h2>",
        _radio_section(log),
        "<h2>Visual recognition</h2>",
        _detections_section(log, names),
        "<h2>Recognised stereo frames</h2>",
        _matches_section(log, names),
        f"<p class='sub' style='margin-top:30px'>Written by wsrn {html.escape(__version__)}; "
        "times are simulated seconds.</p>",
    ]
    page = (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{title}{' — ' + html.escape(str(sc_name)) if sc_name else ''}</title>"
        f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
    path = Path(path)
    atomic_write(path, page.encode())
    return path
