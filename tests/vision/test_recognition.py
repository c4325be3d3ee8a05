"""Recognition: synthetic textured objects (always) and COIL views pasted into clutter."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from tests.conftest import shared_dataset
from wsrn.vision._cloud import CloudError, DescriptorCloud, build_cloud
from wsrn.vision._features import VisionError, apply_motion_blur, extract
from wsrn.vision._recognition import Recognition, Recognizer, fit_similarity_consistent, recognize_images
from wsrn.vision._synthetic import cluttered_background, paste_object

# --------------------------------------------------------------------------- synthetic


def _synthetic_object(seed: int) -> np.ndarray:
    """A richly textured 128x128 'object', bright enough to survive the background mask."""
    img = cluttered_background((128, 128), seed)
    return np.maximum(img, 70).astype(np.uint8)


def _rotations(img: np.ndarray) -> list[np.ndarray]:
    out = []
    for ang in (-10.0, 0.0, 10.0):
        m = cv2.getRotationMatrix2D((64.0, 64.0), ang, 1.0)
        out.append(cv2.warpAffine(img, m, (128, 128), borderValue=(70, 70, 70)))
    return out


@pytest.fixture(scope="module")
def synth():
    objs = {f"syn{i}": _synthetic_object(100 + i) for i in range(3)}
    # the paper's three distances, no virtual blur (the counts below were measured so)
    clouds = [build_cloud(_rotations(im), name, per_view=40, budget_bytes=200_000, distances=(1.0, 3.0, 5.0),
                          virtual_blur_px=0.0) for name, im in objs.items()]
    return objs, clouds


def _iou(a, b) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


@pytest.mark.parametrize("index", ["exact", "flann", "brute"])
def test_synthetic_object_in_clutter(synth, index):
    objs, clouds = synth
    rec = Recognizer(clouds, index=index)
    for k, (name, im) in enumerate(objs.items()):
        bg = cluttered_background((240, 320), 7 + k)
        frame, box = paste_object(bg, im, 0.8, (90 + 20 * k, 60))
        r = rec.recognize(frame)
        assert r.best == name
        d = r.detections[0]
        assert d.inliers >= 6 and d.score == float(d.inliers)
        assert _iou(d.bbox, box) > 0.3
        assert box[0] <= d.centroid[0] <= box[2] and box[1] <= d.centroid[1] <= box[3]
        assert [x.score for x in r.detections] == sorted((x.score for x in r.detections), reverse=True)


def test_synthetic_blurred_and_pure_clutter(synth):
    objs, clouds = synth
    rec = Recognizer(clouds)
    frame, _ = paste_object(cluttered_background((240, 320), 3), objs["syn1"], 1.0, (100, 50))
    assert rec.recognize(apply_motion_blur(frame, 7, 0.3)).best == "syn1"
    # the synthetic objects are made of the same clutter, so allow one chance detection in five
    assert sum(rec.recognize(cluttered_background((240, 320), 1000 + s)).best is not None for s in range(5)) <= 1


def test_spatial_fallback_without_keypoints(synth):
    objs, _ = synth
    clouds = [
        build_cloud(_rotations(im), n, per_view=40, budget_bytes=200_000, keep_keypoints=False)
        for n, im in objs.items()
    ]
    rec = Recognizer(clouds)
    frame, box = paste_object(cluttered_background((240, 320), 11), objs["syn2"], 0.8, (150, 80))
    r = rec.recognize(frame)
    assert r.best == "syn2"
    assert _iou(r.detections[0].bbox, box) > 0.3


def test_parameter_validation(synth):
    _, clouds = synth
    with pytest.raises(VisionError):
        Recognizer(clouds, ratio=0.0)
    with pytest.raises(VisionError):
        Recognizer(clouds, min_inliers=1)
    with pytest.raises(VisionError):
        Recognizer(clouds, index="lsh")
    with pytest.raises(VisionError):
        Recognizer(clouds, method="orb")
    with pytest.raises(CloudError):
        Recognizer([])
    with pytest.raises(CloudError):
        Recognizer([clouds[0], clouds[0]])
    with pytest.raises(VisionError):
        Recognizer(clouds).recognize(np.zeros((0, 0), np.uint8))


def test_generators_deterministic_and_bbox():
    a = cluttered_background((60, 80), 5)
    assert a.shape == (60, 80, 3) and a.dtype == np.uint8
    assert np.array_equal(a, cluttered_background((60, 80), np.random.default_rng(5)))
    assert not np.array_equal(a, cluttered_background((60, 80), 6))
    obj = np.full((40, 40, 3), 20, np.uint8)
    obj[10:30, 5:25] = 200
    frame, box = paste_object(np.zeros((100, 100, 3), np.uint8), obj, 0.5, (10, 20))
    assert np.allclose(box, (12, 25, 22, 35), atol=1)
    assert frame[30, 15].tolist() == [200, 200, 200] and frame[21, 11].tolist() == [0, 0, 0]
    occ, box2 = paste_object(a, obj, 1.0, (10, 10), occlusion=0.5, rng=1)
    assert box2 == (15, 20, 35, 40)
    assert (occ[20:40, 15:35] != 200).all(axis=2).mean() > 0.3
    with pytest.raises(VisionError):
        paste_object(a, obj, 1.0, (500, 500))
    with pytest.raises(VisionError):
        paste_object(a, obj, 1.0, (0, 0), occlusion=1.0)


def test_recognize_images_json(synth, tmp_path):
    objs, clouds = synth
    paths = []
    for k, cloud in enumerate(clouds):
        cloud.save(tmp_path / f"c{k}.cloud")
    f1 = tmp_path / "obj.png"
    frame, _ = paste_object(cluttered_background((240, 320), 21), objs["syn0"], 0.8, (100, 60))
    cv2.imwrite(str(f1), frame)
    f2 = tmp_path / "clutter.png"
    cv2.imwrite(str(f2), cluttered_background((240, 320), 22))
    paths = [f1, f2]
    # min_inliers=6: these "objects" are cut from the clutter generator itself, so pure clutter
    # gives 4-5 pose-consistent inliers for one of them (the default, 4, is for real objects)
    out = recognize_images(paths, [tmp_path / f"c{k}.cloud" for k in range(3)], min_inliers=6)
    out = json.loads(json.dumps(out))
    assert set(out) == {"results"} and len(out["results"]) == 2
    r0, r1 = out["results"]
    assert r0["image"] == str(f1) and r0["best"] == "syn0"
    assert set(r0) == {"image", "best", "detections", "evidence", "candidate"}
    assert r0["evidence"] is None and r0["candidate"] is None  # no templates: no channel, no evidence
    det = r0["detections"][0]
    assert set(det) == {"object", "score", "inliers", "bbox", "log_nfa", "colour_llr", "exemplar_z"}
    assert det["object"] == "syn0" and det["exemplar_z"] is None  # no templates (no plain background)
    assert len(det["bbox"]) == 4 and isinstance(det["inliers"], int)
    assert r1["image"] == str(f2) and r1["best"] is None
    with pytest.raises(VisionError):
        recognize_images([tmp_path / "missing.png"], clouds)
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(VisionError):
        recognize_images([bad], clouds)


def _similarity(scale: float, rot_deg: float, t: tuple[float, float]) -> np.ndarray:
    c, s_ = scale * np.cos(np.radians(rot_deg)), scale * np.sin(np.radians(rot_deg))
    return np.array([[c, -s_, t[0]], [s_, c, t[1]]])


def test_fit_similarity_consistent_uses_scale_and_orientation():
    rng = np.random.default_rng(4)
    m_true = _similarity(0.6, 30.0, (80.0, 40.0))
    src = rng.uniform(0, 128, (12, 2))
    dst = src @ m_true[:, :2].T + m_true[:, 2] + rng.normal(0, 0.5, (12, 2))
    log_s = np.log2(0.6) + rng.normal(0, 0.1, 12)
    d_ang = 30.0 + rng.normal(0, 5.0, 12)
    # outliers: random positions; and "position liars" that sit on the model but disagree
    # in orientation (4) or scale (4): a position-only RANSAC would take them
    o_src = rng.uniform(0, 128, (20, 2))
    o_dst = rng.uniform(0, 320, (20, 2))
    o_dst[:8] = o_src[:8] @ m_true[:, :2].T + m_true[:, 2]
    o_ls = rng.uniform(-2, 1, 20)
    o_ls[:4] = np.log2(0.6)
    o_ls[4:8] = np.log2(0.6) + 1.5
    o_da = rng.uniform(-180, 180, 20)
    o_da[:4] = 30.0 + 120.0
    o_da[4:8] = 30.0
    m, inl = fit_similarity_consistent(
        np.r_[src, o_src], np.r_[dst, o_dst], np.r_[log_s, o_ls], np.r_[d_ang, o_da]
    )
    assert m is not None
    assert inl[:12].all() and not inl[12:20].any()
    assert inl[20:].sum() <= 2  # a random outlier may land on the model by chance
    np.testing.assert_allclose(m[:, :2], m_true[:, :2], atol=0.02)
    np.testing.assert_allclose(m[:, 2], m_true[:, 2], atol=2.0)
    # angles wrap: -350 degrees is 10 degrees, outside a 5 degree tolerance; -360 is 0
    m2, inl2 = fit_similarity_consistent(src, src + 5.0, np.zeros(12), np.full(12, -350.0), angle_tol_deg=5.0)
    assert m2 is None
    m3, inl3 = fit_similarity_consistent(src, src + 5.0, np.zeros(12), np.full(12, -360.0))
    assert m3 is not None and inl3.all()
    # degenerate input
    assert fit_similarity_consistent(src[:1], dst[:1], log_s[:1], d_ang[:1])[0] is None


def test_pose_verification_rejects_what_ransac_accepts(synth):
    objs, clouds = synth
    # exact search, so that the counts below do not depend on FLANN's approximations
    pose = Recognizer(clouds, min_inliers=3, index="brute")
    ransac = Recognizer(clouds, min_inliers=3, index="brute", verification="ransac")
    frame, _ = paste_object(cluttered_background((240, 320), 5), objs["syn0"], 0.8, (120, 70))
    assert pose.recognize(frame).best == "syn0" and ransac.recognize(frame).best == "syn0"
    # frames of pure clutter (the objects are made of the same kind of clutter)
    frames = [cluttered_background((240, 320), 2000 + s) for s in range(8)]
    fp_pose = sum(pose.recognize(f).best is not None for f in frames)
    fp_ransac = sum(ransac.recognize(f).best is not None for f in frames)
    # measured: 8/8 with the position-only RANSAC, 2/8 with the pose check
    assert fp_pose <= 2 and fp_ransac >= 6
    with pytest.raises(VisionError, match="verification"):
        Recognizer(clouds, verification="hough")


def test_recognize_features_matches_recognize(synth):
    objs, clouds = synth
    rec = Recognizer(clouds)
    frame, _ = paste_object(cluttered_background((240, 320), 8), objs["syn2"], 0.9, (40, 30))
    a = rec.recognize(frame)
    b = rec.recognize_features(extract(frame, **rec.feature_params), frame.shape)
    assert a == b and a.best == "syn2"
    with pytest.raises(VisionError):
        rec.recognize_features("not features", frame.shape)  # type: ignore[arg-type]
    with pytest.raises(VisionError):
        rec.recognize_features(extract(frame), (0, 10))


def test_feature_params_reach_the_frame_extraction(synth):
    objs, clouds = synth
    frame, _ = paste_object(cluttered_background((240, 320), 8), objs["syn1"], 0.9, (40, 30))
    frame = apply_motion_blur(frame, 6, 0.4)  # low-contrast extrema
    default = Recognizer(clouds).recognize(frame)
    low = Recognizer(clouds, feature_params={"contrast_threshold": 0.01}).recognize(frame)
    assert low.n_keypoints > default.n_keypoints
    with pytest.raises(VisionError, match="unknown feature parameter"):
        Recognizer(clouds, feature_params={"contrast": 0.02})


def test_paste_keeps_the_objects_dark_parts():
    obj = np.full((60, 60, 3), 25, np.uint8)
    obj[10:50, 10:50] = 200
    obj[20:40, 20:40] = 30  # a dark label, below the background level
    bg = np.full((100, 100, 3), 120, np.uint8)
    sil, _ = paste_object(bg, obj, 1.0, (0, 0))
    thr, _ = paste_object(bg, obj, 1.0, (0, 0), mask="threshold")
    assert sil[30, 30].tolist() == [30, 30, 30]  # the label stays
    assert thr[30, 30].tolist() == [120, 120, 120]  # the earlier mask replaced it by the frame
    assert sil[5, 5].tolist() == [120, 120, 120]  # the photo's background does not come along
    with pytest.raises(VisionError, match="mask"):
        paste_object(bg, obj, 1.0, (0, 0), mask="alpha")


# --------------------------------------------------------------------------- COIL

IN_CLOUD = (7, 9, 13, 39, 45, 60)
NOT_IN_CLOUD = (14, 18, 43, 48, 54, 90)
QUERY_VIEWS = tuple(range(15, 360, 60))  # between the 30°-spaced cloud views
MIN_INLIERS = 3


def _coil(root, obj: int, angle: int) -> np.ndarray:
    img = cv2.imread(str(root / f"obj{obj}__{angle}.png"), cv2.IMREAD_COLOR)
    assert img is not None
    return img


@pytest.fixture(scope="module")
def coil():
    root = shared_dataset("coil")
    clouds = [build_cloud([_coil(root, o, a) for a in range(0, 360, 30)], f"obj{o}") for o in IN_CLOUD]
    return root, Recognizer(clouds, min_inliers=MIN_INLIERS)


def _run(root, rec, scale, blur, occlusion, seed):
    rng = np.random.default_rng(seed)
    correct, ious = 0, []
    n = 0
    for o in IN_CLOUD:
        for a in QUERY_VIEWS:
            bg = cluttered_background((240, 320), rng)
            s = round(128 * scale)
            xy = (int(rng.integers(0, 320 - s)), int(rng.integers(0, 240 - s)))
            frame, box = paste_object(bg, _coil(root, o, a), scale, xy, occlusion=occlusion, rng=rng)
            if blur:
                frame = apply_motion_blur(frame, blur, float(rng.uniform(0, np.pi)))
            r = rec.recognize(frame)
            n += 1
            if r.best == f"obj{o}":
                correct += 1
                ious.append(_iou(r.detections[0].bbox, box))
    return correct / n, ious


def test_coil_clean_photos(coil):
    root, rec = coil
    hits = sum(rec.recognize(_coil(root, o, a)).best == f"obj{o}" for o in IN_CLOUD for a in QUERY_VIEWS)
    assert hits / (len(IN_CLOUD) * len(QUERY_VIEWS)) >= 0.75


@pytest.mark.parametrize(
    ("scale", "blur", "occlusion", "min_acc"),
    [(1.0, 0, 0.0, 0.3), (0.7, 0, 0.0, 0.25), (1.0, 7, 0.0, 0.05), (0.7, 7, 0.0, 0.02), (0.7, 0, 0.3, 0.08)],
)
def test_coil_in_clutter(coil, scale, blur, occlusion, min_acc):
    root, rec = coil
    acc, ious = _run(root, rec, scale, blur, occlusion, seed=1)
    assert acc >= min_acc
    if ious:
        # occlusion hides part of the pasted box, so the detected region covers less of it
        assert np.mean(np.asarray(ious) > 0.3) >= (0.2 if occlusion else 0.5)


def test_coil_false_positives(coil):
    root, rec = coil
    rng = np.random.default_rng(2)
    fp_obj = 0
    for o in NOT_IN_CLOUD:
        for a in QUERY_VIEWS:
            frame, _ = paste_object(cluttered_background((240, 320), rng), _coil(root, o, a), 0.7, (100, 60))
            fp_obj += rec.recognize(frame).best is not None
    fp_clutter = sum(rec.recognize(cluttered_background((240, 320), rng)).best is not None for _ in range(36))
    assert fp_obj / 36 <= 0.45
    assert fp_clutter / 36 <= 0.4


@pytest.fixture(scope="module")
def coil_after():
    """Clouds of this issue's set-up: outline dropped, clutter-survival selection (a cheaper one)."""
    root = shared_dataset("coil")
    clouds = [
        build_cloud(
            [_coil(root, o, a) for a in range(0, 360, 30)],
            f"obj{o}",
            selection="clutter",
            background_level=55,
            clutter_scales=(1.0, 0.6),
            clutter_trials=1,
        )
        for o in IN_CLOUD
    ]
    return root, Recognizer(clouds, min_inliers=MIN_INLIERS)


