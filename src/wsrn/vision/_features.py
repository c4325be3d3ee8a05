"""Local features: OpenCV SIFT and a reconstruction of MoBIF (Pretto et al., ICRA 2009).

One interface, :func:`extract`, returns :class:`Features`: keypoints as an ``(N, 5)``
float32 array ``[x, y, scale, angle_deg, response]`` and descriptors as ``(N, 128)`` uint8.

``scale`` is OpenCV's ``KeyPoint.size`` (diameter of the keypoint's neighbourhood, twice
the Gaussian sigma of its level, in input pixels). Angles of the motion-blur helpers are in
radians in image coordinates (x to the right, y *down*): a blur at angle ``theta`` smears
along ``u = (cos theta, sin theta)``; angles are returned in ``[0, pi)``.

MoBIF here is a reconstruction (the paper's full text was not available); see
``docs/mobif.md`` for what is the paper's and what is ours.
"""

from __future__ import annotations

import io
import math
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from wsrn._limits import MAX_FEATURES, MAX_MOBIF_PIXELS, MAX_SIFT_PIXELS
from wsrn.config import atomic_write
from wsrn.errors import WsrnError
from wsrn.vision import _blur

__all__ = [
    "VisionError",
    "Features",
    "METHODS",
    "MOBIF_RATIO",
    "extract",
    "estimate_motion_blur",
    "motion_blur_kernel",
    "apply_motion_blur",
    "match_descriptors",
    "save_features",
    "load_features",
]

#: Feature extraction methods accepted by :func:`extract`.
METHODS = ("sift", "mobif")
#: Stricter ratio test suggested for MoBIF's "highly distinctive" matches (NOTES.md step 5).
MOBIF_RATIO = 0.7

#: Side of the analysis windows and their stride (pixels), the blur lengths searched: see
#: :mod:`wsrn.vision._blur` (the calibrated "no blur" decision lives there).
WINDOW = _blur.WINDOW
STRIDE = _blur.STRIDE
MIN_BLUR_PX = _blur.MIN_BLUR_PX
MAX_BLUR_PX = _blur.MAX_BLUR_PX
#: Clusters whose centres are closer than this in (L cos 2θ, L sin 2θ) are merged (pixels).
MERGE_DIST_PX = 3.0
#: Clusters holding less than this fraction of the windows are merged into the nearest.
MIN_CLUSTER_FRACTION = 0.05
#: Maximum number of blur clusters (discrete blur regions).
MAX_CLUSTERS = 3
#: Nominal blur of a sharp camera image (sigma, pixels), as SIFT assumes.
NOMINAL_SIGMA = 0.5

#: MoBIF descriptors on blurred regions: ``"level"`` (OpenCV's window for the detected level)
#: or ``"effective"`` (the window of the effective scale sqrt(sigma_s^2 + sigma_b^2)).
DESCRIPTOR_SCALE = "level"
_MOBIF_PARAMS = {"blur", "psf", "z_threshold", "descriptor_scale", "adapt"}
#: What MoBIF does with a blurred region: ``"deconvolve"`` (Wiener with the region's PSF, then
#: SIFT: the best measured against clouds of sharp photos, ``bench.blur``) or
#: ``"isotropize"`` (the blur-adapted scale space of the reconstruction, docs/mobif.md).
ADAPT = "deconvolve"
ADAPTS = ("deconvolve", "isotropize")
#: Wiener noise-to-signal ratio of :func:`_deconvolve` with a known (predicted) PSF: 0.003, 0.01,
#: 0.03, 0.1 measured on COIL recognition (bench.blur's set-up): 0.03 never below SIFT, the
#: smaller ones lose on a curved Levin kernel, 0.1 is a few points lower everywhere.
WIENER_K = 0.03
#: The same for a blind estimate, whose length is off by up to a pixel or two: a mismatched PSF
#: rings under light regularisation (synthetic L = 18 px, estimated 18.75: matching score 0.40,
#: 0.44, 0.49 with 0.01, 0.03, 0.1; SIFT 0.46).
WIENER_K_BLIND = 0.1

_DEFAULT_SIFT = {"n_features": 0, "contrast_threshold": 0.04, "edge_threshold": 10.0, "sigma": 1.6}


class VisionError(WsrnError, ValueError):
    """Invalid input to the vision layer (empty image, bad method, corrupt feature file)."""


