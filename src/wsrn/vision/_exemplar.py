"""Exemplar whitened-HOG detection: a non-keypoint evidence channel (issue 9 §6).

The recognizer's default second channel (:class:`~wsrn.vision.Recognizer`, ``exemplar=True``;
the templates travel in the cloud, :class:`~wsrn.vision._cloud.ExemplarTemplates`; the
product's part is at the end of this module, the study's in ``bench.exemplar_study``;
docs/vision.md "The exemplar channel"). Keypoints fail on the robot's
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

What travels over the radio is ``x`` (non-negative, 4 bits a number after :func:`quantise`,
with one float32 scale a template); the robot computes ``μ, Γ`` (:func:`robot_statistics`)
and ``w`` itself.
"""

from __future__ import annotations

import functools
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
    "UNKNOWN_EVIDENCE",
    "BackgroundStats",
    "ExemplarBank",
    "DEFAULT_BITS",
    "DEFAULT_THRESHOLD",
    "background_statistics",
    "bank_of",
    "cloud_exemplars",
    "dequantise",
    "evidence",
    "frame_scales",
    "hog_reference",
    "posterior_margin",
    "robot_statistics",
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


def _hog_input(image: np.ndarray, cell: int) -> tuple[np.ndarray, int, int, int, int]:
    """The image as float (:func:`_as_float`), its size and its size in cells; raises
    :class:`VisionError` when it holds fewer than 3 × 3 cells."""
    img = _as_float(image)
    h, w = img.shape[:2]
    hc, wc = h // cell, w // cell
    if hc < 3 or wc < 3:
        raise VisionError(f"hog needs at least 3 x 3 cells of {cell} px, got a {w}x{h} image")
    return img, h, w, hc, wc


def hog_reference(image: np.ndarray, cell: int = CELL) -> np.ndarray:
    """The reference implementation of :func:`hog` (per-pixel votes counted with
    ``np.bincount``; slow on large frames, kept as the definition the fast one is tested
    against). The image's HOG, ``(H // cell, W // cell, N_FEATURES)`` float32 (see the module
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
    img, h, w, hc, wc = _hog_input(image, cell)
    mag, b0, b1, f = _gradients(img)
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
    return _normalise(h18)


def _gradients(img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel: the gradient magnitude of the channel with the largest one (centred
    differences, replicated border), its two nearest orientation bins ``b0``, ``b1`` of
    :data:`N_SIGNED` over ``[0, 2π)`` and the weight ``f`` of ``b1``."""
    h, w = img.shape[:2]
    k = np.array([[-1.0, 0.0, 1.0]], np.float32)
    gx = cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REPLICATE).reshape(h, w, -1)
    gy = cv2.filter2D(img, -1, k.T, borderType=cv2.BORDER_REPLICATE).reshape(h, w, -1)
    m2 = gx * gx + gy * gy
    if m2.shape[2] > 1:  # the first channel of the largest magnitude (as argmax picks it)
        bx, by, bm = gx[..., 0], gy[..., 0], m2[..., 0]
        for c in range(1, m2.shape[2]):
            take = m2[..., c] > bm
            bx = np.where(take, gx[..., c], bx)
            by = np.where(take, gy[..., c], by)
            bm = np.where(take, m2[..., c], bm)
        gx, gy, m2 = bx, by, bm
    else:
        gx, gy, m2 = gx[..., 0], gy[..., 0], m2[..., 0]
    mag = np.sqrt(m2)
    b = (np.arctan2(gy, gx) % (2 * np.pi)) * (N_SIGNED / (2 * np.pi))
    b0 = np.floor(b)
    f = (b - b0).astype(np.float32)
    b0 = b0.astype(np.int64) % N_SIGNED
    return mag, b0, (b0 + 1) % N_SIGNED, f


def _normalise(h18: np.ndarray) -> np.ndarray:
    """The 31 features a cell from its 18 contrast-sensitive orientation energies (see the
    module docstring)."""
    hc, wc = h18.shape[:2]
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


def _cell_weights(n: int, cells: int, cell: int):
    """The ``(cells, n)`` sparse matrix of a pixel row's (or column's) linear weights into
    the two nearest cell centres (votes beyond the first or last centre's cell dropped, as
    :func:`hog_reference` does)."""
    from scipy import sparse

    u = (np.arange(n, dtype=np.float32) + 0.5) / cell - 0.5
    i0 = np.floor(u).astype(np.int64)
    f = u - i0
    rows = np.concatenate([i0, i0 + 1])
    cols = np.concatenate([np.arange(n), np.arange(n)])
    data = np.concatenate([1 - f, f]).astype(np.float32)
    keep = (rows >= 0) & (rows < cells)
    return sparse.csr_matrix((data[keep], (rows[keep], cols[keep])), shape=(cells, n))


