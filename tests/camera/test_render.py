"""Simulated stereo cameras: geometry, exact disparity, occlusion, light, blur, ground truth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from tests.conftest import shared_dataset
from wsrn.camera._render import (
    NO_OBJECT,
    Lighting,
    Motion,
    ObjectAppearance,
    PlacedObject,
    Scene,
    StereoRig,
    load_blur_kernel,
    load_coil_appearance,
    render_stereo,
)
from wsrn.vision._cloud import build_cloud
from wsrn.vision._features import VisionError
from wsrn.vision._stereo import StereoError, stereo_object_distance

RIG = StereoRig(width=320, height=240, f_px=300.0, baseline_m=0.12, height_m=0.5, forward_m=0.0)
QUIET = Lighting(noise=False)


def _appearance(n_views: int = 8, seed: int = 3, height_m: float = 0.3) -> ObjectAppearance:
    """A synthetic labelled box: a 64 x 96 printed label (random text) on a black 128 x 128 photo."""
    views = []
    for k in range(n_views):
        g = np.random.default_rng(seed + k)
        img = np.full((128, 128, 3), 25, np.uint8)
        label = np.full((96, 64, 3), 235, np.uint8)
        for _ in range(14):
            text = "".join(chr(c) for c in g.integers(65, 91, 3))
            colour = tuple(int(c) for c in g.integers(0, 140, 3))
            cv2.putText(label, text, (int(g.integers(-5, 40)), int(g.integers(8, 96))), cv2.FONT_HERSHEY_SIMPLEX,
                        float(g.uniform(0.3, 0.6)), colour, 1, cv2.LINE_AA)
        img[16:112, 32:96] = label
        views.append(img)
    return ObjectAppearance("synthetic", np.stack(views), np.arange(n_views) * 360.0 / n_views, height_m)


def _scene(app: ObjectAppearance, xy=(3.0, 2.0), base=0.35, boxes=(), yaw=0.0, front=0.0) -> Scene:
    return Scene([PlacedObject(app, (xy[0], xy[1], base), yaw, label=0, front_offset_m=front)],
                 ((0, 0, 0), (6, 4, 2.5)), boxes, seed=5)


def test_object_geometry_depth_scale_and_exact_disparity():
    app = _appearance()
    fr = render_stereo(_scene(app), RIG, (1.0, 2.0, 0.0), QUIET)
    (o,) = fr.objects
    assert o.depth_m == pytest.approx(2.0, abs=1e-9)
    # the patch is 96 px of a photo whose object spans 96 px: its height on screen is f h / Z
    x0, y0, x1, y1 = o.bbox_left
    assert (y1 - y0) == pytest.approx(RIG.f_px * app.height_m / 2.0, abs=2)
    # the bottom of the object is at base height: below the optical axis (0.5 m) by 0.15 m
    assert y1 == pytest.approx(RIG.cy + RIG.f_px * 0.15 / 2.0, abs=1.5)
    d = RIG.f_px * RIG.baseline_m / 2.0
    assert o.bbox_left[0] - o.bbox_right[0] == pytest.approx(d, abs=1)
    on = fr.labels_left == 0
    assert np.allclose(fr.disparity_left[on], RIG.f_px * RIG.baseline_m / fr.depth_left[on])
    assert np.allclose(fr.depth_left[on], 2.0, atol=0.01)
    # photometric consistency: left (x, y) is right (x - d, y), everywhere (walls and floor too)
    ys, xs = np.nonzero(np.isfinite(fr.disparity_left))
    xr = np.rint(xs - fr.disparity_left[ys, xs]).astype(int)
    keep = (xr >= 0) & (xr < RIG.width)
    diff = np.abs(fr.left[ys[keep], xs[keep]].astype(int) - fr.right[ys[keep], xr[keep]].astype(int))
    assert np.median(diff) <= 3
    # and with the wrong sign it is far worse
    xw = np.rint(xs + fr.disparity_left[ys, xs]).astype(int)
    kw = (xw >= 0) & (xw < RIG.width)
    wrong = np.abs(fr.left[ys[kw], xs[kw]].astype(int) - fr.right[ys[kw], xw[kw]].astype(int))
    assert np.median(wrong) > 3 * max(1, np.median(diff))


def test_the_photo_stands_at_the_objects_front_surface():
    app = _appearance()  # the label is 64 px of 96 px for 0.3 m: 0.2 m wide
    assert app.widths_m[0] == pytest.approx(0.2, abs=0.005)
    fr = render_stereo(_scene(app, front=None), RIG, (1.0, 2.0, 0.0), QUIET)
    (o,) = fr.objects
    assert o.depth_m == pytest.approx(2.0) and o.surface_depth_m == pytest.approx(1.9, abs=0.003)
    on = fr.labels_left == 0
    assert np.allclose(fr.depth_left[on], 1.9, atol=0.01)
    assert (o.bbox_left[3] - o.bbox_left[1]) == pytest.approx(RIG.f_px * app.height_m / 1.9, abs=2)


def test_view_follows_viewing_direction():
    app = _appearance(n_views=8)
    scene = _scene(app, yaw=0.0)
    # from +x (angle 0 relative to yaw) view 0; from +y (90 deg) view 2; from -x view 4
    assert render_stereo(scene, RIG, (5.0, 2.0, math.pi), QUIET).objects[0].view == 0
    assert render_stereo(scene, RIG, (3.0, 3.8, -math.pi / 2), QUIET).objects[0].view == 2
    assert render_stereo(scene, RIG, (1.0, 2.0, 0.0), QUIET).objects[0].view == 4


def test_occlusion_by_a_box_and_out_of_view():
    app = _appearance()
    # a box between the camera and the lower half of the object
    box = ((1.9, 1.0, 0.0), (2.0, 3.0, 0.5))
    fr = render_stereo(_scene(app, boxes=[box]), RIG, (1.0, 2.0, 0.0), QUIET)
    (o,) = fr.objects
    assert 0.3 < o.visible_fraction < 0.7
    clear = render_stereo(_scene(app), RIG, (1.0, 2.0, 0.0), QUIET).objects[0]
    assert clear.visible_fraction > 0.98
    assert o.bbox_left[3] < clear.bbox_left[3] - 10
    # looking away: no object in the truth, no object label in the images
    away = render_stereo(_scene(app), RIG, (1.0, 2.0, math.pi), QUIET)
    assert away.objects == [] and (away.labels_left == NO_OBJECT).all()


def test_deterministic_noise_and_dim_light():
    app = _appearance()
    scene = _scene(app)
    a = render_stereo(scene, RIG, (1.0, 2.0, 0.0), Lighting(), rng=7)
    b = render_stereo(scene, RIG, (1.0, 2.0, 0.0), Lighting(), rng=7)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    clean = render_stereo(scene, RIG, (1.0, 2.0, 0.0), QUIET).left.astype(float)
    bright_noise = np.std(a.left.astype(float) - clean)
    dim = render_stereo(scene, RIG, (1.0, 2.0, 0.0), Lighting(level=0.02), rng=7)
    assert dim.exposure_s == pytest.approx(Lighting().t_max_s)
    dim_noise = np.std(dim.left.astype(float) - render_stereo(scene, RIG, (1.0, 2.0, 0.0),
                                                              Lighting(level=0.02, noise=False)).left)
    assert bright_noise > 0.5 and dim_noise > 2.5 * bright_noise


def _sharpness(img: np.ndarray) -> float:
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
    return float(np.mean(np.abs(cv2.Laplacian(g, cv2.CV_32F))))


def test_motion_blur_integrates_the_exposure():
    app = _appearance()
    scene = _scene(app)
    dark = Lighting(level=0.15, noise=False)  # exposure 66 ms
    still = render_stereo(scene, RIG, (1.0, 2.0, 0.0), dark, Motion())
    assert still.subframes == 1
    turning = render_stereo(scene, RIG, (1.0, 2.0, 0.0), dark, Motion(omega_rad_s=0.8))
    # 0.8 rad/s x 66 ms x 300 px ~ 16 px of image motion: about 17 sub-frames
    assert 12 <= turning.subframes <= 20
    assert _sharpness(turning.left) < 0.6 * _sharpness(still.left)
    # the truth is the mid-exposure geometry, also when few sub-frames are allowed (odd count)
    assert turning.objects[0].bbox_left == still.objects[0].bbox_left
    coarse = render_stereo(scene, RIG, (1.0, 2.0, 0.0), dark, Motion(omega_rad_s=1.0, max_subframe_shift_px=8.0))
    assert coarse.subframes % 2 == 1 and coarse.objects[0].bbox_left == still.objects[0].bbox_left
    capped = render_stereo(scene, RIG, (1.0, 2.0, 0.0), dark, Motion(omega_rad_s=0.8, max_subframes=4))
    assert capped.subframes == 3 and capped.objects[0].bbox_left == still.objects[0].bbox_left
    # a horizontal line kernel blurs horizontally only: columns keep their vertical edges
    k = np.zeros((1, 15))
    k[0, :] = 1
    shaken = render_stereo(scene, RIG, (1.0, 2.0, 0.0), QUIET, Motion(shake_kernel=k))
    g0 = cv2.cvtColor(render_stereo(scene, RIG, (1.0, 2.0, 0.0), QUIET).left, cv2.COLOR_BGR2GRAY).astype(float)
    g1 = cv2.cvtColor(shaken.left, cv2.COLOR_BGR2GRAY).astype(float)
    dx0, dx1 = np.abs(np.diff(g0, axis=1)).mean(), np.abs(np.diff(g1, axis=1)).mean()
    dy0, dy1 = np.abs(np.diff(g0, axis=0)).mean(), np.abs(np.diff(g1, axis=0)).mean()
    assert dx1 < 0.5 * dx0 and dy1 > 0.6 * dy0


def test_stereo_distance_on_a_rendered_pair():
    app = _appearance(n_views=4)
    cloud = build_cloud(list(app.views), "synthetic", size_m=(0.2, 0.2, 0.3), per_view=60, distances=(1.0,))
    rig = StereoRig(width=480, height=360, f_px=450.0, baseline_m=0.12, height_m=0.5, forward_m=0.0)
    fr = render_stereo(_scene(app), rig, (1.5, 2.0, 0.0), Lighting(), rng=1)
    truth = fr.objects[0].depth_m  # the photo is drawn on the axis here (front_offset_m=0)
    res = stereo_object_distance(fr.left, fr.right, rig.calibration(), cloud, spatial=True)
    assert res.recognised
    assert res.distance_m == pytest.approx(truth, rel=0.03)
    # the inliers lie on the object (its left-image box, a few pixels of margin)
    x0, y0, x1, y1 = fr.objects[0].bbox_left
    xy = res.inlier_left_xy
    assert ((xy[:, 0] > x0 - 4) & (xy[:, 0] < x1 + 4) & (xy[:, 1] > y0 - 4) & (xy[:, 1] < y1 + 4)).all()
    # the spatial hypothesis is never worse than a depth-only consensus over the whole frame
    # (which the clutter on the wall behind, at 4.5 m, can fool: docs/BENCHMARKS.md "Rendered scenes")
    plain = stereo_object_distance(fr.left, fr.right, rig.calibration(), cloud)
    assert plain.distance_m is None or abs(res.distance_m - truth) <= abs(plain.distance_m - truth) + 0.01
    # recognise first, then measure: inside the object's box a depth-only consensus is right
    boxed = stereo_object_distance(fr.left, fr.right, rig.calibration(), cloud, region=(x0, y0, x1, y1))
    assert boxed.distance_m == pytest.approx(truth, rel=0.03)
    assert boxed.features["background"] > boxed.features["both"]
    # features extracted once serve every measurement: same answer
    from wsrn.vision._features import extract

    again = stereo_object_distance(fr.left, fr.right, rig.calibration(), cloud, region=(x0, y0, x1, y1),
                                   features=(extract(fr.left), extract(fr.right)))
    assert again.distance_m == boxed.distance_m and again.features == boxed.features
    with pytest.raises(StereoError, match="region"):
        stereo_object_distance(fr.left, fr.right, rig.calibration(), cloud, region=(10, 10, 5, 20))


def test_bad_inputs_fail_clearly(tmp_path):
    app = _appearance()
    with pytest.raises(VisionError, match="outside the room"):
        render_stereo(_scene(app), RIG, (7.0, 2.0, 0.0))
    with pytest.raises(VisionError, match="pose"):
        render_stereo(_scene(app), RIG, (1.0, 2.0))
    with pytest.raises(VisionError, match="f_px"):
        StereoRig(f_px=0)
    with pytest.raises(VisionError, match="level"):
        Lighting(level=-1)
    with pytest.raises(VisionError, match="shake_kernel"):
        Motion(shake_kernel=np.array([[-1.0, 2.0]]))
    with pytest.raises(VisionError, match=r"objects\[0\].*label must be an integer"):
        Scene([PlacedObject(app, (1, 1, 0), label=-1)])
    with pytest.raises(VisionError, match="labels must be distinct"):
        Scene([PlacedObject(app, (1, 1, 0), label=1), PlacedObject(app, (2, 1, 0), label=1)])
    with pytest.raises(VisionError, match="angles_deg"):
        ObjectAppearance("x", app.views, np.zeros(3))
    bad = tmp_path / "k.csv"
    bad.write_text("0.5,abc\n")
    with pytest.raises(VisionError, match="k.csv"):
        load_blur_kernel(bad)
    with pytest.raises(VisionError, match="no views"):
        load_coil_appearance(tmp_path, 5)
    cv2.imwrite(str(tmp_path / "obj5__x.png"), app.views[0])
    with pytest.raises(VisionError, match="obj5__x.png"):
        load_coil_appearance(tmp_path, 5)


def test_open_field_and_scenario_scene():
    from wsrn.world import builtin_scenario

    app = _appearance()
    sc = builtin_scenario("outdoor")
    scene = Scene.from_scenario(sc, [app], seed=2)
    assert scene.room is None and len(scene.objects) == len(sc.objects)
    o = sc.objects[0]
    fr = render_stereo(scene, RIG, (o.position[0] + 2.0, o.position[1], math.pi), QUIET)
    assert [t.label for t in fr.objects] == [0]
    assert fr.objects[0].depth_m == pytest.approx(2.0, abs=1e-6)
    assert np.isinf(fr.depth_left[0]).any()  # sky at the top of the frame


def test_dark_parts_of_an_object_stay_opaque_and_shake_is_centred():
    # a photo with a dark band across the object: a threshold mask would let the wall through
    app = _appearance(n_views=1)
    views = app.views.copy()
    views[0, 60:70, 32:96] = 10
    dark = ObjectAppearance("banded", views, np.zeros(1), 0.3)
    assert dark.masks[0, 60:70, 40:90].all()
    # an off-centre kernel (its mass 4 px right of the centre) does not move the object
    k = np.zeros((9, 9))
    k[4, 8] = 1.0
    scene = _scene(app)
    base = render_stereo(scene, RIG, (1.0, 2.0, 0.0), QUIET).left.astype(float)
    shaken = render_stereo(scene, RIG, (1.0, 2.0, 0.0), QUIET, Motion(shake_kernel=k)).left.astype(float)
    assert np.abs(base - shaken).mean() < 1.0


def test_real_coil_views_and_levin_kernels():
    coil = shared_dataset("coil")
    kernels = shared_dataset("motion_blur_kernels_levin09")
    app = load_coil_appearance(coil, 5, height_m=0.25)
    assert app.views.shape == (72, 128, 128, 3)
    k = load_blur_kernel(kernels / "kernel_01.csv")
    assert k.shape == (19, 19) and k.sum() == pytest.approx(1.0)
    scene = _scene(app)
    fr = render_stereo(scene, RIG, (1.0, 2.0, 0.0), Lighting(), Motion(shake_kernel=k))
    (o,) = fr.objects
    assert o.name == "obj5" and o.visible_fraction > 0.95
    assert (o.bbox_left[3] - o.bbox_left[1]) == pytest.approx(RIG.f_px * 0.25 / 2.0, abs=3)
