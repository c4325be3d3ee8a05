"""Several frames, not one: accumulate recognition evidence over the frames of one scene.

The robot sees its target in a sequence of frames; one decision per *sequence* uses them
all. Two decisions, chosen by the clouds:

* **Combined** (clouds with exemplar templates, the default build): each frame's combined
  evidence (:attr:`~wsrn.vision.Recognition.evidence`) becomes per-object log-odds
  (:func:`frame_log_odds`); a sequence scores each object by the sum of its two best frames'
  log-odds (or, ``statistic="buckets"``, by a table over log-odds buckets that play the part
  of the inlier counts below); thresholds calibrated per sequence length
  (:class:`CombinedEvidenceModel`, :func:`fit_combined_model`, :data:`DEFAULT_COMBINED_MODEL`).
* **Keypoints** (clouds without templates): a single frame of a small, blurred, partly
  hidden object often gives the true object only two or three geometric inliers, no more
  than a wrong cloud collects by chance in clutter. The pipeline:

1. **Per frame**, :class:`~wsrn.vision.Recognizer` (with a low ``min_inliers``, the
   model's floor, so that weak detections are seen) gives each object an inlier count
   (0 when it was not detected) and, where detected, a centroid.
2. **Per-frame evidence** of object ``o``: the log-likelihood ratio of its inlier count,
   ``log P(n | o in the frame) / P(n | o absent)``, read from an :class:`EvidenceModel`
   (a table over inlier buckets, fitted by :func:`fit_evidence_model` on labelled frames:
   counts of the true object on frames that show it, and of every other cloud on every
   frame). A frame where the object is not detected gives negative evidence.
3. **Sharpness weights.** Each frame's sharpness (:func:`frame_sharpness`, Laplacian energy
   over gradient energy after a 1 px smoothing, independent of contrast) relative to the
   sharpest frame of the sequence is its weight ``w`` (:func:`sharpness_weights`; frames
   below ``min_relative_sharpness`` are not used). ``w`` scales the probability that the
   frame shows the object at all (on the COIL robot frames detection is about twice as
   likely in the sharpest frames as in those at half their sharpness), so a blurred frame's
   miss costs less and its detection counts a little less
   (:meth:`EvidenceModel.frame_evidence`); scaling the log-ratios themselves by ``w``
   was measured worse (a detection in a blurred frame is nearly as reliable).
4. **Pose consistency.** The frames are of one scene and the object moves little between
   them: detections of ``o`` whose centroids lie within ``pose_radius_fraction`` of the
   frame's shorter side of each other earn ``pose_llr`` per extra member of the largest
   such cluster (weighted). Detections at random places (chance matches, or frames that do
   not share a viewpoint) earn nothing and lose nothing.
5. **Look-alikes.** In one scene the clutter does not change: a patch that resembles a cloud
   gives it two or three inliers in frame after frame, at the same place, and an evidence
   sum that assumes independent frames would grow without bound. The null hypothesis is
   therefore a mixture: chance matches (``1 - q``) or a look-alike that stays in the scene
   (prior ``q``, per-frame table ``confuser_llr``, as consistent in pose as the object).
   Against it the evidence is ``S - log((1 - q) + q * exp(S_c))``, ``S`` the sum of steps
   2-4 and ``S_c`` the same sum under the look-alike table: repeated weak detections
   saturate near ``log(1/q)``; only counts a look-alike rarely reaches carry it further.
6. **Decision.** The best object is the one with the largest evidence ``E_o`` if it reaches
   the threshold ``log(M / alpha)`` for ``M`` clouds and a stated false-alarm rate
   ``alpha``. Why this threshold: if the model's likelihood ratios are right and the frames
   independent given the hypothesis, ``exp(E_o)`` of an absent object is a non-negative
   martingale of mean 1, so by Ville's inequality ``P(E_o ever reaches log(1/a)) <= a``
   whatever the number of frames; a union bound over the ``M`` clouds gives ``alpha``. The
   frames of one scene are not independent and the tables are estimates, so the rate is
   checked on held-out sequences of unknown objects (``bench.sequence``,
   docs/BENCHMARKS.md), not taken on trust.

:data:`DEFAULT_MODEL` was fitted on the COIL robot case of ``bench.sequence`` (calibration
split only). Everything here is plain functions over numpy arrays plus one small class.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from wsrn.vision._cloud import DescriptorCloud
from wsrn.vision._exemplar import UNKNOWN_EVIDENCE
from wsrn.vision._features import VisionError
from wsrn.vision._recognition import Recognition, Recognizer

__all__ = [
    "DEFAULT_COMBINED_MODEL",
    "STATISTICS",
    "DEFAULT_FALSE_ALARM",
    "DEFAULT_MODEL",
    "CombinedEvidenceModel",
    "EvidenceModel",
    "SequenceDecision",
    "SequenceRecognizer",
    "accumulate_evidence",
    "calibrate_threshold",
    "detection_arrays",
    "fit_combined_model",
    "fit_evidence_model",
    "load_evidence_model",
    "frame_sharpness",
    "recognize_sequence",
    "sharpness_weights",
    "threshold_for",
]

#: Stated false-alarm rate of a sequence decision unless told otherwise.
DEFAULT_FALSE_ALARM = 0.02
#: Frames less sharp than this fraction of the sequence's sharpest are not used.
MIN_RELATIVE_SHARPNESS = 0.25
#: :func:`frame_sharpness`: Gaussian smoothing (s.d., pixels) before measuring.
SHARPNESS_PRESMOOTH_PX = 1.0


@dataclass(frozen=True)
class EvidenceModel:
    """Log-likelihood ratios of a cloud's inlier count in one frame, and the pose bonus.

    Attributes
    ----------
    min_inliers : int
        The recognizer's ``min_inliers`` the model was fitted with (an object with fewer
        inliers is "not detected").
    llr : tuple of float
        ``llr[0]``: not detected; ``llr[i]`` for ``i >= 1``: ``min_inliers + i - 1``
        inliers; the last entry also covers every larger count. Non-decreasing.
    pose_llr : float
        Evidence per extra consistent detection (see the module docstring), nats.
    pose_radius_fraction : float
        Consistency radius over the frame's shorter side.
    confuser_llr : tuple of float, optional
        ``log P(n | a look-alike of the object stays in the scene) / P(n | absent)`` on the
        same buckets as ``llr`` (see the module docstring); ``None``: no look-alike component.
    confuser_prior : float
        Prior probability ``q`` of such a look-alike in a sequence that lacks the object.
    absent_detect : float
        ``P(detected | absent)`` per frame and cloud; with ``llr[0]`` it gives the detection
        probabilities under the other hypotheses, which the frame weights scale
        (:meth:`frame_evidence`).
    feature_params : dict
        Frame feature parameters the model was fitted with (the recognizer must use them).
    note : str
        Where the model comes from.
    """

    min_inliers: int
    llr: tuple[float, ...]
    pose_llr: float = 1.0
    pose_radius_fraction: float = 0.15
    confuser_llr: tuple[float, ...] | None = None
    confuser_prior: float = 0.0
    absent_detect: float = 0.0
    feature_params: dict = field(default_factory=dict)
    note: str = ""

    def __post_init__(self) -> None:
        if int(self.min_inliers) < 2:
            raise VisionError(f"evidence model: min_inliers must be >= 2, got {self.min_inliers!r}")
        llr = tuple(float(v) for v in self.llr)
        if len(llr) < 2 or not all(math.isfinite(v) for v in llr):
            raise VisionError(f"evidence model: llr needs at least 2 finite values, got {self.llr!r}")
        if any(b < a - 1e-9 for a, b in zip(llr, llr[1:])):
            raise VisionError("evidence model: llr must be non-decreasing in the inlier count")
        if not (math.isfinite(self.pose_llr) and self.pose_llr >= 0):
            raise VisionError(f"evidence model: pose_llr must be >= 0, got {self.pose_llr!r}")
        if not 0 < float(self.pose_radius_fraction) <= 1:
            raise VisionError(
                f"evidence model: pose_radius_fraction must be in (0, 1], got {self.pose_radius_fraction!r}")
        if self.confuser_llr is not None:
            cl = tuple(float(v) for v in self.confuser_llr)
            if len(cl) != len(llr) or not all(math.isfinite(v) for v in cl):
                raise VisionError(f"evidence model: confuser_llr needs {len(llr)} finite values, got "
                                  f"{self.confuser_llr!r}")
            object.__setattr__(self, "confuser_llr", cl)
        if not 0.0 <= float(self.confuser_prior) < 1.0:
            raise VisionError(f"evidence model: confuser_prior must be in [0, 1), got {self.confuser_prior!r}")
        if not 0.0 <= float(self.absent_detect) < 1.0:
            raise VisionError(f"evidence model: absent_detect must be in [0, 1), got {self.absent_detect!r}")
        for name, table in (("llr", llr), ("confuser_llr", self.confuser_llr)):
            # (1 - absent_detect) * exp(table[0]) > 1, without exp's overflow on a huge table[0]
            if table is not None and table[0] > math.log((1.0 + 1e-9) / (1.0 - self.absent_detect)):
                raise VisionError(f"evidence model: {name}[0] implies a detection probability below 0")
        if self.confuser_prior > 0 and self.confuser_llr is None:
            raise VisionError("evidence model: confuser_prior > 0 needs confuser_llr")
        object.__setattr__(self, "llr", llr)
        object.__setattr__(self, "feature_params", dict(self.feature_params))

    def _bucket(self, inliers: np.ndarray) -> np.ndarray:
        n = np.asarray(inliers, dtype=np.int64)
        return np.where(n < self.min_inliers, 0, np.minimum(n - self.min_inliers + 1, len(self.llr) - 1))

    def frame_llr(self, inliers: np.ndarray) -> np.ndarray:
        """Per-frame evidence of inlier counts (any shape; counts below ``min_inliers``: not detected)."""
        return np.asarray(self.llr, dtype=np.float64)[self._bucket(inliers)]

    def frame_evidence(self, inliers: np.ndarray, weights: np.ndarray, lookalike: bool = False) -> np.ndarray:
        """Per-frame log-likelihood ratios ``(K, M)`` of frames of detectability ``weights`` ``(K,)``.

        A frame of weight ``w`` (relative sharpness) is taken to give the object (or the
        look-alike, ``lookalike=True``) a detection ``w`` times as often as a frame of weight 1,
        with the same inlier distribution once detected; chance detections do not depend on
        ``w``. So a detection scores ``llr[n] + log(w)`` and a miss ``log(1 - p1 w) - log(1 -
        p0)`` (``p1``, ``p0``: detection probabilities under the hypothesis and when absent):
        a blurred frame's miss costs less and its detection counts a little less. Each
        frame's ratio still has mean 1 under "absent" (what the threshold relies on).
        Weights below :data:`MIN_RELATIVE_SHARPNESS` count as that; a weight 0 frame gives 0.
        """
        table = self.confuser_llr if lookalike else self.llr
        n = np.asarray(inliers, dtype=np.int64)
        w = np.asarray(weights, dtype=np.float64).reshape(-1, *([1] * (n.ndim - 1)))
        if table is None:
            return np.zeros(n.shape)
        b = self._bucket(n)
        t = np.asarray(table, dtype=np.float64)
        wc = np.clip(w, MIN_RELATIVE_SHARPNESS, 1.0)
        p0 = float(self.absent_detect)
        p1 = min(1.0, max(0.0, 1.0 - (1.0 - p0) * math.exp(t[0])))
        hit = t[b] + np.log(wc)
        miss = np.log1p(-np.minimum(p1 * wc, 1 - 1e-12)) - math.log1p(-p0)
        return np.where(w > 0, np.where(b > 0, hit, miss), 0.0)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["llr"] = list(self.llr)
        d["confuser_llr"] = None if self.confuser_llr is None else list(self.confuser_llr)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> EvidenceModel:
        try:
            return cls(min_inliers=int(d["min_inliers"]), llr=tuple(d["llr"]), pose_llr=float(d.get("pose_llr", 1.0)),
                       pose_radius_fraction=float(d.get("pose_radius_fraction", 0.15)),
                       confuser_llr=None if d.get("confuser_llr") is None else tuple(d["confuser_llr"]),
                       confuser_prior=float(d.get("confuser_prior", 0.0)),
                       absent_detect=float(d.get("absent_detect", 0.0)),
                       feature_params=dict(d.get("feature_params", {})), note=str(d.get("note", "")))
        except (KeyError, TypeError, ValueError, OverflowError) as e:  # OverflowError: 1e400-like integers
            raise VisionError(f"evidence model: bad field ({e})") from None

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> EvidenceModel:
        return cls.from_dict(_read_model(path))


#: Fitted by ``python -m bench.sequence`` on its calibration split (COIL robot case: 10 clouds,
#: 20 per view, clutter selection, ``virtual_blur_px=6``; frames 320x240, contrast threshold
#: 0.02; "present": the known objects' frames; "absent": the other clouds on them and every
#: cloud on sequences of objects 45-55; look-alikes: those sequences' pairs detected twice).
DEFAULT_MODEL = EvidenceModel(
    min_inliers=2,
    llr=(-0.2797, 2.0033, 4.3486, 5.954, 6.4167, 6.4167),
    pose_llr=1.0,
    pose_radius_fraction=0.15,
    confuser_llr=(-0.2515, 2.8187, 3.369, 3.0727, 4.1713, 4.1713),
    confuser_prior=0.0179,
    absent_detect=0.01286,
    feature_params={"contrast_threshold": 0.02},
    note="bench.sequence calibration split, COIL robot case",
)


def fit_evidence_model(
    present: np.ndarray,
    absent: np.ndarray,
    confuser: np.ndarray | None = None,
    confuser_prior: float = 0.0,
    min_inliers: int = 2,
    max_inliers: int = 6,
    prior: float = 0.5,
    pose_llr: float = 1.0,
    pose_radius_fraction: float = 0.15,
    feature_params: dict | None = None,
    note: str = "",
) -> EvidenceModel:
    """Fit the per-frame log-likelihood ratios from labelled inlier counts.

    Parameters
    ----------
    present : numpy.ndarray
        Inlier counts of the true object's cloud on frames that show it (0 when not detected).
    absent : numpy.ndarray
        Inlier counts of clouds whose object is not in the frame (unknown objects' frames,
        and the other clouds on known objects' frames).
    confuser : numpy.ndarray, optional
        Inlier counts, over all frames, of clouds that something in the scene resembles:
        in sequences without the object, the (sequence, cloud) pairs detected in two frames
        or more.
    confuser_prior : float
        The fraction of (sequence without the object, cloud) pairs that are such look-alikes.
    min_inliers, max_inliers : int
        Buckets: not detected, ``min_inliers``, …, ``max_inliers`` or more.
    prior : float
        Pseudo-count added to every bucket of both histograms (a count never seen absent
        gets a finite, conservative ratio).
    pose_llr, pose_radius_fraction, feature_params, note
        Stored in the model.

    Returns
    -------
    EvidenceModel
        Buckets whose ratio would fall below the previous one's are pooled with it, so the
        evidence never decreases with the inlier count.
    """
    present = np.asarray(present, dtype=np.int64).ravel()
    absent = np.asarray(absent, dtype=np.int64).ravel()
    if present.size == 0 or absent.size == 0:
        raise VisionError("fit_evidence_model needs present and absent counts")
    if not max_inliers >= min_inliers >= 2:
        raise VisionError(f"need 2 <= min_inliers <= max_inliers, got {min_inliers}, {max_inliers}")
    if prior <= 0:
        raise VisionError(f"prior must be > 0, got {prior!r}")
    nb = max_inliers - min_inliers + 2

    def hist(n: np.ndarray) -> np.ndarray:
        b = np.where(n < min_inliers, 0, np.minimum(n - min_inliers + 1, nb - 1))
        return np.bincount(b, minlength=nb).astype(np.float64) + prior

    h1, h0 = hist(present), hist(absent)
    t1, t0 = h1.sum(), h0.sum()
    # pool adjacent violators: merged buckets share one ratio
    blocks = [[i] for i in range(nb)]
    merged = True
    while merged:
        merged = False
        r = [math.log(h1[b].sum() / t1) - math.log(h0[b].sum() / t0) for b in blocks]
        for k in range(1, len(blocks)):
            if r[k] < r[k - 1]:
                blocks[k - 1] += blocks.pop(k)
                merged = True
                break
    llr = np.zeros(nb)
    for b in blocks:
        llr[b] = math.log(h1[b].sum() / t1) - math.log(h0[b].sum() / t0)
    c_llr = None
    if confuser is not None and np.asarray(confuser).size:
        hc = hist(np.asarray(confuser, dtype=np.int64).ravel())
        c_llr = tuple(float(round(v, 4)) for v in np.log(hc / hc.sum()) - np.log(h0 / t0))
    elif confuser_prior > 0:
        raise VisionError("confuser_prior > 0 needs confuser counts")
    return EvidenceModel(min_inliers=min_inliers, llr=tuple(float(round(v, 4)) for v in llr), pose_llr=pose_llr,
                         pose_radius_fraction=pose_radius_fraction, confuser_llr=c_llr,
                         confuser_prior=float(confuser_prior), absent_detect=float(round(1 - h0[0] / t0, 6)),
                         feature_params=dict(feature_params or {}), note=note)


def threshold_for(n_objects: int, false_alarm: float) -> float:
    """Decision threshold ``log(n_objects / false_alarm)`` (nats; see the module docstring)."""
    if int(n_objects) < 1:
        raise VisionError(f"n_objects must be >= 1, got {n_objects!r}")
    if not 0.0 < float(false_alarm) < 1.0:
        raise VisionError(f"false_alarm must be in (0, 1), got {false_alarm!r}")
    return math.log(int(n_objects) / float(false_alarm))


def calibrate_threshold(null_scores: Sequence[float] | np.ndarray, false_alarm: float) -> float:
    """Empirical threshold from the decision scores of sequences that show none of the objects.

    The conformal rule: with ``n`` null scores, the threshold is the ``ceil((1 - alpha)(n +
    1))``-th smallest, so that a new null sequence exchangeable with them scores at or above
    it with probability at most ``alpha`` (the guarantee is on average over calibration sets;
    a small set gives a noisy threshold). The scores must come from sequences of the same
    length, clouds and set-up as the ones it is used for (``bench.sequence`` calibrates one per
    sequence length). Usually tighter than :func:`threshold_for`, which holds for any length
    but assumes the model's ratios are right.

    Raises
    ------
    VisionError
        Fewer than ``ceil(1 / alpha) - 1`` scores (no order statistic gives ``alpha``), or bad values.
    """
    s = np.sort(np.asarray(null_scores, dtype=np.float64).ravel())
    if not 0.0 < float(false_alarm) < 1.0:
        raise VisionError(f"false_alarm must be in (0, 1), got {false_alarm!r}")
    if not np.all(np.isfinite(s)):
        raise VisionError("null scores must be finite")
    r = int(math.ceil((1.0 - float(false_alarm)) * (s.size + 1)))
    if r > s.size:
        raise VisionError(f"{s.size} null scores cannot calibrate a false-alarm rate of {false_alarm}: "
                          f"need at least {int(math.ceil(1 / float(false_alarm))) - 1}")
    # strictly above the r-th smallest would be exact for ties; the decision is score >= threshold
    return float(np.nextafter(s[r - 1], np.inf))


# --------------------------------------------------------------------------- combined channel

#: :class:`CombinedEvidenceModel`: edges (nats) of the per-frame log-odds buckets; below the
#: first, the object is "not detected" in the frame.
LOG_ODDS_EDGES = (1.0, 2.0, 3.0, 4.0, 6.0)
#: :class:`CombinedEvidenceModel`'s statistics: ``"top2"``, the sum of each object's two best
#: per-frame log-odds (the default: ``bench.sequence``), or ``"buckets"``, the bucket table.
STATISTICS = ("top2", "buckets")


def frame_log_odds(evidence: np.ndarray, unknown: float = -math.inf) -> np.ndarray:
    """Per frame and object, the log-odds of the object against the other known objects and
    an unknown one (softmax over objects, as the single-frame decision,
    :func:`~wsrn.vision._exemplar.posterior_margin`) from the frames' combined evidence.

    Parameters
    ----------
    evidence : numpy.ndarray
        ``(K, M)`` per frame and object (:attr:`~wsrn.vision.Recognition.evidence`, M ≥ 2); a
        row of NaN: the channel did not run on that frame (its row stays NaN); ``-inf``: an
        object without a template score in that frame (it counts as the frame's least likely
        object).
    unknown : float, optional
        An unknown object's evidence ``u`` (the single-frame decision's is
        :data:`~wsrn.vision._exemplar.UNKNOWN_EVIDENCE`); default ``-inf``: the known objects
        alone.

    Returns
    -------
    numpy.ndarray
        ``(K, M)``: ``e_o − log(Σ_{p ≠ o} exp(e_p) + exp(u))``.
    """
    e = np.asarray(evidence, dtype=np.float64)
    if e.ndim != 2 or e.shape[1] < 2:
        raise VisionError(f"evidence must be (K, M) with M >= 2, got shape {e.shape}")
    if np.isposinf(e).any():
        raise VisionError("evidence must not be +inf")
    out = np.full(e.shape, np.nan)
    rows = ~np.isnan(e).all(1)
    if not rows.any():
        return out
    er = e[rows]
    fin = np.isfinite(er)
    low = np.where(fin, er, np.inf).min(1, keepdims=True)
    er = np.where(fin, er, np.where(np.isfinite(low), low, 0.0))
    m = er.shape[1]
    u = float(unknown)
    others = np.stack([np.logaddexp(np.logaddexp.reduce(np.delete(er, o, axis=1), axis=1), u)
                       for o in range(m)], axis=1)
    out[rows] = er - others
    return out


def _bucket_counts(log_odds: np.ndarray, edges: Sequence[float]) -> np.ndarray:
    """:meth:`CombinedEvidenceModel.counts` for bucket ``edges``."""
    lo = np.asarray(log_odds, dtype=np.float64)
    b = np.searchsorted(np.asarray(edges, dtype=np.float64), np.nan_to_num(lo, nan=-np.inf), side="right")
    return np.where(b == 0, 0, b + 1).astype(np.int64)


@dataclass(frozen=True)
class CombinedEvidenceModel:
    """The sequence decision over the combined (exemplar channel) evidence.

    With clouds that carry exemplar templates each frame's :class:`~wsrn.vision.Recognition`
    has an ``evidence`` vector, one value per known object, that the single-frame decision
    turns into the log-odds of its best object against the others. Over a sequence, each
    frame's log-odds of each object (:func:`frame_log_odds`) are quantised at ``edges``
    (below the first edge: not detected in that frame; then one bucket per interval) and the
    buckets play the part the inlier counts play in :class:`EvidenceModel`: the per-frame
    likelihood ratios ``evidence.llr`` (fitted on labelled frames), the sharpness weights
    and the look-alike mixture of the module docstring, summed over the frames
    (:func:`accumulate_evidence`, without the pose bonus). A sum of log-odds or their mean
    was measured worse (``bench.sequence``): one frame that shows the object well is worth
    more than many frames that show it badly can take away, and the frames of one scene
    repeat their look-alikes.

    No independence holds between the frames of one scene, so the thresholds are
    calibrated, not derived: for each stated false-alarm rate and sequence length, the
    conformal quantile (:func:`calibrate_threshold`) of the scores of sequences that show
    none of the objects (:func:`fit_combined_model`).

    Attributes
    ----------
    evidence : EvidenceModel
        The per-frame table over the buckets (``min_inliers`` 2: bucket ``b`` of
        :meth:`counts` is the "count" ``b + 1``, 0 not detected).
    edges : tuple of float
        Bucket edges (nats), increasing.
    frames : tuple of int
        Sequence lengths the thresholds were calibrated for, increasing.
    false_alarms : tuple of float
        Stated false-alarm rates, increasing.
    thresholds : tuple of tuple of float
        ``thresholds[i][j]``: the score a sequence of ``frames[j]`` used frames must reach
        at a false-alarm rate ``false_alarms[i]``; non-increasing in ``i``.
    note : str
        Where the model comes from.
    unknown : float
        The unknown object's evidence in the frames' log-odds (:func:`frame_log_odds`), as
        the model was fitted: :func:`fit_combined_model`'s default is the single-frame
        decision's :data:`~wsrn.vision._exemplar.UNKNOWN_EVIDENCE`; ``-inf`` (a model saved
        without it): the known objects alone.
    statistic : str
        A sequence's score of each object (:meth:`scores`): ``"buckets"`` (a model saved
        without it), the bucket table summed over the frames with their sharpness weights
        and the look-alike mixture; ``"top2"``, the sum of the object's two highest
        per-frame log-odds over the frames used (the one frame's where one is used): one
        frame that shows the object well and one that confirms it, whatever the others
        show. The thresholds are calibrated for the model's statistic.
    """

    evidence: EvidenceModel
    edges: tuple[float, ...]
    frames: tuple[int, ...]
    false_alarms: tuple[float, ...]
    thresholds: tuple[tuple[float, ...], ...]
    note: str = ""
    unknown: float = -math.inf
    statistic: str = "buckets"

    def __post_init__(self) -> None:
        if not isinstance(self.evidence, EvidenceModel):
            raise VisionError("combined evidence model: evidence must be an EvidenceModel")
        try:
            ed = tuple(float(v) for v in self.edges)
            fr = tuple(int(k) for k in self.frames)
            fa = tuple(float(a) for a in self.false_alarms)
            th = tuple(tuple(float(v) for v in row) for row in self.thresholds)
        except (TypeError, ValueError, OverflowError) as e:
            raise VisionError(f"combined evidence model: bad field ({e})") from None
        if not ed or not all(math.isfinite(v) for v in ed) or any(b <= a for a, b in zip(ed, ed[1:])):
            raise VisionError(f"combined evidence model: edges must be increasing finite values, got {self.edges!r}")
        if self.evidence.min_inliers != 2 or len(self.evidence.llr) != len(ed) + 1:
            raise VisionError(f"combined evidence model: the table needs min_inliers 2 and {len(ed) + 1} values "
                              f"(one per bucket of {len(ed)} edges, and not detected)")
        if not fr or any(k < 1 for k in fr) or any(b <= a for a, b in zip(fr, fr[1:])):
            raise VisionError(f"combined evidence model: frames must be increasing integers >= 1, got {self.frames!r}")
        if not fa or not all(0.0 < a < 1.0 for a in fa) or any(b <= a for a, b in zip(fa, fa[1:])):
            raise VisionError("combined evidence model: false_alarms must be increasing rates in (0, 1), got "
                              f"{self.false_alarms!r}")
        if len(th) != len(fa) or any(len(row) != len(fr) for row in th):
            raise VisionError(f"combined evidence model: thresholds must be {len(fa)} rows of {len(fr)} values")
        if not all(math.isfinite(v) for row in th for v in row):
            raise VisionError("combined evidence model: thresholds must be finite")
        if any(b[j] > a[j] + 1e-9 for a, b in zip(th, th[1:]) for j in range(len(fr))):
            raise VisionError("combined evidence model: thresholds must not increase with the false-alarm rate")
        try:
            u = float(self.unknown)
        except (TypeError, ValueError):
            raise VisionError(f"combined evidence model: unknown must be a number, got {self.unknown!r}") from None
        if math.isnan(u) or u == math.inf:
            raise VisionError(f"combined evidence model: unknown must be finite or -inf, got {self.unknown!r}")
        object.__setattr__(self, "unknown", u)
        if self.statistic not in STATISTICS:
            raise VisionError(f"combined evidence model: statistic must be one of {STATISTICS}, got {self.statistic!r}")
        object.__setattr__(self, "edges", ed)
        object.__setattr__(self, "frames", fr)
        object.__setattr__(self, "false_alarms", fa)
        object.__setattr__(self, "thresholds", th)

    def counts(self, log_odds: np.ndarray) -> np.ndarray:
        """The buckets of per-frame log-odds as the table's pseudo-counts (0: below the
        first edge or NaN; ``b + 1`` for the ``b``-th bucket, b ≥ 1)."""
        return _bucket_counts(log_odds, self.edges)

    def scores(self, evidence: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, int]:
        """``((M,) accumulated evidence, frames used)`` of a sequence's ``(K, M)`` evidence
        and ``(K,)`` weights; frames without evidence get weight 0."""
        lo = frame_log_odds(evidence, self.unknown)
        w = np.asarray(weights, dtype=np.float64).ravel()
        if w.shape != (lo.shape[0],):
            raise VisionError(f"weights must be ({lo.shape[0]},), got {w.shape}")
        w = np.where(np.isnan(lo).all(1), 0.0, w)
        used = int(np.count_nonzero(w))
        if self.statistic == "top2":
            if not used:
                return np.zeros(lo.shape[1]), 0
            best = np.sort(lo[w > 0], axis=0)[-2:]
            return best.sum(axis=0), used
        return accumulate_evidence(self.counts(lo), w, self.evidence), used

    def threshold(self, n_frames: int, false_alarm: float) -> float:
        """The threshold for ``n_frames`` used frames at ``false_alarm``.

        Linear in ``log K`` between the calibrated lengths (the first / last length's value
        outside them) and in ``log alpha`` between the calibrated rates.

        Raises
        ------
        VisionError
            ``n_frames < 1``, or a rate outside the calibrated ones (calibrate your own with
            :func:`fit_combined_model`, or pass ``threshold=`` to the recognizer).
        """
        if int(n_frames) < 1:
            raise VisionError(f"n_frames must be >= 1, got {n_frames!r}")
        a = float(false_alarm)
        lo, hi = self.false_alarms[0], self.false_alarms[-1]
        if not lo - 1e-12 <= a <= hi + 1e-12:
            raise VisionError(f"the combined evidence model is calibrated for false-alarm rates {lo:g} to {hi:g}, "
                              f"not {a:g}: calibrate one for it (fit_combined_model) or give a threshold")
        lk = np.log(np.asarray(self.frames, dtype=np.float64))
        per_rate = [float(np.interp(math.log(int(n_frames)), lk, row)) for row in self.thresholds]
        return float(np.interp(math.log(min(max(a, lo), hi)), np.log(np.asarray(self.false_alarms)), per_rate))

    def to_dict(self) -> dict:
        return {"kind": "combined", "evidence": self.evidence.to_dict(), "edges": list(self.edges),
                "frames": list(self.frames), "false_alarms": list(self.false_alarms),
                "thresholds": [list(r) for r in self.thresholds], "note": self.note,
                "unknown": None if self.unknown == -math.inf else self.unknown, "statistic": self.statistic}

    @classmethod
    def from_dict(cls, d: dict) -> CombinedEvidenceModel:
        try:
            ev = d["evidence"]
            if not isinstance(ev, dict):
                raise TypeError("evidence must be an object")
            return cls(evidence=EvidenceModel.from_dict(ev), edges=tuple(d["edges"]), frames=tuple(d["frames"]),
                       false_alarms=tuple(d["false_alarms"]), thresholds=tuple(tuple(r) for r in d["thresholds"]),
                       note=str(d.get("note", "")),
                       unknown=-math.inf if d.get("unknown") is None else d["unknown"],
                       statistic=str(d.get("statistic", "buckets")))
        except (KeyError, TypeError) as e:
            raise VisionError(f"combined evidence model: bad field ({e})") from None

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")


def _read_model(path: str | Path) -> dict:
    """The JSON object of a saved evidence model."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError, RecursionError) as e:  # ValueError: not UTF-8, not JSON, a 4300-digit int
        raise VisionError(f"{path}: cannot read the evidence model ({str(e).split(';')[0]})") from None
    if not isinstance(d, dict):
        raise VisionError(f"{path}: an evidence model is a JSON object")
    return d


