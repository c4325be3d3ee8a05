"""Stereo distance of a recognised object (calibration, rectification, eq. 8, RANSAC).

Pipeline of :func:`stereo_object_distance`:

1. A :class:`Rectifier` built once from a :class:`StereoCalibration` (``cv2.stereoRectify``
   + ``cv2.initUndistortRectifyMap``) maps both images to a rectified pair. A pair that is
   already rectified (``R = I``, no distortion, equal ``fx``, ``fy`` and ``cy``, as the
   Middlebury pairs) is passed through untouched.
2. Local features are extracted in both rectified images and each is matched to the
   object's :class:`~wsrn.vision._cloud.DescriptorCloud` (Lowe ratio test): matching
   features are the object's features of that image.
3. Left and right object features are paired along epipolar lines (``|dy| <= 2`` px,
   positive disparity, ratio test among the candidates of the band, one-to-one mutual
   best). The four classes of the paper's Table 2 are then

   * ``both``: object features paired between the two images (counted once per pair),
   * ``left_only`` / ``right_only``: object features of one image left unpaired,
   * ``background``: features of either image (left plus right) that match no cloud
     descriptor.

4. Each pair gives a depth by eq. 8 with Middlebury's principal-point offset,
   ``Z = b f / (d + doffs)``. A 1-D RANSAC over the depths (every depth is tried as the
   hypothesis, inliers within ``tolerance * Z``) keeps the largest consensus.
5. The object distance is the depth at the inliers' centroid: for a planar patch the
   disparity is affine in ``(x, y)``, so the least-squares disparity plane evaluated at the
   centroid equals the inliers' mean disparity, and ``distance = b f / (mean d + doffs)``.

Calibration files (:func:`load_calibration`) are either Middlebury ``calib.txt``
(``cam0``/``cam1`` matrices in pixels, ``doffs`` in pixels, ``baseline`` in **mm**,
``width``, ``height``) or the project's TOML::

    baseline_m = 0.12
    doffs_px = 0.0          # optional, default right.cx - left.cx
    width = 640
    height = 480
    [left]
    fx = 800.0
    fy = 800.0
    cx = 320.0
    cy = 240.0
    dist = [0.0, 0.0, 0.0, 0.0, 0.0]   # optional
    [right]
    fx = 800.0
    fy = 800.0
    cx = 320.0
    cy = 240.0
    [extrinsics]            # optional: OpenCV's x_right = R x_left + T, T in metres
    R = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    T = [-0.12, 0.0, 0.0]
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import tomli_w

from wsrn._limits import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE
from wsrn.config import atomic_write
from wsrn.errors import WsrnError
from wsrn.vision._cloud import DescriptorCloud
from wsrn.vision._features import Features, extract, match_descriptors

__all__ = [
    "read_pfm",
    "StereoError",
    "StereoCalibration",
    "StereoResult",
    "Rectifier",
    "FEATURE_CLASSES",
    "load_calibration",
    "save_calibration_toml",
    "depth_from_disparity",
    "ransac_depth",
    "stereo_object_distance",
    "stereo_distance_json",
]

#: The four feature classes of the paper's Table 2, in order.
FEATURE_CLASSES = ("both", "left_only", "right_only", "background")


class StereoError(WsrnError, ValueError):
    """Invalid stereo input: a calibration file missing a field, mismatched images, ..."""


def _as_matrix(a: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    m = np.asarray(a, dtype=np.float64)
    if m.shape != shape or not np.all(np.isfinite(m)):
        raise StereoError(f"{name}: expected a finite {shape} array, got {np.shape(a)}")
    return m


@dataclass
class StereoCalibration:
    """Intrinsics and extrinsics of a stereo pair.

    Attributes
    ----------
    K_left, K_right : numpy.ndarray
        ``(3, 3)`` camera matrices in pixels.
    baseline_m : float
        Distance between the optical centres (metres, > 0).
    width, height : int
        Image size in pixels.
    doffs_px : float
        Principal-point offset ``cx_right - cx_left`` of the rectified pair (pixels), added to
        the disparity in eq. 8 (Middlebury's ``doffs``).
    dist_left, dist_right : numpy.ndarray or None
        OpenCV distortion coefficients; ``None`` means none.
    R : numpy.ndarray
        ``(3, 3)`` rotation from left to right camera (OpenCV ``x_r = R x_l + T``);
        default identity.
    T : numpy.ndarray
        ``(3,)`` translation in metres; default ``(-baseline_m, 0, 0)``.
    """

    K_left: np.ndarray
    K_right: np.ndarray
    baseline_m: float
    width: int
    height: int
    doffs_px: float = 0.0
    dist_left: np.ndarray | None = None
    dist_right: np.ndarray | None = None
    R: np.ndarray | None = None
    T: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.K_left = _as_matrix(self.K_left, (3, 3), "K_left")
        self.K_right = _as_matrix(self.K_right, (3, 3), "K_right")
        b = float(self.baseline_m)
        if not math.isfinite(b) or b <= 0:
            raise StereoError(f"baseline_m: must be a finite number > 0, got {self.baseline_m!r}")
        self.baseline_m = b
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer, float)) or v != int(v) or int(v) <= 0:
                raise StereoError(f"{name}: must be a positive integer, got {v!r}")
            setattr(self, name, int(v))
        if self.width > MAX_IMAGE_SIDE or self.height > MAX_IMAGE_SIDE or self.width * self.height > MAX_IMAGE_PIXELS:
            raise StereoError(f"width, height: {self.width}x{self.height} beyond wsrn's stated limit of "
                              f"{MAX_IMAGE_SIDE} px a side and {MAX_IMAGE_PIXELS:,} pixels")
        d = float(self.doffs_px)
        if not math.isfinite(d):
            raise StereoError(f"doffs_px: must be finite, got {self.doffs_px!r}")
        self.doffs_px = d
        for name in ("K_left", "K_right"):
            k = getattr(self, name)
            if not (k[0, 0] > 0 and k[1, 1] > 0):
                raise StereoError(f"{name}: focal lengths must be > 0, got fx={k[0, 0]}, fy={k[1, 1]}")
        for name in ("dist_left", "dist_right"):
            v = getattr(self, name)
            if v is not None:
                arr = np.asarray(v, dtype=np.float64).ravel()
                if arr.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(arr)):
                    raise StereoError(f"{name}: expected 4, 5, 8, 12 or 14 finite coefficients, got {arr.size}")
                setattr(self, name, arr)
        self.R = np.eye(3) if self.R is None else _as_matrix(self.R, (3, 3), "R")
        self.T = np.array([-b, 0.0, 0.0]) if self.T is None else _as_matrix(np.ravel(self.T), (3,), "T")

    @property
    def f_px(self) -> float:
        """Focal length of the left camera (pixels, ``fx``)."""
        return float(self.K_left[0, 0])

    def is_rectified(self) -> bool:
        """Whether the pair is already rectified (identity rotation, no distortion, equal fx, fy, cy)."""
        no_dist = all(d is None or not np.any(d) for d in (self.dist_left, self.dist_right))
        kl, kr = self.K_left, self.K_right
        return bool(
            no_dist
            and np.allclose(self.R, np.eye(3), atol=1e-9)
            and abs(kl[0, 0] - kr[0, 0]) <= 1e-6 * kl[0, 0]
            and abs(kl[1, 1] - kr[1, 1]) <= 1e-6 * kl[1, 1]
            and abs(kl[1, 2] - kr[1, 2]) <= 1e-6
            and abs(self.T[1]) <= 1e-9
            and abs(self.T[2]) <= 1e-9
        )


# --------------------------------------------------------------------------- file formats


def _middlebury_matrix(text: str, path: Path, key: str) -> np.ndarray:
    s = text.strip()
    if not (s.startswith("[") and s.endswith("]")):
        raise StereoError(f"{path}: field {key!r}: expected a matrix '[a b c; d e f; g h i]', got {text!r}")
    rows = [r.split() for r in s[1:-1].split(";")]
    try:
        m = np.array([[float(v) for v in r] for r in rows], dtype=np.float64)
    except ValueError:
        raise StereoError(f"{path}: field {key!r}: not a numeric 3x3 matrix: {text!r}") from None
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise StereoError(f"{path}: field {key!r}: expected a finite 3x3 matrix, got {text!r}")
    return m


def _number(value: object, path: Path, key: str, *, positive: bool = False, integer: bool = False) -> float:
    if isinstance(value, bool):
        raise StereoError(f"{path}: field {key!r}: expected a number, got {value!r}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise StereoError(f"{path}: field {key!r}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise StereoError(f"{path}: field {key!r}: must be finite, got {value!r}")
    if positive and v <= 0:
        raise StereoError(f"{path}: field {key!r}: must be > 0, got {value!r}")
    if integer and v != int(v):
        raise StereoError(f"{path}: field {key!r}: must be an integer, got {value!r}")
    return v


def _load_middlebury(path: Path, text: str) -> StereoCalibration:
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            continue
        if "=" not in line:
            raise StereoError(f"{path}: malformed line {line.strip()!r} (expected 'key=value')")
        key, value = line.split("=", 1)
        fields[key.strip()] = value.strip()
    for key in ("cam0", "cam1", "doffs", "baseline", "width", "height"):
        if key not in fields or not fields[key]:
            raise StereoError(f"{path}: missing field {key!r} (Middlebury calib.txt)")
    k0 = _middlebury_matrix(fields["cam0"], path, "cam0")
    k1 = _middlebury_matrix(fields["cam1"], path, "cam1")
    for key, k in (("cam0", k0), ("cam1", k1)):
        if not (k[0, 0] > 0 and k[1, 1] > 0):
            raise StereoError(f"{path}: field {key!r}: focal lengths must be > 0")
    doffs = _number(fields["doffs"], path, "doffs")
    baseline_mm = _number(fields["baseline"], path, "baseline", positive=True)
    width = _number(fields["width"], path, "width", positive=True, integer=True)
    height = _number(fields["height"], path, "height", positive=True, integer=True)
    return StereoCalibration(
        K_left=k0, K_right=k1, baseline_m=baseline_mm / 1000.0, width=int(width), height=int(height), doffs_px=doffs
    )


def _toml_camera(data: dict, path: Path, side: str) -> tuple[np.ndarray, np.ndarray | None]:
    cam = data.get(side)
    if not isinstance(cam, dict):
        raise StereoError(f"{path}: missing table [{side}] (with fx, fy, cx, cy)")
    vals = {}
    for key in ("fx", "fy", "cx", "cy"):
        if key not in cam:
            raise StereoError(f"{path}: missing field '{side}.{key}'")
        vals[key] = _number(cam[key], path, f"{side}.{key}", positive=key in ("fx", "fy"))
    k = np.array([[vals["fx"], 0.0, vals["cx"]], [0.0, vals["fy"], vals["cy"]], [0.0, 0.0, 1.0]])
    dist = None
    if "dist" in cam:
        try:
            dist = np.asarray(cam["dist"], dtype=np.float64).ravel()
        except (TypeError, ValueError, OverflowError):
            raise StereoError(f"{path}: field '{side}.dist': expected a list of numbers") from None
        if dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
            raise StereoError(f"{path}: field '{side}.dist': expected 4, 5, 8, 12 or 14 finite coefficients")
    return k, dist


def _load_toml(path: Path, text: str) -> StereoCalibration:
    try:
        data = tomllib.loads(text)
    except (ValueError, RecursionError) as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise StereoError(f"{path}: neither a Middlebury calib.txt nor valid TOML ({str(exc).split(';')[0]})") from None
    kl, dl = _toml_camera(data, path, "left")
    kr, dr = _toml_camera(data, path, "right")
    for key in ("baseline_m", "width", "height"):
        if key not in data:
            raise StereoError(f"{path}: missing field {key!r}")
    b = _number(data["baseline_m"], path, "baseline_m", positive=True)
    width = _number(data["width"], path, "width", positive=True, integer=True)
    height = _number(data["height"], path, "height", positive=True, integer=True)
    doffs = _number(data["doffs_px"], path, "doffs_px") if "doffs_px" in data else float(kr[0, 2] - kl[0, 2])
    rot = trans = None
    ext = data.get("extrinsics")
    if ext is not None:
        if not isinstance(ext, dict):
            raise StereoError(f"{path}: field 'extrinsics' must be a table")
        key = ""
        try:
            if "R" in ext:
                key = "extrinsics.R"
                rot = _as_matrix(ext["R"], (3, 3), key)
            if "T" in ext:
                key = "extrinsics.T"
                trans = _as_matrix(np.ravel(np.asarray(ext["T"], dtype=np.float64)), (3,), key)
        except StereoError as exc:
            raise StereoError(f"{path}: {exc}") from None
        except (TypeError, ValueError, OverflowError) as exc:  # not numbers, ragged, beyond the float range
            raise StereoError(f"{path}: {key}: expected numbers ({exc})") from None
    try:
        return StereoCalibration(
            K_left=kl,
            K_right=kr,
            baseline_m=b,
            width=int(width),
            height=int(height),
            doffs_px=doffs,
            dist_left=dl,
            dist_right=dr,
            R=rot,
            T=trans,
        )
    except StereoError as exc:
        raise StereoError(f"{path}: {exc}") from None


_MAX_CALIBRATION_BYTES = 1024 * 1024
_MIDDLEBURY_KEYS = {"cam0", "cam1", "doffs", "baseline", "ndisp"}


def load_calibration(path: str | Path) -> StereoCalibration:
    """Read a stereo calibration: Middlebury ``calib.txt`` or the project's TOML.

    The format is recognised by content: a file with a ``cam0=`` line is Middlebury
    (baseline in mm, converted to metres), anything else is parsed as TOML.

    Parameters
    ----------
    path : str or pathlib.Path
        Calibration file.

    Returns
    -------
    StereoCalibration

    Raises
    ------
    StereoError
        Unreadable file, or a missing or invalid field (the message names file and field).
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            raw = fh.read(_MAX_CALIBRATION_BYTES + 1)
        if len(raw) > _MAX_CALIBRATION_BYTES:
            raise StereoError(f"{p}: larger than {_MAX_CALIBRATION_BYTES // 1024} KiB; not a calibration file")
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise StereoError(f"{p}: cannot read calibration file ({exc})") from None
    keys = {line.split("=", 1)[0].strip() for line in text.splitlines() if "=" in line}
    is_middlebury = bool(keys & _MIDDLEBURY_KEYS)
    if is_middlebury and not any(line.strip().startswith("[") for line in text.splitlines()):
        return _load_middlebury(p, text)
    return _load_toml(p, text)


def save_calibration_toml(calib: StereoCalibration, path: str | Path) -> None:
    """Write a calibration in the project's TOML format (readable by :func:`load_calibration`).

    Parameters
    ----------
    calib : StereoCalibration
        Calibration to write.
    path : str or pathlib.Path
        Destination file (written atomically).
    """

    def cam(k: np.ndarray, dist: np.ndarray | None) -> dict:
        out = {"fx": float(k[0, 0]), "fy": float(k[1, 1]), "cx": float(k[0, 2]), "cy": float(k[1, 2])}
        if dist is not None:
            out["dist"] = [float(v) for v in dist]
        return out

    data: dict = {
        "baseline_m": calib.baseline_m,
        "doffs_px": calib.doffs_px,
        "width": calib.width,
        "height": calib.height,
        "left": cam(calib.K_left, calib.dist_left),
        "right": cam(calib.K_right, calib.dist_right),
        "extrinsics": {
            "R": [[float(v) for v in row] for row in np.asarray(calib.R)],
            "T": [float(v) for v in np.asarray(calib.T)],
        },
    }
    atomic_write(path, tomli_w.dumps(data))


# --------------------------------------------------------------------------- rectification


class Rectifier:
    """Rectification maps of a stereo pair, computed once and reused for every pair.

    Parameters
    ----------
    calib : StereoCalibration
        The pair's calibration.

    Attributes
    ----------
    identity : bool
        True when the pair is already rectified and :meth:`rectify` returns its inputs.
    f_px : float
        Focal length of the rectified images (pixels).
    baseline_m : float
        Baseline (metres).
    doffs_px : float
        Principal-point offset ``cx_right - cx_left`` of the rectified images (pixels).
    """

    def __init__(self, calib: StereoCalibration) -> None:
        self.calib = calib
        self.size = (calib.width, calib.height)
        self.identity = calib.is_rectified()
        self.baseline_m = calib.baseline_m
        self._maps: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None
        if self.identity:
            self.f_px = calib.f_px
            self.doffs_px = calib.doffs_px
            return
        d1 = (np.zeros(5) if calib.dist_left is None else calib.dist_left).reshape(1, -1)
        d2 = (np.zeros(5) if calib.dist_right is None else calib.dist_right).reshape(1, -1)
        t = np.asarray(calib.T, dtype=np.float64).reshape(3, 1)
        r1, r2, p1, p2, _q, _roi1, _roi2 = cv2.stereoRectify(
            calib.K_left, d1, calib.K_right, d2, self.size, calib.R, t,
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=0,
        )
        self._maps = (
            cv2.initUndistortRectifyMap(calib.K_left, d1, r1, p1, self.size, cv2.CV_32FC1),
            cv2.initUndistortRectifyMap(calib.K_right, d2, r2, p2, self.size, cv2.CV_32FC1),
        )
        self.f_px = float(p1[0, 0])
        self.doffs_px = float(p2[0, 2] - p1[0, 2])
        self.baseline_m = float(abs(p2[0, 3] / p2[0, 0]))
        self.P_left, self.P_right = p1, p2

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectify one pair with the precomputed maps.

        Parameters
        ----------
        left, right : numpy.ndarray
            Images of the calibration's size, ``(H, W)`` or ``(H, W, C)``.

        Returns
        -------
        tuple of numpy.ndarray
            The rectified left and right images (the inputs themselves when ``identity``).

        Raises
        ------
        StereoError
            An image whose size differs from the calibration's.
        """
        w, h = self.size
        for name, img in (("left", left), ("right", right)):
            if not isinstance(img, np.ndarray) or img.ndim not in (2, 3) or img.shape[:2] != (h, w):
                shape = getattr(img, "shape", None)
                raise StereoError(f"{name} image: expected size {w}x{h} (calibration), got shape {shape}")
        if self._maps is None:
            return left, right
        (m1x, m1y), (m2x, m2y) = self._maps
        return (
            cv2.remap(left, m1x, m1y, cv2.INTER_LINEAR),
            cv2.remap(right, m2x, m2y, cv2.INTER_LINEAR),
        )


# --------------------------------------------------------------------------- depth


def axis_offset_m(size_m: tuple[float, ...] | np.ndarray) -> float:
    """How far an object's vertical axis lies behind its front surface (metres).

    Eq. 8 measures the surface the features lie on; the object's centre (its axis, where the
    map puts it) lies about half its horizontal extent further: ``0.25 (w + d)`` from the
    profile's width and depth (a round object's radius; a box of unknown orientation, the
    mean of its half-sides). With an accurate profile (``wsrn cloud build --size``) the axis
    depth is ``Z + axis_offset_m(size_m)``.

    Parameters
    ----------
    size_m : sequence of float
        ``(w, d, h)`` (or ``(w, d)``) in metres, finite and >= 0 (a profile may leave a side 0).
    """
    size = [float(v) for v in size_m]
    if len(size) not in (2, 3) or not all(math.isfinite(v) and v >= 0 for v in size):
        raise StereoError(f"size_m must be (w, d[, h]) finite metres >= 0, got {size_m!r}")
    return 0.25 * (size[0] + size[1])


def depth_from_disparity(
    d_px: float | np.ndarray, f_px: float, baseline_m: float, doffs_px: float = 0.0
) -> float | np.ndarray:
    """Depth from disparity, eq. 8 with the principal-point offset: ``Z = b f / (d + doffs)``.

    Parameters
    ----------
    d_px : float or numpy.ndarray
        Disparity ``x_left - x_right`` (pixels).
    f_px : float
        Focal length (pixels).
    baseline_m : float
        Baseline (metres).
    doffs_px : float
        ``cx_right - cx_left`` (pixels).

    Returns
    -------
    float or numpy.ndarray
        Depth in metres; ``inf`` where ``d + doffs <= 0``.
    """
    d = np.asarray(d_px, dtype=np.float64) + float(doffs_px)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(d > 0, float(baseline_m) * float(f_px) / np.where(d > 0, d, 1.0), np.inf)
    return float(z) if z.ndim == 0 else z


def ransac_depth(
    depths: np.ndarray,
    tolerance: float = 0.05,
    xy: np.ndarray | None = None,
    extent_px_m: float | None = None,
) -> np.ndarray:
    """RANSAC consensus over depths, optionally also over image position.

    Every depth is tried as the hypothesis (exhaustive, hence deterministic); its inliers are
    the depths within ``tolerance * hypothesis``. The largest consensus wins (ties: smallest
    spread); it is then refined once around its median.

    With ``xy`` and ``extent_px_m`` the hypothesis is the object itself, at the depth ``z`` and
    the image position of one feature: an object of size ``S`` metres at depth ``z`` spans at
    most ``f S / z`` pixels, so the inliers must also lie within ``extent_px_m / z`` pixels
    (``extent_px_m = f S``) of the hypothesis feature (refined: of the inliers' median
    position). This rejects a consensus of background features that happen to share a depth
    (a textured wall behind the object) but are spread over the frame.

    Parameters
    ----------
    depths : numpy.ndarray
        ``(N,)`` finite positive depths.
    tolerance : float
        Relative inlier tolerance.
    xy : numpy.ndarray, optional
        ``(N, 2)`` image positions of the features.
    extent_px_m : float, optional
        Focal length (pixels) times the object's largest dimension (metres).

    Returns
    -------
    numpy.ndarray
        Boolean inlier mask ``(N,)``; all false when ``N == 0``.
    """
    z = np.asarray(depths, dtype=np.float64).ravel()
    if (xy is None) != (extent_px_m is None):
        raise StereoError("ransac_depth: give both xy and extent_px_m for the spatial hypothesis, or neither")
    spatial = xy is not None
    if spatial and not (math.isfinite(float(extent_px_m)) and extent_px_m > 0):
        raise StereoError(f"extent_px_m must be > 0, got {extent_px_m!r}")
    if z.size == 0:
        return np.zeros(0, dtype=bool)
    inl = np.abs(z[None, :] - z[:, None]) <= tolerance * z[:, None]
    if spatial:
        p = np.asarray(xy, dtype=np.float64).reshape(z.size, 2)
        gap = np.linalg.norm(p[None, :, :] - p[:, None, :], axis=2)
        inl &= gap <= extent_px_m / z[:, None]
    counts = inl.sum(axis=1)
    best = np.flatnonzero(counts == counts.max())
    if best.size > 1:
        spread = [np.std(z[inl[i]]) for i in best]
        best = best[[int(np.argmin(spread))]]
    mask = inl[int(best[0])]
    centre = float(np.median(z[mask]))
    refined = np.abs(z - centre) <= tolerance * centre
    if spatial:
        refined &= np.linalg.norm(p - np.median(p[mask], axis=0), axis=1) <= extent_px_m / centre
    return refined if refined.sum() >= mask.sum() else mask


# --------------------------------------------------------------------------- pipeline


@dataclass
class StereoResult:
    """Outcome of :func:`stereo_object_distance`.

    Attributes
    ----------
    recognised : bool
        At least ``min_both`` paired features agree on one depth.
    distance_m : float or None
        Object distance at the inliers' centroid (metres); ``None`` when not recognised.
    features : dict
        Counts of the four classes ``both``, ``left_only``, ``right_only``, ``background``.
    inlier_depths : numpy.ndarray
        Depths (metres) of the RANSAC inliers.
    centroid_left : tuple of float or None
        Centroid ``(x, y)`` of the inliers in the rectified left image.
    inlier_left_xy : numpy.ndarray
        ``(M, 2)`` left-image positions of the inliers.
    inlier_disparities : numpy.ndarray
        ``(M,)`` disparities (pixels) of the inliers.
    object_left, object_right : numpy.ndarray
        Indices (into the left / right features) of the features matched to the cloud (inside
        the region, when one is given).
    pairs : numpy.ndarray
        ``(P, 2)`` index pairs (left feature, right feature) paired along the epipolar lines:
        the ``both`` class.
    pair_inliers : numpy.ndarray
        ``(P,)`` bool, the pairs the RANSAC kept.
    distance_source : str or None
        ``"pairs"``: ``distance_m`` is the RANSAC inliers' (eq. 8); ``"box"``: fewer than
        ``min_both`` pairs agreed and the region was block-matched instead
        (:func:`box_disparity`; ``recognised`` stays ``False``: the pairs did not recognise
        the object); ``None``: no distance.
    box_ncc : float or None
        The box match's correlation (``distance_source="box"``).
    axis_distance_m : float or None
        Depth of the object's axis: ``distance_m`` plus :func:`axis_offset_m` of the cloud's
        size (the object's profile); ``None`` with no distance.
    """

    recognised: bool
    distance_m: float | None
    features: dict[str, int]
    inlier_depths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    centroid_left: tuple[float, float] | None = None
    inlier_left_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    inlier_disparities: np.ndarray = field(default_factory=lambda: np.zeros(0))
    object_left: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    object_right: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=int))
    pair_inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    distance_source: str | None = None
    box_ncc: float | None = None
    axis_distance_m: float | None = None


def _object_mask(desc: np.ndarray, cloud_desc: np.ndarray, ratio: float) -> np.ndarray:
    mask = np.zeros(desc.shape[0], dtype=bool)
    if desc.shape[0] and cloud_desc.shape[0]:
        if cloud_desc.shape[0] < 2:
            # a one-descriptor cloud: no ratio test is possible; accept the best as a match
            dd = np.linalg.norm(desc.astype(np.float32) - cloud_desc.astype(np.float32), axis=1)
            mask[int(np.argmin(dd))] = True
        else:
            m = match_descriptors(desc, cloud_desc, ratio)
            mask[m[:, 0]] = True
    return mask


def _epipolar_pairs(
    kl: np.ndarray, dl: np.ndarray, kr: np.ndarray, dr: np.ndarray,
    max_dy: float, max_disp: float, ratio: float,
) -> np.ndarray:
    """One-to-one left-right pairs along rows; returns ``(M, 2)`` index pairs."""
    if kl.shape[0] == 0 or kr.shape[0] == 0:
        return np.zeros((0, 2), dtype=int)
    a = dl.astype(np.float32)
    b = dr.astype(np.float32)
    dist = np.sqrt(np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T, 0.0))
    dy = np.abs(kl[:, 1][:, None] - kr[:, 1][None, :])
    disp = kl[:, 0][:, None] - kr[:, 0][None, :]
    ok = (dy <= max_dy) & (disp > 0) & (disp <= max_disp)
    dist = np.where(ok, dist, np.inf)
    pairs = []
    best_r = np.argmin(dist, axis=1)
    best_l = np.argmin(dist, axis=0)
    for i in range(kl.shape[0]):
        j = int(best_r[i])
        d1 = dist[i, j]
        if not np.isfinite(d1) or int(best_l[j]) != i:
            continue
        row = np.sort(dist[i])
        if row.size > 1 and np.isfinite(row[1]) and d1 >= ratio * row[1]:
            continue
        pairs.append((i, j))
    return np.array(pairs, dtype=int).reshape(-1, 2)


def stereo_object_distance(
    left: np.ndarray,
    right: np.ndarray,
    calib: StereoCalibration | Rectifier,
    cloud: DescriptorCloud,
    ratio: float = 0.8,
    *,
    method: str = "sift",
    max_dy_px: float = 2.0,
    max_disparity_px: float | None = None,
    stereo_ratio: float = 0.8,
    tolerance: float = 0.05,
    min_both: int = 4,
    spatial: bool = False,
    region: tuple[float, float, float, float] | None = None,
    features: tuple[Features, Features] | None = None,
    box_fallback: bool = True,
) -> StereoResult:
    """Recognise an object in a stereo pair and measure its distance.

    Parameters
    ----------
    left, right : numpy.ndarray
        Left and right images (grey or BGR), of the calibration's size.
    calib : StereoCalibration or Rectifier
        Calibration, or a :class:`Rectifier` built from it (pass one to reuse its maps).
    cloud : DescriptorCloud
        The object's descriptor cloud.
    ratio : float
        Lowe ratio for matching image features to the cloud.
    method : {"sift", "mobif"}
        Feature extractor.
    max_dy_px : float
        Epipolar band half-height (pixels).
    max_disparity_px : float, optional
        Largest accepted disparity; default the image width.
    stereo_ratio : float
        Lowe ratio among the left-right candidates of the epipolar band.
    tolerance : float
        Relative RANSAC inlier tolerance on depth.
    min_both : int
        Inliers needed to declare the object recognised.
    spatial : bool
        Make the RANSAC hypothesis the object rather than a depth: inliers must also lie within
        the object's image extent at that depth, ``f max(cloud.size_m) / Z`` pixels (see
        :func:`ransac_depth`). Needs the cloud's true size (``wsrn cloud build --size``).
    region : tuple of float, optional
        ``(x0, y0, x1, y1)`` of the object in the rectified left image, e.g. the box of a
        :class:`~wsrn.vision.Detection` (recognise first, then measure: the paper's order); the
        object's features are then taken inside it in the left image and inside the same rows,
        shifted left by up to the largest disparity, in the right one. Features outside count
        as background.
    features : tuple of Features, optional
        Features already extracted (with ``method``) from the *rectified* left and right
        images, to reuse one extraction for recognition and several measurements.
    box_fallback : bool
        With a ``region``: when fewer than ``min_both`` pairs agree on a depth (a blurred,
        dim or far object that was recognised by its appearance), block-match the region
        along the epipolar lines (:func:`box_disparity`) for the distance
        (``distance_source="box"``). ``False``: no distance then.

    Returns
    -------
    StereoResult
    """
    rect = calib if isinstance(calib, Rectifier) else Rectifier(calib)
    if min_both < 1:
        raise StereoError(f"min_both must be >= 1, got {min_both}")
    if not 0.0 < tolerance < 1.0:
        raise StereoError(f"tolerance must be in (0, 1), got {tolerance}")
    if features is None:
        rl, rr = rect.rectify(left, right)
        fl = extract(rl, method)
        fr = extract(rr, method)
    else:
        fl, fr = features
    cd = cloud.descriptors
    obj_l = _object_mask(fl.descriptors, cd, ratio)
    obj_r = _object_mask(fr.descriptors, cd, ratio)
    max_disp = float(rect.size[0] if max_disparity_px is None else max_disparity_px)
    if region is not None:
        x0, y0, x1, y1 = (float(c) for c in region)
        if not (all(math.isfinite(c) for c in (x0, y0, x1, y1)) and x1 > x0 and y1 > y0):
            raise StereoError(f"region must be finite (x0, y0, x1, y1) with x1 > x0 and y1 > y0, got {region!r}")
        kl, kr = fl.keypoints, fr.keypoints
        obj_l &= (kl[:, 0] >= x0) & (kl[:, 0] <= x1) & (kl[:, 1] >= y0) & (kl[:, 1] <= y1)
        # the pairing bounds the raw disparity x_l - x_r by max_disp: the same bound here
        obj_r &= ((kr[:, 0] >= x0 - max_disp) & (kr[:, 0] <= x1)
                  & (kr[:, 1] >= y0 - max_dy_px) & (kr[:, 1] <= y1 + max_dy_px))
    il = np.flatnonzero(obj_l)
    ir = np.flatnonzero(obj_r)
    pairs = _epipolar_pairs(
        fl.keypoints[il], fl.descriptors[il], fr.keypoints[ir], fr.descriptors[ir],
        max_dy_px, max_disp, stereo_ratio,
    )
    n_both = int(pairs.shape[0])
    counts = {
        "both": n_both,
        "left_only": int(il.size - n_both),
        "right_only": int(ir.size - n_both),
        "background": int((len(fl) - il.size) + (len(fr) - ir.size)),
    }
    full_pairs = np.stack([il[pairs[:, 0]], ir[pairs[:, 1]]], axis=1).reshape(-1, 2)

    def completed(result: StereoResult) -> StereoResult:
        """``result`` with the region's box-matched distance where the pairs gave none, and
        the axis' depth where there is a distance."""
        if result.distance_m is None and region is not None and box_fallback:
            bd = box_disparity(*rect.rectify(left, right), region, max_disp, max_dy_px)
            z = None if bd is None else float(depth_from_disparity(bd[0], rect.f_px, rect.baseline_m, rect.doffs_px))
            if z is not None and math.isfinite(z) and z > 0:
                result = replace(result, distance_m=z, distance_source="box", box_ncc=bd[1])
        if result.distance_m is None:
            return result
        return replace(result, axis_distance_m=result.distance_m + axis_offset_m(cloud.size_m))

    if n_both == 0:
        return completed(StereoResult(recognised=False, distance_m=None, features=counts, object_left=il,
                                   object_right=ir, pairs=full_pairs))
    xy_l = fl.keypoints[il[pairs[:, 0]], :2].astype(np.float64)
    xy_r = fr.keypoints[ir[pairs[:, 1]], :2].astype(np.float64)
    disp = xy_l[:, 0] - xy_r[:, 0]
    depths = np.asarray(depth_from_disparity(disp, rect.f_px, rect.baseline_m, rect.doffs_px), dtype=np.float64)
    valid = np.isfinite(depths)
    mask = np.zeros(n_both, dtype=bool)
    extent = rect.f_px * max(cloud.size_m) if spatial else None
    mask[valid] = ransac_depth(depths[valid], tolerance, xy_l[valid] if spatial else None, extent)
    n_in = int(mask.sum())
    recognised = n_in >= min_both
    distance = None
    centroid = None
    if n_in:
        centroid = (float(xy_l[mask, 0].mean()), float(xy_l[mask, 1].mean()))
        if recognised:
            distance = float(depth_from_disparity(float(disp[mask].mean()), rect.f_px, rect.baseline_m, rect.doffs_px))
    return completed(StereoResult(
        recognised=recognised,
        distance_m=distance,
        features=counts,
        inlier_depths=depths[mask],
        centroid_left=centroid,
        inlier_left_xy=xy_l[mask],
        inlier_disparities=disp[mask],
        object_left=il,
        object_right=ir,
        pairs=full_pairs,
        pair_inliers=mask,
        distance_source=None if distance is None else "pairs",
    ))


#: :func:`box_disparity`: the central fraction of the box (each side) that is matched.
BOX_CORE = 0.6
#: :func:`box_disparity`: least normalised cross-correlation of an accepted match.
BOX_MIN_NCC = 0.6


def box_disparity(left: np.ndarray, right: np.ndarray, box: tuple[float, float, float, float],
                  max_disparity_px: float, max_dy_px: float = 2.0, core: float = BOX_CORE,
                  min_ncc: float = BOX_MIN_NCC) -> tuple[float, float] | None:
    """Disparity of an object's box by block matching along the epipolar lines.

    The central ``core`` of ``box`` (``(x0, y0, x1, y1)`` in the rectified left image: the
    object's box less its margins, where the background at another depth lies) is matched
    by normalised cross-correlation (zero-mean) against the rectified right image, along the
    same rows (± ``max_dy_px``) and shifted left by 0 to ``max_disparity_px``; the best
    shift, refined to sub-pixel by a parabola through its neighbours, is the disparity. For
    objects found by their appearance (the exemplar channel) rather than by keypoints: a
    blurred or dim object has too few keypoints to pair, but its whole patch still correlates.

    Returns
    -------
    tuple of float or None
        ``(disparity_px, ncc)``, or ``None`` when the box is too small, leaves the image, or
        the best correlation is below ``min_ncc`` or lies at the search's end.
    """
    gl = _gray_f32(left)
    gr = _gray_f32(right)
    h, w = gl.shape
    x0, y0, x1, y1 = (float(c) for c in box)
    if not (all(math.isfinite(c) for c in (x0, y0, x1, y1)) and x1 > x0 and y1 > y0):
        raise StereoError(f"box must be finite (x0, y0, x1, y1) with x1 > x0 and y1 > y0, got {box!r}")
    cx, cy, hw, hh = (x0 + x1) / 2, (y0 + y1) / 2, core * (x1 - x0) / 2, core * (y1 - y0) / 2
    tx0, tx1 = int(round(max(0.0, cx - hw))), int(round(min(float(w), cx + hw)))
    ty0, ty1 = int(round(max(0.0, cy - hh))), int(round(min(float(h), cy + hh)))
    if tx1 - tx0 < 8 or ty1 - ty0 < 8:
        return None
    templ = gl[ty0:ty1, tx0:tx1]
    if float(templ.std()) < 1e-3:
        return None
    dy = int(math.ceil(max(0.0, max_dy_px)))
    sy0, sy1 = max(0, ty0 - dy), min(h, ty1 + dy)
    sx0 = max(0, tx0 - int(math.ceil(max_disparity_px)))
    strip = gr[sy0:sy1, sx0:tx1]
    if strip.shape[0] < templ.shape[0] or strip.shape[1] < templ.shape[1] + 2:
        return None
    ncc = cv2.matchTemplate(strip, templ, cv2.TM_CCOEFF_NORMED).max(axis=0)  # best row, per shift
    j = int(np.argmax(ncc))
    if not (0 < j < ncc.size - 1) or float(ncc[j]) < min_ncc:
        return None
    a, b, c = (float(v) for v in ncc[j - 1 : j + 2])
    den = a - 2 * b + c
    sub = 0.5 * (a - c) / den if den < 0 else 0.0
    return float(tx0 - (sx0 + j + sub)), float(b)


def _gray_f32(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3] if img.dtype == np.uint8 else img[..., :3].astype(np.float32),
                           cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise StereoError(f"an image must be (H, W) or (H, W, 3), got shape {img.shape}")
    return img.astype(np.float32)


def stereo_distance_json(result: StereoResult) -> dict:
    """The JSON object ``wsrn stereo-distance --json`` prints.

    Parameters
    ----------
    result : StereoResult
        Outcome of :func:`stereo_object_distance`.

    Returns
    -------
    dict
        ``{"recognised": bool, "distance_m": float | None, "features": {"both": int,
        "left_only": int, "right_only": int, "background": int}}``.
    """
    return {
        "recognised": bool(result.recognised),
        "distance_m": None if result.distance_m is None else float(result.distance_m),
        "features": {k: int(result.features[k]) for k in FEATURE_CLASSES},
    }


def write_pfm(path: str | Path, image: np.ndarray) -> None:
    """Write a grey float32 PFM (little-endian, rows bottom to top), atomically; :func:`read_pfm` reads it."""
    a = np.asarray(image, dtype="<f4")
    if a.ndim != 2 or a.size == 0:
        raise StereoError(f"{path}: a PFM image must be a non-empty 2-D array, got shape {a.shape}")
    header = f"Pf\n{a.shape[1]} {a.shape[0]}\n-1.0\n".encode()
    atomic_write(path, header + np.flipud(a).tobytes())


def read_pfm(path: str | Path) -> np.ndarray:
    """Read a grey PFM image (Middlebury's ground-truth disparity), rows top to bottom.

    Header ``Pf``, ``W H``, scale (negative: little-endian); rows stored bottom to top.
    Unknown pixels are ``inf``. Raises :class:`StereoError` naming the file.
    """
    try:
        with open(path, "rb") as fh:
            if fh.readline(16).strip() != b"Pf":
                raise StereoError(f"{path}: not a grey PFM file (header is not 'Pf')")
            size = fh.readline(64).split()
            if len(size) != 2 or not all(v.isdigit() for v in size):
                raise StereoError(f"{path}: PFM header: the size must be two positive integers 'W H', got {size!r}")
            w, h = (int(v) for v in size)
            if not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE and w * h <= MAX_IMAGE_PIXELS):
                raise StereoError(f"{path}: PFM header: size {w}x{h} outside 1..{MAX_IMAGE_SIDE} a side and "
                                  f"{MAX_IMAGE_PIXELS:,} pixels (wsrn's stated limit)")
            scale = float(fh.readline(64))
            if not math.isfinite(scale) or scale == 0:
                raise StereoError(f"{path}: PFM header: the scale must be finite and non-zero, got {scale!r}")
            raw = fh.read(w * h * 4 + 1)
        if len(raw) != w * h * 4:
            raise StereoError(f"{path}: PFM data: {w}x{h} needs {w * h * 4} bytes, the file holds "
                              f"{'more' if len(raw) > w * h * 4 else len(raw)}")
        data = np.frombuffer(raw, dtype="<f4" if scale < 0 else ">f4")
        return np.flipud(data.reshape(h, w)).copy()
    except (OSError, ValueError) as exc:
        raise StereoError(f"{path}: cannot read the PFM file ({exc})") from None
