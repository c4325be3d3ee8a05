"""The visual fix on rendered frames: depth, bearing, range, Fig. 9's feature classes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.camera.test_appearance import FRAME_PARAMS, RIG, facing_pose, indoor_setup
from wsrn.camera import Lighting, render_stereo
from wsrn.vision import Recognizer, StereoError, VisionError, VisualFix, axis_offset_m, object_fix, predicted_region
from wsrn.vision._fix import MIN_DEPTH_M


@pytest.fixture(scope="module")
def setup():
    sc, scene, clouds = indoor_setup()
    return sc, scene, Recognizer(clouds, min_inliers=4, feature_params=FRAME_PARAMS)


def _visible_bearing(frame, label: int) -> float:
    cols = np.nonzero(frame.labels_left == label)[1]
    return math.atan2(RIG.cx - cols.mean(), RIG.f_px)


@pytest.mark.parametrize("distance, aim_deg", [(1.0, 0.0), (1.5, -6.0)])
def test_fix_measures_depth_bearing_and_range(setup, distance, aim_deg):
    sc, scene, rec = setup
    target = sc.objects[0]
    pose = facing_pose(target.position[:2], distance, 80.0, aim_deg=aim_deg)
    frame = render_stereo(scene, RIG, pose, Lighting(noise=True), rng=5)
    truth = frame.objects[0]
    fix = object_fix(frame.left, frame.right, RIG.calibration(), rec, target.name)
    assert isinstance(fix, VisualFix) and fix.recognised and fix.inliers >= 4
    assert fix.distance_m == pytest.approx(truth.surface_depth_m, abs=0.03)
    # the object's axis: the surface plus a quarter of the cloud's width and depth (this box's
    # widest view, 0.32 m, seen nearly face-on): the centre, not the surface, 16 cm behind it
    cloud = rec.clouds[rec.names.index(target.name)]
    assert fix.axis_distance_m == pytest.approx(fix.distance_m + 0.25 * (cloud.size_m[0] + cloud.size_m[1]))
    assert fix.axis_distance_m == pytest.approx(truth.depth_m, abs=0.03)
    # the features' mean column: the object's visible pixels' bearing to about a degree, the
    # object turned to the left of the axis when the robot aims to its right
    assert abs(math.degrees(fix.bearing_rad - _visible_bearing(frame, 0))) < 1.5
    if aim_deg < 0:
        assert fix.bearing_rad > math.radians(2)
    assert fix.range_m == pytest.approx(fix.distance_m / math.cos(fix.bearing_rad))
    assert 0 < fix.sigma_range_m < 0.05 and 0 < fix.sigma_bearing_rad < math.radians(4)
    x0, y0, x1, y1 = fix.bbox_left
    bx0, by0, bx1, by1 = truth.bbox_left
    assert x0 < bx1 and bx0 < x1 and y0 < by1 and by0 < y1  # the detection overlaps the object


def test_fix_classes_are_consistent(setup):
    sc, scene, rec = setup
    target = sc.objects[0]
    frame = render_stereo(scene, RIG, facing_pose(target.position[:2], 1.2, 80.0), rng=6)
    fix = object_fix(frame.left, frame.right, RIG.calibration(), rec, target.name)
    assert fix.kp_left.shape == (fix.class_left.size, 2) and fix.kp_right.shape == (fix.class_right.size, 2)
    assert set(fix.class_left) <= {"both", "left", "background"}
    assert set(fix.class_right) <= {"both", "right", "background"}
    both_l, both_r = fix.kp_left[fix.class_left == "both"], fix.kp_right[fix.class_right == "both"]
    assert both_l.shape[0] == both_r.shape[0] >= fix.n_both >= 4
    max_disp = RIG.f_px * RIG.baseline_m / MIN_DEPTH_M
    for u, v in both_l:  # a partner on the same row within the disparity range
        d = u - both_r[:, 0]
        assert np.any((np.abs(both_r[:, 1] - v) <= 2.0) & (d > 0) & (d <= max_disp))
    c = fix.counts()
    assert c["both"] == both_l.shape[0] and c["background"] > 10 * c["both"]
    # the object's features lie on the object: most of them on its pixels
    lab = frame.labels_left[np.clip(np.rint(both_l[:, 1]).astype(int), 0, RIG.height - 1),
                            np.clip(np.rint(both_l[:, 0]).astype(int), 0, RIG.width - 1)]
    assert np.mean(lab == 0) > 0.8


def test_frame_without_the_object_is_not_recognised(setup):
    sc, scene, rec = setup
    target = sc.objects[0]
    # the same place, looking away from the object
    x, y, th = facing_pose(target.position[:2], 1.2, 80.0)
    frame = render_stereo(scene, RIG, (x, y, th + math.pi), rng=7)
    assert not any(o.label == 0 for o in frame.objects)
    fix = object_fix(frame.left, frame.right, RIG.calibration(), rec, target.name)
    assert not fix.recognised and fix.distance_m is None and fix.bearing_rad is None and fix.range_m is None
    assert fix.bbox_left is None and not np.any(fix.class_left == "both")


def test_fix_rejects_bad_arguments(setup):
    sc, scene, rec = setup
    img = np.zeros((RIG.height, RIG.width, 3), np.uint8)
    with pytest.raises(VisionError, match="not among"):
        object_fix(img, img, RIG.calibration(), rec, "no such object")
    with pytest.raises(VisionError, match="calibration"):
        object_fix(img[:-1], img[:-1], RIG.calibration(), rec, sc.objects[0].name)
    with pytest.raises(VisionError, match="min_depth_m"):
        object_fix(img, img, RIG.calibration(), rec, sc.objects[0].name, min_depth_m=0.0)


def _estimate_rel(pose, xy):
    """``xy`` in the left camera's ground frame (forward, left) for a robot pose."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    cam = np.array([x, y]) + RIG.forward_m * np.array([c, s]) + 0.5 * RIG.baseline_m * np.array([-s, c])
    d = np.asarray(xy, float) - cam
    return d[0] * c + d[1] * s, -d[0] * s + d[1] * c