def load_evidence_model(path: str | Path) -> EvidenceModel | CombinedEvidenceModel:
    """An evidence model saved by :meth:`EvidenceModel.save` or :meth:`CombinedEvidenceModel.save`."""
    d = _read_model(path)
    try:
        return CombinedEvidenceModel.from_dict(d) if d.get("kind") == "combined" else EvidenceModel.from_dict(d)
    except VisionError as e:
        raise VisionError(f"{path}: {e}") from None


def fit_combined_model(
    known: Sequence[tuple[np.ndarray, np.ndarray, int]],
    null: Sequence[tuple[np.ndarray, np.ndarray]],
    frames: Sequence[int] = (1, 3, 5, 10),
    false_alarms: Sequence[float] = (0.01, 0.02, 0.05, 0.1),
    edges: Sequence[float] = LOG_ODDS_EDGES,
    note: str = "",
    unknown: float = UNKNOWN_EVIDENCE,
    statistic: str = "top2",
) -> CombinedEvidenceModel:
    """Fit a :class:`CombinedEvidenceModel` on labelled sequences.

    Parameters
    ----------
    known : sequence of (evidence, sharpness, true)
        Sequences that show a known object: ``(K, M)`` combined evidence per frame (NaN rows:
        no channel), ``(K,)`` frame sharpness (:func:`frame_sharpness`), and the column of
        the object shown. "Present": its bucket in every frame; "absent": the other objects'.
    null : sequence of (evidence, sharpness)
        Sequences that show none of the objects: every bucket is "absent"; the (sequence,
        object) pairs detected in two frames or more are the look-alikes (their buckets the
        look-alike table, their share ``(n + 0.5) / (pairs + 1)`` its prior); their scores,
        on their first ``K`` frames, calibrate the thresholds per length ``K`` in ``frames``
        (each sequence needs at least ``max(frames)`` frames).
    frames, false_alarms
        Calibrated lengths and rates (each rate needs at least ``ceil(1/alpha) - 1`` null
        sequences).
    edges, note
        Stored in the model.
    unknown
        The unknown object's evidence in the frames' log-odds (:func:`frame_log_odds`),
        stored in the model; default the single-frame decision's
        (:data:`~wsrn.vision._exemplar.UNKNOWN_EVIDENCE`).
    statistic
        The sequence's score (:class:`CombinedEvidenceModel`), stored in the model; the
        thresholds are calibrated for it. The bucket table is fitted either way.

    Raises
    ------
    VisionError
        No sequences, too few null sequences for a rate, sequences shorter than the lengths.
    """
    if not known or not null:
        raise VisionError("fit_combined_model needs known and null sequences")
    frames = sorted(int(k) for k in frames)
    edges = tuple(float(v) for v in edges)
    present: list[int] = []
    absent: list[int] = []
    for e, _, true in known:
        c = _bucket_counts(frame_log_odds(e, unknown), edges)
        present.extend(c[:, int(true)].tolist())
        absent.extend(np.delete(c, int(true), axis=1).ravel().tolist())
    confuser: list[int] = []
    pairs = episodes = 0
    for e, sharp in null:
        if len(sharp) < frames[-1] or np.asarray(e).shape[0] < frames[-1]:
            raise VisionError(f"null sequences need at least {frames[-1]} frames")
        c = _bucket_counts(frame_log_odds(e, unknown), edges)
        absent.extend(c.ravel().tolist())
        for j in range(c.shape[1]):
            pairs += 1
            if int((c[:, j] > 0).sum()) >= 2:
                episodes += 1
                confuser.extend(c[:, j].tolist())
    q = (episodes + 0.5) / (pairs + 1)
    table = fit_evidence_model(np.array(present), np.array(absent),
                               confuser=np.array(confuser) if episodes else None,
                               confuser_prior=q if episodes else 0.0, min_inliers=2, max_inliers=len(edges) + 1,
                               note="per-frame log-odds buckets")
    rates = sorted(float(x) for x in false_alarms)
    probe = CombinedEvidenceModel(evidence=table, edges=edges, frames=(1,), false_alarms=(0.5,), thresholds=((0.0,),),
                                  unknown=unknown, statistic=statistic)
    null_scores = {}  # per length, each null sequence's best score (as SequenceRecognizer.decide scores it)
    for k in frames:
        null_scores[k] = []
        for e, s in null:
            ev, used = probe.scores(np.asarray(e)[:k], sharpness_weights(np.asarray(s)[:k]))
            null_scores[k].append(float(ev.max()) if used else -1e9)  # no frame used: never named
    th = np.minimum.accumulate(np.asarray([[calibrate_threshold(null_scores[k], a) for k in frames] for a in rates]),
                               axis=0)
    return CombinedEvidenceModel(evidence=table, edges=edges, frames=tuple(frames), false_alarms=tuple(rates),
                                 thresholds=tuple(tuple(math.ceil(v * 1e4) / 1e4 for v in r) for r in th), note=note,
                                 unknown=unknown, statistic=statistic)


