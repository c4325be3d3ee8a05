"""The visual fix: recognise the target in a stereo pair, then measure its depth, bearing and range.

What the robot does with each frame pair near its target (SPEC §4, the paper's Fig. 3 loop):

1. Rectify the pair (:class:`~wsrn.vision.Rectifier`; an already rectified pair is passed
   through) and extract the local features of each image **once**, with the recognizer's
   method and frame parameters.
2. Recognise (:meth:`~wsrn.vision.Recognizer.recognize_features`): the target counts as seen
   when its cloud is among the detections (``min_inliers`` pose-consistent matches).
3. Measure inside the detection's box (:func:`~wsrn.vision.stereo_object_distance` with its
   ``region`` and the spatial RANSAC, the combination measured best in ``docs/BENCHMARKS.md``):
   the object's features of the two images are paired along the epipolar lines and each pair
   gives a depth by eq. 8, ``Z = b f / d``; RANSAC keeps the consensus and the distance is the
   depth of the inliers' mean disparity.
4. Bearing of the inliers' mean column ``u`` in the left camera, ``atan2(cx - u, f)``
   (counter-clockwise, i.e. to the left, positive), and the ground-plane range from the left
   optical centre ``Z / cos(bearing)``.

Uncertainty: the disparity's standard error is the inliers' spread over their number combined
with the disparity resolution, ``s_d = sqrt(var(d) / n + r^2)``, and
``sigma_Z = Z^2 s_d / (f b)``: the depth of the features, i.e. of the object's front surface
(the object's centre lies behind it, the paper's centroid approximation, left to the caller).
The bearing's is that of the object's centre column: the features' mean column is a sample
mean (``var(u) / n``, the resolution as above) *and* off the object's centre wherever its
texture is uneven, by a fraction :data:`CENTROID_SPREAD_FRACTION` of the features' spread,
``s_u^2 = var(u) / n + r^2 + (c std(u))^2``, through ``d bearing / du = f / (f^2 + (u - cx)^2)``.

Feature classes (the paper's Fig. 9 / Table 2), per keypoint of each image: ``"both"`` (paired
between the two images: matched to the cloud in both), ``"left"`` / ``"right"`` (matched to
the cloud in that image only), ``"background"`` (not the object's). The object's features are
those inside the detection's box (in the right image: its rows, shifted by up to the largest
disparity); when the target is not detected every feature is background.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from wsrn.vision._blur import EgoMotion
from wsrn.vision._features import Features, VisionError
from wsrn.vision._recognition import Detection, Recognizer
from wsrn.vision._stereo import Rectifier, StereoCalibration, stereo_object_distance

__all__ = ["BOX_CENTRE_FRACTION", "BOX_DISPARITY_SIGMA_PX", "CENTROID_SPREAD_FRACTION", "DISPARITY_RESOLUTION_PX",
           "MIN_DEPTH_M", "VisualFix", "object_fix"]

#: Standard error of one keypoint's sub-pixel position, and hence of a disparity (pixels).
DISPARITY_RESOLUTION_PX = 0.3
#: The features' mean column is off the object's centre column by about this fraction of the
#: features' column spread (the texture is uneven); measured in docs/BENCHMARKS.md (visual fix).
CENTROID_SPREAD_FRACTION = 0.5
#: Nearest depth searched (metres): bounds the disparities paired (``f b / MIN_DEPTH_M``).
MIN_DEPTH_M = 0.3
#: A box-matched distance (``distance_source="box"``): its disparity's standard error (pixels;
#: the box holds background at other depths and the object's own relief) and its centre
#: column's, as a fraction of the box's width.
BOX_DISPARITY_SIGMA_PX = 1.0
BOX_CENTRE_FRACTION = 0.1


@dataclass(frozen=True)
class VisualFix:
    """The target as one stereo frame pair saw it.

    Attributes
    ----------
    recognised : bool
        The target was detected (its cloud among the recognizer's detections).
    score : float
        The detection's score (0 when not detected).
    inliers : int
        The detection's inliers (pose-consistent matches in the left image).
    bbox_left : tuple of float or None
        ``(x0, y0, x1, y1)`` of the detection in the rectified left image.
    distance_m, range_m, bearing_rad : float or None
        Depth ``Z`` along the optical axis (eq. 8, RANSAC), ground-plane range from the left
        optical centre ``Z / cos(bearing)``, and bearing of the inliers' mean column
        (counter-clockwise positive); ``None`` when not recognised or when fewer than
        ``min_both`` stereo pairs agree on a depth.
    sigma_range_m, sigma_bearing_rad : float or None
        Their standard errors (see the module's notes).
    n_both : int
        Stereo pairs the RANSAC kept (the distance's support).
    kp_left, kp_right : numpy.ndarray
        ``(n, 2)`` keypoint positions of the rectified left and right images.
    class_left, class_right : numpy.ndarray
        ``(n,)`` str: ``"both"``, ``"left"`` (``"right"``) or ``"background"``.
    detection : Detection or None
        The recognizer's detection of the target in the rectified left image (``None`` when
        not recognised): its significance and colour evidence besides score and box.
    distance_source : str or None
        ``"pairs"``: the distance is the RANSAC of the object's stereo feature pairs (eq. 8);
        ``"box"``: too few pairs agreed, and the detection's box was block-matched along the
        epipolar lines instead (:func:`~wsrn.vision._stereo.box_disparity`; the bearing is
        then the box's centre column); ``None``: no distance.
    axis_distance_m : float or None
        Depth of the object's axis, ``distance_m`` plus
        :func:`~wsrn.vision._stereo.axis_offset_m` of the target cloud's size (the object's
        profile: eq. 8 measures the front surface); ``None`` with no distance.
    """

    recognised: bool
    score: float
    inliers: int
    bbox_left: tuple[float, float, float, float] | None
    distance_m: float | None
    bearing_rad: float | None
    range_m: float | None
    sigma_range_m: float | None
    sigma_bearing_rad: float | None
    n_both: int = 0
    kp_left: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    class_left: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U10"), repr=False)
    kp_right: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    class_right: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U10"), repr=False)
    detection: Detection | None = None
    distance_source: str | None = None
    axis_distance_m: float | None = None

    def counts(self) -> dict[str, int]:
        """Table 2's counts: ``both`` (pairs), ``left_only``, ``right_only``, ``background`` (both images)."""
        return {"both": int(np.sum(self.class_left == "both")),
                "left_only": int(np.sum(self.class_left == "left")),
                "right_only": int(np.sum(self.class_right == "right")),
                "background": int(np.sum(self.class_left == "background") + np.sum(self.class_right == "background"))}


def _classes(n: int, obj: np.ndarray, paired: np.ndarray, own: str) -> np.ndarray:
    out = np.full(n, "background", dtype="<U10")
    out[obj] = own
    out[paired] = "both"
    return out


def object_fix(
    left: np.ndarray,
    right: np.ndarray,
    calib: StereoCalibration | Rectifier,
    recognizer: Recognizer,
    cloud_name: str,
    *,
    min_depth_m: float = MIN_DEPTH_M,
    min_both: int = 4,
    tolerance: float = 0.05,
    disparity_resolution_px: float = DISPARITY_RESOLUTION_PX,
    features: tuple[Features, Features] | None = None,
    motion: EgoMotion | None = None,
    rectified_left: np.ndarray | None = None,
    roi: tuple[float, float, float, float] | None = None,
    expected_size_px: float | None = None,
    upsample: float | None = None,
    box_stereo: bool = True,
) -> VisualFix:
    """Recognise one object in a stereo pair and measure its depth, bearing and range.

    Parameters
    ----------
    left, right : numpy.ndarray
        The pair (grey or BGR), of the calibration's size.
    calib : StereoCalibration or Rectifier
        The rig's calibration (pass a :class:`Rectifier` to reuse its maps).
    recognizer : Recognizer
        Holds the clouds the robot knows; its ``method`` and ``feature_params`` extract the
        frames' features.
    cloud_name : str
        The target's cloud.
    min_depth_m : float
        Nearest depth looked for: disparities above ``f b / min_depth_m`` are not paired.
    min_both : int
        RANSAC inliers needed for a distance.
    tolerance : float
        Relative depth tolerance of the RANSAC.
    disparity_resolution_px : float
        A disparity's (and a column's) resolution, in the uncertainty (module notes).
    features : tuple of Features, optional
        The rectified images' features, already extracted with the recognizer's settings.
    motion : EgoMotion, optional
        The robot's own motion during the exposure (frames grabbed while moving): both
        images' features are extracted by MoBIF with the PSF it predicts
        (:meth:`Recognizer.extract_frame`; the focal length and principal point from the
        calibration where ``motion`` leaves them out). Ignored when ``features`` are given.
    rectified_left : numpy.ndarray, optional
        With ``features``: the rectified left image they came from, where the recognizer
        judges the object's colour (rectified here when it is not given).
    roi, expected_size_px, upsample : optional
        Where the robot expects the object (e.g. :func:`~wsrn.vision.predicted_region` from
        its radio estimate): the left image's features are extracted in that region of the
        rectified image, upsampled as :meth:`Recognizer.recognize` does; the right image's in
        the same rows, from ``f b / min_depth_m`` further left (the disparities paired), at the
        same factor. Positions are mapped back to the whole frame's pixels, so the stereo
        pairing, the bearing and the returned keypoints are in frame pixels. Not with
        ``features``.
    box_stereo : bool
        When the target is detected but fewer than ``min_both`` stereo pairs agree (a blurred,
        dim or far object the exemplar channel found), block-match its box along the epipolar
        lines for the distance (``distance_source="box"``). ``False``: no distance then.

    Returns
    -------
    VisualFix

    Raises
    ------
    VisionError
        An unknown cloud name, images of the wrong size, or bad parameters.
    """
    if cloud_name not in recognizer.names:
        raise VisionError(f"cloud {cloud_name!r} is not among the recognizer's ({', '.join(recognizer.names)})")
    if not (math.isfinite(min_depth_m) and min_depth_m > 0):
        raise VisionError(f"min_depth_m must be a finite number > 0, got {min_depth_m!r}")
    if not (math.isfinite(disparity_resolution_px) and disparity_resolution_px >= 0):
        raise VisionError(f"disparity_resolution_px must be >= 0, got {disparity_resolution_px!r}")
    rect = calib if isinstance(calib, Rectifier) else Rectifier(calib)
    shape = np.asarray(left).shape[:2]
    if tuple(shape[::-1]) != tuple(rect.size) or np.asarray(right).shape[:2] != shape:
        raise VisionError(f"images must be {rect.size[0]}x{rect.size[1]} (the calibration's), got "
                          f"{shape[1]}x{shape[0]} and {np.asarray(right).shape[1]}x{np.asarray(right).shape[0]}")
    region_args = roi is not None or expected_size_px is not None or upsample is not None
    if region_args and features is not None:
        raise VisionError("roi / expected_size_px / upsample choose the extraction: not with features=")
    max_disp = rect.f_px * rect.baseline_m / float(min_depth_m)
    image_map = (1.0, 0.0, 0.0)
    rl = rectified_left if features is not None else None
    if features is None:
        rl, rr = rect.rectify(left, right)
        if motion is not None:
            if not isinstance(motion, EgoMotion):
                raise VisionError(f"motion must be an EgoMotion, got {type(motion).__name__}")
            if motion.f_px is None:
                motion = replace(motion, f_px=float(rect.f_px))
            if motion.principal_point is None:
                p = rect.calib.K_left if rect.identity else rect.P_left
                motion = replace(motion, principal_point=(float(p[0, 2]), float(p[1, 2])))
        if region_args:
            # the region (both images at one factor), keypoints mapped back to frame pixels
            fl, img, image_map = recognizer.region_features(rl, roi, upsample, expected_size_px, motion=motion)
            x0, y0, x1, y1 = (0.0, 0.0, float(shape[1]), float(shape[0])) if roi is None else roi
            fr = recognizer.region_features(rr, (max(0.0, float(x0) - max_disp), y0, x1, y1), image_map[0],
                                            motion=motion)[0]
            features, rl = (fl, fr), img  # the recognizer judges the colour in the searched image
        else:
            # the recognizer's own extraction: what `Recognizer.recognize` (and `wsrn recognize`) sees in the frame
            features = (recognizer.extract_frame(rl, motion=motion), recognizer.extract_frame(rr, motion=motion))
    fl, fr = features
    cloud = recognizer.clouds[recognizer.names.index(cloud_name)]
    if recognizer.colour and rl is None and not region_args:  # the colour is judged in the rectified left image
        rl = rect.rectify(left, right)[0]
    det = next((d for d in recognizer.recognize_features(fl, shape, image=rl, image_map=image_map).detections
                if d.object == cloud_name), None)
    kp_l, kp_r = fl.keypoints[:, :2].astype(np.float64), fr.keypoints[:, :2].astype(np.float64)
    if det is None:  # not seen: no feature is the object's
        return VisualFix(recognised=False, score=0.0, inliers=0, bbox_left=None, distance_m=None, bearing_rad=None,
                         range_m=None, sigma_range_m=None, sigma_bearing_rad=None, n_both=0,
                         kp_left=kp_l, class_left=np.full(len(fl), "background", dtype="<U10"),
                         kp_right=kp_r, class_right=np.full(len(fr), "background", dtype="<U10"))
    st = stereo_object_distance(left, right, rect, cloud, method=recognizer.method, max_disparity_px=max_disp,
                                min_both=min_both, tolerance=tolerance, spatial=True,
                                region=det.bbox, features=(fl, fr), box_fallback=box_stereo)
    classes = dict(kp_left=kp_l, class_left=_classes(len(fl), st.object_left, st.pairs[:, 0], "left"),
                   kp_right=kp_r, class_right=_classes(len(fr), st.object_right, st.pairs[:, 1], "right"))
    f, b = rect.f_px, rect.baseline_m
    cx = float(rect.calib.K_left[0, 2]) if rect.identity else float(rect.P_left[0, 2])
    if st.distance_source != "pairs":
        z_box = st.distance_m if st.distance_source == "box" else None
        if z_box is None or z_box < min_depth_m:
            return VisualFix(detection=det, recognised=True, score=det.score, inliers=det.inliers,
                             bbox_left=det.bbox, distance_m=None, bearing_rad=None, range_m=None, sigma_range_m=None,
                             sigma_bearing_rad=None, n_both=int(st.pair_inliers.sum()), **classes)
        u_box = 0.5 * (det.bbox[0] + det.bbox[2])
        bearing = math.atan2(cx - u_box, f)
        s_z = z_box * z_box * BOX_DISPARITY_SIGMA_PX / (f * b)
        s_u = math.hypot(BOX_CENTRE_FRACTION * (det.bbox[2] - det.bbox[0]), disparity_resolution_px)
        cos_b = math.cos(bearing)
        return VisualFix(detection=det, recognised=True, score=det.score, inliers=det.inliers, bbox_left=det.bbox,
                         distance_m=z_box, bearing_rad=bearing, range_m=z_box / cos_b, sigma_range_m=s_z / cos_b,
                         sigma_bearing_rad=s_u * f / (f * f + (u_box - cx) ** 2),
                         n_both=int(st.pair_inliers.sum()), distance_source="box",
                         axis_distance_m=st.axis_distance_m, **classes)
    n = int(st.inlier_disparities.size)
    z = float(st.distance_m)
    u = st.inlier_left_xy[:, 0]
    u_mean = float(u.mean())
    bearing = math.atan2(cx - u_mean, f)
    s_d = math.sqrt(float(np.var(st.inlier_disparities)) / n + disparity_resolution_px ** 2)
    s_z = z * z * s_d / (f * b)
    s_u = math.sqrt(float(np.var(u)) * (1.0 / n + CENTROID_SPREAD_FRACTION ** 2) + disparity_resolution_px ** 2)
    s_bearing = s_u * f / (f * f + (u_mean - cx) ** 2)
    cos_b = math.cos(bearing)
    return VisualFix(detection=det, recognised=True, score=det.score, inliers=det.inliers, bbox_left=det.bbox,
                     distance_m=z,
                     bearing_rad=bearing, range_m=z / cos_b, sigma_range_m=s_z / cos_b,
                     sigma_bearing_rad=s_bearing, n_both=n, distance_source="pairs",
                     axis_distance_m=st.axis_distance_m, **classes)
