"""Exemplar whitened-HOG detection: a non-keypoint evidence channel (prototype, issue 9 §6).

A feasibility study, not used by the library's defaults. Keypoints fail on the robot's
hardest frames (a 64–128 px object, a quarter hidden, half the frames motion-blurred): the
true object often has no pose fit at all. A dense gradient template degrades gracefully with
size and blur instead. This module is the exemplar-LDA detector of Hariharan, Malik and
Ramanan (ECCV 2012, "Discriminative decorrelation for clustering and classification"): one
linear template per photo of the object, whitened by *generic* background statistics, so
that no negative mining and no per-object training is needed.

Features (:func:`hog`): Felzenszwalb-style HOG on ``cell × cell`` pixel cells, 31 numbers
a cell: 18 contrast-sensitive and 9 contrast-insensitive orientation channels, each
normalised by the gradient energy of the four 2 × 2 cell blocks around the cell
(truncated at :data:`TRUNCATE` and summed over the blocks), and 4 texture-energy channels.
Orientations are interpolated linearly between the two nearest bins, positions bilinearly
between the four nearest cell centres (a triangular filter sampled at the centres).

Background statistics (:func:`background_statistics`): HOG is modelled as a stationary
Gaussian process over cells: a mean ``μ`` (one cell's, ``D`` numbers) and a spatial
auto-covariance ``Γ(dy, dx) = E[(φ(p) − μ)(φ(p + (dy, dx)) − μ)ᵀ]``, both estimated once from
images that are *not* the test backgrounds (here the project's synthetic clutter). The
covariance of an ``n × n``-cell window follows (:func:`window_covariance`):
``Σ[(i, j), (k, l)] = Γ(k − i, l − j)``, regularised ``Σ + λ I``.

Templates (:func:`exemplar_mean`, :func:`lda_template`): a view's feature ``x`` is the mean
HOG of the view pasted into background images (its plain photo background replaced, so
that the cells around the silhouette look like "any background" on average and the
silhouette's edge looks as it will in a frame; optionally blurred, as the robot's frames
are), and its LDA template is

    w = (Σ + λI)⁻¹ (x − μ),

which scores a window ``φ`` by ``s(φ) = wᵀ(φ − μ)``. Under the Gaussian model a background
window scores ``N(0, wᵀΣw)`` and the exemplar itself ``Δ² = wᵀ(x − μ)``, so the scores of
different templates are made comparable (:func:`lda_template` returns ``w`` scaled by
``1 / sqrt(wᵀΣw)`` and the bias): the calibrated score is the background z-score

    z(φ) = wᵀ(φ − μ) / sqrt(wᵀΣw).

Detection (:func:`detect`): a small pyramid of the frame (each level's HOG computed once),
every ``n × n`` window scored by every template at once (one matrix product a level); an
object's score is its best template's best window, with that window's box in frame pixels.

What travels over the radio is ``x`` (non-negative, one byte a number after
:func:`quantise`); the robot holds ``μ, Γ`` and computes ``w`` itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from wsrn.vision._features import VisionError

__all__ = [
    "CELL",
    "LAMBDA",
    "N_FEATURES",
    "TEMPLATE_CELLS",
    "BackgroundStats",
    "ExemplarBank",
    "background_statistics",
    "dequantise",
    "detect",
    "detect_templates",
    "exemplar_mean",
    "hog",
    "lda_template",
    "object_negatives",
    "pyramid_scales",
    "quantise",
    "score_maps",
    "window_covariance",
]

#: Pixels a cell side.
CELL = 8
#: Cells a template side (the template covers the whole square photo).
TEMPLATE_CELLS = 8
#: Contrast-sensitive orientation bins (the insensitive ones are half as many).
N_SIGNED = 18
N_UNSIGNED = N_SIGNED // 2
#: Numbers a cell: 18 + 9 orientation channels and 4 texture energies.
N_FEATURES = N_SIGNED + N_UNSIGNED + 4
#: HOG truncation of the normalised orientation energies (Dalal and Triggs, Felzenszwalb).
TRUNCATE = 0.2
#: Ridge added to the window covariance (Hariharan et al. use 0.01 with HOG of this scale).
LAMBDA = 0.01
_EPS = 1e-4


def _as_float(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim not in (2, 3) or min(img.shape[:2]) < 1:
        raise VisionError(f"hog needs an (H, W) or (H, W, C) image, got shape {img.shape}")
    img = img.astype(np.float32)
    if img.ndim == 2:
        img = img[..., None]
    return img


def hog(image: np.ndarray, cell: int = CELL) -> np.ndarray:
    """The image's HOG, ``(H // cell, W // cell, N_FEATURES)`` float32 (see the module
    docstring).

    A pixel's gradient is that of its colour channel with the largest gradient
    (centred differences); its magnitude votes into the two nearest of
    :data:`N_SIGNED` orientation bins over ``[0, 2π)`` and, bilinearly, into the four
    nearest cells.

    Raises
    ------
    VisionError
        Not an image, or smaller than 3 × 3 cells.
    """
    img = _as_float(image)
    h, w = img.shape[:2]
    hc, wc = h // cell, w // cell
    if hc < 3 or wc < 3:
        raise VisionError(f"hog needs at least 3 x 3 cells of {cell} px, got a {w}x{h} image")
    k = np.array([[-1.0, 0.0, 1.0]], np.float32)
    gx = cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REPLICATE).reshape(h, w, -1)
    gy = cv2.filter2D(img, -1, k.T, borderType=cv2.BORDER_REPLICATE).reshape(h, w, -1)
    m2 = gx * gx + gy * gy
    best = np.argmax(m2, axis=2)[..., None]
    gx = np.take_along_axis(gx, best, 2)[..., 0]
    gy = np.take_along_axis(gy, best, 2)[..., 0]
    mag = np.sqrt(np.take_along_axis(m2, best, 2)[..., 0])
    b = (np.arctan2(gy, gx) % (2 * np.pi)) * (N_SIGNED / (2 * np.pi))
    b0 = np.floor(b)
    f = (b - b0).astype(np.float32)
    b0 = b0.astype(np.int64) % N_SIGNED
    b1 = (b0 + 1) % N_SIGNED
    # bilinear votes into the four nearest cell centres, linear into the two nearest bins
    uy = (np.arange(h, dtype=np.float32) + 0.5) / cell - 0.5
    ux = (np.arange(w, dtype=np.float32) + 0.5) / cell - 0.5
    y0 = np.floor(uy).astype(np.int64)
    x0 = np.floor(ux).astype(np.int64)
    fy, fx = uy - y0, ux - x0
    idx, wts = [], []
    for oy, wy in ((y0, 1 - fy), (y0 + 1, fy)):
        vy = (oy >= 0) & (oy < hc)
        for ox, wx in ((x0, 1 - fx), (x0 + 1, fx)):
            vx = (ox >= 0) & (ox < wc)
            cell_w = (wy * vy)[:, None] * (wx * vx)[None, :] * mag
            cell_i = (np.clip(oy, 0, hc - 1)[:, None] * wc + np.clip(ox, 0, wc - 1)[None, :]) * N_SIGNED
            idx += [cell_i + b0, cell_i + b1]
            wts += [cell_w * (1 - f), cell_w * f]
    h18 = np.bincount(np.concatenate([a.ravel() for a in idx]), np.concatenate([a.ravel() for a in wts]),
                      minlength=hc * wc * N_SIGNED).astype(np.float32).reshape(hc, wc, N_SIGNED)
    h9 = h18[..., :N_UNSIGNED] + h18[..., N_UNSIGNED:]
    energy = np.pad((h9 * h9).sum(axis=2), 1, mode="edge")
    blocks = energy[:-1, :-1] + energy[1:, :-1] + energy[:-1, 1:] + energy[1:, 1:]  # (hc+1, wc+1)
    out = np.zeros((hc, wc, N_FEATURES), np.float32)
    for dy in (0, 1):
        for dx in (0, 1):
            n = 1.0 / np.sqrt(blocks[dy : dy + hc, dx : dx + wc] + _EPS)
            s = np.minimum(h18 * n[..., None], TRUNCATE)
            out[..., :N_SIGNED] += 0.5 * s
            out[..., N_SIGNED : N_SIGNED + N_UNSIGNED] += 0.5 * np.minimum(h9 * n[..., None], TRUNCATE)
            out[..., N_SIGNED + N_UNSIGNED + 2 * dy + dx] = 0.2357 * s.sum(axis=2)
    return out


@dataclass(frozen=True)
class BackgroundStats:
    """Generic HOG statistics: the cell mean ``mu`` ``(D,)`` and the spatial
    auto-covariance ``gamma`` ``(2r − 1, 2r − 1, D, D)``, ``gamma[r − 1 + dy, r − 1 + dx]``
    = ``E[(φ(p) − μ)(φ(p + (dy, dx)) − μ)ᵀ]`` for ``|dy|, |dx| < r``; ``cell`` the HOG cell."""

    mu: np.ndarray
    gamma: np.ndarray
    cell: int

    @property
    def radius(self) -> int:
        return (self.gamma.shape[0] + 1) // 2


def background_statistics(images: Sequence[np.ndarray], radius: int = TEMPLATE_CELLS,
                          cell: int = CELL) -> BackgroundStats:
    """``μ`` and ``Γ`` (offsets up to ``radius − 1`` cells) from the HOG of ``images``
    (each at least ``radius + 2`` cells a side), pooled over all images and positions.

    Raises
    ------
    VisionError
        No usable image.
    """
    maps = []
    for im in images:
        f = hog(im, cell)
        if min(f.shape[:2]) >= radius:
            maps.append(f.astype(np.float64))
    if not maps:
        raise VisionError("background_statistics: no image of at least radius cells")
    d = maps[0].shape[2]
    n_cells = sum(m.shape[0] * m.shape[1] for m in maps)
    mu = sum(m.sum(axis=(0, 1)) for m in maps) / n_cells
    cen = [m - mu for m in maps]
    r = int(radius)
    gamma = np.zeros((2 * r - 1, 2 * r - 1, d, d))
    for dy in range(r):
        for dx in range(-(r - 1), r):
            if dy == 0 and dx < 0:
                continue
            acc = np.zeros((d, d))
            cnt = 0
            for m in cen:
                hh, ww = m.shape[:2]
                if dy >= hh or abs(dx) >= ww:
                    continue
                a = m[: hh - dy, max(0, -dx) : ww - max(0, dx)].reshape(-1, d)
                b = m[dy:, max(0, dx) : ww + min(0, dx)].reshape(-1, d)
                acc += a.T @ b
                cnt += a.shape[0]
            g = acc / max(cnt, 1)
            gamma[r - 1 + dy, r - 1 + dx] = g
            gamma[r - 1 - dy, r - 1 - dx] = g.T
    return BackgroundStats(mu=mu, gamma=gamma, cell=cell)


def window_covariance(stats: BackgroundStats, n: int = TEMPLATE_CELLS) -> np.ndarray:
    """Covariance ``(n·n·D, n·n·D)`` of an ``n × n``-cell window's features (row-major
    cells, then features): ``Σ[(i, j), (k, l)] = Γ(k − i, l − j)``."""
    r = stats.radius
    if n > r:
        raise VisionError(f"window of {n} cells needs statistics of radius >= {n}, have {r}")
    d = stats.mu.shape[0]
    ii, jj = np.divmod(np.arange(n * n), n)
    dy = ii[None, :] - ii[:, None] + r - 1
    dx = jj[None, :] - jj[:, None] + r - 1
    blocks = stats.gamma[dy, dx]  # (nn, nn, d, d)
    return blocks.transpose(0, 2, 1, 3).reshape(n * n * d, n * n * d)


def exemplar_mean(view: np.ndarray, backgrounds: Sequence[np.ndarray], n: int = TEMPLATE_CELLS,
                  cell: int = CELL, blur_px: Sequence[float | None] = (None,),
                  rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """A view's exemplar feature ``x``: the mean ``(n, n, D)`` HOG of the view (a COIL-style
    photo on a plain dark background, resized to ``n · cell`` pixels) pasted into each of
    ``backgrounds`` (BGR, at least ``(n + 2) · cell`` a side; a one-cell margin keeps the
    border's gradients), each paste blurred by the next of ``blur_px`` in turn (``None``:
    sharp; a length in template pixels, random direction).
    """
    from wsrn.vision._features import apply_motion_blur
    from wsrn.vision._synthetic import paste_object

    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    v = np.asarray(view)
    side = n * cell
    scale = side / max(v.shape[:2])
    acc = np.zeros((n, n, N_FEATURES))
    blur = list(blur_px) or [None]
    for k, bg in enumerate(backgrounds):
        b = np.asarray(bg)
        if min(b.shape[:2]) < side + 2 * cell:
            raise VisionError(f"a background must be at least {side + 2 * cell} px a side")
        crop = np.ascontiguousarray(b[: side + 2 * cell, : side + 2 * cell])
        frame, _ = paste_object(crop, v, scale, (cell, cell))
        bl = blur[k % len(blur)]
        if bl is not None and bl > 1:
            frame = apply_motion_blur(frame, float(bl), float(g.uniform(0, np.pi)))
        acc += hog(frame, cell)[1 : n + 1, 1 : n + 1]
    return (acc / max(len(backgrounds), 1)).astype(np.float32)


def lda_template(x: np.ndarray, stats: BackgroundStats, sigma_inv: np.ndarray | None = None,
                 sigma: np.ndarray | None = None, lam: float = LAMBDA,
                 negative_mean: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """The calibrated LDA template of exemplar feature ``x`` ``(n, n, D)``: ``(w, b)`` with

        w = (Σ + λI)⁻¹ (x − m) / sqrt(wᵀ Σ w),   b = −wᵀm,

    ``m`` the negative class's window mean (default ``μ`` in every cell: generic background),
    so that ``w·φ + b`` is the z-score of window ``φ`` under the negative class.
    ``sigma`` / ``sigma_inv``: the negative class's window covariance (default
    :func:`window_covariance`) and its regularised inverse, when already computed for many
    templates."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[0]
    if sigma is None:
        sigma = window_covariance(stats, n)
    if sigma_inv is None:
        sigma_inv = np.linalg.inv(sigma + lam * np.eye(sigma.shape[0]))
    m = np.tile(stats.mu, n * n) if negative_mean is None else np.asarray(negative_mean, np.float64).reshape(-1)
    w = sigma_inv @ (x.reshape(-1) - m)
    w /= np.sqrt(max(float(w @ sigma @ w), 1e-12))
    return w.astype(np.float32), float(-w @ m)


