"""The mission log: everything a mission run leaves for a researcher, kept in memory.

The mission controller calls one method per event (a pose, an odometry step, a map snapshot,
a radio event, a station, a phase, a detection, a camera frame, a recognised stereo pair);
:func:`wsrn.report.write_mcap` and :func:`wsrn.report.write_report_html` read it back.
Times are simulated seconds; nothing here reads a clock, so the same mission gives the same log.
Camera images are kept JPEG-compressed (OpenCV is imported only when an image is recorded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wsrn.errors import WsrnError

__all__ = [
    "MissionLog",
    "MissionLogError",
    "PoseRecord",
    "OdometryRecord",
    "EstimatesRecord",
    "RadioEvent",
    "StationRecord",
    "PhaseRecord",
    "DetectionRecord",
    "FrameRecord",
    "MatchesRecord",
    "JPEG_QUALITY",
    "MATCH_CLASSES_LEFT",
    "MATCH_CLASSES_RIGHT",
]

#: JPEG quality of the stored camera frames (OpenCV's 0-100 scale).
JPEG_QUALITY = 85
#: Keypoint classes of a recognised stereo pair (the paper's Fig. 9 and Table 2).
MATCH_CLASSES_LEFT = ("both", "left", "background")
MATCH_CLASSES_RIGHT = ("both", "right", "background")


class MissionLogError(WsrnError, ValueError):
    """A value handed to :class:`MissionLog` has the wrong shape, type or range."""


@dataclass(frozen=True, slots=True)
class PoseRecord:
    """Robot pose at ``t``: true and (when known) estimated ``(x, y, heading_rad)``."""

    t: float
    true_xyh: tuple[float, float, float]
    est_xyh: tuple[float, float, float] | None = None


@dataclass(frozen=True, slots=True)
class OdometryRecord:
    """One odometry step: distance driven (m) and heading change (rad) ending at ``t``."""

    t: float
    delta_dist_m: float
    delta_heading_rad: float


@dataclass(frozen=True, slots=True, eq=False)
class EstimatesRecord:
    """A snapshot of the online map: ``means`` (n, 2), ``covs`` (n, 2, 2); NaN rows = not placed."""

    t: float
    ids: tuple[str, ...]
    names: tuple[str, ...]
    means: np.ndarray
    covs: np.ndarray

    def placed(self) -> np.ndarray:
        """(n,) bool: the objects whose mean and covariance are finite."""
        return np.all(np.isfinite(self.means), axis=1) & np.all(np.isfinite(self.covs), axis=(1, 2))


@dataclass(frozen=True, slots=True)
class RadioEvent:
    """A radio event (``kind`` e.g. "HELLO", "SYNC", "HARVEST", "TRANSFER") and its fields."""

    t: float
    kind: str
    fields: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class StationRecord:
    """A harvesting station chosen at ``t``: its number, position, the policy and its gain."""

    t: float
    index: int
    xy: tuple[float, float]
    policy: str
    gain: float | None = None


@dataclass(frozen=True, slots=True)
class PhaseRecord:
    """A phase of the mission, ``t_start`` to ``t_end``, with its target object and outcome."""

    name: str
    t_start: float
    t_end: float
    target: str | None = None
    outcome: str | None = None

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start

    def as_dict(self) -> dict[str, Any]:
        """As summary.json's ``phases[]`` holds it."""
        return {"name": self.name, "start_s": self.t_start, "end_s": self.t_end, "target": self.target,
                "outcome": self.outcome}


@dataclass(frozen=True, slots=True)
class DetectionRecord:
    """One recognition attempt on a camera frame (the paper's §4)."""

    t: float
    target_id: str
    recognised: bool
    score: float
    inliers: int
    bbox: tuple[float, ...] | None = None
    distance_m: float | None = None
    bearing_rad: float | None = None
    fix_xy: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class FrameRecord:
    """A camera frame, kept as JPEG bytes."""

    t: float
    name: str
    jpeg: bytes
    width: int
    height: int

    def image(self) -> np.ndarray:
        """The decoded (H, W, 3) uint8 BGR image."""
        return _decode_jpeg(self.jpeg)


