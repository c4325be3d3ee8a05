"""What every mapper consumes: odometry and ranges, as plain arrays.

The robot's motion is known only through wheel odometry increments; ranges come from RSSI
(eq. 2) in simulated runs or from real logs (UWB time of flight in Plaza1). A mapper gets an
:class:`Observations` and nothing else; the ground truth, when known, travels beside it in
:class:`GroundTruth` and is only used to score the result.

Conventions
-----------
* Poses are ``(x, y, heading)``; odometry increment ``k`` moves the robot by ``delta_dist[k]``
  along the mid-step heading and turns it by ``delta_heading[k]``
  (:func:`integrate_odometry`): exact for arcs of constant curvature to second order.
* ``Odometry.time_s[k]`` is the time at the end of increment ``k``; the robot is at
  ``initial_pose`` at ``t0_s`` (before the first increment).
* Ranges are robot-object (``RobotRanges``: the robot at the time of the reading) and,
  optionally, object-object (``ObjectRanges``, eq. 4's internode terms).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wsrn.errors import WsrnError

__all__ = [
    "MappingError",
    "Odometry",
    "RobotRanges",
    "ObjectRanges",
    "Observations",
    "GroundTruth",
    "integrate_odometry",
    "poses_at",
]

#: The longest range (and range std, and odometry step) a mapper accepts: 100 km, far beyond any
#: 802.15.4 link; larger finite values only drive the solvers into overflow or degenerate systems.
MAX_RANGE_M = 1e5


class MappingError(WsrnError, ValueError):
    """A mapper's input is empty, inconsistent or mis-specified; the message says what."""


def _arr(x: object, name: str, dtype: type = float) -> np.ndarray:
    a = np.asarray(x, dtype=dtype)
    if a.ndim != 1:
        raise MappingError(f"{name}: expected a 1-D array, got shape {a.shape}")
    return a


@dataclass(frozen=True)
class Odometry:
    """Wheel odometry increments.

    Parameters
    ----------
    time_s, delta_dist_m, delta_heading_rad : (T,) arrays
    sigma_dist_frac : float
        Std of the distance increment as a fraction of it (wheel slip, radius error).
    sigma_heading_rad_per_m : float
        Heading random walk per metre travelled.
    sigma_heading_rad_per_step : float
        Heading noise per increment, independent of distance.
    """

    time_s: np.ndarray
    delta_dist_m: np.ndarray
    delta_heading_rad: np.ndarray
    sigma_dist_frac: float = 0.05
    sigma_heading_rad_per_m: float = 0.02
    sigma_heading_rad_per_step: float = 0.002

    def __post_init__(self) -> None:
        t = _arr(self.time_s, "odometry.time_s")
        d = _arr(self.delta_dist_m, "odometry.delta_dist_m")
        h = _arr(self.delta_heading_rad, "odometry.delta_heading_rad")
        if not (len(t) == len(d) == len(h)):
            raise MappingError(f"odometry: columns differ in length ({len(t)}, {len(d)}, {len(h)})")
        if len(t) and (not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0)):
            raise MappingError("odometry.time_s must be finite and non-decreasing")
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(h))):
            raise MappingError("odometry increments must be finite")
        if len(d) and (np.max(np.abs(d)) > MAX_RANGE_M or np.max(np.abs(h)) > 1e3):
            raise MappingError(f"odometry increments must be within {MAX_RANGE_M:g} m and 1000 rad a step")
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "delta_dist_m", d)
        object.__setattr__(self, "delta_heading_rad", h)

    def __len__(self) -> int:
        return len(self.time_s)

    def increment_covariance(self, k: np.ndarray | int) -> np.ndarray:
        """Covariance of increment(s) ``k`` in (dist, heading): (..., 2, 2)."""
        d = np.abs(self.delta_dist_m[k])
        var_d = (self.sigma_dist_frac * d) ** 2 + 1e-8
        var_h = self.sigma_heading_rad_per_m**2 * d + self.sigma_heading_rad_per_step**2 + 1e-10
        out = np.zeros((*np.shape(d), 2, 2))
        out[..., 0, 0] = var_d
        out[..., 1, 1] = var_h
        return out