def object_negatives(xs: Sequence[np.ndarray], sigma: np.ndarray, exclude: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """A negative class of *other objects* for LDA: the mean ``m`` of the exemplars ``xs``
    not excluded and the covariance ``Σ + S``, ``S`` their scatter about ``m``
    (``(1/N) Σ_j (x_j − m)(x_j − m)ᵀ``): a window of another object looks like one of
    those exemplars plus background noise."""
    keep = [np.asarray(x, np.float64).reshape(-1) for x, e in zip(xs, exclude) if not e]
    if not keep:
        raise VisionError("object_negatives: no exemplar left")
    a = np.stack(keep)
    m = a.mean(axis=0)
    c = a - m
    return m, sigma + c.T @ c / len(keep)


def quantise(x: np.ndarray, bits: int = 8) -> tuple[np.ndarray, float]:
    """``x`` (non-negative) on ``2**bits`` levels with one scale: ``(q, s)``, ``x ≈ q · s``,
    ``q`` uint8 (``bits`` ≤ 8; two 4-bit values would share a byte on the radio)."""
    if not 1 <= int(bits) <= 8:
        raise VisionError(f"bits must be in 1..8, got {bits!r}")
    top = 2 ** int(bits) - 1
    x = np.asarray(x, dtype=np.float64)
    s = max(float(x.max()), 1e-9) / top
    return np.clip(np.round(x / s), 0, top).astype(np.uint8), s


def dequantise(q: np.ndarray, s: float) -> np.ndarray:
    """Inverse of :func:`quantise`."""
    return np.asarray(q, dtype=np.float32) * np.float32(s)


def pyramid_scales(size_px: tuple[float, float], n: int = TEMPLATE_CELLS, cell: int = CELL,
                   per_octave: int = 4) -> list[float]:
    """Frame resize factors that bring an object (its square photo) of ``size_px`` (min,
    max) to the template's ``n · cell`` pixels, ``per_octave`` a factor of 2."""
    side = n * cell
    hi, lo = side / size_px[0], side / size_px[1]
    k = int(np.ceil(np.log2(hi / lo) * per_octave - 1e-9))
    return [float(hi * 2 ** (-i / per_octave)) for i in range(k + 1)]


@dataclass
class ExemplarBank:
    """Templates ``W`` ``(n·n·D, T)`` with biases ``b`` ``(T,)``, each template's object
    index ``obj`` ``(T,)`` and view ``view`` ``(T,)``; ``n`` cells a side, HOG ``cell``."""

    W: np.ndarray
    b: np.ndarray
    obj: np.ndarray
    view: np.ndarray
    n: int = TEMPLATE_CELLS
    cell: int = CELL

    @classmethod
    def from_exemplars(cls, xs: Sequence[np.ndarray], obj: Sequence[int], view: Sequence[int],
                       stats: BackgroundStats, lam: float = LAMBDA, negatives: str = "background"
                       ) -> ExemplarBank:
        """LDA templates (:func:`lda_template`) of exemplar features ``xs`` (all ``(n, n, D)``).

        ``negatives``: ``"background"`` (Hariharan et al.: generic background statistics) or
        ``"objects"`` (each object's templates against the *other* objects of the bank,
        :func:`object_negatives`: what sets one known object apart from the others and from
        any object-like blob, rather than from clutter)."""
        n = int(np.asarray(xs[0]).shape[0])
        obj = np.asarray(obj)
        sigma = window_covariance(stats, n)
        eye = lam * np.eye(sigma.shape[0])
        ws, bs = [None] * len(xs), [0.0] * len(xs)
        if negatives == "background":
            sigma_inv = np.linalg.inv(sigma + eye)
            for j, x in enumerate(xs):
                ws[j], bs[j] = lda_template(x, stats, sigma_inv, sigma, lam)
        elif negatives == "objects":
            for o in np.unique(obj):
                m, s_neg = object_negatives(xs, sigma, obj == o)
                s_inv = np.linalg.inv(s_neg + eye)
                for j in np.flatnonzero(obj == o):
                    ws[j], bs[j] = lda_template(xs[j], stats, s_inv, s_neg, lam, m)
        else:
            raise VisionError(f"negatives must be 'background' or 'objects', got {negatives!r}")
        return cls(W=np.stack(ws, axis=1), b=np.asarray(bs, np.float32), obj=obj,
                   view=np.asarray(view), n=n, cell=stats.cell)


def score_maps(feat: np.ndarray, bank: ExemplarBank) -> np.ndarray:
    """Every template's score of every ``n × n`` window of HOG map ``feat``:
    ``(Hc − n + 1, Wc − n + 1, T)`` (empty when the map is smaller than a window)."""
    n = bank.n
    hc, wc, d = feat.shape
    if hc < n or wc < n:
        return np.zeros((0, 0, bank.W.shape[1]), np.float32)
    win = np.lib.stride_tricks.sliding_window_view(feat, (n, n), axis=(0, 1))  # (py, px, d, n, n)
    py, px = win.shape[:2]
    cols = np.ascontiguousarray(win.transpose(0, 1, 3, 4, 2)).reshape(py * px, n * n * d)
    return (cols @ bank.W + bank.b).reshape(py, px, -1)


def detect_templates(image: np.ndarray, bank: ExemplarBank, scales: Sequence[float], n_objects: int | None = None
                     ) -> dict[str, np.ndarray]:
    """Every template's and every object's best over the windows of the pyramid ``scales``.

    Returns a dict: ``score`` ``(T,)`` each template's best window score and ``box``
    ``(T, 4)`` that window ``(x0, y0, x1, y1)`` in frame pixels (the template's square);
    ``margin`` ``(K,)`` each object's best *local margin*, over windows, of its best
    template's score over the best score of any other object's template at the same window,

        margin(o) = max_window [ max_{t ∈ o} s_t(window) − max_{t ∉ o} s_t(window) ],

    (a window that looks like object ``o`` and like no other known object) and
    ``margin_box`` ``(K, 4)`` that window. ``-inf`` where no level holds a window.
    """
    t = bank.W.shape[1]
    k = int(bank.obj.max()) + 1 if n_objects is None else int(n_objects)
    best = np.full(t, -np.inf)
    box = np.zeros((t, 4))
    mbest = np.full(k, -np.inf)
    mbox = np.zeros((k, 4))
    img = np.asarray(image)
    groups = [np.flatnonzero(bank.obj == o) for o in range(k)]
    for s in scales:
        im = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        if min(im.shape[:2]) < max(3, bank.n) * bank.cell:
            continue
        sm = score_maps(hog(im, bank.cell), bank)
        if sm.size == 0:
            continue
        px = sm.shape[1]
        flat = sm.reshape(-1, t)
        arg = flat.argmax(axis=0)
        top = flat[arg, np.arange(t)]
        better = top > best
        yy, xx = np.divmod(arg, px)
        best[better] = top[better]
        box[better] = np.stack([xx, yy, xx + bank.n, yy + bank.n], axis=1)[better] * (bank.cell / s)
        per_obj = np.stack([flat[:, g].max(axis=1) if g.size else np.full(flat.shape[0], -np.inf)
                            for g in groups], axis=1)  # (P, K)
        if k > 1:
            order = np.sort(per_obj, axis=1)
            other = np.where(per_obj >= order[:, -1:], order[:, -2:-1], order[:, -1:])
        else:
            other = np.zeros_like(per_obj)
        marg = per_obj - other
        parg = marg.argmax(axis=0)
        ptop = marg[parg, np.arange(k)]
        better = ptop > mbest
        yy, xx = np.divmod(parg, px)
        mbest[better] = ptop[better]
        mbox[better] = np.stack([xx, yy, xx + bank.n, yy + bank.n], axis=1)[better] * (bank.cell / s)
    return {"score": best, "box": box, "margin": mbest, "margin_box": mbox}


def detect(image: np.ndarray, bank: ExemplarBank, scales: Sequence[float], n_objects: int | None = None
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each object's best score over the pyramid ``scales`` of ``image``, its box
    ``(x0, y0, x1, y1)`` in frame pixels (the template's square) and its template index:
    ``(score (K,), box (K, 4), template (K,))``, ``K`` objects (``-inf`` where none fits)."""
    k = int(bank.obj.max()) + 1 if n_objects is None else int(n_objects)
    d = detect_templates(image, bank, scales, k)
    score, boxes = d["score"], d["box"]
    best = np.full(k, -np.inf)
    box = np.zeros((k, 4))
    tmpl = np.full(k, -1)
    for o in range(k):
        sel = np.flatnonzero(bank.obj == o)
        if sel.size:
            j = sel[np.argmax(score[sel])]
            best[o], box[o], tmpl[o] = score[j], boxes[j], j
    return best, box, tmpl