#: Fitted by ``python -m bench.sequence`` on its calibration split (``fit_combined_model``: the
#: COIL robot case of ``bench.vision_robot`` with the library's default clouds of the 10 known
#: objects; known objects' sequences at views the test does not use, sequences of the absent
#: objects 45 48 49 54 55; independent frames and one-scene sequences pooled).
DEFAULT_COMBINED_MODEL = CombinedEvidenceModel(
    evidence=EvidenceModel(min_inliers=2, llr=(-2.1133, 3.1198, 4.3762, 5.2808, 7.0336, 10.1651),
                           confuser_llr=(-0.4597, 3.9149, 4.2638, 4.3424, 4.1655, 4.3768),
                           confuser_prior=0.02394835485214494, absent_detect=0.006414,
                           note="per-frame log-odds buckets"),
    edges=LOG_ODDS_EDGES,
    frames=(1, 3, 5, 10),
    false_alarms=(0.01, 0.02, 0.05, 0.1),
    thresholds=((3.62, 7.2289, 7.7246, 8.6552),
                (3.3589, 6.4385, 6.4748, 8.2904),
                (1.5586, 3.1335, 5.1436, 5.9993),
                (1.2903, 2.3408, 3.2134, 4.7599)),
    note="bench.sequence calibration split, COIL robot case, default clouds",
    unknown=UNKNOWN_EVIDENCE,
    statistic="top2",
)


