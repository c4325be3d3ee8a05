"""The factor graph as a g2o file (``wsrn map --g2o``): what g2o, GTSAM and their viewers read.

What is written, one line each, in this order (docs/mapping.md, "g2o export"):

* ``VERTEX_SE2 k x y theta``: the robot's keyframes (:func:`~wsrn.mapping._graph.build_keyframes`,
  ids ``0 .. K-1``), at the mapper's estimate of its path where the mapper estimates it at those
  keyframes (``graph``), else dead-reckoned;
* ``VERTEX_XY K+j x y``: object ``j`` (ids after the keyframes'), at the mapper's estimate;
  objects the mapper could not place are left out, with their edges;
* ``EDGE_SE2 k k+1 dx dy dtheta I11 I12 I13 I22 I23 I33``: the odometry between consecutive
  keyframes and its information matrix (upper triangle, x-y-theta order), as in the graph's
  ``BetweenFactorPose2``;
* ``EDGE_RANGE_SE2_XY k K+j range_m information``: a robot-object range (``RangeFactor2D``),
  information ``1 / sigma_m**2``; ``EDGE_RANGE_XY_XY K+i K+j range_m information``: an
  object-object range (``RangeFactor2``). g2o has no standard tag for a range-only edge: these
  two are wsrn's; g2o warns and skips unknown tags, GTSAM's ``readG2o`` skips them;
* ``FIX 0`` last (the first keyframe is the graph's anchor, a prior in the mapper).

No comment lines: GTSAM's ``readG2o`` stops reading edges at the first ``#`` (and at ``FIX``,
hence last). ``gtsam.readG2o(path, False)`` gives the pose graph (keyframes, ``L(K+j)`` objects,
the odometry factors). The graph's weak priors on the objects and its range-bias variables are
initialisation and calibration aids, not written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wsrn.config import atomic_write
from wsrn.mapping._base import MapResult
from wsrn.mapping._observations import Observations

__all__ = ["g2o_text", "write_g2o", "RANGE_SE2_XY_TAG", "RANGE_XY_XY_TAG"]

#: wsrn's tags for range-only edges (no standard g2o type exists).
RANGE_SE2_XY_TAG = "EDGE_RANGE_SE2_XY"
RANGE_XY_XY_TAG = "EDGE_RANGE_XY_XY"


def _f(v: float) -> str:
    return f"{float(v):.9g}"


def _keyframe_estimate(chain, result: MapResult | None) -> np.ndarray:
    """The mapper's path at the keyframes when it has one there, else the dead-reckoned keyframes."""
    if result is not None:
        path = np.asarray(result.robot_path, float).reshape(-1, 3)
        t = np.asarray(result.robot_path_time_s, float)
        if len(path) == len(chain) and np.allclose(t, chain.time_s) and np.all(np.isfinite(path)):
            return path
    return np.asarray(chain.poses, float)


def g2o_text(obs: Observations, result: MapResult | None = None, keyframe_m: float = 1.0,
             keyframe_rad: float = 0.25) -> str:
    """The g2o file's text for ``obs`` with the vertices at ``result``'s estimates.

    Parameters
    ----------
    obs : Observations
        What the mapper was given (odometry, robot-object and object-object ranges).
    result : MapResult, optional
        The mapper's answer: the objects' vertices (and the keyframes', when it estimated the
        path at them). Without one, objects sit at the origin and keyframes are dead-reckoned.
    keyframe_m, keyframe_rad : float
        The keyframe spacing (the ``graph`` mapper's defaults).
    """
    from wsrn.mapping._graph import build_keyframes

    chain = build_keyframes(obs, keyframe_m=keyframe_m, keyframe_rad=keyframe_rad)
    k_n = len(chain)
    n = len(obs.object_ids)
    xy = np.zeros((n, 2)) if result is None else np.asarray(result.positions, float)
    placed = np.all(np.isfinite(xy), axis=1)
    lines = []
    for k, (x, y, th) in enumerate(_keyframe_estimate(chain, result)):
        lines.append(f"VERTEX_SE2 {k} {_f(x)} {_f(y)} {_f(th)}")
    for j in np.flatnonzero(placed):
        lines.append(f"VERTEX_XY {k_n + j} {_f(xy[j, 0])} {_f(xy[j, 1])}")
    for k in range(k_n - 1):
        info = np.linalg.pinv(np.asarray(chain.between_cov[k], float))
        info = 0.5 * (info + info.T)
        upper = [info[r, c] for r in range(3) for c in range(r, 3)]
        dx, dy, dth = chain.between[k]
        lines.append(f"EDGE_SE2 {k} {k + 1} {_f(dx)} {_f(dy)} {_f(dth)} " + " ".join(_f(v) for v in upper))
    rr = obs.ranges
    for i in range(len(rr)):
        j = int(rr.object_index[i])
        if placed[j]:
            lines.append(f"{RANGE_SE2_XY_TAG} {int(chain.range_keyframe[i])} {k_n + j} {_f(rr.range_m[i])} "
                         f"{_f(1.0 / rr.sigma_m[i] ** 2)}")
    oi = obs.object_ranges
    for i, j, r, s in zip(oi.i, oi.j, oi.range_m, oi.sigma_m):
        if placed[i] and placed[j]:
            lines.append(f"{RANGE_XY_XY_TAG} {k_n + int(i)} {k_n + int(j)} {_f(r)} {_f(1.0 / s ** 2)}")
    lines.append("FIX 0")
    return "\n".join(lines) + "\n"


def write_g2o(path: str | Path, obs: Observations, result: MapResult | None = None, **keyframes: float) -> None:
    """Write :func:`g2o_text` to ``path`` atomically."""
    atomic_write(path, g2o_text(obs, result, **keyframes))
