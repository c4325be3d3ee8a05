"""Guided matching (wsrn.vision._guided): synthetic textured objects in synthetic clutter."""

from __future__ import annotations

import numpy as np
import pytest

from tests.vision.test_recognition import _rotations, _synthetic_object
from wsrn.vision._cloud import build_cloud
from wsrn.vision._features import VisionError
from wsrn.vision._guided import GUIDED_P0, guided_log_nfa
from wsrn.vision._recognition import Recognizer
from wsrn.vision._synthetic import cluttered_background, paste_object

# the recognition tests' synthetic textured objects and their rotated views (one copy)
_object, _views = _synthetic_object, _rotations


@pytest.fixture(scope="module")
def clouds():
    return [build_cloud(_views(_object(200 + i)), f"g{i}", per_view=30, budget_bytes=200_000,
                        distances=(1.0, 2.0), virtual_blur_px=0.0) for i in range(3)]


def test_log_nfa_is_a_binomial_tail_times_the_hypotheses():
    assert guided_log_nfa(0, 20, 0.01, 10) == float("inf")
    # one agreement among one point: P = p0
    assert guided_log_nfa(1, 1, 0.01, 1) == pytest.approx(-2.0)
    assert guided_log_nfa(1, 1, 0.01, 100) == pytest.approx(0.0)
    # more agreements are more significant, more points or more hypotheses less so
    assert guided_log_nfa(4, 20, GUIDED_P0, 10) < guided_log_nfa(3, 20, GUIDED_P0, 10)
    assert guided_log_nfa(3, 40, GUIDED_P0, 10) > guided_log_nfa(3, 20, GUIDED_P0, 10)
    assert guided_log_nfa(3, 20, GUIDED_P0, 100) == pytest.approx(guided_log_nfa(3, 20, GUIDED_P0, 10) + 1.0)
    # exact: P[Bin(3, p) >= 2] = 3 p^2 (1 - p) + p^3
    p = 0.1
    assert guided_log_nfa(2, 3, p, 1) == pytest.approx(np.log10(3 * p * p * (1 - p) + p ** 3))


def test_guided_detects_what_the_plain_count_would_not(clouds):
    """With an unreachable inlier count the plain fit never decides: the guided test alone
    finds the object (significant, at the right place), and nothing in clutter alone."""
    obj = _object(201)
    frame, box = paste_object(cluttered_background((240, 320), 11), obj, 0.7, (150, 70))
    plain = Recognizer(clouds, min_inliers=500, max_log_nfa=None)
    guided = Recognizer(clouds, min_inliers=500, max_log_nfa=None, guided=True)
    assert plain.recognize(frame).best is None
    r = guided.recognize(frame)
    assert r.best == "g1"
    d = r.detections[0]
    assert d.guided_log_nfa is not None and d.guided_log_nfa <= guided.guided_max_log_nfa
    assert d.log_nfa == d.guided_log_nfa
    cx, cy = d.centroid
    assert box[0] <= cx <= box[2] and box[1] <= cy <= box[3]
    for seed in (21, 22, 23):
        assert guided.recognize(cluttered_background((240, 320), seed)).best is None


def test_guided_keeps_the_plain_decisions_and_maps_regions(clouds):
    frame, box = paste_object(cluttered_background((240, 320), 12), _object(202), 0.6, (40, 90))
    plain, guided = Recognizer(clouds), Recognizer(clouds, guided=True)
    rp, rg = plain.recognize(frame), guided.recognize(frame)
    assert rp.best == rg.best == "g2"
    assert rg.detections[0].inliers == rp.detections[0].inliers
    assert rg.detections[0].guided_log_nfa is not None
    assert rp.detections[0].guided_log_nfa is None
    # a region, upsampled: the guided descriptors are computed in it, detections in frame pixels
    roi = (box[0] - 20, box[1] - 20, box[2] + 20, box[3] + 20)
    g2 = Recognizer(clouds, min_inliers=500, max_log_nfa=None, guided=True).recognize(frame, roi=roi, upsample=1.5)
    assert g2.best == "g2"
    cx, cy = g2.detections[0].centroid
    assert box[0] <= cx <= box[2] and box[1] <= cy <= box[3]
    # features without the image: the plain decision only
    f = guided.extract_frame(frame)
    assert guided.recognize_features(f, frame.shape).detections[0].guided_log_nfa is None


def test_guided_parameters_are_checked(clouds):
    with pytest.raises(VisionError):
        Recognizer(clouds, guided=True, guided_max_log_nfa="strict")
    with pytest.raises(VisionError):
        Recognizer(clouds, guided=True, guided_max_log_nfa=float("nan"))
    assert Recognizer(clouds).guided is False
