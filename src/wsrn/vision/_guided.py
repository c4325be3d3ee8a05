"""Guided matching: from a one-correspondence pose, look for the cloud's other keypoints.

A small, occluded, blurred object in clutter gives very few frame keypoints whose nearest
cloud descriptor is right (``bench.vision_robot``: ≈ 6 of ≈ 100 in the object's box), too
few for a 2-point pose fit. But one right correspondence already carries a whole pose: the
ratio of the two keypoint sizes is the scale, the difference of their orientations the
rotation, the two positions the translation (a similarity). Through that pose the view's
*other* cloud keypoints are projected into the frame, and the frame is asked directly whether
it looks like the cloud there:

1. **Hypotheses.** The :data:`MAX_OBJECTS` objects with most ratio-tested correspondences;
   per object its correspondences, best descriptor distance first, at most
   :data:`HYPOTHESES_PER_OBJECT` (one per frame keypoint and view), and the pose of the plain
   2-point fit when there is one.
2. **Refinement on the detected keypoints.** Each projected cloud keypoint looks for frame
   keypoints near it (the search radius grows with the distance from the seed, whose scale
   and orientation are only known to a SIFT keypoint's precision), agreeing in size and
   orientation, whose descriptor is within :data:`REFINE_DISTANCE` of the cloud's; the
   similarity of :func:`~wsrn.vision._recognition.fit_similarity_consistent` through the seed
   and the pairs found replaces the seed pose when the seed is one of its inliers.
3. **Descriptors where the cloud says.** Under the refined pose, a SIFT descriptor is computed
   in the frame at every projected cloud keypoint (its projected position, size and
   orientation; one batched OpenCV call for all hypotheses of the frame, on the frame's own
   scale space from octave 0); a projected point *agrees* when the frame's descriptor is within
   :data:`GUIDED_DISTANCE` of one of the cloud rows at that point (a physical point has
   several rows: distances, blurred copies). The points the pose was fitted to (the seed, the
   refinement's or the plain fit's inliers) agree by construction and are left out of the test.
4. **Significance, counted honestly** (:func:`guided_log_nfa`). Under the background model a
   projected point agrees by chance with probability :data:`GUIDED_P0` (measured on absent
   objects: the descriptors of the other points of the same hypothesis, the obvious in-frame
   estimate, agree ≈ 6 × less often than a wrong pose's own points, so it is not used). With
   ``n`` described points and ``k`` agreeing::

       NFA = N_hypotheses * P[Binomial(n, p0) >= k]

   ``N_hypotheses`` all hypotheses tried in the frame (every object's), so that the best of
   them is not chosen for free. An object is detected when its best hypothesis has
   ``log10 NFA <= max_log_nfa`` (:data:`DEFAULT_GUIDED_MAX_LOG_NFA`), besides the plain fit's
   own decision.

The cost: one SIFT descriptor per projected point, ≈ 13 hypotheses of ≤ :data:`MAX_POINTS`
points a frame, plus the refinement's small fits.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = [
    "HYPOTHESES_PER_OBJECT",
    "REFINE_DISTANCE",
    "GUIDED_DISTANCE",
    "MIN_PROJECTED_SIZE_PX",
    "DEFAULT_GUIDED_MAX_LOG_NFA",
    "GUIDED_P0",
    "MAX_OBJECTS",
    "MAX_POINTS",
    "guided_log_nfa",
    "GuidedResult",
    "guided_verify",
]

#: Seeds (single correspondences) tried per object, best descriptor distance first.
HYPOTHESES_PER_OBJECT = 3
#: Objects tried per frame: those with most ratio-tested correspondences.
MAX_OBJECTS = 4
#: A detected frame keypoint refines the pose when its descriptor is this close (L2, uint8 SIFT).
REFINE_DISTANCE = 260.0
#: A descriptor computed at a projected point agrees with the cloud within this (L2).
GUIDED_DISTANCE = 250.0
#: Projected keypoints smaller than this (frame pixels, OpenCV size) are not described.
MIN_PROJECTED_SIZE_PX = 2.4
#: The background model: the chance that the frame's descriptor at a projected point agrees
#: with the cloud when the pose is wrong. Measured on absent objects (``bench.vision_robot``'s
#: generator, development frames with their own seeds and views): 0.0035 of the projected points
#: of 1 475 hypotheses agree at :data:`GUIDED_DISTANCE`; taken ≈ 3× higher, since neighbouring
#: points of one hypothesis are not independent.
GUIDED_P0 = 0.01
#: The decision: ``log10 NFA`` of the best hypothesis at most this.
DEFAULT_GUIDED_MAX_LOG_NFA = -2.0
#: Largest number of projected points described per hypothesis (the largest keypoints kept).
MAX_POINTS = 48
#: Refinement search radius: ``REFINE_RADIUS_PX + REFINE_RADIUS_FRACTION * distance from the seed``.
REFINE_RADIUS_PX = 3.0
REFINE_RADIUS_FRACTION = 0.3
#: Two projected points closer than this (frame pixels) are one physical point.
_SAME_POINT_PX = 1.5
_SIFT_SIGMA = 1.6
_SIFT_LAYERS = 3


def guided_log_nfa(agree: int, n: int, p0: float, n_hypotheses: int) -> float:
    """``log10`` of ``n_hypotheses * P[Binomial(n, p0) >= agree]`` (``+inf`` for nothing)."""
    k, n = int(agree), int(n)
    if k <= 0 or n <= 0:
        return float("inf")
    k = min(k, n)
    p = min(1.0 - 1e-12, max(1e-300, float(p0)))
    i = np.arange(k, n + 1, dtype=np.float64)
    lg = np.vectorize(math.lgamma)
    terms = lg(n + 1.0) - lg(i + 1.0) - lg(n - i + 1.0) + i * np.log(p) + (n - i) * np.log1p(-p)
    top = float(terms.max())
    tail = top + float(np.log(np.exp(terms - top).sum()))
    return float(np.log10(max(1, int(n_hypotheses))) + tail / np.log(10.0))


class GuidedResult:
    """The best guided hypothesis of one object."""

    __slots__ = ("object", "view", "m", "agree", "n", "p0", "log_nfa", "points")

    def __init__(self, object: int, view: int, m: np.ndarray, agree: int, n: int, p0: float,
                 log_nfa: float, points: np.ndarray) -> None:
        self.object, self.view, self.m = object, view, m
        self.agree, self.n, self.p0, self.log_nfa = agree, n, p0, log_nfa
        #: ``(agree, 2)`` frame positions of the agreeing projected points.
        self.points = points


def _octave_field(size: np.ndarray) -> np.ndarray:
    """OpenCV's packed ``KeyPoint.octave`` (octave | layer << 8) for keypoints of ``size``,
    never below octave 0 (no doubled scale space for the guided descriptors)."""
    t = np.log2(np.maximum(size, 1e-6) / (2.0 * _SIFT_SIGMA))
    o = np.floor(t)
    layer = np.rint((t - o) * _SIFT_LAYERS)
    o = np.where(layer >= _SIFT_LAYERS, o + 1, o)
    layer = np.where(layer >= _SIFT_LAYERS, 0, layer)
    low = o < 0
    o = np.where(low, 0, o).astype(np.int64)
    layer = np.where(low, 0, layer).astype(np.int64)
    return (o & 255) | (layer << 8)


def _similarity(a: complex, b: complex) -> np.ndarray:
    return np.array([[a.real, -a.imag, b.real], [a.imag, a.real, b.imag]])


def guided_verify(rec, gray: np.ndarray, fkp: np.ndarray, fdesc: np.ndarray, pf: np.ndarray,
                  pc: np.ndarray, pd: np.ndarray, fits: dict, image_map: tuple[float, float, float] = (1.0, 0.0, 0.0),
                  hypotheses_per_object: int | None = None, max_objects: int | None = None,
                  ) -> tuple[dict[int, GuidedResult], int]:
    """Guided matching for every object with correspondences (see the module docstring).

    Parameters
    ----------
    rec : Recognizer
        Its stacked cloud rows (positions in photo pixels, sizes, angles, views, descriptors).
    gray : numpy.ndarray
        The image the frame's features were extracted from (uint8 gray), in which the guided
        descriptors are computed; ``image_map = (u, x0, y0)`` maps frame pixels to it
        (``(p - (x0, y0) + 0.5) * u - 0.5``: a region, upsampled).
    fkp, fdesc : numpy.ndarray
        The frame's keypoints ``(N, 5)`` (frame pixels) and descriptors.
    pf, pc, pd : numpy.ndarray
        Ratio-tested correspondences: frame rows, cloud rows, descriptor distances.
    fits : dict
        ``{object: (2x3 transform, view, inlier frame rows)}`` of the plain 2-point fit, tried as
        a hypothesis too (its inliers are not part of its guided test).

    Returns
    -------
    results : dict
        ``{object: GuidedResult}`` for the objects with a hypothesis.
    n_hypotheses : int
        Hypotheses tried in the frame (all objects).
    """
    u, x0, y0 = (float(v) for v in image_map)
    hypotheses_per_object = HYPOTHESES_PER_OBJECT if hypotheses_per_object is None else int(hypotheses_per_object)
    max_objects = MAX_OBJECTS if max_objects is None else int(max_objects)
    fxy = fkp[:, :2].astype(np.float64)
    fz = fxy[:, 0] + 1j * fxy[:, 1]
    fsize = np.maximum(fkp[:, 2].astype(np.float64), 1e-3)
    fang = fkp[:, 3].astype(np.float64)
    fdesc_f = fdesc.astype(np.float32)
    cz = rec._xy[:, 0] + 1j * rec._xy[:, 1]
    from wsrn.vision._recognition import (
        ANGLE_TOLERANCE_DEG,
        MIN_THRESHOLD_PX,
        RANSAC_THRESHOLD_PX,
        SCALE_RANGE,
        SCALE_TOLERANCE_OCTAVES,
        _wrap_deg,
        fit_similarity_consistent,
    )

    h_img, w_img = gray.shape[:2]
    hyps: list[tuple[int, int, complex, complex, int, int]] = []  # (object, view, a, b, seed frame row, cloud row)
    objs, counts = np.unique(rec._obj[pc], return_counts=True) if pc.size else (np.zeros(0, np.int64), None)
    if objs.size > max_objects:  # the objects with most correspondences (ties: the first)
        objs = np.sort(objs[np.argsort(-counts, kind="stable")[:max_objects]])
    for o in objs:
        o = int(o)
        if not rec._has_kp[o]:
            continue
        sel = np.flatnonzero(rec._obj[pc] == o)
        sel = sel[np.argsort(pd[sel], kind="stable")]
        seen: set[tuple[int, int]] = set()
        seeds = []
        for s in sel:
            key = (int(pf[s]), int(rec._view[pc[s]]))
            if key in seen:
                continue
            seen.add(key)
            seeds.append(s)
            if len(seeds) >= hypotheses_per_object:
                break
        for s in seeds:
            f, c = int(pf[s]), int(pc[s])
            a = (fsize[f] / rec._size[c]) * np.exp(1j * np.radians(fang[f] - rec._angle[c]))
            if not SCALE_RANGE[0] <= abs(a) <= SCALE_RANGE[1]:
                continue
            hyps.append((o, int(rec._view[c]), complex(a), complex(fz[f] - a * cz[c]), f, c))
        if o in fits:
            m, v, used = fits[o]
            hyps.append((o, int(v), complex(m[0, 0] + 1j * m[1, 0]), complex(m[0, 2] + 1j * m[1, 2]), -1,
                         np.asarray(used, dtype=np.int64)))
    if not hyps:
        return {}, 0

    rows_of: dict[tuple[int, int], np.ndarray] = {}
    # ---- 2. refinement on the detected keypoints, then the points to describe
    plan = []  # (hyp index, rows (m,), projected xy (m, 2) frame px, size, angle, point id (m,), seed xy)
    for hi, (o, v, a, b, f, c) in enumerate(hyps):
        key = (o, v)
        if key not in rows_of:
            rows_of[key] = np.flatnonzero((rec._obj == o) & (rec._view == v))
        rows = rows_of[key]
        if rows.size < 2:
            continue
        used = c if f < 0 else np.array([f], dtype=np.int64)  # frame rows the pose was fitted to
        if f >= 0:
            zp = a * cz[rows] + b
            dist_seed = np.abs(zp - fz[f])
            radius = REFINE_RADIUS_PX + REFINE_RADIUS_FRACTION * dist_seed
            r_max = float(radius.max())
            box = ((fz.real > zp.real.min() - r_max) & (fz.real < zp.real.max() + r_max)
                   & (fz.imag > zp.imag.min() - r_max) & (fz.imag < zp.imag.max() + r_max))
            cand = np.flatnonzero(box)
            near = np.abs(zp[:, None] - fz[None, cand]) < radius[:, None]
            ri, cj = np.nonzero(near)
            fj = cand[cj]
            rot = np.degrees(np.angle(a))
            ls = np.log2(abs(a))
            ok = np.abs(_wrap_deg(fang[fj] - rec._angle[rows[ri]] - rot)) < ANGLE_TOLERANCE_DEG
            ok &= np.abs(np.log2(fsize[fj] / rec._size[rows[ri]]) - ls) < SCALE_TOLERANCE_OCTAVES
            ri, fj = ri[ok], fj[ok]
            if ri.size:
                d = np.linalg.norm(rec._desc[rows[ri]] - fdesc_f[fj], axis=1)
                ok = d < REFINE_DISTANCE
                ri, fj = ri[ok], fj[ok]
            if ri.size:
                src = np.concatenate([[cz[c]], cz[rows[ri]]])
                dst = np.concatenate([[fz[f]], fz[fj]])
                ls_all = np.concatenate([[np.log2(abs(a))], np.log2(fsize[fj] / rec._size[rows[ri]])])
                da_all = np.concatenate([[np.degrees(np.angle(a))], fang[fj] - rec._angle[rows[ri]]])
                m, inl = fit_similarity_consistent(np.c_[src.real, src.imag], np.c_[dst.real, dst.imag],
                                                   ls_all, da_all, RANSAC_THRESHOLD_PX, MIN_THRESHOLD_PX,
                                                   ANGLE_TOLERANCE_DEG, SCALE_TOLERANCE_OCTAVES, SCALE_RANGE)
                if m is not None and inl[0]:
                    a, b = complex(m[0, 0] + 1j * m[1, 0]), complex(m[0, 2] + 1j * m[1, 2])
                    used = np.concatenate([used, fj[inl[1:]]])
        zp = a * cz[rows] + b
        size = abs(a) * rec._size[rows]
        ang = (rec._angle[rows] + np.degrees(np.angle(a))) % 360.0
        inside = (zp.real >= 0) & (zp.real < w_img / u + x0) & (zp.imag >= 0) & (zp.imag < h_img / u + y0)
        inside &= (zp.real >= x0) & (zp.imag >= y0) & (size * u >= MIN_PROJECTED_SIZE_PX)
        # the points the pose was fitted to agree by construction: not part of the test
        if used.size:
            gap = np.maximum(MIN_THRESHOLD_PX, 0.5 * fsize[used])
            inside &= (np.abs(zp[:, None] - fz[used][None, :]) > gap[None, :]).all(1)
        sel = np.flatnonzero(inside)
        if sel.size < 2:
            continue
        # one physical point: rows projected to the same place (distances, blurred copies)
        q = np.round(np.c_[zp[sel].real, zp[sel].imag] / _SAME_POINT_PX)
        _, pid = np.unique(q, axis=0, return_inverse=True)
        pid = pid.reshape(-1)
        if pid.max() + 1 > MAX_POINTS:  # keep the largest points (most robust to blur)
            big = np.zeros(pid.max() + 1)
            np.maximum.at(big, pid, size[sel])
            keep_ids = np.argsort(-big, kind="stable")[:MAX_POINTS]
            keep = np.isin(pid, keep_ids)
            sel, pid = sel[keep], pid[keep]
            _, pid = np.unique(pid, return_inverse=True)
        plan.append((hi, rows[sel], zp[sel], size[sel], ang[sel], pid, a, b))
    if not plan:
        return {}, len(hyps)

    # ---- 3. one batched descriptor computation for every described point of every hypothesis
    kps = []
    for _, _, zp, size, ang, pid, _, _ in plan:
        first = np.unique(pid, return_index=True)[1]
        for j in first:
            x = (zp[j].real - x0 + 0.5) * u - 0.5
            y = (zp[j].imag - y0 + 0.5) * u - 0.5
            kps.append((x, y, size[j] * u, ang[j]))
    arr = np.asarray(kps, dtype=np.float64)
    octv = _octave_field(arr[:, 2])
    cv_kps = []
    for (x, y, s, an), oc in zip(arr, octv):
        k = cv2.KeyPoint(float(x), float(y), float(s), float(an))
        k.octave = int(oc)
        cv_kps.append(k)
    sift = cv2.SIFT_create(sigma=_SIFT_SIGMA, nOctaveLayers=_SIFT_LAYERS)
    out_kps, desc = sift.compute(gray, cv_kps)
    if desc is None or len(out_kps) != len(cv_kps):
        return {}, len(hyps)
    desc = np.clip(np.rint(desc), 0, 255).astype(np.float32)
    start = 0
    results: dict[int, GuidedResult] = {}
    for hi, rows, zp, _size, _ang, pid, a, b in plan:
        n_pts = int(pid.max()) + 1
        dsc = desc[start : start + n_pts]
        start += n_pts
        # each described point against the cloud rows at that point (the nearest of them)
        d_row = np.linalg.norm(dsc[pid] - rec._desc[rows], axis=1)
        d_own = np.full(n_pts, np.inf)
        np.minimum.at(d_own, pid, d_row)
        agree_pts = np.flatnonzero(d_own < GUIDED_DISTANCE)
        zpt = np.zeros(n_pts, dtype=np.complex128)
        zpt[pid] = zp
        o, v = hyps[hi][0], hyps[hi][1]
        lnfa = guided_log_nfa(int(agree_pts.size), n_pts, GUIDED_P0, len(hyps))
        best = results.get(o)
        if best is None or lnfa < best.log_nfa:
            results[o] = GuidedResult(o, v, _similarity(a, b), int(agree_pts.size), n_pts, GUIDED_P0, lnfa,
                                      np.c_[zpt[agree_pts].real, zpt[agree_pts].imag])
    return results, len(hyps)
