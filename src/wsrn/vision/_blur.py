"""MoBIF's blur decision: per-window linear-PSF estimates with a calibrated "no blur".

A linear motion PSF of length ``L`` along ``u = (cos θ, sin θ)`` multiplies the image's
spectrum by ``sinc(L f·u)``: periodic nulls along ``u``. In the real cepstrum (inverse FFT of
the log spectrum) these give a negative peak at quefrency ``L`` *on the line of direction θ*,
and nothing in the other directions. The test here is therefore **angular**: at every
quefrency radius ``q`` the cepstrum sampled on the circle of radius ``q`` is compared with its
own median and robust spread over all directions of that circle,

    z(θ, q) = (c(θ, q) − median_φ c(φ, q)) / MAD_φ c(φ, q)

so that isotropic structure (the camera's own blur, upsampling, defocus, the natural 1/f
fall-off, the low-quefrency trend) cancels exactly, and the deepest ``z`` over (θ, q) is the
window's evidence for a linear blur. The log spectrum is floored at the window's *noise
power* (``log(P + N)``, ``N`` from the image's own noise estimate, :func:`noise_sigma`): bins
that hold only noise are flat and carry no direction, so a plain background or the band
beyond an upsampled image's content cannot fake an oriented null.

"No blur" is decided per window: blur is declared only when ``-z`` exceeds
:data:`Z_THRESHOLD`, a threshold calibrated on sharp real photographs (COIL ×1/×2, Oxford
``img1``, Middlebury; ``python -m bench.blur``) to the false-blur rate stated in
``docs/mobif.md``. Windows with too little texture (too few frequency bins above the noise
floor, :data:`MIN_TEXTURE`) **abstain**: they neither declare blur nor count as evidence.

The robot also knows its own motion: :func:`predicted_blur` gives the PSF a pixel should
show from the robot's speed, yaw rate, exposure time and the pixel's depth (rotation: about
``ω·t·f`` pixels whatever the depth; forward translation: radial, ``r·v·t/Z``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BlurWindows",
    "Z_THRESHOLD",
    "MIN_TEXTURE",
    "noise_sigma",
    "analyse_windows",
    "analyse_blur",
    "predicted_blur",
    "EgoMotion",
    "NOMINAL_DEPTH_M",
]

#: Side of the square analysis windows (pixels) and their stride.
WINDOW = 128
STRIDE = 64
#: Angular resolution of the cepstral search (degrees).
ANGLE_STEP_DEG = 2.0
#: Shortest and longest blur length searched (pixels).
MIN_BLUR_PX = 3.0
MAX_BLUR_PX = 0.25 * WINDOW
#: Decision threshold on the angular cepstral z-score (calibrated, see the module docstring).
Z_THRESHOLD = 13.0
#: Fraction of the analysed frequency band that must lie above the noise floor for a window
#: to decide at all (below it the window abstains).
MIN_TEXTURE = 0.05
#: A frequency bin holds signal when its power exceeds this many times the noise floor.
SIGNAL_OVER_NOISE = 4.0
#: Radial band (fraction of the window, cycles per window over W) used for the texture count.
TEXTURE_BAND = (0.02, 0.35)
#: A dip at L/2 or L/3 this deep (relative to the deepest) is the PSF's fundamental.
HARMONIC_RATIO = 0.3
#: Quantisation noise of 8-bit images (grey levels, standard deviation): 1/sqrt(12).
QUANT_SIGMA = 1.0 / np.sqrt(12.0)


@dataclass(frozen=True)
class BlurWindows:
    """Per-window analysis of an image (arrays ``(ny, nx)``).

    Attributes
    ----------
    length, angle : numpy.ndarray
        Location of the deepest angular cepstral minimum: the candidate PSF (pixels,
        radians in ``[0, π)``), whatever the decision.
    z : numpy.ndarray
        Its depth (positive = deeper), in robust standard deviations over directions.
    texture : numpy.ndarray
        Fraction of the band's frequency bins above the noise floor.
    centres_y, centres_x : numpy.ndarray
        Window centres (1-D, pixels).
    noise : float
        The image's noise estimate (grey levels).
    """

    length: np.ndarray
    angle: np.ndarray
    z: np.ndarray
    texture: np.ndarray
    centres_y: np.ndarray
    centres_x: np.ndarray
    noise: float

    def decided(self, min_texture: float = MIN_TEXTURE) -> np.ndarray:
        """Windows with enough texture to decide."""
        return self.texture >= min_texture

    def blurred(self, z_threshold: float = Z_THRESHOLD, min_texture: float = MIN_TEXTURE) -> np.ndarray:
        """Windows that declare a linear blur."""
        return self.decided(min_texture) & (self.z > z_threshold) & (self.length >= MIN_BLUR_PX)


def noise_sigma(gray: np.ndarray) -> float:
    """Robust noise standard deviation of an image (grey levels).

    Immerkær's Laplacian-difference operator (zero on linear ramps), taken as the median
    absolute response over the flattest half of the image (edges and texture excluded);
    at least the 8-bit quantisation noise.
    """
    import cv2

    g = gray.astype(np.float32)
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    r = np.abs(cv2.filter2D(g, -1, k, borderType=cv2.BORDER_REFLECT))[1:-1, 1:-1]
    grad = cv2.Sobel(g, cv2.CV_32F, 1, 0) ** 2 + cv2.Sobel(g, cv2.CV_32F, 0, 1) ** 2
    flat = grad[1:-1, 1:-1] <= np.median(grad)
    vals = r[flat] if flat.any() else r.ravel()
    # for Gaussian noise the operator's output has sd 6 sigma; median |x| = 0.6745 sd
    sigma = float(np.median(vals)) / (0.6745 * 6.0)
    return float(max(sigma, QUANT_SIGMA))


def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    angles = np.deg2rad(np.arange(0.0, 180.0, ANGLE_STEP_DEG))
    c = WINDOW // 2
    q = np.arange(MIN_BLUR_PX - 1.0, MAX_BLUR_PX + 1.0, 0.5)
    qx = c + q[None, :] * np.cos(angles[:, None])
    qy = c + q[None, :] * np.sin(angles[:, None])
    return angles, q, qy, qx


_TABLES: tuple | None = None


def _bilinear(img: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    y0 = np.floor(y).astype(int)
    x0 = np.floor(x).astype(int)
    fy, fx = y - y0, x - x0
    h, w = img.shape[-2:]
    y0 = np.clip(y0, 0, h - 2)
    x0 = np.clip(x0, 0, w - 2)
    return (
        img[..., y0, x0] * (1 - fy) * (1 - fx)
        + img[..., y0, x0 + 1] * (1 - fy) * fx
        + img[..., y0 + 1, x0] * fy * (1 - fx)
        + img[..., y0 + 1, x0 + 1] * fy * fx
    )


def _refine_min(q: np.ndarray, line: np.ndarray, k: int) -> float:
    if 0 < k < q.size - 1:
        a, b, c = line[k - 1], line[k], line[k + 1]
        den = a - 2 * b + c
        if np.isfinite(den) and den > 1e-12:
            # a parabola's vertex; a flat-bottomed dip would put it far away: clamp to the sample
            return float(q[k] + np.clip(0.5 * (a - c) / den, -0.5, 0.5) * (q[1] - q[0]))
    return float(q[k])


def window_power(gray: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Power spectra ``(ny, nx, W, W)`` (fft-shifted) of the Hann-tapered windows, the window
    centres (y, x), the noise floor per bin (same units as the spectra) and the noise sigma."""
    img = gray.astype(np.float32)
    h, w = img.shape
    win = min(WINDOW, h, w)
    ys = np.arange(0, max(h - win, 0) + 1, STRIDE)
    xs = np.arange(0, max(w - win, 0) + 1, STRIDE)
    view = np.lib.stride_tricks.sliding_window_view(img, (win, win))[ys][:, xs]
    taper = np.outer(np.hanning(win), np.hanning(win)).astype(np.float32)
    patches = view - view.mean(axis=(2, 3), keepdims=True)
    spec = np.fft.fft2(patches * taper, s=(WINDOW, WINDOW))
    power = (spec.real**2 + spec.imag**2).astype(np.float32)
    sigma = noise_sigma(gray)
    floor = float(sigma**2 * float((taper.astype(np.float64) ** 2).sum()))
    return np.fft.fftshift(power, axes=(2, 3)), ys + win // 2, xs + win // 2, floor, sigma