def test_coil_clutter_selection_and_pose_check_beat_the_baseline(coil_after):
    root, rec = coil_after
    base = Recognizer(
        [build_cloud([_coil(root, o, a) for a in range(0, 360, 30)], f"obj{o}", selection="spread",
                     background_level=None) for o in IN_CLOUD],
        min_inliers=MIN_INLIERS,
        verification="ransac",
        index="flann",  # the set-up before this issue, FLANN then being the default
    )
    rng = np.random.default_rng(1)

    def frame(o: int, a: int) -> tuple:
        f = paste_object(cluttered_background((240, 320), rng), _coil(root, o, a), 1.0,
                         (int(rng.integers(0, 192)), int(rng.integers(0, 112))))[0]
        return extract(f), f.shape

    known = [(o, *frame(o, a)) for o in IN_CLOUD for a in QUERY_VIEWS]
    unknown = [frame(o, a) for o in NOT_IN_CLOUD for a in QUERY_VIEWS[::2]]
    acc = {k: np.mean([r.recognize_features(f, sh).best == f"obj{o}" for o, f, sh in known])
           for k, r in (("after", rec), ("base", base))}
    fp = {k: np.mean([r.recognize_features(f, sh).best is not None for f, sh in unknown])
          for k, r in (("after", rec), ("base", base))}
    # measured (6 known objects x 6 views; 6 unknown x 3): top-1 0.81 vs 0.67, false 0.00 vs 0.33
    # with FLANN for both; with the exact search for "after": 0.83 (the baseline with it: 0.75)
    assert acc["after"] >= 0.65 and acc["after"] >= acc["base"] + 0.1, acc
    assert fp["after"] <= 0.2 and fp["after"] < fp["base"], fp


