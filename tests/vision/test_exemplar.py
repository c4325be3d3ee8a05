"""Exemplar whitened-HOG detection (the prototype of wsrn.vision._exemplar): features,
background statistics, LDA templates, and detection of a view pasted into synthetic clutter."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from wsrn.vision import _exemplar as ex
from wsrn.vision import apply_motion_blur
from wsrn.vision._features import VisionError
from wsrn.vision._synthetic import cluttered_background, paste_object


def _object(kind: int) -> np.ndarray:
    """A COIL-style 128 × 128 photo (object on black): 0 a striped star, 1 a ringed disc,
    2 a checkered triangle (the absent object)."""
    img = np.zeros((128, 128, 3), np.uint8)
    if kind == 0:
        ang = np.linspace(0, 2 * np.pi, 11)[:-1]
        rad = np.where(np.arange(10) % 2 == 0, 56, 24)
        pts = np.stack([64 + rad * np.cos(ang), 64 + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(img, [pts], (40, 180, 230))
        for y in range(20, 110, 12):
            cv2.line(img, (10, y), (118, y + 20), (200, 60, 60), 3)
        img[~cv2.fillPoly(np.zeros((128, 128), np.uint8), [pts], 1).astype(bool)] = 0
    elif kind == 1:
        cv2.circle(img, (64, 64), 54, (90, 200, 90), -1)
        for r in (44, 30, 16):
            cv2.circle(img, (64, 64), r, (230, 230, 230), 3)
    else:
        tri = np.array([[64, 8], [120, 118], [8, 118]], np.int32)
        m = cv2.fillPoly(np.zeros((128, 128), np.uint8), [tri], 1).astype(bool)
        yy, xx = np.mgrid[:128, :128]
        img[m & (((yy // 16) + (xx // 16)) % 2 == 0)] = (60, 60, 220)
        img[m & (((yy // 16) + (xx // 16)) % 2 == 1)] = (220, 220, 120)
    return img


@pytest.fixture(scope="module")
def stats() -> ex.BackgroundStats:
    return ex.background_statistics([cluttered_background((160, 200), 900 + i) for i in range(8)])


@pytest.fixture(scope="module")
def bank(stats) -> ex.ExemplarBank:
    bgs = [cluttered_background((80, 80), 700 + i) for i in range(6)]
    xs = [ex.exemplar_mean(_object(0), bgs, rng=1), ex.exemplar_mean(_object(1), bgs, rng=1)]
    return ex.ExemplarBank.from_exemplars(xs, [0, 1], [0, 0], stats)


def test_hog_shape_and_contrast_invariance():
    img = cluttered_background((96, 128), 3)
    f = ex.hog(img)
    assert f.shape == (12, 16, ex.N_FEATURES) and f.dtype == np.float32
    assert np.all(f >= 0) and np.all(np.isfinite(f))
    g = ex.hog(np.clip(img.astype(np.float32) * 0.5, 0, 255))  # half the contrast
    assert np.allclose(f, g, atol=0.02)
    assert np.allclose(ex.hog(np.full((64, 64), 77, np.uint8)), 0.0)
    with pytest.raises(VisionError):
        ex.hog(np.zeros((16, 64), np.uint8))


def test_background_statistics_are_a_symmetric_covariance(stats):
    r = stats.radius
    assert stats.gamma.shape == (2 * r - 1, 2 * r - 1, ex.N_FEATURES, ex.N_FEATURES)
    assert np.allclose(stats.gamma[r - 1 + 2, r - 1 - 3], stats.gamma[r - 1 - 2, r - 1 + 3].T)
    s = ex.window_covariance(stats, 4)
    assert s.shape == (16 * ex.N_FEATURES,) * 2 and np.allclose(s, s.T)
    ev = np.linalg.eigvalsh(s)  # the stationary estimate is PSD up to edge effects; λ covers those
    assert ev.min() > -1e-3 * ev.max() and ev.min() + ex.LAMBDA > 0


def test_lda_template_is_a_background_z_score(stats):
    x = ex.exemplar_mean(_object(0), [cluttered_background((80, 80), 5)], rng=0)
    w, b = ex.lda_template(x, stats)
    sigma = ex.window_covariance(stats, ex.TEMPLATE_CELLS)
    assert w @ sigma @ w == pytest.approx(1.0, rel=1e-3)  # unit variance on background
    assert float(w @ np.tile(stats.mu, ex.TEMPLATE_CELLS**2) + b) == pytest.approx(0.0, abs=1e-4)


def test_quantise_round_trip():
    x = np.random.default_rng(0).uniform(0, 0.4, (8, 8, ex.N_FEATURES)).astype(np.float32)
    q, s = ex.quantise(x)
    assert q.dtype == np.uint8 and q.nbytes == 8 * 8 * ex.N_FEATURES
    assert np.abs(ex.dequantise(q, s) - x).max() <= s / 2 + 1e-7


def test_pyramid_scales_cover_the_sizes():
    sc = ex.pyramid_scales((64, 128))
    assert sc[0] == pytest.approx(1.0) and sc[-1] == pytest.approx(0.5) and len(sc) == 5


@pytest.mark.parametrize("blur", [None, 7.0])
def test_template_finds_its_view_in_clutter_and_not_an_absent_object(bank, blur):
    rng = np.random.default_rng(11)
    scales = ex.pyramid_scales((64, 128))
    size, xy = 96, (150, 70)
    frame, _ = paste_object(cluttered_background((240, 320), 12), _object(0), size / 128, xy)
    absent, _ = paste_object(cluttered_background((240, 320), 13), _object(2), size / 128, xy)
    if blur is not None:
        frame = apply_motion_blur(frame, blur, float(rng.uniform(0, np.pi)))
    d = ex.detect_templates(frame, bank, scales)
    score, box = d["score"], d["box"]
    assert int(np.argmax(score)) == 0
    # at the right place; the scale only to within a pyramid step or two (a striped
    # template also fits its own stripes at a neighbouring scale)
    cx, cy = (box[0, 0] + box[0, 2]) / 2, (box[0, 1] + box[0, 3]) / 2
    assert np.hypot(cx - (xy[0] + size / 2), cy - (xy[1] + size / 2)) < size / 4
    assert 1 / 1.6 < (box[0, 2] - box[0, 0]) / size < 1.6
    # an object the bank does not hold and plain clutter score well below the true view
    other = ex.detect_templates(absent, bank, scales)["score"][0]
    clutter = ex.detect_templates(cluttered_background((240, 320), 14), bank, scales)["score"][0]
    assert score[0] > other + 2.0 and score[0] > clutter + 2.0


def test_detect_scores_windows_with_the_given_maps(bank):
    """``maps=`` replaces the window score; the default is :func:`score_maps`."""
    frame, _ = paste_object(cluttered_background((240, 320), 12), _object(0), 96 / 128, (150, 70))
    scales = ex.pyramid_scales((64, 128))
    best, box, tmpl = ex.detect(frame, bank, scales)
    same = ex.detect(frame, bank, scales, maps=ex.score_maps)
    assert all(np.array_equal(a, b) for a, b in zip((best, box, tmpl), same))
    # a score that prefers the second template everywhere: object 1 wins, at the same level's windows
    flipped = ex.detect(frame, bank, scales, maps=lambda f, b: ex.score_maps(f, b)[..., ::-1].copy())
    assert flipped[0][1] == pytest.approx(best[0]) and flipped[0][0] == pytest.approx(best[1])


@pytest.mark.parametrize(("shape", "seed", "blur"), [((96, 128), 1, None), ((83, 61), 2, 9.0), ((240, 320), 3, None),
                                                     ((61, 200), 4, 4.0)])
def test_fast_hog_equals_the_reference(shape, seed, blur):
    img = cluttered_background(shape, seed)
    if blur:
        img = apply_motion_blur(img, blur, 0.7)
    for im in (img, cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)):
        np.testing.assert_allclose(ex.hog(im), ex.hog_reference(im), rtol=1e-5, atol=1e-6)


def test_robot_statistics_are_deterministic_and_the_frame_pyramid_covers_the_sizes():
    st = ex.robot_statistics()
    assert st.mu.shape == (ex.N_FEATURES,) and st.radius == ex.TEMPLATE_CELLS
    assert ex.robot_statistics() is st  # computed once a process
    ex.robot_statistics.cache_clear()
    again = ex.robot_statistics()
    np.testing.assert_array_equal(again.gamma, st.gamma)
    small = ex.frame_scales((240, 320))
    assert small[0] == pytest.approx(1.0) and small[-1] == pytest.approx(0.5)  # 64–128 px
    big = ex.frame_scales((778, 1032))  # rendered frames: objects up to a third of 778 px
    assert big[0] == pytest.approx(1.0) and 64 / big[-1] >= 250
    hint = ex.frame_scales((778, 1032), (40.0, 80.0))
    assert 64 / hint[0] <= 40 and 64 / hint[-1] >= 80
    with pytest.raises(VisionError):
        ex.frame_scales((240, 320), (0.0, 10.0))


def test_decision_log_odds():
    o, m = ex.posterior_margin(np.array([5.0, 1.0, 1.0]), unknown=-np.inf)  # the known objects alone
    assert o == 0 and m == pytest.approx(4.0 - np.log(2.0))
    # the unknown object competes with evidence UNKNOWN_EVIDENCE
    u = ex.UNKNOWN_EVIDENCE
    o, m = ex.posterior_margin(np.array([u + 5.0, 1.0, 1.0]))
    assert o == 0 and m == pytest.approx(u + 5.0 - np.log(2 * np.exp(1.0) + np.exp(u)))
    # two objects, neither far above an unknown one: the best's log-odds stay low whatever the gap
    _, m = ex.posterior_margin(np.array([u + 1.0, u - 3.0]))
    assert m < 1.0 < ex.posterior_margin(np.array([u + 1.0, u - 3.0]), unknown=-np.inf)[1] - 2.9
    e = ex.evidence(np.array([1.0, 2.0]), np.array([np.nan, 0.5]), np.array([10, 1]))
    np.testing.assert_allclose(e, [1.0 + ex.W_INLIERS * ex.INLIER_CAP, 2.0 + ex.W_COLOUR * 0.5 + ex.W_INLIERS])
