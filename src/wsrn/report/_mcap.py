"""``mission.mcap``: a mission log that Foxglove (or any MCAP reader) replays.

Every channel is JSON-encoded with a JSON schema. Where Foxglove has a message type for the
data, the channel uses its schema name and field layout (``foxglove.PoseInFrame``,
``foxglove.CompressedImage``, ``foxglove.SceneUpdate``, ``foxglove.ImageAnnotations``,
``foxglove.Log``), so the 3-D, image and log panels show it as it is; the rest uses small
``wsrn.*`` schemas. Log time is the simulated time in nanoseconds; messages are written in
time order, so each channel is monotonic. All coordinates are in the frame ``"map"``
(metres, z up, the floor at z = 0).

Topics
------
/robot/pose_true, /robot/pose_est   foxglove.PoseInFrame
/tf                                 foxglove.FrameTransform (map -> base_link, the true pose)
/robot/odometry                     wsrn.Odometry
/map/estimates                      foxglove.SceneUpdate (mean, 95 % ellipse, label per placed object)
/map/estimates_data                 wsrn.ObjectEstimates (the numbers: means and covariances)
/map/stations                       foxglove.SceneUpdate (numbered station markers)
/world/scene                        foxglove.SceneUpdate (walls, obstacles, true objects; with a scenario)
/radio/events                       wsrn.RadioEvent (kind + fields)
/mission/stations                   wsrn.Station
/mission/phases                     wsrn.Phase (logged at the phase's start)
/vision/detections                  wsrn.Detection
/camera/<name>                      foxglove.CompressedImage (format "jpeg")
/vision/matches/left, .../right     foxglove.CompressedImage + /vision/matches/{left,right}/keypoints
                                    foxglove.ImageAnnotations (Fig. 9 colours)
/log                                foxglove.Log (one readable line per radio event, station, phase, detection)
"""

from __future__ import annotations

import base64
import io
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from wsrn.config import atomic_write

__all__ = ["write_mcap", "FRAME_ID", "BASE_FRAME_ID", "CHI2_2D_95", "KEYPOINT_COLOURS"]

#: The fixed frame of every pose and scene entity.
FRAME_ID = "map"
#: The robot's body frame, placed by ``/tf`` at the true pose (so a 3-D panel can follow it).
BASE_FRAME_ID = "base_link"
#: Chi-square quantile of 2 degrees of freedom at 95 %: the ellipse is ``sqrt(CHI2_2D_95)`` sigma.
CHI2_2D_95 = 5.991464547107979
#: RGBA (0-1) of each keypoint class, as in the paper's Fig. 9: green both, blue left only,
#: red right only, yellow background.
KEYPOINT_COLOURS = {
    "both": (0.0, 0.75, 0.0, 1.0),
    "left": (0.1, 0.3, 1.0, 1.0),
    "right": (0.9, 0.1, 0.1, 1.0),
    "background": (1.0, 0.85, 0.0, 1.0),
}
_OBJECT_HEIGHT_M = 0.5  # z of estimate markers (the map is 2-D)
_LOG_INFO, _LOG_WARNING = 2, 3


# --- JSON schemas (Foxglove's names and field layouts) -------------------------------------------
def _num(desc: str = "") -> dict:
    return {"type": "number", "description": desc} if desc else {"type": "number"}


def _obj(title: str | None, props: dict, desc: str = "") -> dict:
    d: dict[str, Any] = {"type": "object", "properties": props}
    if title:
        d["title"] = title
    if desc:
        d["description"] = desc
    return d


def _arr(items: dict, desc: str = "") -> dict:
    d: dict[str, Any] = {"type": "array", "items": items}
    if desc:
        d["description"] = desc
    return d