def hog(image: np.ndarray, cell: int = CELL) -> np.ndarray:
    """The image's HOG, ``(H // cell, W // cell, N_FEATURES)`` float32 (see the module
    docstring): :func:`hog_reference`'s features, computed separably. Each pixel's magnitude
    goes into its two orientation images (18 of them), and the bilinear vote into the cells
    is a product with two sparse matrices, ``Ky · O · Kxᵀ`` (two weights a pixel a
    direction), instead of eight scattered votes a pixel (≈ 20 × faster on a 1032 × 778
    frame; equal to the reference to float32 rounding, tested).

    Raises
    ------
    VisionError
        Not an image, or smaller than 3 × 3 cells.
    """
    img, h, w, hc, wc = _hog_input(image, cell)
    mag, b0, b1, f = _gradients(img)
    o = np.zeros((h * w, N_SIGNED), np.float32)
    rows = np.arange(h * w)
    o[rows, b0.ravel()] = (mag * (1 - f)).ravel()
    o[rows, b1.ravel()] = (mag * f).ravel()
    a = _cell_weights(h, hc, cell) @ o.reshape(h, w * N_SIGNED)  # (hc, w·18)
    a = np.ascontiguousarray(a.reshape(hc, w, N_SIGNED).transpose(1, 0, 2)).reshape(w, hc * N_SIGNED)
    h18 = (_cell_weights(w, wc, cell) @ a).reshape(wc, hc, N_SIGNED).transpose(1, 0, 2)
    return _normalise(np.ascontiguousarray(h18, dtype=np.float32))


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