# --------------------------------------------------------------------------- sharpness


def frame_sharpness(image: np.ndarray, presmooth_px: float = SHARPNESS_PRESMOOTH_PX) -> float:
    """Sharpness of a frame: Laplacian energy over gradient energy (1/px²), after a light smoothing.

    Motion or defocus blur removes high spatial frequencies, which the Laplacian weighs
    more than the gradient does, so the ratio falls; scaling the contrast leaves it
    unchanged (the plain variance of the Laplacian would also grow with contrast and with
    the amount of texture in view). The frame is first smoothed with a Gaussian of
    ``presmooth_px``: without it pixel noise dominates the Laplacian and any blur of 2 px
    or more gives the same value; with 1 px, 3 / 5 / 7 px of motion blur on the COIL robot
    frames give about 0.65 / 0.47 / 0.37 of the sharp frame's value.

    Raises
    ------
    VisionError
        An empty or non-image array.
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img[..., :3] if img.dtype == np.uint8 else img[..., :3].astype(np.float32),
                           cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.size == 0 or min(img.shape) < 3:
        raise VisionError(f"frame_sharpness needs a (H, W) or (H, W, 3) image of at least 3x3, got {img.shape}")
    g = img.astype(np.float32)
    if presmooth_px > 0:
        g = cv2.GaussianBlur(g, (0, 0), float(presmooth_px))
    b = 1 + int(math.ceil(2 * max(presmooth_px, 0.0)))
    inner = (slice(b, -b), slice(b, -b)) if min(g.shape) > 2 * b + 2 else (slice(None), slice(None))
    lap = cv2.Laplacian(g, cv2.CV_32F, ksize=1)[inner]
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=1)[inner]
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=1)[inner]
    ge = float(np.mean(gx * gx + gy * gy))
    return float(np.mean(lap * lap) / ge) if ge > 1e-9 else 0.0


def sharpness_weights(sharpness: Sequence[float] | np.ndarray,
                      min_relative: float = MIN_RELATIVE_SHARPNESS) -> np.ndarray:
    """Frame weights: sharpness over the sequence's sharpest, 0 below ``min_relative``.

    Returns
    -------
    numpy.ndarray
        ``(K,)`` weights in ``[0, 1]``, the sharpest frame 1; all 1 when no frame has any
        sharpness (a flat sequence: nothing to prefer).
    """
    s = np.asarray(sharpness, dtype=np.float64).ravel()
    if s.size and not np.all(np.isfinite(s) & (s >= 0)):
        raise VisionError("sharpness values must be finite and >= 0")
    if s.size == 0:
        return s
    top = float(s.max())
    if top <= 0:
        return np.ones_like(s)
    w = s / top
    return np.where(w < float(min_relative), 0.0, w)


# --------------------------------------------------------------------------- evidence


def detection_arrays(recognitions: Sequence[Recognition], names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and object: inlier counts ``(K, M)`` (0: not detected) and centroids ``(K, M, 2)`` (NaN)."""
    col = {n: j for j, n in enumerate(names)}
    k, m = len(recognitions), len(names)
    inl = np.zeros((k, m), dtype=np.int64)
    cen = np.full((k, m, 2), np.nan)
    for i, r in enumerate(recognitions):
        for d in r.detections:
            j = col.get(d.object)
            if j is not None and d.inliers > inl[i, j]:
                inl[i, j] = d.inliers
                cen[i, j] = d.centroid
    return inl, cen


