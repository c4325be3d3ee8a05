"""Synthetic test scenes: seeded clutter, objects pasted into it, and an object's silhouette.

What tests and benchmarks use to stand for the robot's frames without a simulator: a
cluttered background (:func:`cluttered_background`, also the texture of the renderer's
walls), a COIL-style photo (object on a near-black background, :data:`BACKGROUND_LEVEL`)
pasted into it at reduced scale with optional partial occlusion (:func:`paste_object`), and
the photo's silhouette (:func:`object_mask`). The mask is the silhouette, not a threshold: a
plain threshold would replace the object's own dark parts (labels, print, shadowed sides) by
clutter.
"""

from __future__ import annotations

import cv2
import numpy as np

from wsrn.vision._features import VisionError

__all__ = [
    "BACKGROUND_LEVEL",
    "SILHOUETTE_CLOSE_FRACTION",
    "cluttered_background",
    "detect_plain_background",
    "object_mask",
    "paste_object",
]

#: COIL background: a pixel below this in all channels is background (see :func:`paste_object`).
BACKGROUND_LEVEL = 55
#: :func:`object_mask`: closing diameter, as a fraction of the image's shorter side.
SILHOUETTE_CLOSE_FRACTION = 0.12


def object_mask(image: np.ndarray, level: int, close_fraction: float = SILHOUETTE_CLOSE_FRACTION) -> np.ndarray:
    """Silhouette of an object photographed on a plain dark background (COIL-style).

    A plain threshold (any channel above ``level``) also marks the object's own *dark*
    parts (a green label, a barcode, a shadowed side) as background, which punches holes in
    the object: pasting it into clutter replaces them by clutter, and the outline test of
    :func:`build_cloud` discards the keypoints on them. Here the thresholded foreground is
    closed morphologically (a disc of ``close_fraction`` of the shorter side, which seals
    thin dark rims through which the background would leak), and the background is only
    what is below the threshold *and* connected to the image border (flood fill); enclosed
    dark regions belong to the object.

    Parameters
    ----------
    image : numpy.ndarray
        ``(H, W)`` grey or ``(H, W, C)`` uint8 photo.
    level : int
        Pixels at or below this in every channel may be background.
    close_fraction : float
        Closing diameter over the shorter side; 0 disables the closing.

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` bool, True on the object.
    """
    img = np.asarray(image)
    fg = ((img.max(axis=2) if img.ndim == 3 else img) > level).astype(np.uint8)
    h, w = fg.shape
    k = int(round(close_fraction * min(h, w))) | 1  # odd: a centred disc does not shift the mask
    if k >= 3:
        fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    # flood the background from a one-pixel frame around the image
    free = np.pad(1 - fg, 1, constant_values=1).astype(np.uint8)
    cv2.floodFill(free, np.zeros((h + 4, w + 4), np.uint8), (0, 0), 2)
    return free[1:-1, 1:-1] != 2


#: :func:`detect_plain_background`: the border ring examined (fraction of the shorter side, >= 2 px).
BORDER_FRACTION = 0.04
#: ... a background is plain when at least this share of the border is within the band ...
PLAIN_SHARE = 0.6
#: ... of this width (grey levels) above the border's darkest decile, ...
PLAIN_BAND = 24
#: ... which must be dark: at most this level (the silhouette test needs a dark background).
PLAIN_MAX_LEVEL = 90
#: The level returned is this far above the plain border's median.
PLAIN_MARGIN = 30