def test_recognizer_adopts_the_clouds_build_record(synth):
    objs, clouds = synth
    rec = Recognizer(clouds)
    assert rec.feature_params == clouds[0].build["frame_features"] and rec.min_inliers == clouds[0].build["min_inliers"]
    assert rec.method == clouds[0].method
    bare = [type(c)(name=c.name, size_m=c.size_m, descriptors=c.descriptors, view_index=c.view_index,
                    distance_tag=c.distance_tag, distances=c.distances, n_views=c.n_views, keypoints=c.keypoints)
            for c in clouds]
    old = Recognizer(bare)  # clouds of unknown origin: the extractor's defaults
    assert old.feature_params == {} and old.min_inliers == 4
    assert Recognizer(clouds, min_inliers=6, feature_params={}).feature_params == {}


def test_roi_and_upsample_map_back_to_the_frame(synth):
    objs, clouds = synth
    rec = Recognizer(clouds)
    frame, bbox = paste_object(cluttered_background((240, 320), 31), objs["syn1"], 0.45, (150, 90))
    whole = rec.recognize(frame)
    roi = (bbox[0] - 20, bbox[1] - 20, bbox[2] + 20, bbox[3] + 20)
    r = rec.recognize(frame, roi=roi, upsample=2.0)
    assert r.best == "syn1" and r.detections[0].inliers >= (whole.detections[0].inliers if whole.detections else 0)
    d = r.detections[0]
    cx, cy = d.centroid
    assert bbox[0] - 5 <= cx <= bbox[2] + 5 and bbox[1] - 5 <= cy <= bbox[3] + 5  # frame pixels, not the crop's
    assert rec.recognize(frame, roi=roi, expected_size_px=40).best == "syn1"
    for bad in ({"upsample": 0.5}, {"upsample": 9.0}, {"roi": (10, 10, 5, 20)}, {"roi": (400, 300, 500, 400)},
                {"expected_size_px": -1}):
        with pytest.raises(VisionError):
            rec.recognize(frame, **bad)