def _pose_bonus(detected: np.ndarray, centroids: np.ndarray, weights: np.ndarray, radius: float) -> float:
    """Weight of the largest cluster of one object's detections, less its heaviest member."""
    rows = np.flatnonzero(detected & (weights > 0))
    if rows.size < 2:
        return 0.0
    c, w = centroids[rows], weights[rows]
    near = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1)) <= radius
    best = 0.0
    for i in range(rows.size):
        members = near[i]
        best = max(best, float(w[members].sum() - w[members].max()))
    return best


def accumulate_evidence(
    inliers: np.ndarray,
    weights: np.ndarray,
    model: EvidenceModel = DEFAULT_MODEL,
    centroids: np.ndarray | None = None,
    frame_size: float | None = None,
) -> np.ndarray:
    """Evidence per object over a sequence (nats): weighted per-frame LLRs plus the pose bonus.

    Parameters
    ----------
    inliers : numpy.ndarray
        ``(K, M)`` inlier counts, frame by object (0: not detected).
    weights : numpy.ndarray
        ``(K,)`` frame weights in ``[0, 1]`` (:func:`sharpness_weights`).
    model : EvidenceModel
    centroids : numpy.ndarray, optional
        ``(K, M, 2)`` detection centroids (NaN where not detected); no pose bonus without them.
    frame_size : float, optional
        The frames' shorter side in pixels (the pose radius is a fraction of it); needed
        with ``centroids``.

    Returns
    -------
    numpy.ndarray
        ``(M,)`` evidence; ``zeros(M)`` for an empty sequence.
    """
    n = np.asarray(inliers, dtype=np.int64)
    if n.ndim != 2:
        raise VisionError(f"inliers must be (K, M), got shape {n.shape}")
    w = np.asarray(weights, dtype=np.float64).ravel()
    if w.shape != (n.shape[0],):
        raise VisionError(f"weights must be ({n.shape[0]},), got {w.shape}")
    if not np.all(np.isfinite(w) & (w >= 0) & (w <= 1)):
        raise VisionError("weights must lie in [0, 1]")
    ev = model.frame_evidence(n, w).sum(0)
    pose = np.zeros(n.shape[1])
    if centroids is not None and model.pose_llr > 0 and n.shape[0] > 1:
        c = np.asarray(centroids, dtype=np.float64)
        if c.shape != (*n.shape, 2):
            raise VisionError(f"centroids must be {(*n.shape, 2)}, got {c.shape}")
        if frame_size is None or not frame_size > 0:
            raise VisionError("frame_size (the frames' shorter side, px) is needed with centroids")
        radius = model.pose_radius_fraction * float(frame_size)
        detected = (n >= model.min_inliers) & np.isfinite(c).all(-1)
        for j in range(n.shape[1]):
            pose[j] = model.pose_llr * _pose_bonus(detected[:, j], c[:, j], w, radius)
    ev = ev + pose
    q = float(model.confuser_prior)
    if q > 0:
        # the null is a mixture: chance matches (1 - q) or a look-alike that stays put (q), which
        # is as consistent in pose as the object itself
        conf = model.frame_evidence(n, w, lookalike=True).sum(0) + pose
        ev = ev - np.logaddexp(math.log1p(-q), math.log(q) + conf)
    return ev