@dataclass(frozen=True)
class Features:
    """Keypoints and descriptors of one image.

    Attributes
    ----------
    keypoints : numpy.ndarray
        ``(N, 5)`` float32, columns ``x, y, scale, angle_deg, response``.
    descriptors : numpy.ndarray
        ``(N, 128)`` uint8 SIFT-like descriptors, row ``i`` belongs to keypoint ``i``.
    """

    keypoints: np.ndarray
    descriptors: np.ndarray

    def __len__(self) -> int:
        return int(self.keypoints.shape[0])


# --------------------------------------------------------------------------- input handling


def _to_gray_u8(image: np.ndarray) -> np.ndarray:
    """Validate an image and return it as a contiguous 2-D uint8 array."""
    if not isinstance(image, np.ndarray):
        raise VisionError(f"image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise VisionError(f"image is empty (shape {image.shape})")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        if image.shape[2] == 4:
            image = image[:, :, :3]
        image = image.astype(np.float32).mean(axis=2) if image.dtype != np.uint8 else cv2.cvtColor(
            np.ascontiguousarray(image), cv2.COLOR_BGR2GRAY
        )
    if image.ndim != 2:
        raise VisionError(f"image must be gray (H, W) or colour (H, W, 3), got shape {image.shape}")
    if min(image.shape) < 16:
        raise VisionError(f"image too small for feature extraction: {image.shape}")
    if image.dtype == np.uint8:
        return np.ascontiguousarray(image)
    if np.issubdtype(image.dtype, np.floating):
        if not np.all(np.isfinite(image)):
            raise VisionError("image contains NaN or infinite values")
        lo, hi = float(image.min()), float(image.max())
        if lo < -1e-6 or hi > 1.0 + 1e-6:
            raise VisionError(f"float image must lie in [0, 1], got [{lo:.3g}, {hi:.3g}]")
        return np.ascontiguousarray(np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8))
    if np.issubdtype(image.dtype, np.integer):
        if image.min() < 0 or image.max() > 255:
            raise VisionError("integer image must lie in [0, 255]")
        return np.ascontiguousarray(image.astype(np.uint8))
    raise VisionError(f"unsupported image dtype {image.dtype}")


def _pack(kps: list, desc: np.ndarray | None) -> Features:
    n = len(kps)
    k = np.array([(kp.pt[0], kp.pt[1], kp.size, kp.angle, kp.response) for kp in kps],
                 dtype=np.float32).reshape(n, 5)
    if desc is None or n == 0:
        d = np.zeros((0, 128), dtype=np.uint8)
        k = k[:0]
    else:
        d = np.clip(np.rint(desc), 0, 255).astype(np.uint8)
    return Features(keypoints=k, descriptors=d)


def _sift_detector(params: dict) -> cv2.SIFT:
    p = dict(_DEFAULT_SIFT)
    unknown = set(params) - set(p) - _MOBIF_PARAMS
    if unknown:
        raise VisionError(f"unknown feature parameter(s): {sorted(unknown)}")
    p.update({k: v for k, v in params.items() if k in p})
    return cv2.SIFT_create(
        nfeatures=int(p["n_features"]),
        contrastThreshold=float(p["contrast_threshold"]),
        edgeThreshold=float(p["edge_threshold"]),
        sigma=float(p["sigma"]),
    )


# --------------------------------------------------------------------------- blur synthesis