@dataclass(frozen=True, slots=True, eq=False)
class MatchesRecord:
    """A recognised stereo pair with its keypoints classified as in the paper's Fig. 9.

    ``class_left`` holds "both", "left" or "background" per left keypoint; ``class_right``
    holds "both", "right" or "background" per right keypoint.
    """

    t: float
    target_id: str
    left_jpeg: bytes
    right_jpeg: bytes
    kp_left: np.ndarray
    class_left: tuple[str, ...]
    kp_right: np.ndarray
    class_right: tuple[str, ...]

    def left_image(self) -> np.ndarray:
        return _decode_jpeg(self.left_jpeg)

    def right_image(self) -> np.ndarray:
        return _decode_jpeg(self.right_jpeg)

    def counts(self) -> dict[str, dict[str, int]]:
        """Keypoints per class and camera (the paper's Table 2)."""
        return {
            "left": {c: self.class_left.count(c) for c in MATCH_CLASSES_LEFT},
            "right": {c: self.class_right.count(c) for c in MATCH_CLASSES_RIGHT},
        }


class MissionLog:
    """In-memory recorder of one mission: plain lists of small records, in call order.

    Every method checks its arguments and raises :class:`MissionLogError` naming the bad
    value. Records are not reordered; writers sort each stream by time (stably).

    Attributes
    ----------
    poses, odometry_steps, estimate_sets, radio_events, stations, phases, detections, frames : list
        The records of each kind, in the order they were recorded.
    stereo_matches : list of MatchesRecord
        The latest recognised stereo pair per target, in order of each target's first pair.
    """

    def __init__(self) -> None:
        self.poses: list[PoseRecord] = []
        self.odometry_steps: list[OdometryRecord] = []
        self.estimate_sets: list[EstimatesRecord] = []
        self.radio_events: list[RadioEvent] = []
        self.stations: list[StationRecord] = []
        self.phases: list[PhaseRecord] = []
        self.detections: list[DetectionRecord] = []
        self.frames: list[FrameRecord] = []
        self.stereo_matches: list[MatchesRecord] = []

    # --- recording -------------------------------------------------------------------------
    def pose(self, t: float, true_xyh, est_xyh=None) -> None:
        """Robot pose: true ``(x, y, heading_rad)`` and, when the robot has one, its estimate."""
        est = None if est_xyh is None else _vector(est_xyh, 3, "est_xyh")
        self.poses.append(PoseRecord(_time(t), _vector(true_xyh, 3, "true_xyh"), est))

    def odometry(self, t: float, delta_dist_m: float, delta_heading_rad: float) -> None:
        """One odometry step (distance in metres, heading change in radians)."""
        self.odometry_steps.append(
            OdometryRecord(
                _time(t), _finite(delta_dist_m, "delta_dist_m"), _finite(delta_heading_rad, "delta_heading_rad")
            )
        )

    def estimates(self, t: float, ids, names, means, covs) -> None:
        """A snapshot of the object estimates of the online map.

        Parameters
        ----------
        t : float
            Simulated time (s).
        ids, names : list of str, length n
        means : (n, 2) array
            Estimated positions; a NaN row is an object not yet placed.
        covs : (n, 2, 2) array
            Their covariances (NaN where not placed).
        """
        ids = tuple(str(i) for i in ids)
        names = tuple(str(s) for s in names)
        n = len(ids)
        if len(names) != n:
            raise MissionLogError(f"estimates: {n} ids but {len(names)} names")
        m, c = np.asarray(means, dtype=float), np.asarray(covs, dtype=float)
        if n == 0 and m.size == 0 and c.size == 0:
            m, c = np.zeros((0, 2)), np.zeros((0, 2, 2))
        if m.shape != (n, 2):
            raise MissionLogError(f"estimates: means must have shape ({n}, 2), got {m.shape}")
        if c.shape != (n, 2, 2):
            raise MissionLogError(f"estimates: covs must have shape ({n}, 2, 2), got {c.shape}")
        m, c = m.copy(), c.copy()
        m.flags.writeable = False
        c.flags.writeable = False
        self.estimate_sets.append(EstimatesRecord(_time(t), ids, names, m, c))

    def radio(self, t: float, kind: str, **fields) -> None:
        """A radio event; ``fields`` are stored as plain JSON-able values (numpy converted)."""
        if not isinstance(kind, str) or not kind:
            raise MissionLogError(f"radio: kind must be a non-empty string, got {kind!r}")
        self.radio_events.append(RadioEvent(_time(t), kind, {k: _plain(v) for k, v in fields.items()}))

    def station(self, t: float, index: int, xy, policy: str, gain: float | None = None) -> None:
        """A harvesting station chosen: its number, position, choice policy and information gain."""
        if isinstance(index, bool) or not isinstance(index, int | np.integer) or index < 0:
            raise MissionLogError(f"station: index must be a non-negative integer, got {index!r}")
        g = None if gain is None else float(gain)
        self.stations.append(StationRecord(_time(t), int(index), _vector(xy, 2, "xy"), str(policy), g))

    def phase(
        self, name: str, t_start: float, t_end: float, target: str | None = None, outcome: str | None = None
    ) -> None:
        """A phase of the timeline ("discover", "map", "transfer", "search", "recognise", "approach", ...)."""
        if not isinstance(name, str) or not name:
            raise MissionLogError(f"phase: name must be a non-empty string, got {name!r}")
        t0, t1 = _time(t_start, "t_start"), _time(t_end, "t_end")
        if t1 < t0:
            raise MissionLogError(f"phase {name!r}: t_end {t1} is before t_start {t0}")
        self.phases.append(
            PhaseRecord(
                name, t0, t1, None if target is None else str(target), None if outcome is None else str(outcome)
            )
        )

    def detection(
        self,
        t: float,
        target_id: str,
        recognised: bool,
        score: float,
        inliers: int,
        bbox: tuple | None = None,
        distance_m: float | None = None,
        bearing_rad: float | None = None,
        fix_xy: tuple | None = None,
    ) -> None:
        """A recognition attempt: score, RANSAC inliers, box (x0, y0, x1, y1 px), stereo distance, bearing, fix."""
        box = None if bbox is None else tuple(float(v) for v in bbox)
        self.detections.append(
            DetectionRecord(
                _time(t),
                str(target_id),
                bool(recognised),
                float(score),
                int(inliers),
                box,
                None if distance_m is None else float(distance_m),
                None if bearing_rad is None else float(bearing_rad),
                None if fix_xy is None else _vector(fix_xy, 2, "fix_xy"),
            )
        )

    def frame(self, t: float, name: str, image_bgr: np.ndarray) -> None:
        """A camera frame ``name`` ("left", "right", ...): (H, W, 3) uint8 BGR or (H, W) grey, kept as JPEG."""
        if not isinstance(name, str) or not name:
            raise MissionLogError(f"frame: name must be a non-empty string, got {name!r}")
        img = _image(image_bgr, "image_bgr")
        self.frames.append(FrameRecord(_time(t), name, _encode_jpeg(img), img.shape[1], img.shape[0]))

    def matches(
        self, t: float, target_id: str, left_bgr, right_bgr, kp_left, class_left, kp_right, class_right
    ) -> None:
        """The recognised stereo pair of ``target_id`` with classified keypoints (the paper's Fig. 9).

        Parameters
        ----------
        left_bgr, right_bgr : (H, W, 3) uint8 arrays
        kp_left : (n, 2) array of pixel (x, y); class_left : (n,) of "both", "left", "background"
        kp_right : (m, 2) array; class_right : (m,) of "both", "right", "background"

        Only the latest pair per target is kept.
        """
        left, right = _image(left_bgr, "left_bgr"), _image(right_bgr, "right_bgr")
        kl, cl = _keypoints(kp_left, class_left, MATCH_CLASSES_LEFT, "left")
        kr, cr = _keypoints(kp_right, class_right, MATCH_CLASSES_RIGHT, "right")
        rec = MatchesRecord(_time(t), str(target_id), _encode_jpeg(left), _encode_jpeg(right), kl, cl, kr, cr)
        for i, old in enumerate(self.stereo_matches):
            if old.target_id == rec.target_id:
                self.stereo_matches[i] = rec
                return
        self.stereo_matches.append(rec)

    # --- reading ---------------------------------------------------------------------------
    def last_estimates(self) -> EstimatesRecord | None:
        """The latest map snapshot (by time; the last recorded among equal times), or None."""
        if not self.estimate_sets:
            return None
        return max(enumerate(self.estimate_sets), key=lambda p: (p[1].t, p[0]))[1]

    def true_path(self) -> np.ndarray:
        """(K, 4) array of time, x, y, heading of the true poses, sorted by time."""
        rows = [(p.t, *p.true_xyh) for p in self.poses]
        return _sorted_rows(rows, 4)

    def estimated_path(self) -> np.ndarray:
        """(K, 4) array of time, x, y, heading of the estimated poses (those that have one)."""
        rows = [(p.t, *p.est_xyh) for p in self.poses if p.est_xyh is not None]
        return _sorted_rows(rows, 4)

    def end_time(self) -> float:
        """The latest time recorded anywhere in the log (0 for an empty log)."""
        times = [r.t for r in self._timed()] + [p.t_end for p in self.phases]
        return max(times, default=0.0)

    def is_empty(self) -> bool:
        return not (any(True for _ in self._timed()) or self.phases)

    def _timed(self):
        for seq in (
            self.poses,
            self.odometry_steps,
            self.estimate_sets,
            self.radio_events,
            self.stations,
            self.detections,
            self.frames,
            self.stereo_matches,
        ):
            yield from seq

    def __repr__(self) -> str:
        return (
            f"MissionLog(poses={len(self.poses)}, odometry={len(self.odometry_steps)}, "
            f"estimates={len(self.estimate_sets)}, radio={len(self.radio_events)}, stations={len(self.stations)}, "
            f"phases={len(self.phases)}, detections={len(self.detections)}, frames={len(self.frames)}, "
            f"matches={len(self.stereo_matches)})"
        )