# --------------------------------------------------------------------------- decision


@dataclass(frozen=True)
class SequenceDecision:
    """One decision over a sequence of frames.

    Attributes
    ----------
    best : str or None
        The object with the most evidence if it reaches ``threshold``, else ``None``.
    score : float
        The decision score (nats): the largest evidence (keypoint model), or the log-odds
        of the mean combined evidence's best object (combined model); ``-inf`` when no
        frame could be used.
    threshold : float
        The threshold the score had to reach.
    false_alarm : float
        The stated false-alarm rate.
    frames_used : int
        Frames that took part (non-zero weight; with the combined model also evidence).
    evidence : dict
        Evidence per object name (keypoint model: accumulated nats; combined model: the
        weighted mean of the frames' combined evidence; NaN when no frame was used).
    weights : tuple of float
        Per-frame weights.
    recognitions : list of Recognition
        The per-frame results.
    mode : str
        ``"keypoints"`` (:class:`EvidenceModel`) or ``"combined"`` (:class:`CombinedEvidenceModel`).
    """

    best: str | None
    score: float
    threshold: float
    false_alarm: float
    frames_used: int
    evidence: dict[str, float]
    weights: tuple[float, ...]
    recognitions: list[Recognition] = field(default_factory=list, repr=False)
    mode: str = "keypoints"