def motion_blur_kernel(length_px: float, angle_rad: float) -> np.ndarray:
    """Line point spread function of a uniform linear motion.

    Parameters
    ----------
    length_px : float
        Length of the motion (pixels); ``<= 1`` gives the identity kernel.
    angle_rad : float
        Direction of the motion (radians, image coordinates, y down).

    Returns
    -------
    numpy.ndarray
        Square, odd-sized float32 kernel summing to 1 (anti-aliased segment).
    """
    length = float(length_px)
    if not np.isfinite(length) or length < 0:
        raise VisionError(f"blur length must be a finite number >= 0, got {length_px!r}")
    if length <= 1.0:
        return np.ones((1, 1), dtype=np.float32)
    half = int(np.ceil(length / 2.0)) + 1
    size = 2 * half + 1
    k = np.zeros((size, size), dtype=np.float64)
    n = max(int(length * 8), 16)
    t = (np.arange(n) + 0.5) / n * length - length / 2.0
    xs = half + t * np.cos(angle_rad)
    ys = half + t * np.sin(angle_rad)
    x0, y0 = np.floor(xs).astype(int), np.floor(ys).astype(int)
    fx, fy = xs - x0, ys - y0
    for dy, dx, w in ((0, 0, (1 - fx) * (1 - fy)), (0, 1, fx * (1 - fy)), (1, 0, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(k, (y0 + dy, x0 + dx), w)
    return (k / k.sum()).astype(np.float32)


def apply_motion_blur(image: np.ndarray, length_px: float, angle_rad: float) -> np.ndarray:
    """Blur an image with :func:`motion_blur_kernel` (same dtype and shape, reflected borders)."""
    if not isinstance(image, np.ndarray) or image.size == 0:
        raise VisionError("image must be a non-empty numpy array")
    kernel = motion_blur_kernel(length_px, angle_rad)
    src = image.astype(np.float32)
    out = cv2.filter2D(src, -1, kernel, borderType=cv2.BORDER_REFLECT)
    if image.dtype == np.uint8:
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return out.astype(image.dtype)


# --------------------------------------------------------------------------- blur estimation


def estimate_motion_blur(image: np.ndarray, z_threshold: float | None = None) -> tuple[float, float]:
    """Estimate one global linear motion blur, or say "no blur".

    The window spectra (:mod:`wsrn.vision._blur`), each normalised to its band power, are
    averaged over the windows with enough texture; the angular cepstral test decides.

    Parameters
    ----------
    image : numpy.ndarray
        Gray or colour image (uint8, or float in [0, 1]).
    z_threshold : float, optional
        Decision threshold (default :data:`wsrn.vision._blur.Z_THRESHOLD`, calibrated on
        sharp real images).

    Returns
    -------
    tuple of float
        ``(length_px, angle_rad)``; ``(0.0, 0.0)`` when no blur is detected (or the image has
        too little texture to tell). The angle is in ``[0, pi)``, image coordinates (y down).
    """
    gray = _to_gray_u8(image)
    zt = _blur.Z_THRESHOLD if z_threshold is None else float(z_threshold)
    power, _, _, floor, _ = _blur.window_power(gray)
    npow, floors = _blur.normalise_power(power, floor)
    npow = npow.reshape(-1, _blur.WINDOW, _blur.WINDOW)
    floors = floors.ravel()
    _, _, _, tex = _blur.analyse_power(power.reshape(npow.shape), floor)
    keep = tex >= _blur.MIN_TEXTURE
    if not keep.any():
        return (0.0, 0.0)
    length, theta, z, _ = _blur.analyse_mean(npow[keep], floors[keep])
    return (length, theta) if (z > zt and length >= MIN_BLUR_PX) else (0.0, 0.0)


def _cluster_blur(
    gray: np.ndarray, z_threshold: float | None = None
) -> tuple[np.ndarray, list[tuple[float, float]], _blur.BlurWindows]:
    """Blur regions of an image: the window label grid (-1: no blur or abstaining), one PSF
    per label, and the window analysis (:class:`wsrn.vision._blur.BlurWindows`).

    Only windows that declare blur (calibrated test, enough texture) are clustered, in
    ``(L cos 2θ, L sin 2θ)``; each cluster's PSF is re-estimated from the mean normalised
    spectrum of its windows and kept only if that passes the test too.
    """
    zt = _blur.Z_THRESHOLD if z_threshold is None else float(z_threshold)
    power, cy, cx, floor, sigma = _blur.window_power(gray)
    npow, floors = _blur.normalise_power(power, floor)
    ny, nx = power.shape[:2]
    pad = np.pad(npow, ((1, 1), (1, 1), (0, 0), (0, 0)), mode="edge")
    local = sum(pad[dy : dy + ny, dx : dx + nx] for dy in range(3) for dx in range(3)) / 9.0
    padf = np.pad(floors, 1, mode="edge")
    lfloors = sum(padf[dy : dy + ny, dx : dx + nx] for dy in range(3) for dx in range(3)) / 9.0
    lengths, thetas, zs, tex = _blur.analyse_power(local, lfloors)
    win = _blur.BlurWindows(lengths, thetas, zs, tex, cy, cx, sigma)
    blurred = win.blurred(zt).ravel()
    labels = np.full(ny * nx, -1, dtype=int)
    psfs: list[tuple[float, float]] = []
    if not blurred.any():
        return labels.reshape(ny, nx), psfs, win
    l_b, t_b = lengths.ravel()[blurred], thetas.ravel()[blurred]
    pts = np.stack([l_b * np.cos(2 * t_b), l_b * np.sin(2 * t_b)], axis=-1)
    n = pts.shape[0]
    k = min(MAX_CLUSTERS, n)
    if k > 1 and np.ptp(pts, axis=0).max() > MERGE_DIST_PX:
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.01)
        cv2.setRNGSeed(12345)
        _, lab, centres = cv2.kmeans(pts.astype(np.float32), k, None, crit, 3, cv2.KMEANS_PP_CENTERS)
        lab, centres = _merge_clusters(pts, lab.ravel(), centres.astype(np.float64))
    else:
        lab = np.zeros(n, dtype=int)
        centres = pts.mean(axis=0, keepdims=True)
    flat = npow.reshape(ny * nx, _blur.WINDOW, _blur.WINDOW)
    ffl = floors.ravel()
    idx = np.flatnonzero(blurred)
    for c in range(centres.shape[0]):
        member = idx[lab == c]
        length, theta, z, _ = _blur.analyse_mean(flat[member], ffl[member])
        if z > zt and length >= MIN_BLUR_PX:
            labels[member] = len(psfs)
            psfs.append((length, theta))
    return labels.reshape(ny, nx), psfs, win


def _merge_clusters(pts: np.ndarray, labels: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = pts.shape[0]
    while centres.shape[0] > 1:
        counts = np.bincount(labels, minlength=centres.shape[0])
        d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
        np.fill_diagonal(d, np.inf)
        i, j = np.unravel_index(np.argmin(d), d.shape)
        small = int(np.argmin(counts))
        if d[i, j] < MERGE_DIST_PX:
            drop, keep = (j, i) if counts[j] <= counts[i] else (i, j)
        elif counts[small] < MIN_CLUSTER_FRACTION * n:
            drop = small
            dd = d[small].copy()
            keep = int(np.argmin(dd))
        else:
            break
        labels = np.where(labels == drop, keep, labels)
        labels = np.where(labels > drop, labels - 1, labels)
        centres = np.delete(centres, drop, axis=0)
        centres = np.stack([pts[labels == c].mean(axis=0) for c in range(centres.shape[0])])
    return labels, centres


def _psf_regions(psf: object, shape: tuple[int, int]) -> list[tuple[np.ndarray, tuple[float, float]]]:
    """Blur regions ``[(mask uint8, (L, θ))]`` from a known PSF: one ``(L, θ)`` pair for the
    whole image, or an ``(H, W, 2)`` per-pixel map (e.g. :func:`wsrn.vision.predicted_blur`
    over a depth map), quantised into at most :data:`MAX_CLUSTERS` regions plus a sharp one."""
    h, w = shape
    arr = np.asarray(psf, dtype=np.float64)
    if arr.shape == (2,):
        if not np.all(np.isfinite(arr)) or arr[0] < 0:
            raise VisionError(f"psf must be (length_px >= 0, angle_rad), got {psf!r}")
        return [(np.full((h, w), 255, np.uint8), (float(arr[0]), float(arr[1]) % np.pi))]
    if arr.shape != (h, w, 2) or not np.all(np.isfinite(arr)) or (arr[..., 0] < 0).any():
        raise VisionError(f"psf must be a (length, angle) pair or an ({h}, {w}, 2) finite map, got shape {arr.shape}")
    length, theta = arr[..., 0], arr[..., 1] % np.pi
    moving = length >= MIN_BLUR_PX
    regions = []
    if (~moving).any():
        regions.append(((~moving).astype(np.uint8) * 255, (0.0, 0.0)))
    if moving.any():
        pts = np.stack([length * np.cos(2 * theta), length * np.sin(2 * theta)], axis=-1)
        sample = pts[::8, ::8][moving[::8, ::8]]
        if sample.shape[0] == 0:
            sample = pts[moving][:1]
        k = min(MAX_CLUSTERS, sample.shape[0])
        if k > 1 and np.ptp(sample, axis=0).max() > MERGE_DIST_PX:
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.01)
            cv2.setRNGSeed(12345)
            _, lab, centres = cv2.kmeans(sample.astype(np.float32), k, None, crit, 3, cv2.KMEANS_PP_CENTERS)
            _, centres = _merge_clusters(sample, lab.ravel(), centres.astype(np.float64))
        else:
            centres = sample.mean(axis=0, keepdims=True)
        d = np.linalg.norm(pts[:, :, None, :] - centres[None, None], axis=-1)
        lab = d.argmin(axis=-1)
        for c in range(centres.shape[0]):
            m = moving & (lab == c)
            if m.any():
                L = float(np.median(length[m]))
                t = float(np.arctan2(centres[c, 1], centres[c, 0]) / 2.0 % np.pi)
                regions.append((m.astype(np.uint8) * 255, (L, t)))
    return regions


def _isotropize(gray: np.ndarray, length_px: float, angle_rad: float) -> np.ndarray:
    """Smooth perpendicular to the blur with sigma_b = L / sqrt(12).

    Together with SIFT's isotropic level smoothing this is the blur-adapted Gaussian
    ``C = sigma_s^2 I + sigma_b^2 (I - u u^T)`` (Gaussians compose by adding covariances).
    """
    sb = length_px / np.sqrt(12.0)
    half = int(np.ceil(3.0 * sb)) + 1
    yy, xx = np.mgrid[-half : half + 1, -half : half + 1].astype(np.float64)
    along = xx * np.cos(angle_rad) + yy * np.sin(angle_rad)
    across = -xx * np.sin(angle_rad) + yy * np.cos(angle_rad)
    k = np.exp(-0.5 * (across / sb) ** 2 - 0.5 * (along / NOMINAL_SIGMA) ** 2)
    k /= k.sum()
    out = cv2.filter2D(gray.astype(np.float32), -1, k.astype(np.float32), borderType=cv2.BORDER_REFLECT)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _deconvolve(gray: np.ndarray, length_px: float, angle_rad: float, k: float | None = None) -> np.ndarray:
    """Wiener deconvolution with the linear PSF ``(length_px, angle_rad)``.

    ``F = G conj(H) / (|H|^2 + k)`` on the image padded by reflection (no wrap-around at the
    borders); ``k`` (default :data:`WIENER_K`) is the noise-to-signal power ratio, large
    enough that the PSF's spectral nulls are not amplified into ringing.
    """
    kk = WIENER_K if k is None else float(k)
    kern = motion_blur_kernel(length_px, angle_rad).astype(np.float64)
    pad = kern.shape[0] * 2
    img = cv2.copyMakeBorder(gray.astype(np.float64), pad, pad, pad, pad, cv2.BORDER_REFLECT)
    h, w = img.shape
    otf = np.zeros((h, w))
    otf[: kern.shape[0], : kern.shape[1]] = kern
    otf = np.fft.rfft2(np.roll(otf, (-(kern.shape[0] // 2), -(kern.shape[1] // 2)), (0, 1)))
    spec = np.fft.rfft2(img) * np.conj(otf) / (np.abs(otf) ** 2 + kk)
    out = np.fft.irfft2(spec, s=(h, w))[pad:-pad, pad:-pad]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _extract_mobif(gray: np.ndarray, params: dict) -> Features:
    sift = _sift_detector(params)
    psf = params.get("psf", params.get("blur"))
    effective = params.get("descriptor_scale", DESCRIPTOR_SCALE) == "effective"
    adapt = params.get("adapt", ADAPT)
    if adapt not in ADAPTS:
        raise VisionError(f"unknown adapt {adapt!r}; expected one of {ADAPTS}")
    h, w = gray.shape
    if psf is not None:  # a known PSF (global pair or per-pixel map): skip the estimation
        regions = _psf_regions(psf, (h, w))
    else:
        labels, psfs, win = _cluster_blur(gray, params.get("z_threshold"))
        cy, cx = win.centres_y, win.centres_x
        iy = np.clip(np.rint((np.arange(h) - cy[0]) / STRIDE).astype(int), 0, cy.size - 1)
        ix = np.clip(np.rint((np.arange(w) - cx[0]) / STRIDE).astype(int), 0, cx.size - 1)
        pix = labels[iy[:, None], ix[None, :]]
        regions = [((pix == -1).astype(np.uint8) * 255, (0.0, 0.0))]
        regions += [((pix == c).astype(np.uint8) * 255, p) for c, p in enumerate(psfs)]
    if all(p[0] < MIN_BLUR_PX for m, p in regions if m.any()):
        kps, desc = sift.detectAndCompute(gray, None)
        return _pack(list(kps), desc)
    all_kps: list = []
    all_desc: list = []
    for mask, (length, theta) in regions:
        if not mask.any():
            continue
        blurred = length >= MIN_BLUR_PX
        if blurred and adapt == "deconvolve":
            k = WIENER_K if psf is not None else WIENER_K_BLIND
            kps, desc = sift.detectAndCompute(_deconvolve(gray, length, theta, k), mask)
            if desc is not None and len(kps):
                all_kps.extend(kps)
                all_desc.append(desc)
            continue
        img = _isotropize(gray, length, theta) if blurred else gray
        sb2 = (length / np.sqrt(12.0)) ** 2 if blurred else 0.0
        if blurred and effective:
            kps = list(sift.detect(img, mask))
            for kp in kps:
                kp.size = float(2.0 * np.sqrt((kp.size / 2.0) ** 2 + sb2))
            kps, desc = sift.compute(img, kps) if kps else ((), None)
        else:
            kps, desc = sift.detectAndCompute(img, mask)
            for kp in kps:
                # effective (isotropic) scale of the level: sqrt(sigma_s^2 + sigma_b^2)
                kp.size = float(2.0 * np.sqrt((kp.size / 2.0) ** 2 + sb2))
        if desc is None or len(kps) == 0:
            continue
        all_kps.extend(kps)
        all_desc.append(desc)
    if not all_kps:
        return _pack([], None)
    return _pack(all_kps, np.concatenate(all_desc))


# --------------------------------------------------------------------------- public API


def extract(image: np.ndarray, method: str = "sift", **params: object) -> Features:
    """Detect keypoints and compute 128-D descriptors.

    Parameters
    ----------
    image : numpy.ndarray
        Gray ``(H, W)`` or colour ``(H, W, 3)`` image, uint8 or float in [0, 1].
    method : {"sift", "mobif"}
        ``"sift"``: OpenCV SIFT. ``"mobif"``: the blur-adapted scale space (docs/mobif.md).
    **params
        ``n_features``, ``contrast_threshold``, ``edge_threshold``, ``sigma`` (OpenCV SIFT's);
        for ``"mobif"`` also ``psf``: a known PSF instead of the blind estimate, either
        ``(length_px, angle_rad)`` for the whole image or an ``(H, W, 2)`` per-pixel map of
        them (e.g. :func:`~wsrn.vision.predicted_blur` from the robot's own motion);
        ``blur`` is the older name of the pair form. ``z_threshold``: the blind decision's
        threshold (default the calibrated :data:`wsrn.vision._blur.Z_THRESHOLD`);
        ``adapt``: ``"deconvolve"`` (default, :data:`ADAPT`) or ``"isotropize"``;
        ``descriptor_scale`` (isotropize only): ``"level"`` or ``"effective"``
        (:data:`DESCRIPTOR_SCALE`).

    Returns
    -------
    Features
        Keypoints ``(N, 5)`` float32 and descriptors ``(N, 128)`` uint8.

    Raises
    ------
    VisionError
        Empty or invalid image, unknown method or parameter.
    """
    if method in METHODS and isinstance(image, np.ndarray) and image.ndim >= 2:
        most = MAX_MOBIF_PIXELS if method == "mobif" else MAX_SIFT_PIXELS
        if image.shape[0] * image.shape[1] > most:
            raise VisionError(
                f"image of {image.shape[1]}x{image.shape[0]} pixels: {method.upper()} extracts from at most "
                f"{most:,} pixels (about 4 GB of memory; docs/RELIABILITY.md); downscale it first")
    gray = _to_gray_u8(image)
    if method == "sift":
        extra = sorted(set(params) & _MOBIF_PARAMS)
        if extra:
            raise VisionError(f"parameter(s) {extra} are only for method 'mobif'")
        kps, desc = _sift_detector(params).detectAndCompute(gray, None)
        return _pack(list(kps), desc)
    if method == "mobif":
        return _extract_mobif(gray, params)
    raise VisionError(f"unknown feature method {method!r}; expected one of {METHODS}")


def match_descriptors(d1: np.ndarray, d2: np.ndarray, ratio: float = 0.8) -> np.ndarray:
    """Nearest-neighbour matches that pass Lowe's ratio test (brute force, L2).

    Parameters
    ----------
    d1, d2 : numpy.ndarray
        ``(N1, 128)`` and ``(N2, 128)`` descriptors.
    ratio : float
        Keep a match when its distance is below ``ratio`` times the second best.

    Returns
    -------
    numpy.ndarray
        ``(M, 2)`` int array of index pairs ``(i in d1, j in d2)``.
    """
    if not 0.0 < ratio <= 1.0:
        raise VisionError(f"ratio must be in (0, 1], got {ratio}")
    a = np.asarray(d1, dtype=np.float32)
    b = np.asarray(d2, dtype=np.float32)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise VisionError(f"descriptor arrays must be (N, D) with equal D, got {a.shape} and {b.shape}")
    if a.shape[0] == 0 or b.shape[0] < 2:
        return np.zeros((0, 2), dtype=int)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(a, b, k=2)
    out = [(m.queryIdx, m.trainIdx) for m, n in (p for p in knn if len(p) == 2) if m.distance < ratio * n.distance]
    return np.array(out, dtype=int).reshape(-1, 2)


def save_features(path: str | Path, features: Features) -> None:
    """Write features to an ``.npz`` file atomically (arrays ``keypoints``, ``descriptors``)."""
    k = np.asarray(features.keypoints, dtype=np.float32)
    d = np.asarray(features.descriptors)
    if k.ndim != 2 or k.shape[1] != 5 or d.shape != (k.shape[0], 128) or d.dtype != np.uint8:
        raise VisionError(f"features must be (N, 5) keypoints and (N, 128) uint8 descriptors, got {k.shape}, {d.shape}")
    buf = io.BytesIO()
    np.savez(buf, keypoints=k, descriptors=d)
    atomic_write(path, buf.getvalue())


def _npz_array(zf: zipfile.ZipFile, p: Path, name: str) -> np.ndarray:
    """Array ``name`` of an ``.npz``, its ``.npy`` header checked against what the member holds first.

    ``np.load`` allocates what a member's header claims (a 1 kB file can claim terabytes) and lets
    zipfile's NotImplementedError and RuntimeError (encrypted members) through.
    """
    try:
        info = zf.getinfo(f"{name}.npy")
    except KeyError:
        raise VisionError(f"{p}: cannot read features: no array {name!r}") from None
    if info.flag_bits & 0x1:
        raise VisionError(f"{p}: cannot read features: {name}.npy is encrypted")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise VisionError(f"{p}: cannot read features: {name}.npy is compressed with zip method "
                          f"{info.compress_type}, not stored or deflated")
    limit = MAX_FEATURES * (128 + 5 * 8) + 4096
    if info.file_size > limit or (info.compress_type == zipfile.ZIP_DEFLATED
                                  and info.file_size > 1100 * info.compress_size + 4096):
        raise VisionError(f"{p}: cannot read features: {name}.npy claims {info.file_size:,} bytes "
                          f"({info.compress_size:,} stored); at most {MAX_FEATURES:,} features")
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ValueError(f"unsupported .npy version {version}")
        if dtype.hasobject:
            raise ValueError(f"{name}: an object array")
        n = math.prod(shape) * dtype.itemsize
        if n > info.file_size:
            raise ValueError(f"{name}: the header claims {shape} {dtype} ({n:,} bytes), the member holds "
                             f"{info.file_size:,}")
        raw = fh.read(n)
    if len(raw) != n:
        raise ValueError(f"{name}: {len(raw):,} data bytes, the header claims {n:,}")
    return np.frombuffer(raw, dtype).reshape(shape, order="F" if fortran else "C")


def load_features(path: str | Path) -> Features:
    """Read features written by :func:`save_features`.

    Raises
    ------
    VisionError
        Missing, unreadable or malformed file (the message names it), or one whose arrays claim
        more than the file holds or more than :data:`~wsrn._limits.MAX_FEATURES` features.
    """
    p = Path(path)
    try:
        with zipfile.ZipFile(p) as zf:
            k = np.asarray(_npz_array(zf, p, "keypoints"), dtype=np.float32)
            d = np.asarray(_npz_array(zf, p, "descriptors"))
    except VisionError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError, RuntimeError, zlib.error,
            struct.error, SyntaxError) as exc:
        raise VisionError(f"{p}: cannot read features: {exc}") from None
    if k.ndim != 2 or k.shape[1] != 5 or d.dtype != np.uint8 or d.shape != (k.shape[0], 128):
        raise VisionError(f"{p}: malformed features: keypoints {k.shape}, descriptors {d.shape} {d.dtype}")
    return Features(keypoints=k, descriptors=d)
