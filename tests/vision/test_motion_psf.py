"""Recognition with the PSF the robot's own motion predicts (issue 9 §2): EgoMotion, psf=, motion=."""

from __future__ import annotations

import numpy as np
import pytest

from tests.vision.test_recognition import _rotations
from wsrn.vision._blur import NOMINAL_DEPTH_M, EgoMotion, predicted_blur
from wsrn.vision._cloud import build_cloud
from wsrn.vision._features import VisionError, apply_motion_blur, extract
from wsrn.vision._fix import object_fix
from wsrn.vision._recognition import Recognizer
from wsrn.vision._stereo import StereoCalibration
from wsrn.vision._synthetic import cluttered_background, paste_object


def _object(seed: int) -> np.ndarray:
    return np.maximum(cluttered_background((128, 128), seed), 70).astype(np.uint8)


@pytest.fixture(scope="module")
def synth():
    objs = {f"syn{i}": _object(100 + i) for i in range(3)}
    clouds = [build_cloud(_rotations(im), name, per_view=40, budget_bytes=200_000) for name, im in objs.items()]
    return objs, clouds


def _turning(length_px: float, f_px: float = 2000.0) -> EgoMotion:
    """A turn whose rotation blur is ``length_px`` (horizontal) at the image centre."""
    return EgoMotion(0.0, 0.5, length_px / (0.5 * f_px), f_px=f_px)


def _inliers(r, name: str) -> int:
    d = next((x for x in r.detections if x.object == name), None)
    return 0 if d is None else d.inliers


def test_predicted_psf_recognises_where_the_blind_path_fails(synth):
    objs, clouds = synth
    rec = Recognizer(clouds)  # SIFT clouds, SIFT recognizer (the clouds' 3 significant inliers)
    count4 = Recognizer(clouds, min_inliers=4)  # the inlier count alone, as before the NFA
    blind = Recognizer(clouds, method="mobif", min_inliers=4)
    frame, _ = paste_object(cluttered_background((240, 320), 5), objs["syn2"], 1.0, (100, 50))
    blurred = apply_motion_blur(frame, 20.0, 0.0)  # 20 px horizontal: the robot turning
    assert count4.recognize(blurred).best is None  # SIFT misses it at 4 inliers
    assert blind.recognize(blurred).best is None  # so does the blind MoBIF
    # the significant 3-inlier rule finds it on SIFT alone (measured: 3, log NFA -2.7); the
    # predicted PSF gives it more inliers, enough for the 4-inlier rule too
    plain = rec.recognize(blurred).detections
    assert [d.object for d in plain] in ([], ["syn2"])
    pred = rec.recognize(blurred, motion=_turning(20.0))
    assert pred.best == "syn2" and pred.detections[0].inliers > max([d.inliers for d in plain], default=0)
    assert count4.recognize(blurred, motion=_turning(20.0)).best == "syn2"
    # a pair PSF with odometry-sized errors (10 % length, 3 degrees) too
    assert rec.recognize(blurred, psf=(22.0, np.deg2rad(3.0))).best == "syn2"


def test_predicted_psf_adds_inliers_over_sift(synth):
    objs, clouds = synth
    rec = Recognizer(clouds)
    plain, predicted = 0, 0
    for k, (name, im) in enumerate(objs.items()):
        frame, _ = paste_object(cluttered_background((240, 320), 3 + k), im, 1.0, (100, 50))
        blurred = apply_motion_blur(frame, 16.0, 0.0)
        plain += _inliers(rec.recognize(blurred), name)
        predicted += _inliers(rec.recognize(blurred, motion=_turning(16.0)), name)
    assert predicted >= plain + 6


def test_api_backward_compatible_and_sharp_prediction_is_sift(synth):
    objs, clouds = synth
    rec = Recognizer(clouds)
    frame, _ = paste_object(cluttered_background((240, 320), 3), objs["syn1"], 0.9, (90, 60))
    base = rec.recognize(frame)
    # a robot standing still (or moving too little to blur by 3 px) changes nothing
    for motion in (EgoMotion(0.0, 0.0, 0.066, f_px=1000.0), EgoMotion(0.1, 0.0, 0.01, f_px=1000.0)):
        r = rec.recognize(frame, motion=motion)
        assert r.best == base.best and r.n_keypoints == base.n_keypoints
        assert [d.inliers for d in r.detections] == [d.inliers for d in base.detections]
    feats = rec.extract_frame(frame)
    ref = extract(frame, "sift", **rec.feature_params)
    np.testing.assert_array_equal(feats.descriptors, ref.descriptors)
    assert rec.recognize_features(feats, frame.shape).best == base.best