@dataclass(frozen=True)
class RobotRanges:
    """Robot-to-object range readings.

    Parameters
    ----------
    time_s : (N,) array
    object_index : (N,) int array
        Index into ``Observations.object_ids``.
    range_m : (N,) array
    sigma_m : (N,) array
        Std of each range (from the ranging model: ``d * sigma_ln`` for RSSI ranges).
    rssi_dbm : (N,) array, optional
        Channel-averaged received power behind each range (NaN when not from RSSI), for the
        paper's MDS weight ``w = exp(-P^2 / Pth^2)``.
    station : (N,) int array, optional
        Harvesting station of each reading (-1: none, e.g. ranges taken while driving).
    """

    time_s: np.ndarray
    object_index: np.ndarray
    range_m: np.ndarray
    sigma_m: np.ndarray
    rssi_dbm: np.ndarray | None = None
    station: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = _arr(self.time_s, "ranges.time_s")
        n = len(t)
        idx = _arr(self.object_index, "ranges.object_index", int)
        r = _arr(self.range_m, "ranges.range_m")
        s = _arr(self.sigma_m, "ranges.sigma_m")
        p = _arr(self.rssi_dbm if self.rssi_dbm is not None else np.full(n, np.nan), "ranges.rssi_dbm")
        st = _arr(self.station if self.station is not None else np.full(n, -1), "ranges.station", int)
        for name, a in (("object_index", idx), ("range_m", r), ("sigma_m", s), ("rssi_dbm", p), ("station", st)):
            if len(a) != n:
                raise MappingError(f"ranges.{name}: length {len(a)} differs from time_s ({n})")
        if n and (np.any(~np.isfinite(r)) or np.any(r < 0) or np.any(r > MAX_RANGE_M)):
            raise MappingError(f"ranges.range_m must be finite and in [0, {MAX_RANGE_M:g}] m")
        if n and (np.any(~np.isfinite(s)) or np.any(s <= 0) or np.any(s > MAX_RANGE_M)):
            raise MappingError(f"ranges.sigma_m must be finite and in (0, {MAX_RANGE_M:g}] m")
        for f, v in (("time_s", t), ("object_index", idx), ("range_m", r), ("sigma_m", s), ("rssi_dbm", p),
                     ("station", st)):
            object.__setattr__(self, f, v)

    def __len__(self) -> int:
        return len(self.time_s)


@dataclass(frozen=True)
class ObjectRanges:
    """Object-to-object ranges (eq. 4): ``i``, ``j`` index ``Observations.object_ids``."""

    i: np.ndarray
    j: np.ndarray
    range_m: np.ndarray
    sigma_m: np.ndarray
    rssi_dbm: np.ndarray | None = None

    def __post_init__(self) -> None:
        i = _arr(self.i, "object_ranges.i", int)
        j = _arr(self.j, "object_ranges.j", int)
        r = _arr(self.range_m, "object_ranges.range_m")
        s = _arr(self.sigma_m, "object_ranges.sigma_m")
        p = _arr(self.rssi_dbm if self.rssi_dbm is not None else np.full(len(i), np.nan), "object_ranges.rssi_dbm")
        if not (len(i) == len(j) == len(r) == len(s) == len(p)):
            raise MappingError("object_ranges: columns differ in length")
        if np.any(i == j):
            raise MappingError("object_ranges: a range from an object to itself")
        if len(r) and (np.any(r < 0) or np.any(s <= 0) or not np.all(np.isfinite(r)) or not np.all(np.isfinite(s))
                       or np.any(r > MAX_RANGE_M) or np.any(s > MAX_RANGE_M)):
            raise MappingError(f"object_ranges: ranges must be in [0, {MAX_RANGE_M:g}] m and sigmas in "
                               f"(0, {MAX_RANGE_M:g}] m")
        for f, v in (("i", i), ("j", j), ("range_m", r), ("sigma_m", s), ("rssi_dbm", p)):
            object.__setattr__(self, f, v)

    def __len__(self) -> int:
        return len(self.i)

    @classmethod
    def empty(cls) -> ObjectRanges:
        return cls(np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0))