# --------------------------------------------------------------------------- significance (NFA)


def test_log_nfa_orders_fits_by_significance():
    from wsrn.vision._recognition import log_nfa

    small, large = (240, 320), (778, 1032)
    # two points fit any hypothesis: the NFA is then just the number of tests
    assert log_nfa(2, 5, 1.0, small, 120) == pytest.approx(np.log10(120 * 10))
    assert log_nfa(1, 5, 1.0, small, 120) == float("inf")
    # each further inlier is much less likely by chance ...
    v = [log_nfa(k, 8, 0.5, small, 120) for k in (2, 3, 4, 5)]
    assert all(b < a - 2 for a, b in zip(v, v[1:]))
    # ... 3 inliers among few correspondences in a small frame are significant (NFA < 1), not
    # among many, and a coarser fit (larger tolerance) is less significant
    assert log_nfa(3, 5, 0.5, small, 120) < 0.0 < log_nfa(3, 40, 0.5, small, 120)
    assert log_nfa(3, 8, 2.0, small, 120) > log_nfa(3, 8, 0.5, small, 120)
    assert log_nfa(3, 8, 1.0, large, 120) < log_nfa(3, 8, 1.0, small, 120)
    # the direct binomial sum for 3 of 6 (4 trials, at least 1 agreeing)
    p = (np.pi * 6.0**2 / (240 * 320)) * (1.2 / np.log2(4.0 / 0.15)) * (60 / 360)
    assert log_nfa(3, 6, 1.0, small, 10) == pytest.approx(np.log10(10 * 15 * (1 - (1 - p) ** 4)), rel=1e-6)