def detect_plain_background(views) -> int | None:
    """The background level of photos taken on a plain dark background, or ``None``.

    A photo is taken to have a plain dark background (COIL-style: the object on black
    cloth) when most of its border ring is dark and uniform: at least :data:`PLAIN_SHARE` of
    the ring's pixels (brightest channel) lie within :data:`PLAIN_BAND` grey levels of the
    ring's darkest decile, and that decile is at most :data:`PLAIN_MAX_LEVEL` (an object
    may touch the border; a cluttered or bright background fails). The photos agree when
    at least half of them pass; the level is then the median over those of the ring's
    median plus :data:`PLAIN_MARGIN` (COIL: 25 → 55, the level found best by hand).

    Parameters
    ----------
    views : sequence of numpy.ndarray
        Photos (grey or BGR uint8).

    Returns
    -------
    int or None
        The level for :func:`object_mask` / ``build_cloud(background_level=...)``, or
        ``None`` when the background is not plain.
    """
    levels = []
    n = 0
    for v in views:
        img = np.asarray(v)
        if img.ndim not in (2, 3) or img.size == 0:
            continue
        n += 1
        m = img.max(axis=2) if img.ndim == 3 else img
        h, w = m.shape
        k = max(2, int(round(BORDER_FRACTION * min(h, w))))
        if 2 * k >= min(h, w):
            continue
        ring = np.concatenate([m[:k].ravel(), m[-k:].ravel(), m[k:-k, :k].ravel(), m[k:-k, -k:].ravel()]).astype(float)
        low = float(np.percentile(ring, 10))
        if low > PLAIN_MAX_LEVEL or float(np.mean(ring <= low + PLAIN_BAND)) < PLAIN_SHARE:
            continue
        levels.append(float(np.median(ring[ring <= low + PLAIN_BAND])))
    if not n or len(levels) * 2 < n:
        return None
    return int(round(min(254.0, float(np.median(levels)) + PLAIN_MARGIN)))


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def cluttered_background(shape: tuple[int, int], rng: np.random.Generator | int | None = None) -> np.ndarray:
    """A cluttered BGR frame: smoothed noise, random textured rectangles, ellipses and lines.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)`` of the frame.
    rng : numpy.random.Generator or int, optional
        Source of randomness; the frame is a deterministic function of it.

    Returns
    -------
    numpy.ndarray
        ``(H, W, 3)`` uint8.
    """
    h, w = int(shape[0]), int(shape[1])
    if h < 1 or w < 1:
        raise VisionError(f"background shape must be positive, got {shape!r}")
    g = _rng(rng)
    base = g.uniform(40, 200, size=(max(2, h // 16), max(2, w // 16), 3)).astype(np.float32)
    img = cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC)
    n_shapes = max(4, int(h * w / 1500))
    for _ in range(n_shapes):
        colour = tuple(float(c) for c in g.uniform(0, 255, 3))
        kind = g.integers(0, 4)
        cx, cy = int(g.integers(0, w)), int(g.integers(0, h))
        sx, sy = int(g.integers(3, max(4, w // 6))), int(g.integers(3, max(4, h // 6)))
        if kind == 0:
            cv2.rectangle(img, (cx - sx, cy - sy), (cx + sx, cy + sy), colour, -1)
        elif kind == 1:
            cv2.ellipse(img, (cx, cy), (sx, sy), float(g.uniform(0, 180)), 0, 360, colour, -1)
        elif kind == 2:
            x2, y2 = int(g.integers(0, w)), int(g.integers(0, h))
            cv2.line(img, (cx, cy), (x2, y2), colour, int(g.integers(1, 4)))
        else:  # a striped (textured) rectangle
            x0, y0, x1, y1 = max(0, cx - sx), max(0, cy - sy), min(w, cx + sx), min(h, cy + sy)
            if x1 > x0 and y1 > y0:
                period = int(g.integers(3, 9))
                yy, xx = np.mgrid[y0:y1, x0:x1]
                stripes = ((xx + yy * int(g.integers(0, 3))) // period) % 2 == 0
                img[y0:y1, x0:x1][stripes] = colour
    img += g.normal(0.0, 6.0, size=img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def paste_object(
    background: np.ndarray,
    obj_image: np.ndarray,
    scale: float,
    xy: tuple[int, int],
    occlusion: float = 0.0,
    rng: np.random.Generator | int | None = None,
    mask: str = "silhouette",
) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """Paste an object photo (dark background masked out) into a frame.

    Parameters
    ----------
    background : numpy.ndarray
        ``(H, W, 3)`` uint8 frame (not modified).
    obj_image : numpy.ndarray
        ``(h, w, 3)`` uint8 photo on a near-black background: pixels below
        :data:`BACKGROUND_LEVEL` in all channels are background.
    scale : float
        Resize factor of the photo (``< 1``: the object is farther than in its photo).
    xy : tuple of int
        Frame position of the resized photo's top-left corner (may lie partly outside).
    occlusion : float
        Fraction in ``[0, 1)`` of the object's bounding box covered by a random rectangle of
        fresh clutter (:func:`cluttered_background`).
    rng : numpy.random.Generator or int, optional
        Randomness of the occluder.
    mask : {"silhouette", "threshold"}
        Which pixels are the object: ``"silhouette"`` (:func:`object_mask`:
        the thresholded region, closed and with enclosed dark parts filled) or
        ``"threshold"`` (every pixel at or above the level in some channel; the earlier
        behaviour, which replaces an object's dark parts by clutter).

    Returns
    -------
    frame : numpy.ndarray
        The composed ``(H, W, 3)`` uint8 frame.
    bbox : tuple of int
        ``(x0, y0, x1, y1)`` (exclusive end) of the pasted object's mask in the frame,
        before occlusion.

    Raises
    ------
    VisionError
        Bad images or parameters, or an object that falls entirely outside the frame.
    """
    bg = np.asarray(background)
    ob = np.asarray(obj_image)
    if bg.ndim != 3 or bg.shape[2] != 3 or bg.dtype != np.uint8 or bg.size == 0:
        raise VisionError(f"background must be (H, W, 3) uint8, got {bg.shape} {bg.dtype}")
    if ob.ndim == 2:
        ob = cv2.cvtColor(ob, cv2.COLOR_GRAY2BGR)
    if ob.ndim != 3 or ob.shape[2] != 3 or ob.dtype != np.uint8 or ob.size == 0:
        raise VisionError(f"object image must be (h, w, 3) uint8, got {ob.shape} {ob.dtype}")
    if not (np.isfinite(scale) and scale > 0):
        raise VisionError(f"scale must be > 0, got {scale!r}")
    if not 0.0 <= float(occlusion) < 1.0:
        raise VisionError(f"occlusion must be in [0, 1), got {occlusion!r}")
    if mask == "silhouette":
        fg = object_mask(ob, BACKGROUND_LEVEL - 1).astype(np.float32)
    elif mask == "threshold":
        fg = (ob >= BACKGROUND_LEVEL).any(axis=2).astype(np.float32)
    else:
        raise VisionError(f"unknown mask {mask!r}; expected 'silhouette' or 'threshold'")
    size = (max(1, round(ob.shape[1] * scale)), max(1, round(ob.shape[0] * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    obj = cv2.resize(ob, size, interpolation=interp)
    m = cv2.resize(fg, size, interpolation=interp) >= 0.5
    H, W = bg.shape[:2]
    x, y = int(xy[0]), int(xy[1])
    fx0, fy0, fx1, fy1 = max(0, x), max(0, y), min(W, x + size[0]), min(H, y + size[1])
    if fx1 <= fx0 or fy1 <= fy0:
        raise VisionError("the pasted object falls entirely outside the frame")
    sub_m = m[fy0 - y : fy1 - y, fx0 - x : fx1 - x]
    if not sub_m.any():
        raise VisionError("the pasted object has no foreground inside the frame")
    frame = bg.copy()
    region = frame[fy0:fy1, fx0:fx1]
    region[sub_m] = obj[fy0 - y : fy1 - y, fx0 - x : fx1 - x][sub_m]
    ys, xs = np.nonzero(sub_m)
    bbox = (int(fx0 + xs.min()), int(fy0 + ys.min()), int(fx0 + xs.max() + 1), int(fy0 + ys.max() + 1))
    if occlusion > 0:
        g = _rng(rng)
        ox, oy, ow, oh = occluder_box(bbox, occlusion, g)
        frame[oy : oy + oh, ox : ox + ow] = cluttered_background((oh, ow), g)
    return frame, bbox


def occluder_box(bbox: tuple[int, int, int, int], occlusion: float, rng: np.random.Generator
                 ) -> tuple[int, int, int, int]:
    """``(x, y, w, h)`` of a random box covering about ``occlusion`` of ``bbox`` (aspect 0.5-2)."""
    bw, bh = bbox[2] - bbox[0], bbox[3] - bbox[1]
    area = occlusion * bw * bh
    aspect = float(rng.uniform(0.5, 2.0))
    ow = int(np.clip(round(np.sqrt(area * aspect)), 1, bw))
    oh = int(np.clip(round(area / max(ow, 1)), 1, bh))
    ox = bbox[0] + int(rng.integers(0, bw - ow + 1))
    oy = bbox[1] + int(rng.integers(0, bh - oh + 1))
    return ox, oy, ow, oh