class SequenceRecognizer:
    """Recognise one object from the frames of one scene, with a stated false-alarm rate.

    Two decisions, chosen by the model (and so by the clouds, :meth:`from_clouds`):

    * :class:`CombinedEvidenceModel` (clouds with exemplar templates, the default build):
      the frames' combined evidence vectors (:attr:`~wsrn.vision.Recognition.evidence`)
      averaged with the sharpness weights, the best object named when its log-odds reach
      the threshold calibrated for that many frames and the stated rate;
    * :class:`EvidenceModel` (keypoint decision): per-frame inlier-count likelihood ratios,
      pose consistency and the look-alike mixture of the module docstring, with the
      threshold ``log(M / alpha)``.

    Parameters
    ----------
    recognizer : Recognizer
        Per-frame recognizer. With an :class:`EvidenceModel` its ``min_inliers`` and
        ``feature_params`` must be the model's; with a :class:`CombinedEvidenceModel` its
        exemplar channel must run (``recognizer.exemplar``).
    model : EvidenceModel or CombinedEvidenceModel, optional
        Default: :data:`DEFAULT_COMBINED_MODEL` when the recognizer runs the exemplar
        channel, else :data:`DEFAULT_MODEL`.
    false_alarm : float
        Stated probability of naming an object in a sequence that shows none of them.
    threshold : float, optional
        Overrides the model's threshold (e.g. one calibrated on your own sequences), for
        every sequence length.
    min_relative_sharpness : float
        See :func:`sharpness_weights`.
    use_pose : bool
        Add the pose-consistency bonus (keypoint model).

    Raises
    ------
    VisionError
        Bad parameters, or a recognizer that does not match the model.
    """

    def __init__(
        self,
        recognizer: Recognizer,
        model: EvidenceModel | CombinedEvidenceModel | None = None,
        false_alarm: float = DEFAULT_FALSE_ALARM,
        threshold: float | None = None,
        min_relative_sharpness: float = MIN_RELATIVE_SHARPNESS,
        use_pose: bool = True,
    ) -> None:
        if not isinstance(recognizer, Recognizer):
            raise VisionError(f"recognizer must be a Recognizer, got {type(recognizer).__name__}")
        if model is None:
            model = DEFAULT_COMBINED_MODEL if recognizer.exemplar else DEFAULT_MODEL
        if isinstance(model, CombinedEvidenceModel):
            if not recognizer.exemplar:
                raise VisionError("a combined evidence model needs a recognizer that runs the exemplar channel "
                                  "(clouds with exemplar templates, at least two, exemplar=True)")
        elif isinstance(model, EvidenceModel):
            if recognizer.min_inliers != model.min_inliers:
                raise VisionError(f"the recognizer's min_inliers ({recognizer.min_inliers}) must be the evidence "
                                  f"model's ({model.min_inliers})")
            if dict(recognizer.feature_params) != model.feature_params:
                raise VisionError(f"the recognizer's feature_params {recognizer.feature_params} must be the "
                                  f"evidence model's {model.feature_params}")
        else:
            raise VisionError(f"model must be an EvidenceModel or a CombinedEvidenceModel, got {type(model).__name__}")
        if not 0.0 <= float(min_relative_sharpness) < 1.0:
            raise VisionError(f"min_relative_sharpness must be in [0, 1), got {min_relative_sharpness!r}")
        self.recognizer = recognizer
        self.model = model
        self.mode = "combined" if isinstance(model, CombinedEvidenceModel) else "keypoints"
        self.names = list(recognizer.names)
        if not 0.0 < float(false_alarm) < 1.0:
            raise VisionError(f"false_alarm must be in (0, 1), got {false_alarm!r}")
        self.false_alarm = float(false_alarm)
        if threshold is not None:
            self.threshold: float | None = float(threshold)
            if not math.isfinite(self.threshold):
                raise VisionError(f"threshold must be finite, got {threshold!r}")
        elif self.mode == "combined":
            self.threshold = None  # by sequence length, from the model
            model.threshold(1, self.false_alarm)  # type: ignore[union-attr]  # a rate it is calibrated for
        else:
            self.threshold = threshold_for(len(self.names), false_alarm)
        self.min_relative_sharpness = float(min_relative_sharpness)
        self.use_pose = bool(use_pose)

    @classmethod
    def from_clouds(cls, clouds: Sequence[DescriptorCloud], model: EvidenceModel | CombinedEvidenceModel | None = None,
                    recognizer_params: dict | None = None, **kwargs: object) -> SequenceRecognizer:
        """Build the per-frame :class:`Recognizer` the model needs, then the sequence recognizer.

        ``recognizer_params`` go to :class:`Recognizer`; ``kwargs`` to this class. Without a
        model the clouds choose: the combined decision when the recognizer runs the exemplar
        channel (clouds with templates, at least two, ``exemplar`` not turned off), else the
        keypoint model :data:`DEFAULT_MODEL`. With an :class:`EvidenceModel` the recognizer
        takes its ``min_inliers`` and ``feature_params`` (do not pass them) and the keypoint
        decision alone.
        """
        params = dict(recognizer_params or {})
        if not isinstance(model, EvidenceModel):
            rec = Recognizer(clouds, **params)  # type: ignore[arg-type]
            if model is not None or rec.exemplar:
                return cls(rec, model, **kwargs)  # type: ignore[arg-type]
            model = DEFAULT_MODEL
        params["exemplar"] = False
        for key in ("min_inliers", "feature_params"):
            if key in params:
                raise VisionError(f"{key} comes from the evidence model; do not pass it")
        rec = Recognizer(clouds, min_inliers=model.min_inliers, feature_params=model.feature_params, **params)
        return cls(rec, model, **kwargs)  # type: ignore[arg-type]

    def threshold_for_frames(self, n_frames: int) -> float:
        """The threshold a sequence of ``n_frames`` used frames must reach."""
        if self.threshold is not None:
            return self.threshold
        return self.model.threshold(max(1, int(n_frames)), self.false_alarm)  # type: ignore[union-attr]

    def decide(self, recognitions: Sequence[Recognition], sharpness: Sequence[float],
               frame_size: float) -> SequenceDecision:
        """Decide from per-frame results already computed (same order as ``sharpness``).

        ``frame_size`` is the frames' shorter side in pixels (for the pose radius).
        """
        recognitions = list(recognitions)
        if not recognitions:
            raise VisionError("a sequence needs at least one frame")
        if len(sharpness) != len(recognitions):
            raise VisionError(f"{len(recognitions)} recognitions but {len(sharpness)} sharpness values")
        w = sharpness_weights(sharpness, self.min_relative_sharpness)
        if self.mode == "combined":
            m = len(self.names)
            ev_rows = []
            for r in recognitions:
                e = r.evidence
                if e is not None and len(e) != m:
                    raise VisionError(f"a frame's evidence has {len(e)} values for {m} objects")
                ev_rows.append([math.nan] * m if e is None else list(e))
            ev, used = self.model.scores(np.asarray(ev_rows, dtype=np.float64), w)  # type: ignore[union-attr]
            j = int(np.lexsort((np.arange(len(ev)), -ev))[0])
            score = float(ev[j]) if used else -math.inf
            threshold = self.threshold_for_frames(used)
            best = self.names[j] if used and score >= threshold else None
        else:
            inl, cen = detection_arrays(recognitions, self.names)
            ev = accumulate_evidence(inl, w, self.model, cen if self.use_pose else None, frame_size)  # type: ignore[arg-type]
            j = int(np.lexsort((np.arange(len(ev)), -ev))[0])
            score = float(ev[j])
            used = int(np.count_nonzero(w))
            threshold = self.threshold_for_frames(used)
            best = self.names[j] if score >= threshold else None
        return SequenceDecision(
            best=best,
            score=float(score),
            threshold=float(threshold),
            false_alarm=self.false_alarm,
            frames_used=int(used),
            evidence={n: float(e) for n, e in zip(self.names, ev)},
            weights=tuple(float(x) for x in w),
            recognitions=recognitions,
            mode=self.mode,
        )

    def recognize(self, frames: Sequence[np.ndarray]) -> SequenceDecision:
        """Recognise over the frames of one scene (gray or BGR images, one size or not).

        Raises
        ------
        VisionError
            No frames, or an invalid image.
        """
        frames = list(frames)
        if not frames:
            raise VisionError("a sequence needs at least one frame")
        recs = [self.recognizer.recognize(f) for f in frames]
        sharp = [frame_sharpness(f) for f in frames]
        size = float(min(min(np.asarray(f).shape[:2]) for f in frames))
        return self.decide(recs, sharp, size)