def test_cloud_records_three_inliers_with_significance_and_recognizer_adopts_them(synth):
    objs, clouds = synth
    assert clouds[0].build["min_inliers"] == 3 and clouds[0].build["max_log_nfa"] == -1.0
    rec = Recognizer(clouds)
    assert rec.min_inliers == 3 and rec.max_log_nfa == -1.0
    # a caller's own inlier count is the whole decision unless they also ask for significance
    assert Recognizer(clouds, min_inliers=4).max_log_nfa is None
    assert Recognizer(clouds, min_inliers=4, max_log_nfa=-3).max_log_nfa == -3.0
    assert Recognizer(clouds, max_log_nfa=None).max_log_nfa is None
    for bad in ("strict", float("nan"), [1]):
        with pytest.raises(VisionError):
            Recognizer(clouds, max_log_nfa=bad)
    frame, _ = paste_object(cluttered_background((240, 320), 5), objs["syn2"], 0.8, (120, 70))
    f = extract(frame, **rec.feature_params)
    d = rec.recognize_features(f, frame.shape).detections[0]
    assert d.object == "syn2" and d.log_nfa is not None and d.log_nfa < -5
    # the significance filter removes what the count alone lets through, and only that
    loose = Recognizer(clouds, min_inliers=2, max_log_nfa=None).recognize_features(f, frame.shape).detections
    strict = Recognizer(clouds, min_inliers=2, max_log_nfa=0.0).recognize_features(f, frame.shape).detections
    assert [x for x in loose if x.log_nfa <= 0.0] == strict
    assert all(x.log_nfa > 0.0 for x in loose if x.inliers == 2)
    # RANSAC verification has no NFA: never filtered by it
    assert all(x.log_nfa is None for x in Recognizer(clouds, verification="ransac").recognize(frame).detections)