def analyse_power(
    power: np.ndarray, floor: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(length, angle, z, texture) for a stack of fft-shifted power spectra ``(..., W, W)``.

    ``floor``: the noise power per bin, a scalar or one per spectrum.
    """
    global _TABLES
    if _TABLES is None:
        _TABLES = _tables()
    angles, q, qy, qx = _TABLES
    shape = power.shape[:-2]
    p = power.reshape(-1, WINDOW, WINDOW).astype(np.float64)
    fl = np.broadcast_to(np.asarray(floor, dtype=np.float64), shape).reshape(-1, 1, 1)
    c = WINDOW // 2
    yy, xx = np.mgrid[0:WINDOW, 0:WINDOW]
    rad = np.hypot(yy - c, xx - c) / WINDOW
    band = (rad >= TEXTURE_BAND[0]) & (rad <= TEXTURE_BAND[1])
    texture = (p[:, band] > SIGNAL_OVER_NOISE * fl[:, :, 0]).mean(axis=1)
    logp = np.log(p + fl)
    ceps = np.fft.fftshift(np.real(np.fft.ifft2(np.fft.ifftshift(logp, axes=(1, 2)))), axes=(1, 2))
    lines = _bilinear(ceps, qy, qx)  # (n, n_angles, n_q)
    lines = (np.roll(lines, 1, 1) + 2.0 * lines + np.roll(lines, -1, 1)) / 4.0
    med = np.median(lines, axis=1, keepdims=True)
    mad = np.median(np.abs(lines - med), axis=1, keepdims=True) * 1.4826 + 1e-12
    zfull = (med - lines) / mad  # positive where the cepstrum dips below its circle
    z = zfull.copy()
    z[:, :, (q < MIN_BLUR_PX) | (q > MAX_BLUR_PX)] = -np.inf
    # a peak must be a local maximum of the depth along q (not a trend cut by the search range)
    nb = np.maximum(np.roll(zfull, 1, 2), np.roll(zfull, -1, 2))
    z[z < nb] = -np.inf
    n = p.shape[0]
    flat = z.reshape(n, -1).argmax(axis=1)
    ia, iq = np.unravel_index(flat, z.shape[1:])
    zbest = z.reshape(n, -1)[np.arange(n), flat]
    lengths = np.zeros(n)
    for i in range(n):
        k = int(iq[i])
        # the PSF's cepstrum also dips at 2L, 3L: prefer the fundamental when it is there too
        for div in (3, 2):
            kk = int(np.argmin(np.abs(q - q[k] / div)))
            lo, hi = max(kk - 1, 0), min(kk + 2, q.size)
            j = lo + int(np.argmax(zfull[i, ia[i], lo:hi]))
            if q[j] >= MIN_BLUR_PX and zfull[i, ia[i], j] >= HARMONIC_RATIO * zbest[i]:
                k = j
                break
        lengths[i] = _refine_min(q, lines[i, ia[i]], k)
    zbest = np.where(np.isfinite(zbest), zbest, 0.0)
    return lengths.reshape(shape), angles[ia].reshape(shape), zbest.reshape(shape), texture.reshape(shape)


def normalise_power(power: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Each window's spectrum (and its noise floor) divided by its mean power in the band, so
    that a high-contrast window (an object's outline on a black background) does not outweigh
    its neighbours when spectra are averaged."""
    c = WINDOW // 2
    yy, xx = np.mgrid[0:WINDOW, 0:WINDOW]
    rad = np.hypot(yy - c, xx - c) / WINDOW
    band = (rad >= TEXTURE_BAND[0]) & (rad <= TEXTURE_BAND[1])
    e = power[..., band].mean(axis=-1) + floor
    return power / e[..., None, None], floor / e


def analyse_windows(gray: np.ndarray, neighbours: bool = True) -> BlurWindows:
    """Per-window PSF candidates, their angular cepstral z-scores and texture.

    ``neighbours``: average each window's power spectrum with its 3×3 neighbouring windows
    (Welch, each window normalised to its band power first, :func:`normalise_power`; a
    single window's spectrum is dominated by its few edges).
    """
    power, cy, cx, floor, sigma = window_power(gray)
    power, floors = normalise_power(power, floor)
    if neighbours:
        ny, nx = power.shape[:2]
        pad = np.pad(power, ((1, 1), (1, 1), (0, 0), (0, 0)), mode="edge")
        power = sum(pad[dy : dy + ny, dx : dx + nx] for dy in range(3) for dx in range(3)) / 9.0
        padf = np.pad(floors, 1, mode="edge")
        floors = sum(padf[dy : dy + ny, dx : dx + nx] for dy in range(3) for dx in range(3)) / 9.0
    length, angle, z, texture = analyse_power(power, floors)
    return BlurWindows(length, angle, z, texture, cy, cx, sigma)


def analyse_mean(power: np.ndarray, floors: np.ndarray) -> tuple[float, float, float, float]:
    """(length, angle, z, texture) of the mean of normalised spectra ``(n, W, W)``."""
    length, angle, z, texture = analyse_power(power.mean(axis=0)[None], np.array([floors.mean()]))
    return float(length[0]), float(angle[0]), float(z[0]), float(texture[0])


def predicted_blur(
    v_m_s: float,
    omega_rad_s: float,
    exposure_s: float,
    f_px: float,
    depth_m: float | np.ndarray = np.inf,
    xy_px: tuple[float, float] | np.ndarray = (0.0, 0.0),
    forward_m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Linear PSF (length, angle) of an image point from the robot's own motion.

    A camera looking along the robot's heading (x right, y down, principal point at
    ``xy_px = (0, 0)``); the robot drives forward at ``v_m_s`` and turns at ``omega_rad_s``
    (counter-clockwise positive: the scene moves right) during ``exposure_s``.

    * Rotation: the point at horizontal offset ``x`` moves by ``ω t f (1 + x²/f²)``
      horizontally and ``ω t x y / f`` vertically, *whatever its depth*.
    * Forward translation: radial expansion from the principal point, ``(x, y) v t / Z``.
    * A camera mounted ``forward_m`` ahead of the turning axis is also carried sideways by
      ``forward_m ω t``: ``f forward_m ω t / Z`` horizontally (towards the left: the
      scene moves right).

    Parameters
    ----------
    depth_m : float or numpy.ndarray
        Depth along the optical axis (``inf``: rotation only).
    xy_px : pair or ``(..., 2)`` array
        Image position relative to the principal point.

    Returns
    -------
    tuple of numpy.ndarray
        ``(length_px, angle_rad)``, broadcast over ``depth_m`` and ``xy_px``; the angle in
        ``[0, π)`` (image coordinates), 0 where the length is 0.
    """
    for name, val in (("v_m_s", v_m_s), ("omega_rad_s", omega_rad_s), ("exposure_s", exposure_s), ("f_px", f_px)):
        if not np.isfinite(float(val)):
            raise ValueError(f"{name} must be finite, got {val!r}")
    if exposure_s < 0 or f_px <= 0:
        raise ValueError(f"exposure_s must be >= 0 and f_px > 0, got {exposure_s!r}, {f_px!r}")
    xy = np.asarray(xy_px, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    z = np.asarray(depth_m, dtype=np.float64)
    if np.any(z <= 0):
        raise ValueError("depth_m must be > 0")
    rot = float(omega_rad_s) * float(exposure_s)
    trans = float(v_m_s) * float(exposure_s)
    inv_z = np.where(np.isinf(z), 0.0, 1.0 / z)
    dx = rot * f_px * (1.0 + (x / f_px) ** 2) + x * trans * inv_z + f_px * forward_m * rot * inv_z
    dy = rot * x * y / f_px + y * trans * inv_z
    length = np.hypot(dx, dy)
    angle = np.arctan2(dy, dx) % np.pi
    angle = np.where((length > 0) & (angle < np.pi), angle, 0.0)
    return length, angle


#: Depth assumed for the translation part of :class:`EgoMotion`'s PSF when none is given
#: (metres): the middle of the distances at which the robot recognises (1-3 m).
NOMINAL_DEPTH_M = 2.0


@dataclass(frozen=True)
class EgoMotion:
    """What the robot knows of its own motion during a frame's exposure.

    The blur of each image region follows (:func:`predicted_blur`): the rotation part
    (``ω·t·f`` pixels, horizontal) whatever the depth, the forward translation radial and
    inversely proportional to the depth, which is not known per pixel: ``depth_m`` (e.g. the
    radio map's range to the target, whose region is the one that matters), else
    :data:`NOMINAL_DEPTH_M`.

    Attributes
    ----------
    v_m_s, omega_rad_s : float
        Forward speed (m/s) and yaw rate (rad/s, counter-clockwise positive), as the
        renderer's :class:`wsrn.camera.Motion`.
    exposure_s : float
        Exposure time (s), e.g. ``StereoFrame.exposure_s`` or ``Lighting.exposure_s()``.
    f_px : float, optional
        Focal length (pixels); :func:`wsrn.vision.object_fix` fills it from the calibration.
    principal_point : pair of float, optional
        ``(cx, cy)`` in frame pixels; default the frame's centre ``((W - 1) / 2, (H - 1) / 2)``.
    forward_m : float
        The camera's mounting offset ahead of the turning axis (m).
    depth_m : float, optional
        Depth of the scene for the translation part (m); default :data:`NOMINAL_DEPTH_M`.
    """

    v_m_s: float
    omega_rad_s: float
    exposure_s: float
    f_px: float | None = None
    principal_point: tuple[float, float] | None = None
    forward_m: float = 0.0
    depth_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("v_m_s", "omega_rad_s", "exposure_s", "forward_m"):
            val = getattr(self, name)
            if isinstance(val, bool) or not np.isfinite(float(val)):
                raise ValueError(f"EgoMotion.{name} must be finite, got {val!r}")
        if self.exposure_s < 0:
            raise ValueError(f"EgoMotion.exposure_s must be >= 0, got {self.exposure_s!r}")
        if self.f_px is not None and not (np.isfinite(float(self.f_px)) and self.f_px > 0):
            raise ValueError(f"EgoMotion.f_px must be > 0, got {self.f_px!r}")
        if self.depth_m is not None and not (np.isfinite(float(self.depth_m)) and self.depth_m > 0):
            raise ValueError(f"EgoMotion.depth_m must be a finite number > 0, got {self.depth_m!r}")
        if self.principal_point is not None:
            pp = np.asarray(self.principal_point, dtype=np.float64)
            if pp.shape != (2,) or not np.all(np.isfinite(pp)):
                raise ValueError(f"EgoMotion.principal_point must be (cx, cy), got {self.principal_point!r}")

    def psf_map(
        self,
        frame_shape: tuple[int, ...],
        region: tuple[int, int, int, int] | None = None,
        scale: float = 1.0,
    ) -> np.ndarray:
        """Per-pixel PSF ``(h, w, 2)`` of (length px, angle rad) over a frame or a region of it.

        Parameters
        ----------
        frame_shape : tuple of int
            The whole frame's ``(H, W, ...)`` (the principal point's default is its centre).
        region : tuple of int, optional
            ``(x0, y0, x1, y1)`` integer region of the frame (default the whole frame) ...
        scale : float
            ... resized by this factor: the map is for the resized region's pixels (lengths
            times ``scale``).
        """
        if self.f_px is None:
            raise ValueError("EgoMotion.f_px is needed for a PSF map (the camera's focal length)")
        H, W = int(frame_shape[0]), int(frame_shape[1])
        x0, y0, x1, y1 = region if region is not None else (0, 0, W, H)
        cx, cy = self.principal_point if self.principal_point is not None else ((W - 1) / 2.0, (H - 1) / 2.0)
        h = int(round((y1 - y0) * scale)) if scale != 1.0 else y1 - y0
        w = int(round((x1 - x0) * scale)) if scale != 1.0 else x1 - x0
        xs = (np.arange(w) + 0.5) / scale - 0.5 + x0 - cx
        ys = (np.arange(h) + 0.5) / scale - 0.5 + y0 - cy
        xy = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None]), axis=-1)
        depth = NOMINAL_DEPTH_M if self.depth_m is None else float(self.depth_m)
        length, angle = predicted_blur(self.v_m_s, self.omega_rad_s, self.exposure_s, float(self.f_px), depth, xy,
                                       self.forward_m)
        return np.stack([length * scale, angle], axis=-1)


#: Public name of :func:`analyse_windows` (exported as ``wsrn.vision.analyse_blur``).
analyse_blur = analyse_windows
