"""An object's colour as evidence beside its descriptors (beyond the paper).

SIFT sees grey levels. In the robot's first sight of its target (a small, partly hidden and
often motion-blurred object in clutter) the true object's cloud often gets only two
geometrically consistent matches, which chance gives a wrong cloud too; the object's colours,
which blur and distance leave almost unchanged, tell the two apart. The mote sends, with its
descriptors, a colour model of its object: the distribution of its pixels over
:data:`N_BINS` hue–saturation / brightness bins (:func:`colour_bins`), from the on-object
pixels of the cloud's photos (:func:`colour_model`; a plain background tells which those are).
It travels in the cloud's build record (about 120 bytes of its 70 kB budget).

In a frame the evidence for object *o* in a region *B* (a pose fit's box) is the mean
log-likelihood ratio of its pixels under the object's model against the frame's own colour
distribution (Swain and Ballard's colour indexing, as a likelihood ratio):

    LLR(o, B) = (1 / |B|) Σ_{p ∈ B} log[(m_o(b(p)) + ε) / (f(b(p)) + ε)]

with ``b(p)`` the pixel's bin, ``m_o`` the model, ``f`` the frame's histogram and ``ε`` =
:data:`EPS`. It is positive when the object's colours explain the region better than the
frame's do on average. :class:`~wsrn.vision.Recognizer` detects an object whose best pose
fit has at least :data:`MIN_INLIERS` inliers and an LLR above :data:`MIN_LLR` (chosen on
held-out rendered frames), and ranks detections by it
(docs/vision.md, docs/BENCHMARKS.md "Colour").
"""

from __future__ import annotations

import base64
from collections.abc import Sequence

import cv2
import numpy as np

from wsrn.vision._features import VisionError

__all__ = [
    "EPS",
    "MIN_INLIERS",
    "MIN_LLR",
    "INNER_FRACTION",
    "MODEL_NAME",
    "N_BINS",
    "FrameColour",
    "colour_bins",
    "colour_model",
    "model_from_record",
    "model_to_record",
]

#: Hue bins of a chromatic pixel, and saturation bins within each.
HUE_BINS = 16
SAT_BINS = 4
#: Brightness bins of an achromatic (grey, white, black) pixel.
VALUE_BINS = 8
#: A pixel is chromatic at OpenCV saturation >= this (of 255) and value >= :data:`MIN_VALUE`.
MIN_SATURATION = 50
MIN_VALUE = 40
#: Number of bins: the achromatic ones first, then hue-major chromatic ones.
N_BINS = VALUE_BINS + HUE_BINS * SAT_BINS
#: Name of the bin layout, recorded with the model.
MODEL_NAME = "hsv72"
#: Probability floor of the likelihood ratio (both sides).
EPS = 1e-3
#: A model is stored as one byte a bin: ``round(255 * sqrt(p))`` (fine steps for the rare
#: colours, whose ratio matters most), base64 in the record (96 characters).
_LEVELS = 255
#: Colour detection: inliers of the pose fit, and the LLR it must exceed. 0 (the ratio's
#: natural zero) gave 2 false detections of 40 on ``bench.render_threshold``'s held-out
#: rendered frames (an unknown object whose colours resemble a known one's, LLR 0.27 and 0.54);
#: 0.75 gives none there at the same top-1 (0.90, against 0.80 without the colour) and costs
#: ≤ 0.06 of the gain on ``bench.vision_robot``'s frames (docs/BENCHMARKS.md "Colour").
MIN_INLIERS = 2
MIN_LLR = 0.75
#: The exemplar channel's colour evidence (:meth:`FrameColour.intersection`): the central part
#: of the template's window, this fraction of its side, where the object is (the photo's
#: object fills its middle; the window's rim is background or another object).
INNER_FRACTION = 0.6