# --------------------------------------------------------------------------- exact search


def _descriptor_clouds(rng, n_obj: int, n_views: int, per_view: int) -> tuple[list, np.ndarray]:
    """Clouds whose views hold noisy copies of each object's points, and their stacked rows."""
    clouds = []
    for o in range(n_obj):
        base = rng.integers(0, 120, size=(per_view, 128))
        desc = np.concatenate([np.clip(base + rng.integers(-12, 13, size=base.shape), 0, 255) for _ in range(n_views)])
        n = desc.shape[0]
        kp = np.column_stack([rng.uniform(0, 128, (n, 2)), rng.uniform(2, 20, n), rng.uniform(0, 360, n)])
        clouds.append(DescriptorCloud(name=f"o{o}", size_m=(0.1, 0.1, 0.1), descriptors=desc.astype(np.uint8),
                                      view_index=np.repeat(np.arange(n_views), per_view), distance_tag=np.zeros(n),
                                      n_views=n_views, keypoints=kp.astype(np.float32)))
    return clouds, np.concatenate([c.descriptors for c in clouds])


def _frame_descriptors(rng, rows: np.ndarray, n_copies: int, n_random: int) -> np.ndarray:
    """Noisy copies of cloud rows (some exact), then unrelated descriptors."""
    pick = rows[rng.integers(0, rows.shape[0], n_copies)].astype(np.int64)
    noise = rng.integers(-20, 21, size=pick.shape) * (rng.random((n_copies, 1)) < 0.8)
    return np.concatenate([np.clip(pick + noise, 0, 255), rng.integers(0, 120, size=(n_random, 128))]).astype(np.uint8)


