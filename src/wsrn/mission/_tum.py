"""Trajectories in the TUM RGB-D format, for evo (``evo_traj tum``, ``evo_ape tum``).

One pose per line: ``timestamp tx ty tz qx qy qz qw`` (seconds, metres, a unit quaternion);
lines starting with ``#`` are comments. A planar pose ``(x, y, heading)`` is written at the
height ``z`` (the robot's antenna) with the rotation ``heading`` about the z axis, so
``qx = qy = 0, qz = sin(heading / 2), qw = cos(heading / 2)``. Timestamps are simulated
seconds, strictly increasing (of poses with the same time the last is kept), so evo can
associate two files of one run by time.
"""

from __future__ import annotations

import numpy as np

from wsrn.errors import WsrnError

__all__ = ["tum_text", "read_tum"]

_HEADER = "# timestamp tx ty tz qx qy qz qw\n"


def tum_text(times: np.ndarray, xyh: np.ndarray, z: float = 0.0, comment: str = "") -> str:
    """The TUM text of planar poses ``xyh`` (N, 3) at ``times`` (N,)."""
    t = np.asarray(times, float).ravel()
    p = np.asarray(xyh, float).reshape(-1, 3)
    if len(t) != len(p):
        raise WsrnError(f"tum: {len(t)} timestamps for {len(p)} poses")
    if len(t):
        keep = np.append(t[1:] != t[:-1], True)  # of equal times, the last pose
        t, p = t[keep], p[keep]
        if np.any(np.diff(t) <= 0):
            raise WsrnError("tum: timestamps must be non-decreasing")
    half = 0.5 * p[:, 2]
    lines = [f"{ti:.9f} {x:.6f} {y:.6f} {z:.6f} 0 0 {qz:.9f} {qw:.9f}\n"
             for ti, x, y, qz, qw in zip(t, p[:, 0], p[:, 1], np.sin(half), np.cos(half))]
    head = "".join(f"# {c}\n" for c in comment.splitlines()) if comment else ""
    return head + _HEADER + "".join(lines)


def read_tum(text: str, where: str = "tum") -> tuple[np.ndarray, np.ndarray]:
    """``(times (N,), xyh (N, 3))`` of a TUM text (heading from the quaternion's yaw)."""
    rows = []
    for i, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) != 8:
            raise WsrnError(f"{where}:{i}: {len(parts)} columns, a TUM pose has 8")
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise WsrnError(f"{where}:{i}: not a number in {s!r}") from None
    a = np.array(rows, float).reshape(-1, 8)
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return a[:, 0], np.column_stack([a[:, 1], a[:, 2], yaw])