def _enum(title: str, names: list[str]) -> dict:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_DURATION = {
    "type": "object",
    "title": "duration",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
}
_VEC3 = _obj("foxglove.Vector3", {"x": _num(), "y": _num(), "z": _num()})
_POINT3 = _obj("foxglove.Point3", {"x": _num(), "y": _num(), "z": _num()})
_POINT2 = _obj("foxglove.Point2", {"x": _num(), "y": _num()})
_QUAT = _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()})
_STR = {"type": "string"}
_INT = {"type": "integer"}
_BOOL = {"type": "boolean"}

_POSE_IN_FRAME = _obj(
    "foxglove.PoseInFrame",
    {"timestamp": _TIME, "frame_id": _STR, "pose": _POSE},
    "A timestamped pose for an object or reference frame in 3D space",
)
_COMPRESSED_IMAGE = _obj(
    "foxglove.CompressedImage",
    {"timestamp": _TIME, "frame_id": _STR, "data": {"type": "string", "contentEncoding": "base64"}, "format": _STR},
    "A compressed image",
)
_LOG = _obj(
    "foxglove.Log",
    {
        "timestamp": _TIME,
        "level": _enum("foxglove.LogLevel", ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]),
        "message": _STR,
        "name": _STR,
        "file": _STR,
        "line": {"type": "integer", "minimum": 0},
    },
    "A log message",
)
_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "id": _STR,
        "lifetime": _DURATION,
        "frame_locked": _BOOL,
        "metadata": _arr(_obj("foxglove.KeyValuePair", {"key": _STR, "value": _STR})),
        "arrows": _arr(
            _obj(
                "foxglove.ArrowPrimitive",
                {
                    "pose": _POSE,
                    "shaft_length": _num(),
                    "shaft_diameter": _num(),
                    "head_length": _num(),
                    "head_diameter": _num(),
                    "color": _COLOR,
                },
            )
        ),
        "cubes": _arr(_obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})),
        "spheres": _arr(_obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})),
        "cylinders": _arr(
            _obj(
                "foxglove.CylinderPrimitive",
                {"pose": _POSE, "size": _VEC3, "bottom_scale": _num(), "top_scale": _num(), "color": _COLOR},
            )
        ),
        "lines": _arr(
            _obj(
                "foxglove.LinePrimitive",
                {
                    "type": _enum("foxglove.LineType", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
                    "pose": _POSE,
                    "thickness": _num(),
                    "scale_invariant": _BOOL,
                    "points": _arr(_POINT3),
                    "color": _COLOR,
                    "colors": _arr(_COLOR),
                    "indices": _arr({"type": "integer", "minimum": 0}),
                },
            )
        ),
        "texts": _arr(
            _obj(
                "foxglove.TextPrimitive",
                {
                    "pose": _POSE,
                    "billboard": _BOOL,
                    "font_size": _num(),
                    "scale_invariant": _BOOL,
                    "color": _COLOR,
                    "text": _STR,
                },
            )
        ),
    },
)
_SCENE_UPDATE = _obj(
    "foxglove.SceneUpdate",
    {
        "deletions": _arr(
            _obj(
                "foxglove.SceneEntityDeletion",
                {
                    "timestamp": _TIME,
                    "type": _enum("foxglove.SceneEntityDeletionType", ["MATCHING_ID", "ALL"]),
                    "id": _STR,
                },
            )
        ),
        "entities": _arr(_ENTITY),
    },
    "An update to the entities displayed in a 3D scene",
)
_IMAGE_ANNOTATIONS = _obj(
    "foxglove.ImageAnnotations",
    {
        "circles": _arr(
            _obj(
                "foxglove.CircleAnnotation",
                {
                    "timestamp": _TIME,
                    "position": _POINT2,
                    "diameter": _num(),
                    "thickness": _num(),
                    "fill_color": _COLOR,
                    "outline_color": _COLOR,
                },
            )
        ),
        "points": _arr(
            _obj(
                "foxglove.PointsAnnotation",
                {
                    "timestamp": _TIME,
                    "type": _enum(
                        "foxglove.PointsAnnotationType", ["UNKNOWN", "POINTS", "LINE_LOOP", "LINE_STRIP", "LINE_LIST"]
                    ),
                    "points": _arr(_POINT2),
                    "outline_color": _COLOR,
                    "outline_colors": _arr(_COLOR),
                    "fill_color": _COLOR,
                    "thickness": _num(),
                },
            )
        ),
        "texts": _arr(
            _obj(
                "foxglove.TextAnnotation",
                {
                    "timestamp": _TIME,
                    "position": _POINT2,
                    "text": _STR,
                    "font_size": _num(),
                    "text_color": _COLOR,
                    "background_color": _COLOR,
                },
            )
        ),
    },
    "Array of annotations for a 2D image",
)
_FRAME_TRANSFORM = _obj(
    "foxglove.FrameTransform",
    {
        "timestamp": _TIME,
        "parent_frame_id": _STR,
        "child_frame_id": _STR,
        "translation": _VEC3,
        "rotation": _QUAT,
    },
    "A transform between two reference frames in 3D space",
)
_NULLABLE_NUM = {"type": ["number", "null"]}
_ODOMETRY = _obj(
    "wsrn.Odometry",
    {
        "timestamp": _TIME,
        "delta_dist_m": _num("distance driven (m)"),
        "delta_heading_rad": _num("heading change (rad)"),
    },
    "One wheel-odometry step of the robot",
)
_ESTIMATES = _obj(
    "wsrn.ObjectEstimates",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "objects": _arr(
            _obj(
                None,
                {
                    "id": _STR,
                    "name": _STR,
                    "placed": _BOOL,
                    "x": _NULLABLE_NUM,
                    "y": _NULLABLE_NUM,
                    "cov_xx": _NULLABLE_NUM,
                    "cov_xy": _NULLABLE_NUM,
                    "cov_yy": _NULLABLE_NUM,
                },
            )
        ),
    },
    "Object estimates of the online map (null = not yet placed)",
)
_RADIO = _obj(
    "wsrn.RadioEvent",
    {"timestamp": _TIME, "kind": _STR, "fields": {"type": "object", "description": "event fields (kind-specific)"}},
    "A radio event: HELLO, SYNC, HARVEST, TRANSFER, ...",
)
_STATION = _obj(
    "wsrn.Station",
    {"timestamp": _TIME, "index": _INT, "x": _num(), "y": _num(), "policy": _STR, "gain": _NULLABLE_NUM},
    "A harvesting station chosen",
)
_PHASE = _obj(
    "wsrn.Phase",
    {
        "timestamp": _TIME,
        "name": _STR,
        "t_start_s": _num(),
        "t_end_s": _num(),
        "duration_s": _num(),
        "target": {"type": ["string", "null"]},
        "outcome": {"type": ["string", "null"]},
    },
    "A phase of the mission timeline",
)
_DETECTION = _obj(
    "wsrn.Detection",
    {
        "timestamp": _TIME,
        "target_id": _STR,
        "recognised": _BOOL,
        "score": _num(),
        "inliers": _INT,
        "bbox": {"type": ["array", "null"], "items": _num()},
        "distance_m": _NULLABLE_NUM,
        "bearing_rad": _NULLABLE_NUM,
        "fix_x": _NULLABLE_NUM,
        "fix_y": _NULLABLE_NUM,
    },
    "A visual recognition attempt (stereo distance, bearing, position fix)",
)


