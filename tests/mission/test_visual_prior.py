"""The mission's visual search uses the radio estimate's region ([vision] prior): a far target
seen only there."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from tests.camera.test_appearance import RIG, facing_pose, indoor_setup
from wsrn.camera import Lighting, render_stereo
from wsrn.mission import CameraParams, RunConfig, VisionParams
from wsrn.mission._visual import VisualPhase


def _phase(prior: bool, pose, estimate, cloud) -> VisualPhase:
    """The visual phase of a mission whose robot stands (and knows it stands) at ``pose`` and
    whose radio map puts the target at ``estimate`` (0.5 m s.d.); the rest of the mission left out."""
    cfg = RunConfig(camera=CameraParams(width=RIG.width, height=RIG.height, f_px=RIG.f_px, baseline_m=RIG.baseline_m,
                                        height_m=RIG.height_m, forward_m=RIG.forward_m),
                    vision=VisionParams(prior=prior))
    m = SimpleNamespace(config=cfg, log=None, w=SimpleNamespace(env=SimpleNamespace(now=0.0)),
                        estimated_pose=lambda: np.asarray(pose, float))
    vp = VisualPhase.__new__(VisualPhase)
    vp.m, vp.rig, vp.calib = m, RIG, RIG.calibration()
    vp.half_fov = math.atan2(0.5 * RIG.width, RIG.f_px)
    vp.clouds = {"t": cloud}
    vp._partial, vp._partial_step = None, 0.0
    vp._estimate = lambda oid: (np.asarray(estimate, float), np.eye(2) * 0.25)
    vp.pose_sigma = lambda: 0.05
    vp._size = lambda oid: (0.3, 0.2, 0.2)
    vp._implausible = lambda oid, xy: ""
    return vp


def test_a_far_target_is_fixed_only_in_the_region_of_its_radio_estimate():
    sc, scene, clouds = indoor_setup()
    target = sc.objects[0]
    pose = facing_pose(target.position[:2], 4.5, 0.0)  # 4.5 m: the object about 30 px
    frame = render_stereo(scene, RIG, pose, Lighting(noise=True), rng=5)
    estimate = np.asarray(target.position[:2]) + np.array([0.3, -0.2])  # the radio map 0.36 m off
    assert _phase(False, pose, estimate, clouds[0])._fix("t", frame, None) is None
    vp = _phase(True, pose, estimate, clouds[0])
    pr = vp._prior("t")
    box = frame.objects[0].bbox_left
    assert pr.roi[0] <= box[0] and box[2] <= pr.roi[2]  # the region holds the object
    fix = vp._fix("t", frame, None)
    assert fix is not None and fix.fix.inliers >= 8
    # the fix in the map frame, from the stereo distance and bearing in frame pixels: on the object
    assert np.linalg.norm(fix.xy_map - np.asarray(target.position[:2])) < 0.15