# --- validation helpers ----------------------------------------------------------------------
def _time(t, what: str = "t") -> float:
    try:
        v = float(t)
    except (TypeError, ValueError):
        raise MissionLogError(f"{what} must be a number of simulated seconds, got {t!r}") from None
    if not math.isfinite(v) or v < 0:
        raise MissionLogError(f"{what} must be finite and >= 0 (simulated seconds), got {t!r}")
    return v


def _finite(x, what: str) -> float:
    v = float(x)
    if not math.isfinite(v):
        raise MissionLogError(f"{what} must be finite, got {x!r}")
    return v


def _vector(x, n: int, what: str) -> tuple[float, ...]:
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise MissionLogError(f"{what} must have {n} values, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise MissionLogError(f"{what} must be finite, got {a.tolist()}")
    return tuple(float(v) for v in a)


def _image(img, what: str) -> np.ndarray:
    """(H, W, 3) uint8 BGR; a grey (H, W) or (H, W, 1) image is repeated into three channels."""
    a = np.asarray(img)
    if a.dtype == np.uint8 and (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 1)):
        a = np.repeat(a.reshape(a.shape[0], a.shape[1], 1), 3, axis=2)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise MissionLogError(f"{what} must be an (H, W, 3) uint8 BGR (or (H, W) grey) image, got {a.dtype} {a.shape}")
    return a