def test_psf_map_over_a_region_and_upsampled(synth):
    objs, clouds = synth
    rec = Recognizer(clouds)
    m = EgoMotion(0.3, 0.2, 0.05, f_px=500.0, forward_m=0.1, depth_m=1.5)
    full = m.psf_map((240, 320))
    assert full.shape == (240, 320, 2)
    cx, cy = 159.5, 119.5
    yy, xx = np.mgrid[0:240, 0:320]
    length, angle = predicted_blur(0.3, 0.2, 0.05, 500.0, 1.5, np.stack([xx - cx, yy - cy], -1), 0.1)
    np.testing.assert_allclose(full[..., 0], length)
    np.testing.assert_allclose(full[..., 1], angle)
    # a region resized x2: lengths double, positions follow the resize's pixel centres
    sub = m.psf_map((240, 320), (40, 20, 140, 120), 2.0)
    assert sub.shape == (200, 200, 2)
    np.testing.assert_allclose(sub[1::2, 1::2, 0][:5, :5], 2 * length[20:25, 40:45], rtol=0.02)
    assert rec.frame_psf((240, 320), psf=(6.0, 0.5), scale=2.0) == (12.0, 0.5)
    amap = rec.frame_psf((240, 320), psf=full, region=(40, 20, 140, 120), scale=2.0)
    assert amap.shape == (200, 200, 2)
    np.testing.assert_allclose(amap[0, 0, 0], 2 * full[20, 40, 0])
    # the default depth for the translation part
    far = EgoMotion(0.3, 0.0, 0.05, f_px=500.0).psf_map((240, 320))
    assert far[0, 0, 0] == pytest.approx(float(np.hypot(cx, cy)) * 0.3 * 0.05 / NOMINAL_DEPTH_M, rel=1e-6)
    # through recognize with a region and upsampling: runs and maps back to the frame
    frame, _ = paste_object(cluttered_background((240, 320), 3), objs["syn0"], 1.0, (100, 50))
    blurred = apply_motion_blur(frame, 14.0, 0.0)
    r = rec.recognize(blurred, roi=(80, 30, 250, 200), upsample=1.5, motion=_turning(14.0))
    assert r.best == "syn0"
    x0, y0, x1, y1 = r.detections[0].bbox
    assert 60 <= x0 < x1 <= 260 and 20 <= y0 < y1 <= 210


def test_motion_parameter_validation(synth):
    _, clouds = synth
    rec = Recognizer(clouds)
    img = np.zeros((64, 64), np.uint8)
    with pytest.raises(VisionError):
        rec.recognize(img, motion=EgoMotion(0.1, 0.1, 0.05))  # no focal length
    with pytest.raises(VisionError):
        rec.recognize(img, motion=_turning(5.0), psf=(5.0, 0.0))
    with pytest.raises(VisionError):
        rec.recognize(img, motion=(0.1, 0.1, 0.05))  # type: ignore[arg-type]
    with pytest.raises(VisionError):
        rec.recognize(img, psf=np.zeros((10, 10, 2)))
    for bad in ({"exposure_s": -1.0}, {"v_m_s": float("nan")}, {"depth_m": 0.0}, {"f_px": -5.0}):
        with pytest.raises(ValueError):
            EgoMotion(**{"v_m_s": 0.1, "omega_rad_s": 0.1, "exposure_s": 0.05, **bad})


def test_object_fix_with_motion(synth):
    """A shifted stereo pair blurred by the turn: object_fix with motion= recognises it."""
    objs, clouds = synth
    rec = Recognizer(clouds, min_inliers=4)  # the count alone: plain SIFT misses the blurred pair
    h, w, f, b = 240, 320, 2000.0, 0.12
    k = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    calib = StereoCalibration(k, k.copy(), b, w, h, 0.0)
    bg = cluttered_background((h, w), 5)
    left, _ = paste_object(bg, objs["syn2"], 1.0, (100, 50))
    right, _ = paste_object(bg, objs["syn2"], 1.0, (76, 50))  # disparity 24 px: Z = 10 m
    left, right = (apply_motion_blur(im, 20.0, 0.0) for im in (left, right))
    assert not object_fix(left, right, calib, rec, "syn2").recognised
    fix = object_fix(left, right, calib, rec, "syn2", motion=EgoMotion(0.0, 0.5, 20.0 / (0.5 * f)))
    assert fix.recognised