# --------------------------------------------------------------------------- CLI


def recognize_sequence(
    paths: Sequence[str | Path],
    clouds: Sequence[DescriptorCloud | str | Path],
    min_inliers: int | None = None,
    false_alarm: float = DEFAULT_FALSE_ALARM,
    model: EvidenceModel | CombinedEvidenceModel | str | Path | None = None,
    exemplar: bool = True,
) -> dict:
    """``wsrn recognize --sequence --json``: per-image results plus one sequence decision.

    Parameters
    ----------
    paths : sequence of path-like
        The frames of one scene.
    clouds : sequence of DescriptorCloud or path-like
    min_inliers : int, optional
        Combined decision (clouds with exemplar templates): the recognizer's ``min_inliers``
        (default the clouds'), and the ``results`` are each image's own decision, what
        ``wsrn recognize`` without ``--sequence`` gives. Keypoint decision: the per-image
        threshold of the ``results`` (default 6; the recognizer sees down to the model's
        ``min_inliers``).
    false_alarm : float
        Stated false-alarm rate of the sequence decision.
    model : EvidenceModel, CombinedEvidenceModel or path-like, optional
        Evidence model (a JSON file from ``save``); default: the clouds choose
        (:meth:`SequenceRecognizer.from_clouds`).
    exemplar : bool
        ``False``: the keypoint decision even for clouds with templates.

    Returns
    -------
    dict
        ``{"results": [...as recognize_images...], "sequence": {"best", "frames_used",
        "score", "threshold", "false_alarm", "mode", "evidence": {NAME: value}, "weights": [...]}}``.
    """
    if isinstance(model, (str, Path)):
        model = load_evidence_model(model)
    paths = list(paths)
    if not paths:
        raise VisionError("a sequence needs at least one image")
    from wsrn.vision._recognition import _read_image

    frames = [_read_image(p) for p in paths]
    loaded = [c if isinstance(c, DescriptorCloud) else DescriptorCloud.load(c) for c in clouds]
    keypoints = isinstance(model, EvidenceModel) or not exemplar
    if keypoints:
        km = model if isinstance(model, EvidenceModel) else DEFAULT_MODEL
        cut = 6 if min_inliers is None else int(min_inliers)
        if cut < km.min_inliers:
            raise VisionError(f"min_inliers ({cut}) must be >= the evidence model's ({km.min_inliers})")
        seq = SequenceRecognizer.from_clouds(loaded, km, false_alarm=false_alarm)
    else:
        if min_inliers is not None and int(min_inliers) < 2:
            raise VisionError(f"min_inliers must be >= 2, got {min_inliers!r}")
        seq = SequenceRecognizer.from_clouds(loaded, model, recognizer_params={"min_inliers": min_inliers},
                                             false_alarm=false_alarm)
    dec = seq.recognize(frames)
    results = []
    for p, r in zip(paths, dec.recognitions):
        one = seq.recognizer.result_json(r)  # what `wsrn recognize` gives of the image
        if seq.mode == "keypoints":  # the detections the evidence model counts
            dets = [d for d in r.detections if d.inliers >= cut]
            one.update(best=dets[0].object if dets else None, detections=[d.as_json() for d in dets])
        results.append({"image": str(p), **one})

    def num(v: float) -> float | None:
        return round(v, 4) if math.isfinite(v) else None

    return {
        "results": results,
        "sequence": {
            "best": dec.best,
            "frames_used": dec.frames_used,
            "score": num(dec.score),
            "threshold": num(dec.threshold),
            "false_alarm": dec.false_alarm,
            "mode": dec.mode,
            "evidence": {k: num(v) for k, v in dec.evidence.items()},
            "weights": [round(v, 4) for v in dec.weights],
        },
    }