# --- message helpers ---------------------------------------------------------------------------
def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _f(x) -> float | None:
    """A JSON number, or None where not finite."""
    if x is None:
        return None
    v = float(x)
    return v if math.isfinite(v) else None


def _clean(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


def _pose(x: float, y: float, z: float = 0.0, heading: float = 0.0) -> dict:
    return {
        "position": {"x": float(x), "y": float(y), "z": float(z)},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(heading / 2), "w": math.cos(heading / 2)},
    }


def _colour(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _entity(ns: int, eid: str, **prims) -> dict:
    e: dict[str, Any] = {
        "timestamp": _stamp(ns),
        "frame_id": FRAME_ID,
        "id": eid,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": str(v)} for k, v in prims.pop("metadata", {}).items()],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "texts"):
        e[kind] = prims.pop(kind, [])
    return e


def _text(x: float, y: float, z: float, text: str, colour: dict) -> dict:
    return {
        "pose": _pose(x, y, z),
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": colour,
        "text": text,
    }


def _cube(lo, hi, colour: dict) -> dict:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c, s = (lo + hi) / 2, hi - lo
    return {"pose": _pose(*c), "size": {"x": s[0], "y": s[1], "z": s[2]}, "color": colour}


def _ellipse_points(mean: np.ndarray, cov: np.ndarray, z: float, points: int = 48) -> list[dict]:
    vals, vecs = np.linalg.eigh(cov)
    r = np.sqrt(np.maximum(vals, 0.0) * CHI2_2D_95)
    t = np.linspace(0, 2 * np.pi, points, endpoint=False)
    xy = mean[:, None] + vecs @ (r[:, None] * np.stack([np.cos(t), np.sin(t)]))
    return [{"x": float(a), "y": float(b), "z": z} for a, b in xy.T]


def _topic_part(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_") or "camera"


class _Messages:
    """Channels registered in first-use order and their messages, written sorted by time."""

    def __init__(self) -> None:
        self.channels: dict[str, tuple[str, dict]] = {}
        self.messages: list[tuple[int, int, int, str, bytes]] = []

    def add(self, topic: str, schema: dict, ns: int, msg: dict) -> None:
        if topic not in self.channels:
            self.channels[topic] = (schema["title"], schema)
        order = list(self.channels).index(topic)
        data = json.dumps(_clean(msg), allow_nan=False, separators=(",", ":")).encode()
        self.messages.append((ns, order, len(self.messages), topic, data))


def _scene(log, scenario, out: _Messages) -> None:
    if scenario is None:
        return
    ns = 0
    lx, ly, lz = (float(v) for v in scenario.environment.size_m)
    wall = _colour(0.6, 0.6, 0.6, 0.35)
    th = 0.05
    walls = []
    if scenario.environment.kind == "room":
        walls = [
            _cube((-th, -th, 0), (lx + th, 0, lz), wall),
            _cube((-th, ly, 0), (lx + th, ly + th, lz), wall),
            _cube((-th, 0, 0), (0, ly, lz), wall),
            _cube((lx, 0, 0), (lx + th, ly, lz), wall),
        ]
    floor = _cube((0, 0, -0.01), (lx, ly, 0), _colour(0.85, 0.85, 0.8, 0.5))
    entities = [_entity(ns, "world/room", cubes=[floor, *walls], metadata={"kind": scenario.environment.kind})]
    for i, ob in enumerate(scenario.obstacles):
        entities.append(
            _entity(
                ns,
                f"world/obstacle/{i}",
                cubes=[_cube(ob.lo, ob.hi, _colour(0.45, 0.35, 0.25, 0.8))],
                texts=[
                    _text(
                        (ob.lo[0] + ob.hi[0]) / 2,
                        (ob.lo[1] + ob.hi[1]) / 2,
                        ob.hi[2] + 0.1,
                        ob.name,
                        _colour(0.2, 0.2, 0.2),
                    )
                ],
                metadata={"name": ob.name, "material": ob.material},
            )
        )
    for o in scenario.objects:
        p, s = np.asarray(o.position, float), np.asarray(o.size_m, float)
        entities.append(
            _entity(
                ns,
                f"world/object/{o.id}",
                cubes=[_cube(p - s / 2, p + s / 2, _colour(0.1, 0.1, 0.1, 0.9))],
                texts=[_text(p[0], p[1], p[2] + s[2] / 2 + 0.15, f"{o.name} (true)", _colour(0.1, 0.1, 0.1))],
                metadata={"id": o.id, "name": o.name, "profile": o.profile},
            )
        )
    out.add("/world/scene", _SCENE_UPDATE, ns, {"deletions": [], "entities": entities})


def _estimates(log, out: _Messages) -> None:
    red, dark = _colour(0.85, 0.1, 0.1, 0.9), _colour(0.6, 0.0, 0.0)
    for rec in sorted(log.estimate_sets, key=lambda r: r.t):
        ns = _ns(rec.t)
        placed = rec.placed()
        entities, rows = [], []
        for i, (oid, name) in enumerate(zip(rec.ids, rec.names)):
            m, c = rec.means[i], rec.covs[i]
            rows.append(
                {
                    "id": oid,
                    "name": name,
                    "placed": bool(placed[i]),
                    "x": _f(m[0]),
                    "y": _f(m[1]),
                    "cov_xx": _f(c[0, 0]),
                    "cov_xy": _f(c[0, 1]),
                    "cov_yy": _f(c[1, 1]),
                }
            )
            if not placed[i]:
                continue
            z = _OBJECT_HEIGHT_M
            sphere = {"pose": _pose(m[0], m[1], z), "size": {"x": 0.15, "y": 0.15, "z": 0.15}, "color": red}
            line = {
                "type": 1,
                "pose": _pose(0, 0, 0),
                "thickness": 2.0,
                "scale_invariant": True,
                "points": _ellipse_points(m, c, z),
                "color": red,
                "colors": [],
                "indices": [],
            }
            entities.append(
                _entity(
                    ns,
                    f"estimate/{oid}",
                    spheres=[sphere],
                    lines=[line],
                    texts=[_text(m[0], m[1], z + 0.25, name, dark)],
                    metadata={"id": oid, "name": name, "ellipse": "95 %"},
                )
            )
        deletion = {"timestamp": _stamp(ns), "type": 1, "id": ""}
        out.add("/map/estimates", _SCENE_UPDATE, ns, {"deletions": [deletion], "entities": entities})
        out.add("/map/estimates_data", _ESTIMATES, ns, {"timestamp": _stamp(ns), "frame_id": FRAME_ID, "objects": rows})


def _format_fields(fields: dict) -> str:
    return " ".join(f"{k}={json.dumps(_clean(v), separators=(',', ':'))}" for k, v in fields.items())


def _log_line(out: _Messages, ns: int, name: str, message: str, level: int = _LOG_INFO) -> None:
    out.add(
        "/log",
        _LOG,
        ns,
        {"timestamp": _stamp(ns), "level": level, "message": message, "name": name, "file": "", "line": 0},
    )


def _collect(log, scenario) -> _Messages:
    out = _Messages()
    _scene(log, scenario, out)
    for p in sorted(log.poses, key=lambda r: r.t):
        ns = _ns(p.t)
        out.add(
            "/robot/pose_true",
            _POSE_IN_FRAME,
            ns,
            {"timestamp": _stamp(ns), "frame_id": FRAME_ID, "pose": _pose(*p.true_xyh[:2], 0.0, p.true_xyh[2])},
        )
        pose = _pose(*p.true_xyh[:2], 0.0, p.true_xyh[2])
        tf = {"timestamp": _stamp(ns), "parent_frame_id": FRAME_ID, "child_frame_id": BASE_FRAME_ID}
        out.add("/tf", _FRAME_TRANSFORM, ns, tf | {"translation": pose["position"], "rotation": pose["orientation"]})
        if p.est_xyh is not None:
            out.add(
                "/robot/pose_est",
                _POSE_IN_FRAME,
                ns,
                {"timestamp": _stamp(ns), "frame_id": FRAME_ID, "pose": _pose(*p.est_xyh[:2], 0.0, p.est_xyh[2])},
            )
    for o in sorted(log.odometry_steps, key=lambda r: r.t):
        ns = _ns(o.t)
        out.add(
            "/robot/odometry",
            _ODOMETRY,
            ns,
            {"timestamp": _stamp(ns), "delta_dist_m": o.delta_dist_m, "delta_heading_rad": o.delta_heading_rad},
        )
    _estimates(log, out)
    for e in sorted(log.radio_events, key=lambda r: r.t):
        ns = _ns(e.t)
        out.add("/radio/events", _RADIO, ns, {"timestamp": _stamp(ns), "kind": e.kind, "fields": e.fields})
        _log_line(out, ns, "radio", f"{e.kind} {_format_fields(e.fields)}".rstrip())
    blue = _colour(0.1, 0.3, 0.9, 0.9)
    for s in sorted(log.stations, key=lambda r: r.t):
        ns = _ns(s.t)
        out.add(
            "/mission/stations",
            _STATION,
            ns,
            {
                "timestamp": _stamp(ns),
                "index": s.index,
                "x": s.xy[0],
                "y": s.xy[1],
                "policy": s.policy,
                "gain": _f(s.gain),
            },
        )
        marker = {"pose": _pose(s.xy[0], s.xy[1], 0.05), "size": {"x": 0.2, "y": 0.2, "z": 0.1}, "color": blue}
        ent = _entity(
            ns,
            f"station/{s.index}",
            cubes=[marker],
            texts=[_text(s.xy[0], s.xy[1], 0.35, str(s.index), blue)],
            metadata={"policy": s.policy, "gain": s.gain},
        )
        out.add("/map/stations", _SCENE_UPDATE, ns, {"deletions": [], "entities": [ent]})
        gain = "" if s.gain is None else f" gain={s.gain:.4g}"
        _log_line(out, ns, "planner", f"station {s.index} at ({s.xy[0]:.2f}, {s.xy[1]:.2f}) policy={s.policy}{gain}")
    for ph in sorted(log.phases, key=lambda r: r.t_start):
        ns = _ns(ph.t_start)
        out.add(
            "/mission/phases",
            _PHASE,
            ns,
            {
                "timestamp": _stamp(ns),
                "name": ph.name,
                "t_start_s": ph.t_start,
                "t_end_s": ph.t_end,
                "duration_s": ph.duration_s,
                "target": ph.target,
                "outcome": ph.outcome,
            },
        )
        target = "" if ph.target is None else f" target={ph.target}"
        outcome = "" if ph.outcome is None else f" outcome={ph.outcome}"
        _log_line(out, ns, "mission", f"phase {ph.name} {ph.t_start:.3f}-{ph.t_end:.3f} s{target}{outcome}")
    for d in sorted(log.detections, key=lambda r: r.t):
        ns = _ns(d.t)
        fx, fy = (None, None) if d.fix_xy is None else d.fix_xy
        out.add(
            "/vision/detections",
            _DETECTION,
            ns,
            {
                "timestamp": _stamp(ns),
                "target_id": d.target_id,
                "recognised": d.recognised,
                "score": d.score,
                "inliers": d.inliers,
                "bbox": None if d.bbox is None else list(d.bbox),
                "distance_m": d.distance_m,
                "bearing_rad": d.bearing_rad,
                "fix_x": fx,
                "fix_y": fy,
            },
        )
        dist = "" if d.distance_m is None else f" distance={d.distance_m:.3f} m"
        _log_line(
            out,
            ns,
            "vision",
            f"{'recognised' if d.recognised else 'not recognised'} {d.target_id} score={d.score:.3g} "
            f"inliers={d.inliers}{dist}",
            _LOG_INFO if d.recognised else _LOG_WARNING,
        )
    for fr in sorted(log.frames, key=lambda r: r.t):
        ns = _ns(fr.t)
        part = _topic_part(fr.name)
        out.add(
            f"/camera/{part}",
            _COMPRESSED_IMAGE,
            ns,
            {
                "timestamp": _stamp(ns),
                "frame_id": f"camera_{part}",
                "data": base64.b64encode(fr.jpeg).decode(),
                "format": "jpeg",
            },
        )
    for m in sorted(log.stereo_matches, key=lambda r: r.t):
        ns = _ns(m.t)
        for side, jpeg, kp, cls in (
            ("left", m.left_jpeg, m.kp_left, m.class_left),
            ("right", m.right_jpeg, m.kp_right, m.class_right),
        ):
            out.add(
                f"/vision/matches/{side}",
                _COMPRESSED_IMAGE,
                ns,
                {
                    "timestamp": _stamp(ns),
                    "frame_id": f"camera_{side}",
                    "data": base64.b64encode(jpeg).decode(),
                    "format": "jpeg",
                },
            )
            points = []
            for c in dict.fromkeys(cls):
                sel = [i for i, ci in enumerate(cls) if ci == c]
                col = _colour(*KEYPOINT_COLOURS[c])
                points.append(
                    {
                        "timestamp": _stamp(ns),
                        "type": 1,
                        "points": [{"x": float(kp[i, 0]), "y": float(kp[i, 1])} for i in sel],
                        "outline_color": col,
                        "outline_colors": [],
                        "fill_color": col,
                        "thickness": 4.0,
                    }
                )
            text = {
                "timestamp": _stamp(ns),
                "position": {"x": 10.0, "y": 20.0},
                "text": f"{m.target_id} ({side})",
                "font_size": 14.0,
                "text_color": _colour(1, 1, 1),
                "background_color": _colour(0, 0, 0, 0.6),
            }
            out.add(
                f"/vision/matches/{side}/keypoints",
                _IMAGE_ANNOTATIONS,
                ns,
                {"circles": [], "points": points, "texts": [text]},
            )
    return out


def write_mcap(log, path: str | Path, scenario=None) -> Path:
    """Write the mission log as ``path`` (an MCAP file, JSON channels), atomically.

    Parameters
    ----------
    log : wsrn.mission.MissionLog
    path : str or Path
        The file to write (its folder must exist); replaced by a rename, so a reader never
        sees it half-written.
    scenario : wsrn.world.Scenario, optional
        With it, ``/world/scene`` holds the floor plan (walls, obstacles) and the true objects.

    Returns
    -------
    Path
        ``path``.

    Notes
    -----
    The output depends only on the log and the scenario (no wall-clock time): the same
    mission writes the same bytes.
    """
    from mcap.writer import CompressionType, Writer

    from wsrn import __version__

    out = _collect(log, scenario)
    buf = io.BytesIO()
    w = Writer(buf, compression=CompressionType.ZSTD)
    w.start(profile="", library=f"wsrn {__version__}")
    schema_ids: dict[str, int] = {}
    channel_ids: dict[str, int] = {}
    for topic, (name, schema) in out.channels.items():
        if name not in schema_ids:
            schema_ids[name] = w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
        channel_ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=schema_ids[name])
    seq: dict[str, int] = {}
    for ns, _order, _k, topic, data in sorted(out.messages, key=lambda m: m[:3]):
        seq[topic] = seq.get(topic, 0) + 1
        w.add_message(channel_ids[topic], log_time=ns, data=data, publish_time=ns, sequence=seq[topic])
    meta = {"generator": f"wsrn {__version__}", "frame_id": FRAME_ID, "time": "simulated seconds (log time in ns)"}
    if scenario is not None:
        meta["scenario"] = scenario.name
        meta["size_m"] = json.dumps([float(v) for v in scenario.environment.size_m])
    w.add_metadata("wsrn.mission", meta)
    w.finish()
    path = Path(path)
    atomic_write(path, buf.getvalue())
    return path