@pytest.mark.parametrize(("n_obj", "n_views", "per_view"), [(4, 3, 40), (1, 4, 30), (3, 2, 3), (2, 1, 2)])
def test_exact_index_matches_the_exact_knn_reference(n_obj, n_views, per_view, monkeypatch):
    """``index="exact"`` gives the votes, (frame, cloud) pairs, their order and distances of the
    exact k-NN search (OpenCV brute force, ``index="brute"``), with one or several blocks."""
    import wsrn.vision._recognition as recognition

    rng = np.random.default_rng(100 + n_obj * 10 + per_view)
    clouds, rows = _descriptor_clouds(rng, n_obj, n_views, per_view)
    exact, ref = Recognizer(clouds, index="exact"), Recognizer(clouds, index="brute")
    for _ in range(4):
        q = _frame_descriptors(rng, rows, 150, 100)
        want = ref._correspondences(q)
        for block in (recognition._EXACT_BLOCK, rows.shape[0] * 7):  # one block; blocks of 7 frame rows
            monkeypatch.setattr(recognition, "_EXACT_BLOCK", block)
            got = exact._correspondences(q)
            assert np.array_equal(got[0], want[0])
            assert np.array_equal(got[1], want[1]) and np.array_equal(got[2], want[2])
            assert np.allclose(got[3], want[3], atol=1e-3)
        assert want[0].sum() > 0 or n_obj * n_views * per_view < 8  # the test exercises votes
    empty = exact._correspondences(np.zeros((0, 128), np.uint8))
    assert empty[0].sum() == 0 and empty[1].size == 0


def test_exact_index_decides_as_the_exact_reference(synth):
    objs, clouds = synth
    exact, ref = Recognizer(clouds, index="exact"), Recognizer(clouds, index="brute")
    for k, im in enumerate(objs.values()):
        frame, _ = paste_object(cluttered_background((240, 320), 40 + k), im, 0.6, (60 + 30 * k, 50))
        for f in (frame, apply_motion_blur(frame, 9, 0.5), cluttered_background((240, 320), 60 + k)):
            a, b = exact.recognize(f), ref.recognize(f)
            assert a == b