@dataclass(frozen=True)
class Observations:
    """Everything a mapper may use.

    Parameters
    ----------
    object_ids : tuple of str
    odometry : Odometry
    ranges : RobotRanges
    initial_pose : (3,) array
        The robot's pose at ``t0_s`` (the map's frame is anchored to it).
    t0_s : float
    object_ranges : ObjectRanges
    station_times_s : (m,) array
        When the robot stood at each harvesting station (its virtual beacons, §3.2);
        empty when the ranges were taken on the move.
    rssi_model : PathLossModel, optional
        A dB-domain model of the mean power (eq. 1', ``has_floor``) for the ranges'
        ``rssi_dbm`` (as measured: its per-object offsets are removed by the mapper), for a
        mapper that works in the RSSI domain (``graph``); the ranges themselves stay eq. (2)'s.
    """

    object_ids: tuple[str, ...]
    odometry: Odometry
    ranges: RobotRanges
    initial_pose: np.ndarray
    t0_s: float = 0.0
    object_ranges: ObjectRanges = field(default_factory=ObjectRanges.empty)
    station_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rssi_model: Any = None

    def __post_init__(self) -> None:
        n = len(self.object_ids)
        if n == 0:
            raise MappingError("observations: no objects to map")
        if len(set(self.object_ids)) != n:
            raise MappingError("observations: object ids must be unique")
        if len(self.ranges) == 0:
            raise MappingError("observations: no robot-object ranges (nothing to map from)")
        if self.ranges.object_index.min() < 0 or self.ranges.object_index.max() >= n:
            raise MappingError("ranges.object_index refers to an object that is not in object_ids")
        oi = self.object_ranges
        if len(oi) and (min(oi.i.min(), oi.j.min()) < 0 or max(oi.i.max(), oi.j.max()) >= n):
            raise MappingError("object_ranges refer to an object that is not in object_ids")
        pose = np.asarray(self.initial_pose, float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise MappingError(f"initial_pose must be (x, y, heading), got {self.initial_pose!r}")
        object.__setattr__(self, "initial_pose", pose)
        object.__setattr__(self, "station_times_s", _arr(self.station_times_s, "station_times_s"))

    @property
    def n_objects(self) -> int:
        return len(self.object_ids)

    def dead_reckoning(self) -> tuple[np.ndarray, np.ndarray]:
        """Times (T+1,) and dead-reckoned poses (T+1, 3), the initial pose first."""
        poses = integrate_odometry(self.initial_pose, self.odometry.delta_dist_m, self.odometry.delta_heading_rad)
        times = np.concatenate([[self.t0_s], self.odometry.time_s])
        return times, poses

    def poses_at(self, times_s: np.ndarray) -> np.ndarray:
        """Dead-reckoned poses at arbitrary times (linear interpolation, heading unwrapped)."""
        t, p = self.dead_reckoning()
        return poses_at(t, p, times_s)


@dataclass(frozen=True)
class GroundTruth:
    """What a scorer may compare with (never given to a mapper)."""

    object_xy: np.ndarray  # (n, 2), rows in Observations.object_ids order
    path_time_s: np.ndarray | None = None
    path_xy: np.ndarray | None = None  # (K, 2)


def integrate_odometry(pose0: np.ndarray, delta_dist: np.ndarray, delta_heading: np.ndarray) -> np.ndarray:
    """Poses after each increment, mid-step heading model; (T+1, 3) with ``pose0`` first."""
    d = np.asarray(delta_dist, float)
    h = np.asarray(delta_heading, float)
    heading = pose0[2] + np.concatenate([[0.0], np.cumsum(h)])
    mid = heading[:-1] + 0.5 * h
    x = pose0[0] + np.concatenate([[0.0], np.cumsum(d * np.cos(mid))])
    y = pose0[1] + np.concatenate([[0.0], np.cumsum(d * np.sin(mid))])
    return np.column_stack([x, y, heading])


def poses_at(times: np.ndarray, poses: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Interpolate poses (K, 3) known at ``times`` (K,) to ``query`` (Q,); clamps at the ends."""
    q = np.asarray(query, float)
    out = np.empty((len(q), 3))
    for c in range(3):
        out[:, c] = np.interp(q, times, poses[:, c])
    return out