def test_a_far_object_is_fixed_in_the_region_its_radio_estimate_predicts(setup):
    """At 4.5 m (the object about 30 px) the whole frame gives nothing; the region an estimate
    0.36 m off predicts, upsampled for the expected size, gives the object, and upsampled x3
    its distance, with the stereo pairs and keypoints in the whole frame's pixels."""
    sc, scene, rec = setup
    target = sc.objects[0]
    pose = facing_pose(target.position[:2], 4.5, 0.0)
    frame = render_stereo(scene, RIG, pose, Lighting(noise=True), rng=5)
    truth = frame.objects[0]
    calib = RIG.calibration()
    whole = object_fix(frame.left, frame.right, calib, rec, target.name)
    assert not whole.recognised
    est = np.asarray(target.position[:2]) + np.array([0.3, -0.2])
    pr = predicted_region(_estimate_rel(pose, est), np.eye(2) * 0.25, target.size_m, f_px=RIG.f_px,
                          principal_point=(RIG.cx, RIG.cy), image_size=(RIG.width, RIG.height))
    assert rec.upsample_for(pr.expected_size_px) > 1.5
    fix = object_fix(frame.left, frame.right, calib, rec, target.name, roi=pr.roi,
                     expected_size_px=pr.expected_size_px)
    assert fix.recognised and fix.inliers >= 4
    # x3: enough stereo pairs for a distance (at 30 px the pairs come and go with the factor)
    fix = object_fix(frame.left, frame.right, calib, rec, target.name, roi=pr.roi, upsample=3.0)
    assert fix.recognised and fix.inliers >= 4
    assert fix.distance_m == pytest.approx(truth.surface_depth_m, abs=0.05)
    assert abs(math.degrees(fix.bearing_rad - _visible_bearing(frame, 0))) < 1.0
    x0, y0, x1, y1 = fix.bbox_left
    bx0, by0, bx1, by1 = truth.bbox_left
    assert x0 < bx1 and bx0 < x1 and y0 < by1 and by0 < y1
    both_l, both_r = fix.kp_left[fix.class_left == "both"], fix.kp_right[fix.class_right == "both"]
    lab = frame.labels_left[np.clip(np.rint(both_l[:, 1]).astype(int), 0, RIG.height - 1),
                            np.clip(np.rint(both_l[:, 0]).astype(int), 0, RIG.width - 1)]
    assert both_l.shape[0] >= 4 and np.mean(lab == 0) > 0.8  # frame pixels, on the object
    expected_disp = RIG.f_px * RIG.baseline_m / truth.surface_depth_m
    # the distance's pairs: a partner on the same row at the object's disparity (frame pixels)
    at_object = [np.any((np.abs(both_r[:, 1] - v) <= 2.0) & (np.abs(u - both_r[:, 0] - expected_disp) < 1.0))
                 for u, v in both_l]
    assert sum(at_object) >= 4
    with pytest.raises(VisionError, match="not with features"):
        object_fix(frame.left, frame.right, calib, rec, target.name, roi=pr.roi,
                   features=(rec.extract_frame(frame.left), rec.extract_frame(frame.right)))


def test_too_few_pairs_fall_back_to_the_box_matched_distance(setup):
    """min_both no pair set can reach: the detection's box block-matched gives the distance."""
    sc, scene, rec = setup
    target = sc.objects[0]
    frame = render_stereo(scene, RIG, facing_pose(target.position[:2], 1.5, 80.0), Lighting(noise=True), rng=7)
    truth = frame.objects[0]
    pairs = object_fix(frame.left, frame.right, RIG.calibration(), rec, target.name)
    assert pairs.distance_source == "pairs"
    box = object_fix(frame.left, frame.right, RIG.calibration(), rec, target.name, min_both=10_000)
    assert box.recognised and box.distance_source == "box"
    assert box.distance_m == pytest.approx(truth.surface_depth_m, rel=0.05)
    assert box.axis_distance_m == pytest.approx(truth.depth_m, rel=0.05)
    assert box.axis_distance_m - box.distance_m == pytest.approx(pairs.axis_distance_m - pairs.distance_m)
    assert box.range_m == pytest.approx(box.distance_m / math.cos(box.bearing_rad))
    # the box's centre column, a little less exact than the features' mean; a wider sigma than the pairs'
    assert abs(math.degrees(box.bearing_rad - _visible_bearing(frame, 0))) < 3
    assert box.sigma_range_m > pairs.sigma_range_m > 0
    off = object_fix(frame.left, frame.right, RIG.calibration(), rec, target.name, min_both=10_000, box_stereo=False)
    assert off.recognised and off.distance_m is None and off.distance_source is None
    assert off.axis_distance_m is None


def test_axis_offset_is_a_quarter_of_width_and_depth():
    assert axis_offset_m((0.2, 0.2, 0.3)) == pytest.approx(0.1)  # a round object: its radius
    assert axis_offset_m((0.3, 0.1)) == pytest.approx(0.1)  # a box of unknown orientation
    assert axis_offset_m((0.3, 0.0, 0.1)) == pytest.approx(0.075)  # a profile without a depth
    for bad in ((0.2,), (0.2, -0.1, 0.3), (0.2, float("nan"), 0.3), (1, 2, 3, 4)):
        with pytest.raises(StereoError, match="size_m"):
            axis_offset_m(bad)