def colour_bins(image: np.ndarray) -> np.ndarray:
    """Each pixel's colour bin, ``(H, W)`` int64 in ``[0, N_BINS)``.

    Chromatic pixels (saturation ≥ :data:`MIN_SATURATION`, value ≥ :data:`MIN_VALUE`) by hue
    (:data:`HUE_BINS`) and saturation (:data:`SAT_BINS` over ``[MIN_SATURATION, 255]``);
    the others by brightness (:data:`VALUE_BINS`): hue means nothing for them.

    Raises
    ------
    VisionError
        Not an ``(H, W, 3)`` BGR image.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or min(img.shape[:2]) < 1:
        raise VisionError(f"colour needs an (H, W, 3) BGR image, got shape {img.shape}")
    if img.dtype != np.uint8:
        img = np.clip(np.nan_to_num(img.astype(np.float64)) * (255.0 if img.dtype.kind == "f" else 1.0),
                      0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2HSV)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]  # h 0..179
    chrom = (s >= MIN_SATURATION) & (v >= MIN_VALUE)
    # the bins of every (hue, saturation) and every value, looked up (the same integer formulas)
    return np.where(chrom, _HS_BIN[h.astype(np.intp) * 256 + s], _V_BIN[v]).astype(np.int64)


def _bin_tables() -> tuple[np.ndarray, np.ndarray]:
    """:func:`colour_bins`' chromatic bin of each ``hue * 256 + saturation`` and grey bin of each value."""
    h, s = (a.ravel().astype(np.int64) for a in np.meshgrid(np.arange(180), np.arange(256), indexing="ij"))
    sat = np.clip((s - MIN_SATURATION) * SAT_BINS // (256 - MIN_SATURATION), 0, SAT_BINS - 1)
    hs = (VALUE_BINS + (h * HUE_BINS // 180) * SAT_BINS + sat).astype(np.uint8)
    v = np.minimum(np.arange(256) * VALUE_BINS // 256, VALUE_BINS - 1).astype(np.uint8)
    return hs, v


_HS_BIN, _V_BIN = _bin_tables()


def colour_model(views: Sequence[np.ndarray], masks: Sequence[np.ndarray]) -> np.ndarray | None:
    """The object's colour distribution over :data:`N_BINS` bins (sums to 1) from the
    ``masks`` (True on the object) of its photos; ``None`` when no photo is in colour or no
    pixel is on the object."""
    hist = np.zeros(N_BINS, dtype=np.float64)
    for view, mask in zip(views, masks, strict=True):
        img = np.asarray(view)
        if img.ndim != 3 or img.shape[2] != 3:
            continue
        m = np.asarray(mask, dtype=bool)
        if m.shape != img.shape[:2]:
            raise VisionError(f"mask shape {m.shape} differs from the photo's {img.shape[:2]}")
        hist += np.bincount(colour_bins(img)[m], minlength=N_BINS)
    total = hist.sum()
    return None if total <= 0 else hist / total


def model_to_record(model: np.ndarray) -> dict:
    """The model as the build record stores it: ``{"model": "hsv72", "q": BASE64}``, one
    byte a bin, ``round(255 * sqrt(p))`` (a bin with any pixel keeps at least 1)."""
    p = np.asarray(model, dtype=np.float64)
    q = np.round(_LEVELS * np.sqrt(np.clip(p, 0.0, 1.0)))
    q[(p > 0) & (q == 0)] = 1
    return {"model": MODEL_NAME, "q": base64.b64encode(q.astype(np.uint8).tobytes()).decode("ascii")}


def model_from_record(record: object) -> np.ndarray | None:
    """The model (probabilities summing to 1) of a build record's ``"colour"`` entry,
    ``None`` if absent.

    Raises
    ------
    VisionError
        An entry that is not a valid model (unknown layout, not base64 of :data:`N_BINS`
        bytes, all zero).
    """
    if record is None:
        return None
    if not isinstance(record, dict) or record.get("model") != MODEL_NAME or not isinstance(record.get("q"), str):
        raise VisionError(f"cloud colour model: expected {{'model': '{MODEL_NAME}', 'q': BASE64}}, got {record!r:.80}")
    try:
        raw = base64.b64decode(record["q"].encode("ascii"), validate=True)
    except (ValueError, UnicodeEncodeError):
        raise VisionError("cloud colour model: 'q' is not base64") from None
    if len(raw) != N_BINS:
        raise VisionError(f"cloud colour model: 'q' holds {len(raw)} bytes, expected {N_BINS}")
    p = np.frombuffer(raw, dtype=np.uint8).astype(np.float64) ** 2
    if p.sum() <= 0:
        raise VisionError("cloud colour model: every bin is zero")
    return p / p.sum()


class FrameColour:
    """A frame's colour bins and histogram, and the per-model integral images of the
    log-likelihood ratio (computed on first use), for :meth:`llr` over boxes."""

    def __init__(self, image: np.ndarray) -> None:
        self.bins = colour_bins(image)
        self.shape = self.bins.shape
        self.hist = np.bincount(self.bins.ravel(), minlength=N_BINS) / self.bins.size
        self._integral: dict[int, np.ndarray] = {}

    def _pixels(self, box: tuple[float, float, float, float]) -> tuple[int, int, int, int] | None:
        """``box`` ``(x0, y0, x1, y1)`` as the whole pixels it touches, clipped to the frame;
        ``None`` when that is under 4 × 4 pixels."""
        h, w = self.shape
        x0 = int(np.clip(np.floor(box[0]), 0, w))
        y0 = int(np.clip(np.floor(box[1]), 0, h))
        x1 = int(np.clip(np.ceil(box[2]), 0, w))
        y1 = int(np.clip(np.ceil(box[3]), 0, h))
        return None if x1 - x0 < 4 or y1 - y0 < 4 else (x0, y0, x1, y1)

    def llr(self, key: int, model: np.ndarray, box: tuple[float, float, float, float]) -> float | None:
        """Mean LLR of object ``model`` (cached as ``key``) over ``box`` ``(x0, y0, x1, y1)``
        (pixels, clipped to the frame); ``None`` for a box under 4 × 4 pixels after clipping."""
        px = self._pixels(box)
        if px is None:
            return None
        x0, y0, x1, y1 = px
        ii = self._integral.get(key)
        if ii is None:
            ratio = np.log((np.asarray(model, dtype=np.float64) + EPS) / (self.hist + EPS))
            ii = cv2.integral(ratio[self.bins])
            self._integral[key] = ii
        total = ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]
        return float(total / ((x1 - x0) * (y1 - y0)))

    def intersection(self, model: np.ndarray, box: tuple[float, float, float, float],
                     inner: float = INNER_FRACTION) -> float | None:
        """How much of object ``model``'s colour distribution the middle of ``box`` holds:
        Swain and Ballard's histogram intersection ``Σ_b min(h(b), m_o(b))`` of the
        normalised histogram ``h`` of the central ``inner`` of the box (each side, about
        its centre; clipped to the frame) with the model, in ``[0, 1]``. Unlike the mean
        LLR it is not diluted by the window's background: an object whose colours are all
        there scores high whatever else the window holds, a look-alike of other colours (a
        red can for a green one) low. ``None`` for a region under 4 × 4 pixels."""
        cx, cy = (box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0
        hw, hh = (box[2] - box[0]) * inner / 2.0, (box[3] - box[1]) * inner / 2.0
        px = self._pixels((cx - hw, cy - hh, cx + hw, cy + hh))
        if px is None:
            return None
        x0, y0, x1, y1 = px
        b = self.bins[y0:y1, x0:x1].ravel()
        hist = np.bincount(b, minlength=N_BINS) / b.size
        return float(np.minimum(hist, np.asarray(model, dtype=np.float64)).sum())