def _level_scores(image: np.ndarray, bank: ExemplarBank, scales: Sequence[float], maps=score_maps):
    """``(scale, scores (P, T), windows a row)`` of each pyramid level that holds a window:
    the image resized by ``scale``, its HOG (:func:`hog`) scored by every template
    (``maps(feat, bank)``, default :func:`score_maps`)."""
    img = np.asarray(image)
    for s in scales:
        im = img if s == 1.0 else cv2.resize(img, None, fx=s, fy=s,
                                             interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        if min(im.shape[:2]) < max(3, bank.n) * bank.cell:
            continue
        sm = maps(hog(im, bank.cell), bank)
        if sm.size == 0:
            continue
        yield s, sm.reshape(-1, sm.shape[-1]), sm.shape[1]


def _keep_best(best: np.ndarray, box: np.ndarray, values: np.ndarray, px: int, s: float, bank: ExemplarBank) -> None:
    """Update ``best`` (M,) and ``box`` (M, 4) in place with each column's best window of
    ``values`` (P, M) at level ``s``, the box in frame pixels (the template's square)."""
    arg = values.argmax(axis=0)
    top = values[arg, np.arange(values.shape[1])]
    better = top > best
    yy, xx = np.divmod(arg, px)
    best[better] = top[better]
    box[better] = np.stack([xx, yy, xx + bank.n, yy + bank.n], axis=1)[better] * (bank.cell / s)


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
    groups = [np.flatnonzero(bank.obj == o) for o in range(k)]
    for s, flat, px in _level_scores(image, bank, scales):
        _keep_best(best, box, flat, px, s, bank)
        per_obj = np.stack([flat[:, g].max(axis=1) if g.size else np.full(flat.shape[0], -np.inf)
                            for g in groups], axis=1)  # (P, K)
        if k > 1:
            order = np.sort(per_obj, axis=1)
            other = np.where(per_obj >= order[:, -1:], order[:, -2:-1], order[:, -1:])
        else:
            other = np.zeros_like(per_obj)
        _keep_best(mbest, mbox, per_obj - other, px, s, bank)
    return {"score": best, "box": box, "margin": mbest, "margin_box": mbox}


def detect(image: np.ndarray, bank: ExemplarBank, scales: Sequence[float], n_objects: int | None = None,
           maps=score_maps) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each object's best score over the pyramid ``scales`` of ``image``, its box
    ``(x0, y0, x1, y1)`` in frame pixels (the template's square) and its template index:
    ``(score (K,), box (K, 4), template (K,))``, ``K`` objects (``-inf`` where none fits).
    One HOG a level (:func:`hog`), every window scored by every template at once:
    ``maps(feat, bank)`` ``(Hc − n + 1, Wc − n + 1, T)``, default :func:`score_maps` (another
    window score plugs in here, e.g. ``bench.occlusion_study``'s)."""
    k = int(bank.obj.max()) + 1 if n_objects is None else int(n_objects)
    t = bank.W.shape[1]
    tbest = np.full(t, -np.inf)
    tbox = np.zeros((t, 4))
    for s, flat, px in _level_scores(image, bank, scales, maps):
        _keep_best(tbest, tbox, flat, px, s, bank)
    best = np.full(k, -np.inf)
    box = np.zeros((k, 4))
    tmpl = np.full(k, -1)
    for o in range(k):
        sel = np.flatnonzero(bank.obj == o)
        if sel.size:
            j = sel[np.argmax(tbest[sel])]
            best[o], box[o], tmpl[o] = tbest[j], tbox[j], j
    return best, box, tmpl


# ----------------------------------------------------------------------------- the product
#
# What the cloud carries (``build_cloud``: one quantised ``x`` a view, :func:`cloud_exemplars`)
# and what the robot does with it (:class:`~wsrn.vision.Recognizer`: :func:`robot_statistics`,
# :func:`bank_of`, :func:`detect`, :func:`decide`); the settings are the exemplar study's
# (bench.exemplar_study, docs/BENCHMARKS.md "Exemplar study").

#: Synthetic clutter frames of the robot's background statistics (seeds far from any other use).
STATS_SEEDS = tuple(range(50_000, 50_060))
#: Their size, and the object sizes (pixels) and motion blur (pixels) their pyramid levels
#: and blurred half stand for (the robot's first sight, bench.vision_robot).
STATS_FRAME = (240, 320)
STATS_SIZE_PX = (64.0, 128.0)
STATS_BLUR_PX = (3.0, 15.0)
#: Synthetic clutter pastes a view's ``x`` is the mean HOG of (every other one blurred).
N_PASTES = 16
#: Blur of the blurred pastes, template pixels.
PASTE_BLUR_PX = (2.0, 12.0)
#: Bits a quantised value of ``x`` (what the cloud carries; two values a byte).
DEFAULT_BITS = 4
#: The decision's weights: z + W_COLOUR · colour intersection + W_INLIERS · min(inliers, INLIER_CAP),
#: the intersection :meth:`~wsrn.vision._colour.FrameColour.intersection` of the window's middle
#: with the object's colour model (in [0, 1]; it replaced 0.5 × the window's mean colour LLR:
#: docs/BENCHMARKS.md "The colour of the window's middle").
W_COLOUR = 6.0
W_INLIERS = 0.5
INLIER_CAP = 6
#: The evidence of an object the robot does not know, the decision's extra competitor
#: (:func:`posterior_margin`): about the lower quartile of the best evidence of the development
#: absent frames (8.6–8.8; docs/BENCHMARKS.md "The colour of the window's middle"). Among ten
#: known objects it costs nothing (top-1 at 2 % false 0.785 against 0.79); with few known
#: objects it is what keeps a colour-alike absent object from being named for want of rivals.
UNKNOWN_EVIDENCE = 8.0
#: The decision's threshold on the best object's log-odds against the other known objects and
#: the unknown one (``python -m bench.exemplar_threshold``): the lowest, rounded up to 0.1, with
#: ≤ 2 % false detections on the pooled development absent frames of the library's clouds, 200
#: COIL robot frames and 40 rendered ones (2.46 with the window's colour intersection: 2 % and
#: 0 % there, top-1 0.75 and 0.975; 2.46 too with the mean LLR before it, 1.5 % and 2.5 %).
DEFAULT_THRESHOLD = 2.5
#: Object sizes (pixels) searched when nothing is known: from the template's 64 px to a
#: third of the frame's shorter side, at least 128 px.
MIN_OBJECT_PX = 64.0
MAX_OBJECT_FRACTION = 1.0 / 3.0
MIN_MAX_OBJECT_PX = 128.0
#: Pyramid levels an octave.
PER_OCTAVE = 4


@functools.lru_cache(maxsize=2)
def robot_statistics(cell: int = CELL, n: int = TEMPLATE_CELLS) -> BackgroundStats:
    """The robot's generic background statistics ``μ, Γ``: :func:`background_statistics` of
    the 60 synthetic clutter frames :data:`STATS_SEEDS` (:func:`~wsrn.vision._synthetic.cluttered_background`,
    320 × 240), each resized like one of the pyramid levels of a 64–128 px object, every
    other one motion-blurred 3–15 px. Deterministic; computed once a process (about 1 s)
    rather than shipped, so that they always follow this module's HOG."""
    from wsrn.vision._features import apply_motion_blur
    from wsrn.vision._synthetic import cluttered_background

    rng = np.random.default_rng(STATS_SEEDS[0])
    levels = pyramid_scales(STATS_SIZE_PX, n, cell)
    ims = []
    for k, s in enumerate(STATS_SEEDS):
        im = cluttered_background(STATS_FRAME, s)
        if k % 2:
            im = apply_motion_blur(im, float(rng.uniform(*STATS_BLUR_PX)), float(rng.uniform(0, np.pi)))
        f = levels[k % len(levels)]
        ims.append(cv2.resize(im, None, fx=f, fy=f, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR))
    return background_statistics(ims, n, cell)


@functools.lru_cache(maxsize=2)
def _robot_sigma(lam: float = LAMBDA) -> tuple[np.ndarray, np.ndarray]:
    st = robot_statistics()
    sigma = window_covariance(st, TEMPLATE_CELLS)
    return sigma, np.linalg.inv(sigma + lam * np.eye(sigma.shape[0]))


def cloud_exemplars(views: Sequence[np.ndarray], seed: int = 0, n_pastes: int = N_PASTES
                    ) -> list[np.ndarray]:
    """Each view's exemplar feature ``x`` (:func:`exemplar_mean`): the view (a photo on a
    plain dark background) pasted into ``n_pastes`` crops of synthetic clutter, every other
    paste blurred by :data:`PASTE_BLUR_PX` (seeded by ``seed``)."""
    from wsrn.vision._synthetic import cluttered_background

    g = np.random.default_rng((int(seed), 4099))
    side = (TEMPLATE_CELLS + 2) * CELL
    out = []
    for v in views:
        bgs = [cluttered_background((side, side), g) for _ in range(int(n_pastes))]
        blur = [None if i % 2 == 0 else float(g.uniform(*PASTE_BLUR_PX)) for i in range(int(n_pastes))]
        out.append(exemplar_mean(np.asarray(v), bgs, TEMPLATE_CELLS, CELL, blur, g))
    return out


def bank_of(xs: Sequence[np.ndarray], obj: Sequence[int], view: Sequence[int], lam: float = LAMBDA) -> ExemplarBank:
    """The LDA templates of exemplar features ``xs`` against :func:`robot_statistics`
    (the regularised window covariance inverted once a process)."""
    st = robot_statistics()
    sigma, sigma_inv = _robot_sigma(float(lam))
    ws, bs = [], []
    for x in xs:
        w, b = lda_template(x, st, sigma_inv, sigma, lam)
        ws.append(w)
        bs.append(b)
    return ExemplarBank(W=np.stack(ws, axis=1), b=np.asarray(bs, np.float32), obj=np.asarray(obj),
                        view=np.asarray(view), n=TEMPLATE_CELLS, cell=CELL)


def frame_scales(shape: tuple[int, ...], size_px: tuple[float, float] | None = None) -> list[float]:
    """The pyramid of a frame of ``shape``: :func:`pyramid_scales` of ``size_px`` (the object
    sizes to look for, pixels), by default :data:`MIN_OBJECT_PX` to a third of the shorter side
    (at least :data:`MIN_MAX_OBJECT_PX`); levels whose image is under a window are left out."""
    h, w = int(shape[0]), int(shape[1])
    if size_px is None:
        size_px = (MIN_OBJECT_PX, max(MIN_MAX_OBJECT_PX, MAX_OBJECT_FRACTION * min(h, w)))
    lo, hi = (float(v) for v in size_px)
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
        raise VisionError(f"size_px must be 0 < min <= max, got {size_px!r}")
    side = TEMPLATE_CELLS * CELL
    return [s for s in pyramid_scales((lo, hi), per_octave=PER_OCTAVE) if min(h, w) * s >= side]


def posterior_margin(s: np.ndarray, unknown: float | None = None) -> tuple[int, float]:
    """The best object of evidence ``s`` ``(K,)`` (K ≥ 2) and its log-odds against the
    other known objects and an unknown one (softmax over objects):
    ``s_best − log(Σ_{o ≠ best} exp(s_o) + exp(u))``, ``u`` = ``unknown`` (default
    :data:`UNKNOWN_EVIDENCE`; ``-inf``: the known objects alone)."""
    s = np.asarray(s, dtype=np.float64)
    u = UNKNOWN_EVIDENCE if unknown is None else float(unknown)
    o = int(np.argmax(s))
    rest = np.append(np.delete(s, o), u)
    top = rest.max()
    return o, float(s[o] - (top + np.log(np.exp(rest - top).sum())))


def evidence(z: np.ndarray, colour: np.ndarray, inliers: np.ndarray) -> np.ndarray:
    """Per object: ``z + W_COLOUR · colour + W_INLIERS · min(inliers, INLIER_CAP)``, ``colour``
    the window's colour intersection (a missing one, NaN, counts 0)."""
    return (np.asarray(z, np.float64) + W_COLOUR * np.nan_to_num(np.asarray(colour, np.float64))
            + W_INLIERS * np.minimum(np.asarray(inliers, np.float64), INLIER_CAP))