def test_distinct_positions_is_unique_rows_of_the_rounded_points():
    from wsrn.vision._recognition import _distinct_positions

    rng = np.random.default_rng(3)
    for t in range(200):
        n = int(rng.integers(0, 50))
        xy = np.round(rng.uniform(-1, 400, (n, 2)), int(rng.integers(0, 3)))
        if n:  # repeated keypoints, some a rounding step apart
            xy[rng.integers(0, n, n // 3)] = xy[rng.integers(0, n, n // 3)] + rng.uniform(-0.06, 0.06, (n // 3, 2))
        _, first = np.unique(np.round(xy, 1), axis=0, return_index=True)
        assert np.array_equal(_distinct_positions(xy), np.sort(first)), t


# --------------------------------------------------------------------------- the exemplar channel


def _plain_object(kind: int) -> np.ndarray:
    from tests.vision.test_exemplar import _object

    return _object(kind)


# the fixture exemplar_clouds (two clouds with templates) is in tests/vision/conftest.py


def test_exemplar_channel_detects_with_a_box_and_can_be_turned_off(exemplar_clouds):
    from dataclasses import replace as _replace

    clouds = exemplar_clouds
    assert all(c.exemplars is not None for c in clouds)
    rec = Recognizer(clouds)
    assert rec.exemplar and rec.exemplar_threshold == pytest.approx(clouds[0].build["exemplar"]["threshold"])
    size, xy = 96, (170, 90)
    frame, box = paste_object(cluttered_background((240, 320), 31), _plain_object(0), size / 128, xy)
    frame = apply_motion_blur(frame, 6.0, 0.4)  # blurred: keypoints alone rarely fit
    r = rec.recognize(frame)
    assert r.best == "obj0" and len(r.detections) == 1
    d = r.detections[0]
    assert d.exemplar_z is not None and d.exemplar_z > 3 and d.score >= rec.exemplar_threshold
    assert _iou(d.bbox, box) > 0.3
    j = d.as_json()
    assert j["object"] == "obj0" and j["exemplar_z"] == pytest.approx(d.exemplar_z, abs=1e-3) and len(j["bbox"]) == 4
    # plain clutter: nothing
    assert rec.recognize(cluttered_background((240, 320), 32)).best is None
    # exemplar=False is the recognizer of the same clouds without their templates
    off = Recognizer(clouds, exemplar=False)
    bare = Recognizer([DescriptorCloud(**{**{f: getattr(c, f) for f in ("name", "size_m", "descriptors",
                                                                          "view_index", "distance_tag", "distances",
                                                                          "n_views", "keypoints", "method", "build")},
                                          "exemplars": None}) for c in clouds])
    assert not off.exemplar and not bare.exemplar
    for f in (frame, cluttered_background((240, 320), 33)):
        assert off.recognize(f) == bare.recognize(f)
    # one cloud: the keypoint decision (the log-odds need other known objects)
    assert not Recognizer(clouds[:1]).exemplar
    with pytest.raises(VisionError, match="exemplar must be True or False"):
        Recognizer(clouds, exemplar="no")
    with pytest.raises(VisionError, match="exemplar_threshold"):
        Recognizer(clouds, exemplar_threshold=float("nan"))
    del _replace


def test_result_json_states_the_candidate_and_how_near_it_came(exemplar_clouds):
    """Named or not, the JSON says which object the evidence favours and its log-odds."""
    from wsrn.vision._exemplar import posterior_margin

    rec = Recognizer(exemplar_clouds)
    frame, _ = paste_object(cluttered_background((240, 320), 31), _plain_object(0), 96 / 128, (170, 90))
    r = rec.recognize(frame)
    j = rec.result_json(r)
    assert j["best"] == "obj0" and j["detections"] == [d.as_json() for d in r.detections]
    assert set(j["evidence"]) == {"obj0", "obj1"} and j["evidence"]["obj0"] > j["evidence"]["obj1"]
    o, margin = posterior_margin(np.asarray(r.evidence))
    assert j["candidate"] == {"object": "obj0", "log_odds": pytest.approx(margin, abs=1e-3),
                              "threshold": rec.exemplar_threshold}
    assert j["candidate"]["log_odds"] == pytest.approx(r.detections[0].score, abs=1e-3)  # the decision's own
    # a threshold no frame reaches: nothing named, the candidate still stated, below it
    strict = Recognizer(exemplar_clouds, exemplar_threshold=1e6)
    near = strict.result_json(strict.recognize(frame))
    assert near["best"] is None and near["detections"] == []
    assert near["candidate"]["object"] == "obj0" and near["candidate"]["log_odds"] < near["candidate"]["threshold"]
    # one object scored: its log-odds against no other is not a number
    one = rec.result_json(Recognition(best=None, evidence=(2.0, float("-inf"))))
    assert one["candidate"] == {"object": "obj0", "log_odds": None, "threshold": rec.exemplar_threshold}
    assert one["evidence"] == {"obj0": 2.0, "obj1": None}
    assert rec.result_json(Recognition(best=None, evidence=(float("-inf"),) * 2))["candidate"] is None
    json.dumps(j), json.dumps(near), json.dumps(one)  # plain JSON


def test_exemplar_channel_follows_roi_and_expected_size(exemplar_clouds):
    rec = Recognizer(exemplar_clouds)
    size, xy = 80, (40, 30)
    frame, box = paste_object(cluttered_background((480, 640), 41), _plain_object(1), size / 128, xy)
    r = rec.recognize(frame, roi=(0, 0, 200, 180), expected_size_px=size)
    assert r.best == "obj1"
    assert _iou(r.detections[0].bbox, box) > 0.3
