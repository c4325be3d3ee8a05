"""The object's colour beside its descriptors: bins, the model's record, the box likelihood
ratio and the recognizer's colour decision."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wsrn.vision import Recognizer, build_cloud
from wsrn.vision._cloud import CloudError, DescriptorCloud
from wsrn.vision._colour import (
    EPS,
    MIN_LLR,
    N_BINS,
    VALUE_BINS,
    FrameColour,
    colour_bins,
    colour_model,
    model_from_record,
    model_to_record,
)
from wsrn.vision._features import VisionError
from wsrn.vision._synthetic import cluttered_background


def _bgr(h: int, s: int, v: int, shape=(8, 8)) -> np.ndarray:
    hsv = np.zeros((*shape, 3), np.uint8)
    hsv[...] = (h, s, v)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def test_bins_separate_hues_and_put_greys_by_brightness():
    red, green, blue = (colour_bins(_bgr(h, 255, 255)) for h in (0, 60, 120))
    assert len({int(red[0, 0]), int(green[0, 0]), int(blue[0, 0])}) == 3
    assert all(int(b[0, 0]) >= VALUE_BINS for b in (red, green, blue))  # chromatic bins
    black, grey, white = (colour_bins(np.full((4, 4, 3), v, np.uint8)) for v in (0, 128, 255))
    assert [int(black[0, 0]), int(grey[0, 0]), int(white[0, 0])] == [0, VALUE_BINS // 2, VALUE_BINS - 1]
    assert colour_bins(cluttered_background((40, 50), 3)).max() < N_BINS
    with pytest.raises(VisionError, match="BGR"):
        colour_bins(np.zeros((4, 4), np.uint8))


def test_bins_are_the_hue_saturation_value_formula():
    """The looked-up bins equal the formula on every (hue, saturation, value) OpenCV produces."""
    from wsrn.vision._colour import HUE_BINS, MIN_SATURATION, MIN_VALUE, SAT_BINS

    img = np.random.default_rng(5).integers(0, 256, (200, 300, 3), dtype=np.uint8)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(np.int64)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    chrom = (s >= MIN_SATURATION) & (v >= MIN_VALUE)
    want = np.where(chrom, VALUE_BINS + (h * HUE_BINS // 180) * SAT_BINS
                    + np.minimum((s - MIN_SATURATION) * SAT_BINS // (256 - MIN_SATURATION), SAT_BINS - 1),
                    np.minimum(v * VALUE_BINS // 256, VALUE_BINS - 1))
    got = colour_bins(img)
    assert got.dtype == np.int64 and np.array_equal(got, want)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=N_BINS, max_size=N_BINS).filter(lambda v: sum(v) > 1e-3))
def test_record_round_trip(values):
    p = np.asarray(values) / np.sum(values)
    q = model_from_record(model_to_record(p))
    assert q.shape == (N_BINS,) and abs(q.sum() - 1) < 1e-9
    assert np.all((q > 0) == (p > 0))  # a colour present stays present
    # one byte a bin on sqrt(p): within half a step of sqrt(p), so close in total variation
    r = np.maximum(np.round(255 * np.sqrt(p)), (p > 0).astype(float))
    assert np.allclose(q, r**2 / np.sum(r**2))
    assert 0.5 * np.abs(q - p).sum() <= np.sqrt(N_BINS) / 255 + 1e-9


@pytest.mark.parametrize("bad", [{"model": "rgb8", "q": ""}, {"model": "hsv72"}, {"model": "hsv72", "q": "!!"},
                                 {"model": "hsv72", "q": "AAAA"}, {"model": "hsv72", "q": model_to_record(
                                     np.full(N_BINS, 1 / N_BINS))["q"][:-4]}, [1, 2],
                                 {"model": "hsv72", "q": "A" * 96}])
def test_malformed_colour_record_is_a_cloud_error(bad):
    with pytest.raises(CloudError, match="colour model"):
        DescriptorCloud(name="x", size_m=(0.1, 0.1, 0.1), descriptors=np.zeros((1, 128), np.uint8),
                        view_index=np.zeros(1), distance_tag=np.zeros(1), build={"colour": bad})


def test_llr_against_a_direct_computation():
    frame = np.concatenate([_bgr(0, 255, 200, (40, 30)), _bgr(120, 255, 200, (40, 50))], axis=1)
    frame[::7, ::5] = (255, 255, 255)
    red = colour_model([_bgr(0, 255, 200, (10, 10))], [np.ones((10, 10), bool)])
    fc = FrameColour(frame)
    b = colour_bins(frame)
    f = np.bincount(b.ravel(), minlength=N_BINS) / b.size
    ratio = np.log((red + EPS) / (f + EPS))
    for box in ((0, 0, 30, 40), (30, 0, 80, 40), (10.4, 3.2, 55.7, 38.9)):
        x0, y0, x1, y1 = int(np.floor(box[0])), int(np.floor(box[1])), int(np.ceil(box[2])), int(np.ceil(box[3]))
        assert fc.llr(0, red, box) == pytest.approx(ratio[b[y0:y1, x0:x1]].mean(), rel=1e-9)
    assert fc.llr(0, red, (0, 0, 30, 40)) > 0 > fc.llr(0, red, (30, 0, 80, 40))
    assert fc.llr(0, red, (78, 0, 200, 40)) is None  # clipped to under 4 px
    assert colour_model([np.zeros((4, 4), np.uint8)], [np.ones((4, 4), bool)]) is None  # grey photos


def test_intersection_counts_the_model_in_the_middle_of_the_box():
    """Swain and Ballard's intersection of the box middle's histogram with the model, against
    a direct count; the box's rim does not dilute it (the mean LLR's weakness)."""
    from wsrn.vision._colour import INNER_FRACTION

    frame = np.zeros((60, 100, 3), np.uint8)
    frame[...] = _bgr(120, 255, 200, (60, 100))  # blue surroundings
    frame[20:40, 40:60] = _bgr(0, 255, 200, (20, 20))  # a red object, 20 x 20
    frame[30:40, 40:50] = _bgr(60, 255, 200, (10, 10))  # its green quarter
    model = colour_model([frame[20:40, 40:60]], [np.ones((20, 20), bool)])  # 3/4 red, 1/4 green
    fc = FrameColour(frame)
    assert fc.intersection(model, (40, 20, 60, 40), inner=1.0) == pytest.approx(1.0)
    # a box twice the object's side: with its middle (the object) all of the model is there ...
    assert fc.intersection(model, (30, 10, 70, 50), inner=0.5) == pytest.approx(1.0)
    # ... with the whole box a quarter of it, blue being no part of the model
    assert fc.intersection(model, (30, 10, 70, 50), inner=1.0) == pytest.approx(0.25)
    # against a direct count of an off-centre box with fractional corners (the default middle)
    box = (33.3, 12.8, 61.9, 44.1)
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    hw, hh = (box[2] - box[0]) * INNER_FRACTION / 2, (box[3] - box[1]) * INNER_FRACTION / 2
    b = colour_bins(frame)[int(np.floor(cy - hh)):int(np.ceil(cy + hh)), int(np.floor(cx - hw)):int(np.ceil(cx + hw))]
    h = np.bincount(b.ravel(), minlength=N_BINS) / b.size
    assert fc.intersection(model, box) == pytest.approx(np.minimum(h, model).sum(), rel=1e-12)
    # the object's colours elsewhere in the frame do not count; no region, no value
    assert fc.intersection(model, (0, 0, 30, 60)) == pytest.approx(0.0)
    assert fc.intersection(model, (98, 0, 140, 60)) is None


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.2, 1.0), st.tuples(st.floats(0, 60), st.floats(0, 40),
                                                           st.floats(8, 60), st.floats(8, 40)))
def test_intersection_is_a_share_of_the_model(seed, inner, box):
    """In [0, 1]; 1 for the model of the region's own pixels; the model's mass in the region
    can only shrink when another colour is mixed into the model."""
    rng = np.random.default_rng(seed)
    frame = cluttered_background((50, 70), int(rng.integers(0, 1000)))
    fc = FrameColour(frame)
    x0, y0, w, h = box
    b = (x0, y0, x0 + w, y0 + h)
    model = colour_model([frame], [np.ones(frame.shape[:2], bool)])
    c = fc.intersection(model, b, inner)
    if c is None:
        return
    assert -1e-12 <= c <= 1 + 1e-12
    cx, cy, hw, hh = x0 + w / 2, y0 + h / 2, w * inner / 2, h * inner / 2
    xa, xb = int(np.clip(np.floor(cx - hw), 0, 70)), int(np.clip(np.ceil(cx + hw), 0, 70))
    ya, yb = int(np.clip(np.floor(cy - hh), 0, 50)), int(np.clip(np.ceil(cy + hh), 0, 50))
    own = colour_model([frame[ya:yb, xa:xb]], [np.ones((yb - ya, xb - xa), bool)])
    assert fc.intersection(own, b, inner) == pytest.approx(1.0)
    other = np.zeros(N_BINS)
    other[int(np.argmin(own))] = 1.0  # the colour the region holds least of (often none)
    mixed = 0.5 * own + 0.5 * other
    assert fc.intersection(mixed, b, inner) <= fc.intersection(own, b, inner) + 1e-12


def _plain_object(seed: int) -> np.ndarray:
    """A textured object on a black background (a COIL-style photo)."""
    img = np.zeros((128, 128, 3), np.uint8)
    img[24:104, 24:104] = np.maximum(cluttered_background((80, 80), seed), 70)
    return img


def test_build_records_the_colour_of_the_object_only():
    views = [_plain_object(5)]
    cloud = build_cloud(views, "o", virtual_blur_px=0.0, selection="spread")
    m = cloud.colour
    assert m is not None and m.shape == (N_BINS,)
    expected = colour_model(views, [np.any(views[0] > 55, axis=2)])
    assert np.abs(m - expected).max() < 0.01  # the black background is not in it
    assert m[0] < 0.01
    back = DescriptorCloud.from_bytes(cloud.to_bytes())
    assert np.array_equal(back.colour, m)
    assert build_cloud(views, "o", virtual_blur_px=0.0, selection="spread", colour=False).colour is None
    grey = [cv2.cvtColor(views[0], cv2.COLOR_BGR2GRAY)]
    assert build_cloud(grey, "o", virtual_blur_px=0.0, selection="spread").colour is None
    textured = [np.maximum(cluttered_background((128, 128), 5), 70)]  # no plain background: no mask
    assert build_cloud(textured, "o", virtual_blur_px=0.0).colour is None


@pytest.fixture(scope="module")
def two_clouds():
    objs = [_plain_object(11), _plain_object(12)]
    objs[1][24:104, 24:104, 0] = 250  # a bluer object
    # the keypoint decision's colour rule (step 4): clouds without exemplar templates
    return objs, [build_cloud([im], f"o{i}", virtual_blur_px=0.0, selection="spread", exemplar=False)
                  for i, im in enumerate(objs)]


def _fake_evidence(rec, obj: int, box_px: float, n_inliers: int):
    """One plain fit of ``obj``: ``n_inliers`` frame rows, the view's extent mapped to a box at
    ``box_px`` (identity scale), not significant."""
    ext = rec._extent[(obj, 0)]
    m = np.array([[1.0, 0.0, box_px - ext[0, 0]], [0.0, 1.0, box_px - ext[0, 1]]])

    def evidence(feats, shape, image=None, image_map=(1.0, 0.0, 0.0)):
        xy = feats.keypoints[:, :2]
        lo, hi = ext @ m[:, :2].T + m[:, 2]
        inside = np.flatnonzero(((xy >= lo) & (xy <= hi)).all(1))[:n_inliers]  # frame rows in the fit's box
        assert inside.size == n_inliers
        return [{"object": obj, "inliers": inside, "m": m, "view": 0, "log_nfa": 2.0,
                 "votes": n_inliers, "guided": None}]

    return evidence


def test_a_two_inlier_fit_is_detected_where_the_colours_agree(two_clouds):
    objs, clouds = two_clouds
    from wsrn.vision._features import extract

    frame = cv2.cvtColor(cv2.cvtColor(cluttered_background((240, 320), 4), cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    frame[40:120, 40:120] = objs[0][24:104, 24:104]  # the only colourful patch
    feats = extract(frame, "sift")
    for colour, where, n, expected in ((True, 40.0, 2, "o0"), (True, 180.0, 2, None), (False, 40.0, 2, None),
                                       (True, 40.0, 1, None)):
        rec = Recognizer(clouds, colour=colour)
        rec._evidence = _fake_evidence(rec, 0, where, n)
        r = rec.recognize_features(feats, frame.shape, image=frame)
        assert r.best == expected, (colour, where, n)
        if expected:
            d = r.detections[0]
            assert d.inliers == 2 and d.colour_llr > 0
    rec = Recognizer(clouds)
    rec._evidence = _fake_evidence(rec, 0, 40.0, 2)
    assert rec.recognize_features(feats, frame.shape).best is None  # no image: no colour
    assert rec.recognize_features(feats, frame.shape, image=cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)).best is None
    with pytest.raises(VisionError, match="colour"):
        Recognizer(clouds, colour="yes")


def test_colour_detects_a_real_two_inlier_fit_the_plain_decision_misses(two_clouds):
    objs, clouds = two_clouds
    frame = cv2.cvtColor(cv2.cvtColor(cluttered_background((240, 320), 9), cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    frame[60:188, 100:228] = np.where(objs[0] > 0, objs[0], frame[60:188, 100:228])
    r = Recognizer(clouds).recognize(frame)
    assert r.best == "o0"
    d = r.detections[0]
    assert d.inliers == 2 and d.colour_llr > MIN_LLR
    assert Recognizer(clouds, colour=False).recognize(frame).best is None  # 2 inliers: not significant


def test_detections_are_ranked_by_their_colour(two_clouds):
    objs, clouds = two_clouds
    from wsrn.vision._features import extract

    frame = cv2.cvtColor(cv2.cvtColor(cluttered_background((240, 320), 4), cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    frame[40:120, 40:120] = objs[0][24:104, 24:104]
    feats = extract(frame, "sift")
    for colour, expected in ((True, "o0"), (False, "o1")):
        rec = Recognizer(clouds, colour=colour)
        true_fit = _fake_evidence(rec, 0, 40.0, 2)(feats, frame.shape)[0]
        wrong_fit = {**_fake_evidence(rec, 1, 180.0, 3)(feats, frame.shape)[0], "log_nfa": -3.0}  # significant
        rec._evidence = lambda *a, fits=(true_fit, wrong_fit), **k: list(fits)
        r = rec.recognize_features(feats, frame.shape, image=frame)
        # with the colour: the 2-inlier fit in the object's colours outranks a significant 3-inlier
        # fit on grey clutter; without it only the significant fit is detected
        assert r.best == expected and [d.object for d in r.detections] == (["o0", "o1"] if colour else ["o1"])
