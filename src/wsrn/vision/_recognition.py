"""Object recognition: match a frame against descriptor clouds, verify geometrically, decide.

The robot's case: the object is small in a cluttered frame, farther than in its photos,
partly occluded and motion-blurred. The pipeline of :class:`Recognizer`:

1. **One index.** The descriptors of all clouds are stacked into one matrix, built once; a
   row remembers its cloud, view and distance tag. The default ``index="exact"`` finds what
   step 2 needs of the exact L2 neighbours from one matrix product per block of frame
   descriptors (:meth:`Recognizer._correspondences_exact`: the same decisions as an exact
   ``K_NEIGHBOURS``-nearest search, without a search); ``"flann"`` (OpenCV FLANN randomised
   KD-trees, approximate; the default before) and ``"brute"`` (OpenCV's brute-force k-NN, the
   exact reference) search the neighbours themselves.
2. **Ratio test across objects.** For each frame descriptor the ``K_NEIGHBOURS`` nearest
   cloud rows are found. A cloud holds the same physical point seen from several views and
   distances, so the second neighbour is usually the *same* point and Lowe's classic test
   would reject the good matches. The reference distance is therefore the distance to the
   nearest row of a *different* object; when all ``K_NEIGHBOURS`` rows belong to one object
   (always so with a single cloud) it is the distance of the farthest of them, a lower bound
   of the distance to anything else. A frame descriptor whose nearest row is at ``d1``
   votes for that row's object when ``d1 < ratio * d_ref``; all of its neighbours of that
   object within ``d1 / ratio`` become candidate correspondences (at most one per view).
3. **Geometric verification.** Clouds built with keypoints (:func:`~wsrn.vision.build_cloud`
   keeps them by default) give a position in the source photo for every descriptor. Cloud
   positions are brought back to the photo's own pixels (a descriptor from a photo
   rescaled for distance ``d`` is divided by ``distances[0] / d``), correspondences are
   grouped by (object, view) and a similarity transform is fitted per group; the group with
   most inliers (distinct frame positions) wins. A transform whose scale falls outside
   ``SCALE_RANGE`` is rejected. ``verification="pose"`` (default,
   :func:`fit_similarity_consistent`): every 2-correspondence hypothesis is tried and an
   inlier must agree with the transform in position (``RANSAC_THRESHOLD_PX`` times its
   scale, at least ``MIN_THRESHOLD_PX``), in keypoint size ratio (``SCALE_TOLERANCE_OCTAVES``)
   and in orientation difference (``ANGLE_TOLERANCE_DEG``), and a cloud descriptor supports
   one frame keypoint only. In clutter a position-only fit collects 3–5 "inliers" for a
   wrong object out of random matches; with the scale/orientation check that falls to at
   most 2 in almost every frame, so ``min_inliers=3`` becomes a usable decision threshold
   (``bench.vision``: false detections on unknown objects in clutter 0.46 → 0.02).
   ``verification="ransac"``: OpenCV's RANSAC on positions only (the earlier behaviour). Without cloud
   keypoints a spatial-consistency check is used instead: the inliers are the largest set
   of the object's matched frame keypoints within ``CLUSTER_RADIUS_FRACTION`` of the
   frame's shorter side of one of them.
4. **Decision.** An object is detected when its inlier count reaches ``min_inliers`` and,
   with ``max_log_nfa`` set (what the clouds of :func:`~wsrn.vision.build_cloud` ask for:
   3 inliers, NFA ≤ 0.1), the fit is significant: :func:`log_nfa`, the expected number of
   such fits in this frame by chance, at most ``10 ** max_log_nfa``;
   ``score`` is the inlier count (a float, so that a normalised score could replace it
   without changing the interface). With the object's colour (clouds with a colour
   model, a colour frame; :mod:`wsrn.vision._colour`) an object is also detected when its
   fit has at least 2 inliers and the colours of its box favour it (``colour_llr`` > 0.75).
   Detections are sorted by ``colour_llr`` where they have one, then by score (then name);
   ``best`` is the first one's object, or ``None``.
5. **The exemplar channel** (default, when every cloud carries exemplar templates, as
   :func:`~wsrn.vision.build_cloud`'s do, and there are at least two; :mod:`wsrn.vision._exemplar`):
   every cloud view's whitened-HOG template scores every window of the frame's pyramid;
   per object ``e = z + 6 · C + 0.5 · min(inliers, 6)`` (``z`` its best template's
   background z-score, ``C`` the colour evidence of that window: the intersection of the
   colours of its middle with the object's, :meth:`~wsrn.vision._colour.FrameColour.intersection`;
   ``inliers`` the pose fit's of step 3), and the best object is the one detection when its
   log-odds against the other known objects and an unknown one,
   ``e_best − log(Σ_{o ≠ best} exp(e_o) + exp(u))`` with ``u`` =
   :data:`~wsrn.vision._exemplar.UNKNOWN_EVIDENCE`, reach ``exemplar_threshold``
   (2.5: ≤ 2 % false on COIL and rendered development frames). This replaces step 4's decision;
   ``exemplar=False`` keeps step 4.

The region of a detection: ``bbox`` is the bounding box of the inlier frame keypoints,
united with the projection (through the fitted transform) of the bounding box of all the
winning view's cloud keypoints (the object's extent in that photo), clipped to the frame;
``centroid`` is the mean of the inlier frame keypoints.

The synthetic test scenes (clutter, pasted objects) are in :mod:`wsrn.vision._synthetic`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from wsrn.vision._blur import EgoMotion
from wsrn.vision._cloud import CloudError, DescriptorCloud
from wsrn.vision._colour import MIN_INLIERS as COLOUR_MIN_INLIERS
from wsrn.vision._colour import MIN_LLR as COLOUR_MIN_LLR
from wsrn.vision._colour import FrameColour
from wsrn.vision._features import METHODS, Features, VisionError, extract

__all__ = [
    "INDEXES",
    "VERIFICATIONS",
    "ANGLE_TOLERANCE_DEG",
    "SCALE_TOLERANCE_OCTAVES",
    "fit_similarity_consistent",
    "log_nfa",
    "DEFAULT_MAX_LOG_NFA",
    "K_NEIGHBOURS",
    "DEFAULT_RATIO",
    "RANSAC_THRESHOLD_PX",
    "SCALE_RANGE",
    "CLUSTER_RADIUS_FRACTION",
    "DEFAULT_MIN_INLIERS",
    "MAX_UPSAMPLE",
    "TARGET_SIZE_PX",
    "TARGET_VIEW_FACTOR",
    "Detection",
    "Recognition",
    "Recognizer",
    "recognize_images",
]

#: Nearest-neighbour back ends: ``"exact"`` (the ratio test's exact neighbours from one matrix
#: product, the default), OpenCV FLANN KD-trees (approximate) or OpenCV brute force (exact k-NN).
INDEXES = ("exact", "flann", "brute")
#: Geometric verification: ``"pose"`` (similarity whose inliers also agree in keypoint scale
#: and orientation, exhaustive 2-point hypotheses) or ``"ransac"`` (OpenCV RANSAC, positions only).
VERIFICATIONS = ("pose", "ransac")
#: ``"pose"``: an inlier's orientation difference must be within this of the fit's rotation.
ANGLE_TOLERANCE_DEG = 30.0
#: ``"pose"``: an inlier's keypoint size ratio must be within this (log2) of the fit's scale.
SCALE_TOLERANCE_OCTAVES = 0.6
#: ``"pose"``: the position tolerance is ``RANSAC_THRESHOLD_PX`` times the fit's scale, at least this.
MIN_THRESHOLD_PX = 2.5
#: ``"pose"``: above this many point pairs, hypotheses are a fixed random sample of them.
MAX_HYPOTHESES = 4000
#: Neighbours looked up per frame descriptor.
K_NEIGHBOURS = 8
#: The ratio test's default threshold. 0.84 with the exact neighbours (``index="exact"``): FLANN's
#: approximate ones (the default before, with 0.8) miss the nearest row of another object for
#: some descriptors, a looser test in effect; with exact neighbours 0.8 lost one of 40 known
#: objects on ``bench.render_threshold``'s held-out frames (0.875, false 0.00), 0.84 is the
#: smallest of 0.82 / 0.84 / 0.86 back at 0.90 / 0.00 (0.86: false 0.025); ``bench.vision_robot``
#: 0.35 / 0.00 at 0.8, 0.36 / 0.01 at 0.84 (FLANN with 0.8: 0.33 / 0.01; docs/BENCHMARKS.md "Speed").
DEFAULT_RATIO = 0.84
#: RANSAC reprojection threshold of the similarity fit (frame pixels).
RANSAC_THRESHOLD_PX = 6.0
#: Accepted scale (frame size / photo size) of a fitted similarity transform.
SCALE_RANGE = (0.15, 4.0)
#: Radius of the spatial-consistency fallback, as a fraction of the frame's shorter side.
CLUSTER_RADIUS_FRACTION = 0.2

#: Decision threshold when neither the caller nor the clouds' build records give one: the
#: best measured with the pose verification (``bench.render_threshold``, ``bench.vision_robot``).
DEFAULT_MIN_INLIERS = 4
#: The significance :func:`~wsrn.vision.build_cloud` records (``max_log_nfa``, with 3 inliers):
#: a detection's :func:`log_nfa` must not exceed it (NFA ≤ 0.1; measured in ``_cloud``'s
#: ``RECOMMENDED_MIN_INLIERS``).
DEFAULT_MAX_LOG_NFA = -1.0
#: ``recognize(..., upsample=...)``: the largest upsampling factor of a frame (region).
MAX_UPSAMPLE = 4.0
#: ``recognize(..., expected_size_px=...)``: the region is upsampled so that the object is
#: at least this large (pixels; :data:`TARGET_VIEW_FACTOR` times the photo size the clouds'
#: middle distance stands for when the clouds record it), up to :data:`MAX_UPSAMPLE`.
TARGET_SIZE_PX = 96.0
#: The upsampling target as a multiple of the clouds' recorded ``view_px``, for an
#: ``expected_size_px`` that is the object's height (``f h / depth``, what
#: :func:`~wsrn.vision.predicted_region` gives): 0.8, the best of 0, 0.6, 0.8, 1.0 and 1.4 on
#: development frames at 2-5 m (``bench.render_upsample``: top-1 0.75 against 0.70 with 1.0
#: and 0.675 on the whole frame; within the noise of 40 frames).
TARGET_VIEW_FACTOR = 0.8

#: ``index="exact"``: frame descriptors per matrix product, so that a block holds at most this
#: many (frame, cloud row) entries (16 MB of float32).
_EXACT_BLOCK = 1 << 22
_FLANN_INDEX_KDTREE = 1
_FLANN_TREES = 4
_FLANN_CHECKS = 64
_RANSAC_ITERS = 2000
_MIN_GROUP = 3


def _distinct_positions(xy: np.ndarray) -> np.ndarray:
    """Indices (ascending) of the first of each distinct position of ``(n, 2)`` points rounded to
    0.1 px (SIFT repeats a keypoint for several orientations): what ``np.unique(np.round(xy, 1),
    axis=0, return_index=True)`` gives, sorted, from one integer key a point."""
    r = np.rint(np.asarray(xy, dtype=np.float64).reshape(-1, 2) * 10.0).astype(np.int64)
    _, first = np.unique(r[:, 0] * (1 << 32) + r[:, 1], return_index=True)
    return np.sort(first)


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    """Angles in degrees wrapped to ``[-180, 180)``."""
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def fit_similarity_consistent(
    src: np.ndarray,
    dst: np.ndarray,
    log_scale: np.ndarray,
    d_angle: np.ndarray,
    threshold_px: float = RANSAC_THRESHOLD_PX,
    min_threshold_px: float = MIN_THRESHOLD_PX,
    angle_tol_deg: float = ANGLE_TOLERANCE_DEG,
    scale_tol_oct: float = SCALE_TOLERANCE_OCTAVES,
    scale_range: tuple[float, float] = SCALE_RANGE,
    max_hypotheses: int = MAX_HYPOTHESES,
) -> tuple[np.ndarray | None, np.ndarray]:
    """Similarity ``dst ≈ s R src + t`` whose inliers agree in position, scale and orientation.

    A SIFT correspondence carries more than a point pair: the ratio of the two keypoint
    sizes and the difference of their orientations must equal the transform's scale and
    rotation. Random matches (clutter, another object) that line up in position by chance
    rarely also agree in those two, so checking them removes most false inliers, the
    failure mode of a position-only RANSAC with few true matches among many wrong ones.

    Hypotheses are the similarities through two correspondences: all pairs when there are
    at most ``max_hypotheses`` (deterministic, exhaustive), else a fixed random sample. A
    hypothesis whose own two correspondences disagree in scale/orientation is skipped. The
    one with most inliers (ties: smaller summed position error) is refitted by least squares
    on its inliers and the inliers are recomputed once.

    Parameters
    ----------
    src, dst : numpy.ndarray
        ``(n, 2)`` points (cloud photo pixels, frame pixels).
    log_scale : numpy.ndarray
        ``(n,)`` ``log2(frame keypoint size / cloud keypoint size)``.
    d_angle : numpy.ndarray
        ``(n,)`` frame keypoint angle minus cloud keypoint angle, degrees (OpenCV's
        convention: it equals the rotation ``atan2(m[1, 0], m[0, 0])`` of the transform).
    threshold_px : float
        Position tolerance at scale 1; it is scaled by the fit's scale (the residual of an
        out-of-plane rotation grows with the object's size in the frame) ...
    min_threshold_px : float
        ... but not below this.
    angle_tol_deg, scale_tol_oct : float
        Orientation (degrees) and scale (octaves) tolerances.
    scale_range : tuple of float
        Accepted scale of the transform.
    max_hypotheses : int
        Most point pairs tried.

    Returns
    -------
    m : numpy.ndarray or None
        ``(2, 3)`` transform, ``None`` when no hypothesis has two inliers.
    inliers : numpy.ndarray
        ``(n,)`` bool.
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    ls = np.asarray(log_scale, dtype=np.float64).reshape(-1)
    da = np.asarray(d_angle, dtype=np.float64).reshape(-1)
    n = src.shape[0]
    none = np.zeros(n, dtype=bool)
    if n < 2:
        return None, none
    zs = src[:, 0] + 1j * src[:, 1]
    zd = dst[:, 0] + 1j * dst[:, 1]
    i, j = np.triu_indices(n, 1)
    if i.size > max_hypotheses:
        pick = np.random.default_rng(0).choice(i.size, size=int(max_hypotheses), replace=False)
        i, j = i[pick], j[pick]
    dz = zs[j] - zs[i]
    ok = np.abs(dz) > 1.0
    i, j, dz = i[ok], j[ok], dz[ok]
    if i.size == 0:
        return None, none
    a = (zd[j] - zd[i]) / dz
    b = zd[i] - a * zs[i]

    def pose_agrees(rot_deg: np.ndarray, log_scale: np.ndarray, d_ang: np.ndarray, log_s: np.ndarray) -> np.ndarray:
        """A correspondence's orientation and size change against a hypothesis' (broadcast)."""
        return (np.abs(_wrap_deg(d_ang - rot_deg)) < angle_tol_deg) & (np.abs(log_s - log_scale) < scale_tol_oct)

    def agree(a_: np.ndarray, b_: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        scale = np.abs(a_)
        rot = np.degrees(np.angle(a_))
        thr = np.maximum(min_threshold_px, threshold_px * scale)
        err = np.abs(a_[:, None] * zs[None, :] + b_[:, None] - zd[None, :])
        good = (err < thr[:, None]) & pose_agrees(rot[:, None], np.log2(np.maximum(scale, 1e-12))[:, None],
                                                  da[None, :], ls[None, :])
        return good, np.where(good, err, 0.0).sum(1)

    # a hypothesis must fit its own two correspondences in scale and orientation: checked
    # first, on the pairs alone, which discards most of them before the (H, n) residuals
    scale = np.abs(a)
    rot = np.degrees(np.angle(a))
    log_sc = np.log2(np.maximum(scale, 1e-12))
    valid = (scale >= scale_range[0]) & (scale <= scale_range[1])
    for e in (i, j):
        valid &= pose_agrees(rot, log_sc, da[e], ls[e])
    i, j, a, b = i[valid], j[valid], a[valid], b[valid]
    if i.size == 0:
        return None, none
    good, err = agree(a, b)
    count = good.sum(1)
    if count.max() < 2:
        return None, none
    best = int(np.lexsort((err, -count))[0])
    inl = good[best]
    # least-squares similarity on the inliers (complex form), then the inliers once more
    ms, md = zs[inl].mean(), zd[inl].mean()
    cs, cd = zs[inl] - ms, zd[inl] - md
    den = float(np.sum(np.abs(cs) ** 2))
    a_ls = np.sum(np.conj(cs) * cd) / den if den > 0 else a[best]
    b_ls = md - a_ls * ms
    if scale_range[0] <= abs(a_ls) <= scale_range[1]:
        g2, _ = agree(np.array([a_ls]), np.array([b_ls]))
        if g2[0].sum() >= inl.sum():
            a_best, b_best, inl = a_ls, b_ls, g2[0]
        else:
            a_best, b_best = a[best], b[best]
    else:
        a_best, b_best = a[best], b[best]
    m = np.array([[a_best.real, -a_best.imag, b_best.real], [a_best.imag, a_best.real, b_best.imag]])
    return m, inl


def log_nfa(inliers: int, n_group: int, scale: float, shape: tuple[int, int], n_groups: int,
            threshold_px: float = RANSAC_THRESHOLD_PX, min_threshold_px: float = MIN_THRESHOLD_PX,
            angle_tol_deg: float = ANGLE_TOLERANCE_DEG, scale_tol_oct: float = SCALE_TOLERANCE_OCTAVES,
            scale_range: tuple[float, float] = SCALE_RANGE) -> float:
    """``log10`` of the number of false alarms (a-contrario) of a pose fit with ``inliers``.

    The background model: the correspondences of a wrong object are independent and land
    anywhere in the frame, at any scale in ``scale_range`` and any orientation. One of them
    then agrees with a given similarity (:func:`fit_similarity_consistent`'s tolerances:
    position within ``max(min_threshold_px, threshold_px * scale)``, size within
    ``scale_tol_oct``, orientation within ``angle_tol_deg``) with probability ``p``, the
    product of the three fractions. The fit was the best of ``n_groups`` (object, view)
    groups times ``n_group (n_group - 1) / 2`` two-point hypotheses, and the two points of a
    hypothesis fit it by construction, so::

        NFA = n_groups * C(n_group, 2) * P[Binomial(n_group - 2, p) >= inliers - 2]

    An NFA below 1 (``log10`` below 0) means fewer than one such fit is expected by chance:
    3 inliers among a handful of correspondences in a small frame are significant, 3 among
    dozens in a large cluttered frame are not. ``+inf`` with fewer than 2 inliers.

    Parameters
    ----------
    inliers : int
        The fit's inliers (distinct frame positions).
    n_group : int
        Distinct frame positions among the correspondences the fit was chosen from.
    scale : float
        The fit's scale (frame pixels per cloud-photo pixel).
    shape : tuple of int
        The frame's ``(H, W)``.
    n_groups : int
        (object, view) groups verified per frame (all clouds' views).

    Returns
    -------
    float
    """
    k, n = int(inliers), max(int(n_group), int(inliers))
    if k < 2:
        return float("inf")
    area = float(shape[0]) * float(shape[1])
    thr = max(float(min_threshold_px), float(threshold_px) * float(scale))
    p_pos = min(1.0, np.pi * thr * thr / max(area, 1.0))
    p_scale = min(1.0, 2.0 * scale_tol_oct / np.log2(scale_range[1] / scale_range[0]))
    p_angle = min(1.0, 2.0 * angle_tol_deg / 360.0)
    p = min(1.0 - 1e-12, max(1e-300, p_pos * p_scale * p_angle))
    tests = max(1.0, float(n_groups) * n * (n - 1) / 2.0)
    m, need = n - 2, k - 2
    if need <= 0:
        return float(np.log10(tests))
    # log P[Bin(m, p) >= need], summed in log space
    i = np.arange(need, m + 1, dtype=np.float64)
    lg = np.vectorize(math.lgamma)
    terms = lg(m + 1.0) - lg(i + 1.0) - lg(m - i + 1.0) + i * np.log(p) + (m - i) * np.log1p(-p)
    top = float(terms.max())
    tail = top + float(np.log(np.exp(terms - top).sum()))
    return float(np.log10(tests) + tail / np.log(10.0))


@dataclass(frozen=True)
class Detection:
    """One recognised object in a frame.

    Attributes
    ----------
    object : str
        The cloud's name.
    score : float
        Decision score; equal to ``inliers`` (see the module docstring).
    inliers : int
        Geometrically consistent matches (distinct frame keypoints).
    bbox : tuple of float
        ``(x0, y0, x1, y1)`` image region of the object in frame pixels.
    centroid : tuple of float
        ``(x, y)`` mean of the inlier frame keypoints.
    matches : int
        Frame descriptors that passed the ratio test for this object (votes).
    log_nfa : float or None
        ``log10`` of the number of false alarms of the pose fit (:func:`log_nfa`: how many
        fits this good the frame's correspondences would give by chance; below 0 it is
        significant); ``None`` without the pose verification.
    guided_log_nfa : float or None
        The best guided hypothesis' ``log10`` NFA (``guided=True``), else ``None``.
    colour_llr : float or None
        Mean log-likelihood ratio of the object's colour model in its box against the
        frame's colours (:mod:`wsrn.vision._colour`; > 0: the box looks like the object);
        ``None`` without a colour model or a colour frame.
    exemplar_z : float or None
        The exemplar channel's score of the object (its best template's background z-score
        over the frame's windows, :mod:`wsrn.vision._exemplar`) when the channel decided;
        ``score`` is then the decision's log-odds, ``colour_llr`` that of the template's
        window, and ``bbox`` the keypoint fit's box (and ``log_nfa`` its significance) where
        the object has a fit of at least 2 inliers that is a keypoint detection itself or
        lies in the window, else the window.
    """

    object: str
    score: float
    inliers: int
    bbox: tuple[float, float, float, float]
    centroid: tuple[float, float]
    matches: int
    log_nfa: float | None = None
    guided_log_nfa: float | None = None
    colour_llr: float | None = None
    exemplar_z: float | None = None

    def as_json(self) -> dict:
        """What ``wsrn recognize --json`` and ``stereo-distance --json`` print of it (the box
        in frame pixels)."""
        return {"object": self.object, "score": round(self.score, 3), "inliers": self.inliers,
                "bbox": [round(v, 2) for v in self.bbox],
                "log_nfa": None if self.log_nfa is None else round(self.log_nfa, 3),
                "colour_llr": None if self.colour_llr is None else round(self.colour_llr, 3),
                "exemplar_z": None if self.exemplar_z is None else round(self.exemplar_z, 3)}


@dataclass(frozen=True)
class Recognition:
    """Result of :meth:`Recognizer.recognize`.

    Attributes
    ----------
    best : str or None
        Name of the highest-scoring detected object, ``None`` when nothing passed.
    detections : list of Detection
        Detected objects, best first.
    n_keypoints : int
        Keypoints found in the frame.
    evidence : tuple of float, optional
        The combined decision's evidence of every cloud's object, in the recognizer's
        ``names`` order (``e = z + 6 · colour intersection + 0.5 · min(inliers, 6)``, see
        :class:`Recognizer`; an object without a template score gets ``-inf``), whether or
        not the frame's best reached the threshold: what a decision over several frames
        (:class:`~wsrn.vision.SequenceRecognizer`) adds up. ``None`` when the exemplar
        channel did not run (keypoint decision, a frame too small for a template).
    """

    best: str | None
    detections: list[Detection] = field(default_factory=list)
    n_keypoints: int = 0
    evidence: tuple[float, ...] | None = None


class Recognizer:
    """Recognise objects of a set of descriptor clouds in frames.

    Parameters
    ----------
    clouds : list of DescriptorCloud
        The objects to look for (distinct names).
    ratio : float
        Ratio-test threshold in ``(0, 1]`` (default :data:`DEFAULT_RATIO`, chosen with the
        exact neighbours; with ``index="flann"`` the earlier default was 0.8).
    min_inliers : int, optional
        Inliers needed to detect an object (at least 2). Default: the largest ``min_inliers``
        the clouds' build records recommend, else :data:`DEFAULT_MIN_INLIERS`.
    method : {"sift", "mobif"}, optional
        Frame feature extractor. Default: the clouds' (they must agree), the one they were
        built with.
    index : {"exact", "flann", "brute"}
        ``"exact"`` (default): the exact neighbours' decisions from one matrix product
        (``bench.vision_robot``: 2 × faster than FLANN here and more accurate,
        docs/BENCHMARKS.md "Speed"); ``"flann"``: approximate FLANN KD-trees (the default
        before); ``"brute"``: OpenCV's exact k-NN search (the same decisions as ``"exact"``).
    pool_views : bool
        Verify each view's matches together with those of the next view (views are taken
        to be in order around the object, as :func:`~wsrn.vision.build_cloud` numbers them):
        a frame seen between two photos matches both.
    verification : {"pose", "ransac"}
        ``"pose"``: :func:`fit_similarity_consistent`, inliers must agree with the fitted
        similarity in position *and* in keypoint scale ratio and orientation difference, and
        each cloud descriptor counts once. ``"ransac"``: OpenCV's RANSAC on positions only
        (the earlier behaviour, kept for comparison). Only used for clouds with keypoints.
    feature_params : dict, optional
        Passed to :func:`~wsrn.vision.extract` for the frames (e.g. ``{"contrast_threshold":
        0.02}``: a small or motion-blurred object has low-contrast extrema that the default
        0.04 drops). Checked here: an unknown parameter raises :class:`VisionError`. Default:
        what the clouds' build records ask for (``frame_features``; the lowest contrast
        threshold among them), else the extractor's defaults (clouds without a record).
    max_log_nfa : float, "auto" or None
        Significance of a detection besides its inlier count: its :func:`log_nfa` (pose
        verification) must not exceed this. ``"auto"`` (default): what the clouds' build
        records ask for (``max_log_nfa``, the strictest of them) when ``min_inliers`` is not
        given either (the two are chosen together: 3 inliers and NFA ≤ 0.1 for a cloud of
        :func:`~wsrn.vision.build_cloud`), else ``None``; ``None``: the inlier count alone.
    guided : bool
        Guided matching besides the plain fit (:mod:`wsrn.vision._guided`): from single
        correspondences of the objects with most of them, the view's other keypoints are
        projected into the frame and described there; an object is also detected when its
        best guided hypothesis is significant (``guided_log_nfa``). Off by default:
        ``bench.vision_robot`` measured +0.02 top-1 (+0.01 false) for ≈ +0.5 × one SIFT
        extraction of the frame (docs/BENCHMARKS.md).
    guided_max_log_nfa : float, optional
        The guided decision's ``log10`` NFA threshold (default
        :data:`~wsrn.vision._guided.DEFAULT_GUIDED_MAX_LOG_NFA`).
    colour : bool
        Use the clouds' colour models (:mod:`wsrn.vision._colour`; recorded by
        :func:`~wsrn.vision.build_cloud` for colour photos on a plain background) on colour
        frames: an object whose pose fit has at least
        :data:`~wsrn.vision._colour.MIN_INLIERS` inliers is also detected when the colours of
        its box favour it (``colour_llr`` > :data:`~wsrn.vision._colour.MIN_LLR`), and the
        detections are ranked by ``colour_llr`` (those without one after, by score). Default
        on: ``bench.vision_robot`` measured it best (docs/BENCHMARKS.md "Colour"). Clouds
        without a model, grey frames and ``recognize_features`` without the ``image`` are
        decided as without it.
    exemplar : bool
        Run the exemplar channel (:mod:`wsrn.vision._exemplar`) when every cloud carries
        exemplar templates (:func:`~wsrn.vision.build_cloud`'s default) and there are at
        least two of them, on frames given as images (:meth:`recognize`, or
        ``recognize_features`` with ``image``). The decision is then the combined one: per
        object ``e = z + 6 · colour intersection of z's window's middle
        + 0.5 · min(pose-fit inliers, 6)``,
        ``z`` its best template's background z-score over the frame's pyramid; the best
        object is detected when its log-odds against the other known objects and an unknown
        one (softmax over objects) reach ``exemplar_threshold``; at most one detection a frame. ``False``:
        the keypoint decision alone (the behaviour before the channel). One cloud: the
        keypoint decision (the log-odds need other known objects).
    exemplar_threshold : float, optional
        The combined decision's threshold; default the clouds' build records' (the largest
        of them), else :data:`~wsrn.vision._exemplar.DEFAULT_THRESHOLD`.

    Raises
    ------
    VisionError
        Bad parameters.
    CloudError
        No clouds, duplicate names, or no descriptors at all.
    """

    def __init__(
        self,
        clouds: Sequence[DescriptorCloud],
        ratio: float = DEFAULT_RATIO,
        min_inliers: int | None = None,
        method: str | None = None,
        index: str = "exact",
        pool_views: bool = True,
        verification: str = "pose",
        feature_params: dict | None = None,
        max_log_nfa: float | str | None = "auto",
        guided: bool = False,
        guided_max_log_nfa: float | None = None,
        colour: bool = True,
        exemplar: bool = True,
        exemplar_threshold: float | None = None,
    ) -> None:
        clouds = list(clouds)
        records = [c.build for c in clouds if isinstance(getattr(c, "build", None), dict) and c.build]
        if method is None:
            methods = sorted({c.method for c in clouds}) or ["sift"]
            if len(methods) > 1:
                raise VisionError(f"the clouds were built with different methods {methods}: pass method=")
            method = methods[0]
        if isinstance(max_log_nfa, str):
            if max_log_nfa != "auto":
                raise VisionError(f"max_log_nfa must be a number, 'auto' or None, got {max_log_nfa!r}")
            # the records' significance goes with the records' inlier count, not with the caller's
            nfa = [float(r["max_log_nfa"]) for r in records if isinstance(r.get("max_log_nfa"), (int, float))]
            max_log_nfa = min(nfa) if nfa and min_inliers is None else None
        elif max_log_nfa is not None:
            try:
                max_log_nfa = float(max_log_nfa)
            except (TypeError, ValueError):
                raise VisionError(f"max_log_nfa must be a number, 'auto' or None, got {max_log_nfa!r}") from None
            if not np.isfinite(max_log_nfa):
                raise VisionError(f"max_log_nfa must be finite, got {max_log_nfa!r}")
        if min_inliers is None:
            recs = [int(r["min_inliers"]) for r in records if isinstance(r.get("min_inliers"), int)]
            min_inliers = max(recs) if recs else DEFAULT_MIN_INLIERS
        if feature_params is None:
            feature_params = _frame_features(records)
        if not 0.0 < float(ratio) <= 1.0:
            raise VisionError(f"ratio must be in (0, 1], got {ratio!r}")
        if int(min_inliers) < 2:
            raise VisionError(f"min_inliers must be >= 2, got {min_inliers!r}")
        if method not in METHODS:
            raise VisionError(f"unknown feature method {method!r}; expected one of {METHODS}")
        if index not in INDEXES:
            raise VisionError(f"unknown index {index!r}; expected one of {INDEXES}")
        if verification not in VERIFICATIONS:
            raise VisionError(f"unknown verification {verification!r}; expected one of {VERIFICATIONS}")
        params = dict(feature_params or {})
        extract(np.zeros((16, 16), np.uint8), method, **params)  # raises VisionError on a bad parameter
        if not clouds:
            raise CloudError("no clouds: the recognizer needs at least one object")
        names = [c.name for c in clouds]
        if len(set(names)) != len(names):
            raise CloudError(f"duplicate cloud names: {sorted({n for n in names if names.count(n) > 1})}")
        self.clouds = clouds
        self.names = names
        self.ratio = float(ratio)
        self.min_inliers = int(min_inliers)
        self.method = method
        self.index = index
        self.pool_views = bool(pool_views)
        self.verification = verification
        self.feature_params = params
        #: A detection's :func:`log_nfa` must not exceed this (``None``: inlier count only).
        self.max_log_nfa = max_log_nfa
        from wsrn.vision._guided import DEFAULT_GUIDED_MAX_LOG_NFA

        #: Guided matching (:mod:`wsrn.vision._guided`) besides the plain fit.
        self.guided = bool(guided)
        g = DEFAULT_GUIDED_MAX_LOG_NFA if guided_max_log_nfa is None else guided_max_log_nfa
        try:
            g = float(g)
        except (TypeError, ValueError):
            raise VisionError(f"guided_max_log_nfa must be a number, got {guided_max_log_nfa!r}") from None
        if not np.isfinite(g):
            raise VisionError(f"guided_max_log_nfa must be finite, got {guided_max_log_nfa!r}")
        #: A guided detection's ``log10`` NFA must not exceed this.
        self.guided_max_log_nfa = g
        if not isinstance(colour, (bool, np.bool_)):
            raise VisionError(f"colour must be True or False, got {colour!r}")
        #: The clouds' colour models (``None`` where a cloud has none, or with ``colour=False``).
        self.colour_models = [c.colour if colour else None for c in clouds]
        #: Whether any cloud's colour is used.
        self.colour = any(m is not None for m in self.colour_models)
        if not isinstance(exemplar, (bool, np.bool_)):
            raise VisionError(f"exemplar must be True or False, got {exemplar!r}")
        thr = [float(r["exemplar"]["threshold"]) for r in records if isinstance(r.get("exemplar"), dict)
               and isinstance(r["exemplar"].get("threshold"), (int, float))]
        et = (max(thr) if thr else None) if exemplar_threshold is None else exemplar_threshold
        from wsrn.vision import _exemplar as ex

        try:
            et = float(ex.DEFAULT_THRESHOLD if et is None else et)
        except (TypeError, ValueError):
            raise VisionError(f"exemplar_threshold must be a number, got {exemplar_threshold!r}") from None
        if not np.isfinite(et):
            raise VisionError(f"exemplar_threshold must be finite, got {exemplar_threshold!r}")
        #: The combined decision's threshold on the best object's log-odds.
        self.exemplar_threshold = et
        #: Whether the exemplar channel runs (every cloud carries templates, at least two).
        self.exemplar = bool(exemplar) and len(clouds) >= 2 and all(
            getattr(c, "exemplars", None) is not None for c in clouds)
        self._bank = None
        if self.exemplar:
            xs, obj, view = [], [], []
            for i, c in enumerate(clouds):
                t = c.exemplars
                if t.levels.shape[1:] != (ex.TEMPLATE_CELLS, ex.TEMPLATE_CELLS, ex.N_FEATURES) or t.cell != ex.CELL:
                    raise CloudError(f"{c.name}: exemplar templates of {t.levels.shape[1:]} cells x features at "
                                     f"{t.cell} px; this recognizer knows {ex.TEMPLATE_CELLS} x {ex.TEMPLATE_CELLS} "
                                     f"x {ex.N_FEATURES} at {ex.CELL} px")
                xs += t.features()
                obj += [i] * t.n_templates
                view += t.view.tolist()
            self._bank = ex.bank_of(xs, obj, view)
        self._n_groups = max(1, sum(max(1, int(c.n_views)) for c in clouds))
        px = [float(r["view_px"]) for r in records if isinstance(r.get("view_px"), (int, float))]
        #: The object size (frame pixels) a region is upsampled to (``expected_size_px``):
        #: :data:`TARGET_VIEW_FACTOR` times the size the clouds' virtual distances are centred on.
        self.target_size_px = TARGET_VIEW_FACTOR * float(np.median(px)) if px else TARGET_SIZE_PX

        n_total = sum(len(c) for c in clouds)
        if n_total == 0:
            raise CloudError("the clouds hold no descriptors")
        self._desc = np.concatenate([c.descriptors for c in clouds]).astype(np.float32)
        self._obj = np.concatenate([np.full(len(c), i, dtype=np.int64) for i, c in enumerate(clouds)])
        self._view = np.concatenate([c.view_index.astype(np.int64) for c in clouds])
        # Cloud keypoint positions in each photo's own pixels (NaN where a cloud has none).
        xy = np.full((n_total, 2), np.nan, dtype=np.float64)
        size = np.full(n_total, np.nan, dtype=np.float64)
        angle = np.zeros(n_total, dtype=np.float64)
        off = 0
        for c in clouds:
            n = len(c)
            if c.keypoints is not None and n:
                d = np.asarray(c.distances, dtype=np.float64)
                factor = d[0] / d[c.distance_tag.astype(np.int64)]
                xy[off : off + n] = c.keypoints[:, :2].astype(np.float64) / factor[:, None]
                size[off : off + n] = c.keypoints[:, 2].astype(np.float64) / factor
                angle[off : off + n] = c.keypoints[:, 3].astype(np.float64)
            off += n
        self._xy = xy
        self._size = np.maximum(size, 1e-3)
        self._angle = angle
        self._has_kp = np.array([c.keypoints is not None for c in clouds])
        # Extent of each (object, view) in its photo: the bounding box of its cloud keypoints.
        self._extent: dict[tuple[int, int], np.ndarray] = {}
        for o in range(len(clouds)):
            if not self._has_kp[o]:
                continue
            rows = np.flatnonzero(self._obj == o)
            for v in np.unique(self._view[rows]):
                pts = xy[rows[self._view[rows] == v]]
                self._extent[(o, int(v))] = np.array([pts.min(0), pts.max(0)])
        self._k = int(min(K_NEIGHBOURS, n_total))
        self._flann = None
        if index == "exact":
            # [c; -|c|^2 / 2] per cloud row: one product gives q.c - |c|^2 / 2, the squared
            # distance's part that depends on the row (|q - c|^2 = |q|^2 - 2 (q.c - |c|^2 / 2))
            sq = np.einsum("ij,ij->i", self._desc.astype(np.float64), self._desc.astype(np.float64))
            self._gemm_t = np.ascontiguousarray(np.vstack([self._desc.T, -0.5 * sq[None, :]]).astype(np.float32))
            # the rows of one cloud are contiguous: the first row of each non-empty cloud
            self._seg_start = np.flatnonzero(np.r_[True, self._obj[1:] != self._obj[:-1]])
            self._seg_obj = self._obj[self._seg_start]
        elif index == "flann":
            cv2.setRNGSeed(0)  # the randomised KD-trees: the same index every time
            self._flann = cv2.flann_Index(self._desc, {"algorithm": _FLANN_INDEX_KDTREE, "trees": _FLANN_TREES})
        else:
            self._matcher = cv2.BFMatcher(cv2.NORM_L2)
            self._matcher.add([self._desc])
            self._matcher.train()

    def __len__(self) -> int:
        return int(self._desc.shape[0])

    # ------------------------------------------------------------------ matching

    def _knn(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(n, k)`` neighbour rows and L2 distances (missing neighbours: row -1, inf)."""
        n, k = query.shape[0], self._k
        idx = np.full((n, k), -1, dtype=np.int64)
        dist = np.full((n, k), np.inf, dtype=np.float64)
        if n == 0:
            return idx, dist
        if self._flann is not None:
            i, d2 = self._flann.knnSearch(np.ascontiguousarray(query, dtype=np.float32), k,
                                          params={"checks": _FLANN_CHECKS})
            i = np.asarray(i, dtype=np.int64).reshape(n, k)
            d = np.sqrt(np.maximum(np.asarray(d2, dtype=np.float64).reshape(n, k), 0.0))
            bad = (i < 0) | (i >= self._desc.shape[0])
            idx[:] = np.where(bad, -1, i)
            dist[:] = np.where(bad, np.inf, d)
            return idx, dist
        for r, ms in enumerate(self._matcher.knnMatch(query, k=k)):
            for j, m in enumerate(ms[:k]):
                idx[r, j] = m.trainIdx
                dist[r, j] = m.distance
        return idx, dist

    def _correspondences(self, desc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Ratio-tested matches: per object the voting frame rows, all (frame, cloud) pairs and
        their descriptor distances."""
        if self.index == "exact":
            return self._correspondences_exact(desc)
        idx, dist = self._knn(desc.astype(np.float32))
        n, k = idx.shape
        votes = np.zeros(len(self.clouds), dtype=np.int64)
        empty = np.zeros(0, dtype=np.int64)
        if n == 0:
            return votes, empty, empty, np.zeros(0)
        valid = idx >= 0
        safe = np.maximum(idx, 0)
        objs = np.where(valid, self._obj[safe], -1)
        o = objs[:, 0]
        other = valid & (objs != o[:, None])
        has_other = other.any(1)
        first_other = np.argmax(other, axis=1)
        last_valid = np.maximum(valid.sum(1) - 1, 0)
        rows = np.arange(n)
        d_ref = np.where(has_other, dist[rows, first_other], dist[rows, last_valid])
        ok = valid[:, 0] & (dist[:, 0] < self.ratio * d_ref) & (has_other | (valid.sum(1) >= 2))
        np.add.at(votes, o[ok], 1)
        # candidates: the voting rows' neighbours of the same object within d1 / ratio, one per view
        limit = dist[:, :1] / self.ratio + 1e-6
        cand = ok[:, None] & valid & (objs == o[:, None]) & (dist <= limit)
        views = np.where(cand, self._view[safe], -1)
        earlier = np.tril(np.ones((k, k), dtype=bool), -1)  # [j, j']: j' < j
        dup = ((views[:, :, None] == views[:, None, :]) & cand[:, None, :] & earlier[None]).any(2)
        fi, fj = np.nonzero(cand & ~dup)
        return votes, fi.astype(np.int64), idx[fi, fj].astype(np.int64), dist[fi, fj].astype(np.float64)

    def _correspondences_exact(self, desc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_correspondences` of an exact ``K_NEIGHBOURS``-nearest search, without the search.

        The ratio test needs less than the ``k`` nearest rows. With ``d1`` the nearest row's
        distance (object ``o``) and ``d_other`` the nearest row of another object, the
        reference distance of the k-NN rule is ``min(d_other, d_k)`` (``d_k`` the k-th nearest
        distance), so a descriptor votes when ``d1 < ratio * d_other`` and fewer than ``k``
        rows lie within ``d1 / ratio``; its candidates are then the rows within ``d1 / ratio``
        (all of object ``o``, all among the ``k`` nearest), the nearest one per view, in order
        of distance. Computed from one matrix product per block of frame descriptors (the
        squared distances of uint8 descriptors are integers below 2**24: exact in float32),
        a per-cloud maximum, and a threshold on the descriptors that pass the first test.
        """
        n = int(desc.shape[0])
        n_obj = len(self.clouds)
        votes = np.zeros(n_obj, dtype=np.int64)
        empty = np.zeros(0, dtype=np.int64)
        if n == 0 or self._k < 2:
            return votes, empty, empty, np.zeros(0)
        q = np.asarray(desc, dtype=np.float32)
        qn = np.einsum("ij,ij->i", q.astype(np.float64), q.astype(np.float64))
        gt = self._gemm_t
        n_rows = gt.shape[1]
        block = max(1, _EXACT_BLOCK // n_rows)
        out_f, out_c, out_d = [], [], []
        for b0 in range(0, n, block):
            b1 = min(n, b0 + block)
            qa = np.empty((b1 - b0, gt.shape[0]), dtype=np.float32)
            qa[:, :-1] = q[b0:b1]
            qa[:, -1] = 1.0
            g = qa @ gt  # q.c - |c|^2 / 2: larger is nearer
            best = np.maximum.reduceat(g, self._seg_start, axis=1) if self._seg_start.size > 1 else g.max(1)[:, None]
            top = np.argmax(best, axis=1)
            g1 = best[np.arange(b1 - b0), top].astype(np.float64)
            if best.shape[1] > 1:
                g2 = (-np.partition(-best, 1, axis=1)[:, 1]).astype(np.float64)
                d_other = np.sqrt(np.maximum(qn[b0:b1] - 2.0 * g2, 0.0))
            else:
                d_other = np.full(b1 - b0, np.inf)
            d1 = np.sqrt(np.maximum(qn[b0:b1] - 2.0 * g1, 0.0))
            rows = np.flatnonzero(d1 < self.ratio * d_other)
            if rows.size == 0:
                continue
            lim = d1[rows] / self.ratio + 1e-6
            # |q - c| <= lim  <=>  q.c - |c|^2 / 2 >= (|q|^2 - lim^2) / 2
            near = g[rows] >= ((qn[b0 + rows] - lim * lim) / 2.0).astype(np.float32)[:, None]
            ok = near.sum(1) < self._k
            o = self._seg_obj[top[rows]]
            np.add.at(votes, o[ok], 1)
            ri, cj = np.nonzero(near & ok[:, None])
            keep = self._obj[cj] == o[ri]
            ri, cj = ri[keep], cj[keep]
            out_f.append(b0 + rows[ri])
            out_c.append(cj)
            out_d.append(np.sqrt(np.maximum(qn[b0 + rows[ri]] - 2.0 * g[rows[ri], cj].astype(np.float64), 0.0)))
        if not out_f:
            return votes, empty, empty, np.zeros(0)
        fi, cj, dd = np.concatenate(out_f), np.concatenate(out_c), np.concatenate(out_d)
        order = np.lexsort((cj, dd, fi))  # per frame row, nearest first
        fi, cj, dd = fi[order], cj[order], dd[order]
        # the nearest candidate of each view
        _, first = np.unique(fi * (int(self._view.max()) + 1) + self._view[cj], return_index=True)
        first = np.sort(first)
        return votes, fi[first].astype(np.int64), cj[first].astype(np.int64), dd[first]

    # ------------------------------------------------------------------ verification

    def _verify_geometric(
        self, o: int, fkp: np.ndarray, pf: np.ndarray, pc: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None, int, int]:
        """Best (object, view) similarity fit: inlier frame rows, the 2x3 transform, the view,
        and the number of distinct frame positions among that view group's correspondences."""
        fxy = fkp[:, :2].astype(np.float64)
        best_rows = np.zeros(0, dtype=np.int64)
        best_m: np.ndarray | None = None
        best_v = -1
        best_n = 0
        views = self._view[pc]
        n_views = max(1, int(self.clouds[o].n_views))
        for v in np.unique(views):
            # the view and its successor: a frame seen between two photos matches both
            sel = (views == v) | (views == (v + 1) % n_views) if self.pool_views else views == v
            if int(sel.sum()) < max(_MIN_GROUP, 2):
                continue
            f_rows, c_rows = pf[sel], pc[sel]
            # distinct frame positions only (SIFT repeats a keypoint for several orientations)
            first = _distinct_positions(fxy[f_rows])
            if first.size < max(_MIN_GROUP, best_rows.size + 1):
                continue
            n_group = int(first.size)
            if self.verification == "pose":
                m, mask = fit_similarity_consistent(
                    self._xy[c_rows],
                    fxy[f_rows],
                    np.log2(np.maximum(fkp[f_rows, 2].astype(np.float64), 1e-3) / self._size[c_rows]),
                    fkp[f_rows, 3].astype(np.float64) - self._angle[c_rows],
                )
                if m is None:
                    continue
                keep = np.flatnonzero(mask)
                # one-to-one: a cloud descriptor supports one frame keypoint
                _, first_c = np.unique(c_rows[keep], return_index=True)
                inl = f_rows[keep[np.sort(first_c)]]
            else:
                src = self._xy[c_rows].astype(np.float32)
                dst = fxy[f_rows].astype(np.float32)
                m, cv_mask = cv2.estimateAffinePartial2D(
                    src,
                    dst,
                    method=cv2.RANSAC,
                    ransacReprojThreshold=RANSAC_THRESHOLD_PX,
                    maxIters=_RANSAC_ITERS,
                    confidence=0.995,
                )
                if m is None or cv_mask is None:
                    continue
                scale = float(np.hypot(m[0, 0], m[1, 0]))
                if not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
                    continue
                inl = f_rows[cv_mask.ravel().astype(bool)]
            inl = inl[_distinct_positions(fxy[inl])]
            if inl.size > best_rows.size:
                best_rows, best_m, best_v, best_n = inl, m, int(v), n_group
        return best_rows, best_m, best_v, best_n

    @staticmethod
    def _verify_spatial(fxy: np.ndarray, rows: np.ndarray, radius: float) -> np.ndarray:
        """Largest set of matched frame keypoints within ``radius`` of one of them."""
        rows = np.unique(rows)
        if rows.size == 0:
            return rows
        pts = fxy[rows]
        d2 = ((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
        near = d2 <= radius * radius
        centre = int(np.argmax(near.sum(1)))
        inl = rows[near[centre]]
        return inl[_distinct_positions(fxy[inl])]

    def _fit_box(self, o: int, m: np.ndarray | None, v: int, pts: np.ndarray) -> tuple[float, float, float, float]:
        """The frame box ``(x0, y0, x1, y1)`` of a fit: its points and, with a transform, the
        view's keypoint extent projected by it (not clipped)."""
        lo, hi = pts.min(0), pts.max(0)
        if m is not None and (o, v) in self._extent:
            ext = self._extent[(o, v)]
            corners = np.array([[ext[0, 0], ext[0, 1]], [ext[1, 0], ext[0, 1]], [ext[0, 0], ext[1, 1]], ext[1]])
            proj = corners @ m[:, :2].T + m[:, 2]
            lo = np.minimum(lo, proj.min(0))
            hi = np.maximum(hi, proj.max(0))
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    # ------------------------------------------------------------------ public

    def recognize(
        self,
        image: np.ndarray,
        roi: tuple[float, float, float, float] | None = None,
        upsample: float | None = None,
        expected_size_px: float | None = None,
        motion: EgoMotion | None = None,
        psf: object = None,
    ) -> Recognition:
        """Recognise the clouds' objects in one frame (or a region of it).

        The robot knows roughly where the object is and how far (the radio map): a small,
        distant object is found better in that region of the frame, upsampled so that the
        object has the pixels its cloud was built from (SIFT loses a small object's fine
        scales). Detections are always in the whole frame's pixels.

        Parameters
        ----------
        image : numpy.ndarray
            Gray or BGR frame (uint8, or float in [0, 1]).
        roi : tuple of float, optional
            ``(x0, y0, x1, y1)`` region of the frame to search (clipped to it); default the
            whole frame.
        upsample : float, optional
            Resize factor of the searched region, in ``[1, MAX_UPSAMPLE]`` (bilinear).
            Default 1, or what ``expected_size_px`` asks for.
        expected_size_px : float, optional
            The object's expected size in the frame (pixels, e.g. its size over the radio
            distance times the focal length): without ``upsample``, the region is upsampled
            by ``target / expected_size_px`` (at least 1, at most :data:`MAX_UPSAMPLE`),
            ``target`` :data:`TARGET_VIEW_FACTOR` times the size the clouds' distances are
            centred on (recorded by :func:`~wsrn.vision.build_cloud`, else
            :data:`TARGET_SIZE_PX`).
        motion : EgoMotion, optional
            The robot's own motion during the exposure (with the camera's ``f_px``): the
            frame's features are extracted by MoBIF with the PSF it predicts per pixel
            (:meth:`EgoMotion.psf_map`, Wiener deconvolution of the blurred regions), then
            matched against the clouds as usual (docs/mobif.md). Where the predicted blur is
            under 3 px everywhere this is exactly the plain extraction.
        psf : optional
            A known PSF instead: ``(length_px, angle_rad)`` for the whole frame or an
            ``(H, W, 2)`` map over the whole frame (cropped and scaled here with ``roi`` /
            ``upsample``). Not together with ``motion``.

        Returns
        -------
        Recognition
            ``best`` and the detections, best first.

        Raises
        ------
        VisionError
            Invalid image, region or factor.
        """
        img = np.asarray(image)
        shape = img.shape[:2]
        feats, region_img, image_map = self.region_features(img, roi, upsample, expected_size_px, motion, psf)
        if region_img is None:
            return Recognition(best=None, detections=[], n_keypoints=0)
        size_px = None  # the exemplar channel's pyramid: the expected size, in the region's pixels
        if expected_size_px is not None:
            e = float(expected_size_px) * float(image_map[0])
            size_px = (max(e / np.sqrt(2.0), 8.0), max(e * np.sqrt(2.0), 8.0))
        return self.recognize_features(feats, shape, image=region_img, image_map=image_map, size_px=size_px)

    def upsample_for(self, expected_size_px: float | None) -> float:
        """The factor :meth:`recognize` resizes a region by for an object expected at
        ``expected_size_px`` pixels: ``target_size_px / expected_size_px`` in ``[1, MAX_UPSAMPLE]``
        (1 without an expected size)."""
        if expected_size_px is None:
            return 1.0
        try:
            e = float(expected_size_px)
        except (TypeError, ValueError):
            raise VisionError(f"expected_size_px must be > 0, got {expected_size_px!r}") from None
        if not (np.isfinite(e) and e > 0):
            raise VisionError(f"expected_size_px must be > 0, got {expected_size_px!r}")
        return float(np.clip(self.target_size_px / e, 1.0, MAX_UPSAMPLE))

    def region_features(
        self,
        image: np.ndarray,
        roi: tuple[float, float, float, float] | None = None,
        upsample: float | None = None,
        expected_size_px: float | None = None,
        motion: EgoMotion | None = None,
        psf: object = None,
    ) -> tuple[Features, np.ndarray | None, tuple[float, float, float]]:
        """The features :meth:`recognize` finds in a frame's region, in the **whole frame's**
        pixels (positions and sizes mapped back from the cropped, resized region).

        ``roi``, ``upsample``, ``expected_size_px``, ``motion`` and ``psf`` as in
        :meth:`recognize`. Returns ``(features, region_image, image_map)``: the searched
        (cropped, resized) image and ``(u, x0, y0)``, what :meth:`recognize_features` takes as
        ``image`` and ``image_map``; ``region_image`` is ``None`` (and no features) where the
        resized region is under 16 pixels. Stereo pairs extract both images' regions at the
        same factor (:func:`~wsrn.vision.object_fix`): the disparities stay in frame pixels.
        """
        img = np.asarray(image)
        shape = img.shape[:2]
        if img.ndim < 2 or min(shape) < 1:
            raise VisionError(f"image must be (H, W) or (H, W, C), got shape {img.shape}")
        u = self.upsample_for(expected_size_px) if upsample is None else upsample
        try:
            u = float(u)
        except (TypeError, ValueError):
            raise VisionError(f"upsample must be in [1, {MAX_UPSAMPLE}], got {upsample!r}") from None
        if not (np.isfinite(u) and 1.0 <= u <= MAX_UPSAMPLE):
            raise VisionError(f"upsample must be in [1, {MAX_UPSAMPLE}], got {upsample!r}")
        x0 = y0 = 0
        x1, y1 = int(shape[1]), int(shape[0])
        if roi is not None:
            try:
                rx0, ry0, rx1, ry1 = (float(v) for v in roi)
            except (TypeError, ValueError):
                raise VisionError(f"roi must be (x0, y0, x1, y1), got {roi!r}") from None
            if not all(np.isfinite(v) for v in (rx0, ry0, rx1, ry1)) or rx1 <= rx0 or ry1 <= ry0:
                raise VisionError(f"roi must be finite (x0, y0, x1, y1) with x1 > x0 and y1 > y0, got {roi!r}")
            x0, y0 = int(np.clip(np.floor(rx0), 0, shape[1])), int(np.clip(np.floor(ry0), 0, shape[0]))
            x1, y1 = int(np.clip(np.ceil(rx1), 0, shape[1])), int(np.clip(np.ceil(ry1), 0, shape[0]))
            if x1 - x0 < 1 or y1 - y0 < 1:
                raise VisionError(f"roi {roi!r} lies outside the {shape[1]}x{shape[0]} frame")
            img = img[y0:y1, x0:x1]
        if u > 1.0:
            img = cv2.resize(np.ascontiguousarray(img), None, fx=u, fy=u, interpolation=cv2.INTER_LINEAR)
        image_map = (u, float(x0), float(y0))
        if min(img.shape[:2]) < 16:
            return (Features(keypoints=np.zeros((0, 5), np.float32), descriptors=np.zeros((0, 128), np.uint8)),
                    None, image_map)
        region = None if roi is None else (x0, y0, x1, y1)
        feats = self._extract(img, shape, region, u, motion, psf)
        if u > 1.0 or x0 or y0:
            k = feats.keypoints.copy()
            k[:, 0] = (k[:, 0] + 0.5) / u - 0.5 + x0
            k[:, 1] = (k[:, 1] + 0.5) / u - 0.5 + y0
            k[:, 2] /= u
            feats = Features(keypoints=k, descriptors=feats.descriptors)
        return feats, img, image_map

    def frame_psf(self, shape: tuple[int, ...], motion: EgoMotion | None = None, psf: object = None,
                  region: tuple[int, int, int, int] | None = None, scale: float = 1.0) -> object:
        """The PSF to extract a frame (or a region of it, resized by ``scale``) with: ``None``
        (no motion known), a ``(length, angle)`` pair or an ``(h, w, 2)`` map (see
        :meth:`recognize`)."""
        if motion is not None and psf is not None:
            raise VisionError("pass motion= or psf=, not both")
        if motion is not None:
            if not isinstance(motion, EgoMotion):
                raise VisionError(f"motion must be an EgoMotion, got {type(motion).__name__}")
            try:
                return motion.psf_map(shape, region, scale)
            except ValueError as e:
                raise VisionError(str(e)) from None
        if psf is None:
            return None
        arr = np.asarray(psf, dtype=np.float64)
        if arr.shape == (2,):
            return (float(arr[0]) * scale, float(arr[1]))
        H, W = int(shape[0]), int(shape[1])
        if arr.shape != (H, W, 2):
            raise VisionError(f"psf must be a (length, angle) pair or an ({H}, {W}, 2) map, got shape {arr.shape}")
        if region is not None:
            arr = arr[region[1] : region[3], region[0] : region[2]]
        if scale != 1.0:
            size = (int(round(arr.shape[1] * scale)), int(round(arr.shape[0] * scale)))
            arr = np.stack([cv2.resize(np.ascontiguousarray(arr[..., i]), size, interpolation=cv2.INTER_NEAREST)
                            for i in range(2)], axis=-1)
            arr[..., 0] *= scale
        return arr

    def _extract(self, img: np.ndarray, shape: tuple[int, ...], region, scale: float, motion, psf) -> Features:
        p = self.frame_psf(shape, motion, psf, region, scale)
        if p is None:
            return extract(img, self.method, **self.feature_params)
        if isinstance(p, np.ndarray) and p.shape[:2] != img.shape[:2]:  # rounding of the resized region
            p = np.stack([cv2.resize(np.ascontiguousarray(p[..., i]), (img.shape[1], img.shape[0]),
                                     interpolation=cv2.INTER_NEAREST) for i in range(2)], axis=-1)
        # MoBIF with the known PSF: a sharp prediction runs exactly the plain SIFT extraction
        return extract(img, "mobif", psf=p, **self.feature_params)

    def extract_frame(self, image: np.ndarray, motion: EgoMotion | None = None, psf: object = None) -> Features:
        """A whole frame's features as :meth:`recognize` extracts them (``motion`` / ``psf``:
        MoBIF with that PSF; else the recognizer's ``method`` and ``feature_params``)."""
        img = np.asarray(image)
        if img.ndim < 2 or min(img.shape[:2]) < 1:
            raise VisionError(f"image must be (H, W) or (H, W, C), got shape {img.shape}")
        return self._extract(img, img.shape[:2], None, 1.0, motion, psf)

    def _evidence(self, feats: Features, shape: tuple[int, int], image: np.ndarray | None = None,
                  image_map: tuple[float, float, float] = (1.0, 0.0, 0.0)) -> list[dict]:
        """Per object with votes: its plain pose fit (inlier rows, transform, view, ``log_nfa``)
        and, with ``guided`` and the frame's ``image``, its best guided hypothesis."""
        h, w = shape
        votes, pf, pc, pd = self._correspondences(feats.descriptors)
        pobj = self._obj[pc] if pc.size else np.zeros(0, dtype=np.int64)
        fxy = feats.keypoints[:, :2].astype(np.float64)
        out = []
        fits: dict[int, tuple[np.ndarray, int, np.ndarray]] = {}
        for o in np.flatnonzero(votes):
            sel = pobj == o
            m = None
            v = -1
            lnfa = None
            if self._has_kp[o]:
                inl, m, v, n_group = self._verify_geometric(int(o), feats.keypoints, pf[sel], pc[sel])
                if m is not None and self.verification == "pose":
                    lnfa = log_nfa(int(inl.size), n_group, float(np.hypot(m[0, 0], m[1, 0])), (h, w),
                                   self._n_groups)
                if m is not None:
                    fits[int(o)] = (m, int(v), inl)
            else:
                inl = self._verify_spatial(fxy, pf[sel], CLUSTER_RADIUS_FRACTION * min(h, w))
            out.append({"object": int(o), "inliers": inl, "m": m, "view": v, "log_nfa": lnfa,
                        "votes": int(votes[o]), "guided": None})
        if self.guided and image is not None and out:
            from wsrn.vision._guided import guided_verify

            gray = _gray(image)
            res, _ = guided_verify(self, gray, feats.keypoints, feats.descriptors, pf, pc, pd, fits, image_map)
            for ev in out:
                ev["guided"] = res.get(ev["object"])
        return out

    def result_json(self, r: Recognition) -> dict:
        """What ``wsrn recognize --json`` prints of one frame's :class:`Recognition` (beside
        its ``image``): ``best``, ``detections`` (:meth:`Detection.as_json`) and, when the
        exemplar channel ran (``r.evidence``), ``evidence`` (each object's, ``None`` where it
        has no template score) and ``candidate``: the object of highest evidence with its
        log-odds against the other known objects and an unknown one
        (:func:`~wsrn.vision._exemplar.posterior_margin`) and the threshold they must reach, whether
        or not it did (a near miss shows how near; ``log_odds`` ``None`` when no other object
        has a score). Without the channel ``evidence`` and ``candidate`` are ``None``."""
        out: dict = {"best": r.best, "detections": [d.as_json() for d in r.detections],
                     "evidence": None, "candidate": None}
        if r.evidence is None:
            return out
        from wsrn.vision._exemplar import posterior_margin

        e = np.asarray(r.evidence, dtype=np.float64)
        out["evidence"] = {n: (round(float(v), 3) if np.isfinite(v) else None) for n, v in zip(self.names, e)}
        if np.isfinite(e).any():
            if int(np.isfinite(e).sum()) >= 2:
                o, margin = posterior_margin(e)
                odds: float | None = round(float(margin), 3)
            else:
                o, odds = int(np.argmax(e)), None
            out["candidate"] = {"object": self.names[o], "log_odds": odds,
                                "threshold": float(self.exemplar_threshold)}
        return out

    def recognize_features(self, feats: Features, shape: tuple[int, ...], image: np.ndarray | None = None,
                           image_map: tuple[float, float, float] = (1.0, 0.0, 0.0),
                           size_px: tuple[float, float] | None = None) -> Recognition:
        """Recognise the clouds' objects from a frame's already extracted features.

        The robot (or a benchmark) that extracts a frame's features once for several
        purposes calls this instead of :meth:`recognize`.

        Parameters
        ----------
        feats : Features
            The frame's features (from :func:`~wsrn.vision.extract` with this recognizer's
            ``method``).
        shape : tuple of int
            The frame's ``(H, W, ...)`` shape (the detected regions are clipped to it).
        image : numpy.ndarray, optional
            The image the features were extracted from: guided matching (``guided=True``)
            computes descriptors in it; without it only the plain fit decides.
        image_map : tuple of float
            ``(u, x0, y0)``: the image is the frame's region from ``(x0, y0)`` resized by
            ``u`` (what :meth:`recognize` passes for ``roi`` / ``upsample``).
        size_px : tuple of float, optional
            The exemplar channel's object sizes ``(min, max)`` in the image's pixels (its
            pyramid, :func:`~wsrn.vision._exemplar.frame_scales`); default 64 px to a third
            of the image's shorter side (at least 128).

        Returns
        -------
        Recognition

        Raises
        ------
        VisionError
            Features of the wrong shape, or a bad frame shape.
        """
        if not isinstance(feats, Features):
            raise VisionError(f"feats must be Features, got {type(feats).__name__}")
        if len(shape) < 2 or int(shape[0]) < 1 or int(shape[1]) < 1:
            raise VisionError(f"frame shape must be (H, W, ...) with H, W >= 1, got {tuple(shape)!r}")
        if feats.keypoints.ndim != 2 or feats.keypoints.shape[1] != 5 or feats.descriptors.shape != (
            feats.keypoints.shape[0],
            128,
        ):
            raise VisionError(
                f"features must be (N, 5) keypoints and (N, 128) descriptors, got {feats.keypoints.shape}, "
                f"{feats.descriptors.shape}"
            )
        h, w = int(shape[0]), int(shape[1])
        n = len(feats)
        if n == 0 and not (self.exemplar and image is not None):
            return Recognition(best=None, detections=[], n_keypoints=0)
        fxy = feats.keypoints[:, :2].astype(np.float64)
        colour_img = None if not self.colour or image is None else np.asarray(image)
        if colour_img is not None and not (colour_img.ndim == 3 and colour_img.shape[2] == 3):
            colour_img = None  # a grey frame: no colour
        fc = None  # the frame's colours, computed for the first fit that needs them
        u, mx0, my0 = (float(v) for v in image_map)
        dets: list[Detection] = []
        evs = self._evidence(feats, (h, w), image, image_map) if n else []
        if self.exemplar and image is not None:
            return self._combined(evs, fxy, (h, w), np.asarray(image), colour_img, image_map, size_px, n)
        for ev in evs:
            o, inl, m, v, lnfa, g = ev["object"], ev["inliers"], ev["m"], ev["view"], ev["log_nfa"], ev["guided"]
            plain = inl.size >= self.min_inliers and not (
                self.max_log_nfa is not None and lnfa is not None and lnfa > self.max_log_nfa)
            by_guide = g is not None and g.log_nfa <= self.guided_max_log_nfa
            box = self._fit_box(int(o), m, v, fxy[inl]) if m is not None and inl.size else None
            llr = None
            model = self.colour_models[o]
            if colour_img is not None and model is not None and box is not None:
                fc = fc or FrameColour(colour_img)
                llr = fc.llr(int(o), model, ((box[0] - mx0) * u, (box[1] - my0) * u,
                                             (box[2] - mx0) * u, (box[3] - my0) * u))
            by_colour = llr is not None and inl.size >= COLOUR_MIN_INLIERS and llr > COLOUR_MIN_LLR
            if by_colour and not plain:
                plain = True
            if not (plain or by_guide):
                continue
            pts = fxy[inl] if inl.size else np.zeros((0, 2))
            if by_guide and not plain:
                m, v, pts = g.m, g.view, g.points
                box = self._fit_box(int(o), m, v, pts)
            if box is None:
                box = (*pts.min(0), *pts.max(0))
            lo = np.clip(np.asarray(box[:2], dtype=np.float64), 0.0, [w, h])
            hi = np.clip(np.asarray(box[2:], dtype=np.float64), 0.0, [w, h])
            c = pts.mean(0)
            dets.append(
                Detection(
                    object=self.names[o],
                    score=float(inl.size) if plain else float(g.agree),
                    inliers=int(inl.size) if plain else int(g.agree),
                    bbox=(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
                    centroid=(float(c[0]), float(c[1])),
                    matches=int(ev["votes"]),
                    log_nfa=(None if lnfa is None else float(lnfa)) if plain else float(g.log_nfa),
                    guided_log_nfa=None if g is None else float(g.log_nfa),
                    colour_llr=llr,
                )
            )
        dets.sort(key=lambda d: (d.colour_llr is None, -(d.colour_llr or 0.0), -d.score, -d.matches, d.object))
        return Recognition(best=dets[0].object if dets else None, detections=dets, n_keypoints=n)

    def _combined(self, evs: list[dict], fxy: np.ndarray, shape: tuple[int, int], image: np.ndarray,
                  colour_img: np.ndarray | None, image_map: tuple[float, float, float],
                  size_px: tuple[float, float] | None, n_keypoints: int) -> Recognition:
        """The exemplar channel and the combined decision (see the class docstring)."""
        from wsrn.vision import _exemplar as ex

        h, w = shape
        u, mx0, my0 = (float(v) for v in image_map)
        k = len(self.clouds)
        if min(image.shape[:2]) < ex.TEMPLATE_CELLS * ex.CELL:
            return Recognition(best=None, detections=[], n_keypoints=n_keypoints)
        z, wbox, _ = ex.detect(image, self._bank, ex.frame_scales(image.shape, size_px), k)
        if not np.isfinite(z).any():
            return Recognition(best=None, detections=[], n_keypoints=n_keypoints)
        col = np.full(k, np.nan)
        fc = None if colour_img is None else FrameColour(colour_img)
        if fc is not None:
            for o in range(k):
                if self.colour_models[o] is not None and np.isfinite(z[o]):
                    v = fc.intersection(self.colour_models[o], tuple(wbox[o]))
                    col[o] = np.nan if v is None else v
        inl = np.zeros(k)
        by_obj = {ev["object"]: ev for ev in evs}
        for o, ev in by_obj.items():
            inl[o] = ev["inliers"].size
        e = ex.evidence(np.where(np.isfinite(z), z, -1e9), col, inl)
        evidence = tuple(float(v) if np.isfinite(zv) else -math.inf for v, zv in zip(e, z))
        o, margin = ex.posterior_margin(e)
        if margin < self.exemplar_threshold:
            return Recognition(best=None, detections=[], n_keypoints=n_keypoints, evidence=evidence)
        ev = by_obj.get(o)
        box = None
        lnfa = None
        bx = wbox[o]
        window = (bx[0] / u + mx0, bx[1] / u + my0, bx[2] / u + mx0, bx[3] / u + my0)  # in frame pixels
        if ev is not None and ev["m"] is not None and ev["inliers"].size >= COLOUR_MIN_INLIERS:
            # the fit's pose where it is a keypoint detection itself or lies in the window
            pts = fxy[ev["inliers"]]
            c = pts.mean(0)
            significant = ev["inliers"].size >= self.min_inliers and not (
                self.max_log_nfa is not None and ev["log_nfa"] is not None and ev["log_nfa"] > self.max_log_nfa)
            if significant or (window[0] <= c[0] <= window[2] and window[1] <= c[1] <= window[3]):
                box = self._fit_box(o, ev["m"], ev["view"], pts)
                lnfa = ev["log_nfa"]
        if box is None:
            box = window
            c = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
        lo = np.clip(np.asarray(box[:2], dtype=np.float64), 0.0, [w, h])
        hi = np.clip(np.asarray(box[2:], dtype=np.float64), 0.0, [w, h])
        # the reported colour LLR of the template's window (of the detected object only)
        llr = None if fc is None or self.colour_models[o] is None else fc.llr(o, self.colour_models[o], tuple(wbox[o]))
        det = Detection(object=self.names[o], score=float(margin), inliers=int(inl[o]),
                        bbox=(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
                        centroid=(float(c[0]), float(c[1])), matches=int(ev["votes"]) if ev else 0,
                        log_nfa=None if lnfa is None else float(lnfa),
                        colour_llr=llr, exemplar_z=float(z[o]))
        return Recognition(best=det.object, detections=[det], n_keypoints=n_keypoints, evidence=evidence)


def _gray(image: np.ndarray) -> np.ndarray:
    """A frame as the contiguous uint8 gray image the guided descriptors are computed in."""
    from wsrn.vision._features import _to_gray_u8

    return _to_gray_u8(np.asarray(image))


def _frame_features(records: list[dict]) -> dict:
    """The frame extraction the clouds' build records ask for (the lowest contrast threshold)."""
    thr = []
    for r in records:
        ff = r.get("frame_features")
        if isinstance(ff, dict) and isinstance(ff.get("contrast_threshold"), (int, float)):
            thr.append(float(ff["contrast_threshold"]))
    return {"contrast_threshold": min(thr)} if thr else {}


# --------------------------------------------------------------------------- batch / CLI


def _read_image(path: str | Path) -> np.ndarray:
    """An image file, its header's size checked before decoding (:func:`~wsrn.vision._image_io.read_image`)."""
    from wsrn.errors import WsrnError
    from wsrn.vision._image_io import read_image

    try:
        return read_image(path)
    except VisionError:
        raise
    except WsrnError as exc:
        raise VisionError(str(exc)) from None


def recognize_images(
    paths: Sequence[str | Path],
    clouds: Sequence[DescriptorCloud | str | Path],
    roi: tuple[float, float, float, float] | None = None,
    upsample: float | None = None,
    expected_size_px: float | None = None,
    **params: object,
) -> dict:
    """Recognise objects in image files (what ``wsrn recognize --json`` prints).

    The clouds are loaded and indexed once for all images.

    Parameters
    ----------
    paths : sequence of path-like
        Image files, in output order.
    clouds : sequence of DescriptorCloud or path-like
        The clouds, or ``.cloud`` files to load.
    roi, upsample, expected_size_px
        Passed to :meth:`Recognizer.recognize` for every image (a region, its upsampling, or
        the object's expected size in pixels).
    **params
        Passed to :class:`Recognizer` (``ratio``, ``min_inliers``, ``method``, ``index``,
        ``feature_params``); what is not given comes from the clouds' build records.

    Returns
    -------
    dict
        ``{"results": [{"image": PATH, "best": NAME or None, "detections": [{"object",
        "score", "inliers", "bbox": [x0, y0, x1, y1], "log_nfa", "colour_llr"}, ...],
        "evidence": …, "candidate": …}, ...]}``, one result per image
        (:meth:`Recognizer.result_json`).

    Raises
    ------
    VisionError
        An unreadable image, or bad parameters.
    CloudError
        An invalid cloud file.
    """
    loaded = [c if isinstance(c, DescriptorCloud) else DescriptorCloud.load(c) for c in clouds]
    rec = Recognizer(loaded, **params)  # type: ignore[arg-type]
    results = []
    for p in paths:
        r = rec.recognize(_read_image(p), roi=roi, upsample=upsample, expected_size_px=expected_size_px)
        results.append({"image": str(p), **rec.result_json(r)})
    return {"results": results}
