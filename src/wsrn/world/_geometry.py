"""Plain geometry over numpy arrays: segments against axis-aligned boxes."""

from __future__ import annotations

import numpy as np

__all__ = ["segments_cross_box", "distance"]


def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance between points ``a`` (..., D) and ``b`` (..., D)."""
    return np.sqrt(np.sum((np.asarray(a, float) - np.asarray(b, float)) ** 2, axis=-1))


def segments_cross_box(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Whether segments ``p -> q`` intersect axis-aligned boxes ``[lo, hi]``.

    Slab method, vectorised: the arrays broadcast against each other over their leading axes
    (the last axis is the coordinate), e.g. segments ``p[i] -> q[i]`` (N, D) against one box
    (D,) give (N,); one origin (1, 1, D), end points (1, N, D) and boxes (B, 1, D) give (B, N).

    Parameters
    ----------
    p, q : (..., D) array
        Segment end points.
    lo, hi : (..., D) array
        Box corners, ``lo <= hi``.

    Returns
    -------
    bool array of the broadcast leading shape
    """
    p = np.atleast_2d(np.asarray(p, float))  # one segment (D,) is (1, D)
    q = np.atleast_2d(np.asarray(q, float))
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    d = q - p
    shape = np.broadcast_shapes(p.shape[:-1], q.shape[:-1], lo.shape[:-1], hi.shape[:-1])
    t0 = np.zeros(shape)
    t1 = np.ones(shape)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(p.shape[-1]):
            dk = d[..., k]
            par = dk == 0.0
            inside = (p[..., k] >= lo[..., k]) & (p[..., k] <= hi[..., k])
            ta = (lo[..., k] - p[..., k]) / dk
            tb = (hi[..., k] - p[..., k]) / dk
            tmin = np.where(par, -np.inf, np.minimum(ta, tb))
            tmax = np.where(par, np.inf, np.maximum(ta, tb))
            t0 = np.maximum(t0, tmin)
            t1 = np.minimum(t1, tmax)
            t1 = np.where(par & ~inside, -1.0, t1)
    return t0 <= t1