def _keypoints(kp, classes, allowed: tuple[str, ...], side: str) -> tuple[np.ndarray, tuple[str, ...]]:
    k = np.array(kp, dtype=float)
    if k.size == 0:
        k = np.zeros((0, 2))
    if k.ndim != 2 or k.shape[1] != 2:
        raise MissionLogError(f"kp_{side} must have shape (n, 2), got {k.shape}")
    c = tuple(str(v) for v in np.asarray(classes, dtype=object).reshape(-1))
    if len(c) != len(k):
        raise MissionLogError(f"class_{side} has {len(c)} labels for {len(k)} keypoints")
    bad = sorted(set(c) - set(allowed))
    if bad:
        raise MissionLogError(f"class_{side}: unknown classes {bad}; allowed {list(allowed)}")
    k.flags.writeable = False
    return k, c


def _plain(v: Any) -> Any:
    """A JSON-able copy: numpy scalars and arrays to Python, tuples to lists, bytes to hex."""
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple | set | frozenset):
        seq = sorted(v, key=repr) if isinstance(v, set | frozenset) else v
        return [_plain(x) for x in seq]
    if isinstance(v, bytes | bytearray):
        return bytes(v).hex()
    if v is None or isinstance(v, bool | int | float | str):
        return v
    return str(v)


def _sorted_rows(rows: list[tuple], width: int) -> np.ndarray:
    if not rows:
        return np.zeros((0, width))
    a = np.array(rows, dtype=float)
    return a[np.argsort(a[:, 0], kind="stable")]


def _encode_jpeg(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:  # pragma: no cover - OpenCV fails only on invalid input, checked above
        raise MissionLogError(f"could not JPEG-encode an image of shape {img.shape}")
    return buf.tobytes()


def _decode_jpeg(data: bytes) -> np.ndarray:
    import cv2

    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
