"""Where a far object should appear in a frame: the region the radio map predicts.

The robot's first sight of its target is far away (40-100 px at 2.5-6 m for a 0.25 m object at
f = 1000 px), where SIFT loses the object's fine scales. The radio map knows roughly where the
object is and how far: :func:`predicted_region` turns that estimate (a position in the camera's
ground frame and its covariance) and the object's size (its HELLO profile) into the image
region it falls in and the size it should have there, what
:meth:`~wsrn.vision.Recognizer.recognize` takes as ``roi`` and ``expected_size_px`` (the
region is cropped and upsampled so that the object has the pixels its cloud was built from).

The region covers the ``n_sigma`` ellipse of the estimate, widened by the object's half-width:
its columns are the bearings of the ellipse's points, its rows the heights ``z_range_m`` the
object may occupy, seen from the nearest and the farthest point of the ellipse. Where part of
the ellipse comes closer than ``min_depth_m`` (or lies behind the camera), every column.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from wsrn.vision._features import VisionError

__all__ = ["PredictedRegion", "predicted_region", "PRIOR_N_SIGMA"]

#: Default half-size of the predicted region, in standard deviations of the estimate.
PRIOR_N_SIGMA = 2.0
#: Points on the ellipse's boundary.
_N_ELLIPSE = 32


@dataclass(frozen=True)
class PredictedRegion:
    """The region of a frame where the estimate puts the object.

    Attributes
    ----------
    roi : tuple of float
        ``(x0, y0, x1, y1)`` in the frame's pixels (clipped to it).
    expected_size_px : float
        The object's height in pixels at the estimate's depth (``f h / depth``).
    depth_m : float
        The estimate's depth along the optical axis (at least ``min_depth_m``).
    near_m : float
        The nearest depth of the covered ellipse (at least ``min_depth_m``): a stereo pair's
        disparities are at most ``f b / near_m``.
    """

    roi: tuple[float, float, float, float]
    expected_size_px: float
    depth_m: float
    near_m: float


def predicted_region(
    rel_xy: Sequence[float],
    cov: Sequence[Sequence[float]] | np.ndarray,
    size_m: Sequence[float],
    *,
    f_px: float,
    principal_point: Sequence[float],
    image_size: Sequence[int],
    z_range_m: Sequence[float] | None = None,
    n_sigma: float = PRIOR_N_SIGMA,
    min_depth_m: float = 0.3,
) -> PredictedRegion | None:
    """The image region and size of an object whose position is known roughly.

    Parameters
    ----------
    rel_xy : sequence of float
        The estimate of the object's centre in the camera's ground frame: ``(forward, left)``
        metres from the (left) optical centre, ``forward`` along the optical axis.
    cov : array_like
        ``2 x 2`` covariance of ``rel_xy`` (m²), the radio map's and the robot's own.
    size_m : sequence of float
        ``(w, d, h)`` or ``(w, h)``: the object's extent (its HELLO profile).
    f_px : float
        Focal length (pixels).
    principal_point : sequence of float
        ``(cx, cy)`` (pixels).
    image_size : sequence of int
        ``(width, height)`` of the frame.
    z_range_m : sequence of float, optional
        ``(lowest, highest)`` height the object may occupy, relative to the optical axis
        (metres, up positive): its bottom at the lowest, its top at the highest. Default: every
        row.
    n_sigma : float
        Half-size of the covered ellipse, in standard deviations.
    min_depth_m : float
        Nearer than this the object's bearing is anything: every column.

    Returns
    -------
    PredictedRegion or None
        ``None`` where the whole ellipse lies behind the camera or the region misses the frame.

    Raises
    ------
    VisionError
        Bad parameters.
    """
    try:
        rel = np.asarray(rel_xy, dtype=np.float64).reshape(2)
        c = np.asarray(cov, dtype=np.float64).reshape(2, 2)
        size = [float(v) for v in size_m]
        f, (cx, cy), (W, H) = float(f_px), (float(v) for v in principal_point), (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise VisionError("predicted_region: rel_xy (2,), cov (2, 2), size_m (w, [d,] h), f_px, "
                          "principal_point (cx, cy) and image_size (W, H) must be numbers") from None
    if len(size) not in (2, 3) or not all(math.isfinite(v) and v > 0 for v in size):
        raise VisionError(f"size_m must be (w, h) or (w, d, h), positive, got {size_m!r}")
    if not (np.all(np.isfinite(rel)) and np.all(np.isfinite(c))):
        raise VisionError("rel_xy and cov must be finite")
    if not (math.isfinite(f) and f > 0 and W >= 1 and H >= 1 and math.isfinite(cx) and math.isfinite(cy)):
        raise VisionError("f_px must be > 0 and image_size at least 1 x 1")
    if not (math.isfinite(n_sigma) and n_sigma >= 0 and math.isfinite(min_depth_m) and min_depth_m > 0):
        raise VisionError(f"n_sigma must be >= 0 and min_depth_m > 0, got {n_sigma!r}, {min_depth_m!r}")
    vals, vecs = np.linalg.eigh(0.5 * (c + c.T))
    if vals.min() < -1e-9 * max(1.0, abs(vals.max())):
        raise VisionError("cov must be positive semi-definite")
    half_w = 0.5 * max(size[:-1])
    h = size[-1]
    t = np.linspace(0.0, 2.0 * math.pi, _N_ELLIPSE, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1) * np.sqrt(np.maximum(vals, 0.0))
    pts = np.vstack([rel, rel + n_sigma * circle @ vecs.T])
    fwd, left = pts[:, 0], pts[:, 1]
    if fwd.max() < min_depth_m:
        return None
    near, far = max(min_depth_m, float(fwd.min())), float(fwd.max())
    if fwd.min() < min_depth_m:
        u0, u1 = 0.0, float(W)
    else:
        u = np.concatenate([cx - f * (left + half_w) / fwd, cx - f * (left - half_w) / fwd])
        u0, u1 = float(u.min()), float(u.max()) + 1.0
    if z_range_m is None:
        v0, v1 = 0.0, float(H)
    else:
        lo, hi = (float(v) for v in z_range_m)
        if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
            raise VisionError(f"z_range_m must be (lowest, highest) with highest > lowest, got {z_range_m!r}")
        v0 = cy - f * hi / (near if hi > 0 else far)
        v1 = cy - f * lo / (near if lo < 0 else far) + 1.0
    x0, x1 = max(0.0, u0), min(float(W), u1)
    y0, y1 = max(0.0, v0), min(float(H), v1)
    if x1 - x0 < 1.0 or y1 - y0 < 1.0:
        return None
    depth = max(min_depth_m, float(rel[0]))
    return PredictedRegion(roi=(x0, y0, x1, y1), expected_size_px=f * h / depth, depth_m=depth, near_m=near)
