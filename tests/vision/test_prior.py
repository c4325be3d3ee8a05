"""The region a radio estimate predicts (wsrn.vision.predicted_region)."""

from __future__ import annotations

import numpy as np
import pytest

from wsrn.vision import VisionError, predicted_region

CAM = {"f_px": 1000.0, "principal_point": (515.5, 388.5), "image_size": (1032, 778)}
SIZE = (0.2, 0.2, 0.25)


def _projected_box(rel, size=SIZE, z=(-0.15, 0.1)):
    """The true image box of an object whose centre is at ``rel`` (forward, left) and whose
    bottom and top are ``z`` about the optical axis."""
    f, (cx, cy) = CAM["f_px"], CAM["principal_point"]
    fwd, left = rel
    hw = 0.5 * size[0]
    return (cx - f * (left + hw) / fwd, cy - f * z[1] / fwd, cx - f * (left - hw) / fwd, cy - f * z[0] / fwd)


def test_the_region_holds_the_object_wherever_the_error_puts_it():
    rng = np.random.default_rng(3)
    sigma = 0.5
    inside = []
    for _ in range(200):
        true_rel = np.array([rng.uniform(2.0, 5.0), rng.uniform(-0.5, 0.5)])
        est = true_rel + rng.normal(0.0, sigma, 2)
        pr = predicted_region(est, np.eye(2) * sigma**2, SIZE, z_range_m=(-0.6, 0.65), **CAM)
        assert pr is not None
        x0, y0, x1, y1 = _projected_box(true_rel)
        inside.append(pr.roi[0] <= x0 and x1 <= pr.roi[2] and pr.roi[1] <= y0 and y1 <= pr.roi[3])
        assert pr.expected_size_px == pytest.approx(CAM["f_px"] * SIZE[2] / max(0.3, est[0]))
        assert 0.3 <= pr.near_m <= pr.depth_m
    # 2 sigma of the estimate: the object's bearing is inside in about 95 % of the cases
    assert np.mean(inside) > 0.9


def test_an_exact_estimate_gives_a_tight_region_and_a_loose_one_a_wide_one():
    rel = (4.0, 0.0)
    tight = predicted_region(rel, np.eye(2) * 1e-6, SIZE, z_range_m=(-0.15, 0.1), **CAM)
    box = _projected_box(rel)
    assert tight.roi[0] == pytest.approx(box[0], abs=1.0) and tight.roi[2] == pytest.approx(box[2], abs=1.5)
    assert tight.roi[1] == pytest.approx(box[1], abs=1.0) and tight.roi[3] == pytest.approx(box[3], abs=1.5)
    loose = predicted_region(rel, np.eye(2) * 0.25, SIZE, z_range_m=(-0.15, 0.1), **CAM)
    assert loose.roi[0] < tight.roi[0] - 200 and loose.roi[2] > tight.roi[2] + 200
    assert loose.expected_size_px == tight.expected_size_px == pytest.approx(62.5)
    # without a height range: every row
    rows = predicted_region(rel, np.eye(2) * 0.25, SIZE, **CAM).roi
    assert rows[1] == 0.0 and rows[3] == 778.0


def test_behind_or_beside_the_camera():
    cov = np.eye(2) * 0.25
    assert predicted_region((-2.0, 0.0), cov, SIZE, **CAM) is None  # behind
    assert predicted_region((2.0, 30.0), np.eye(2) * 1e-6, SIZE, **CAM) is None  # far off to the side
    near = predicted_region((0.6, 0.0), cov, SIZE, **CAM)  # the ellipse reaches the camera: every column
    assert near.roi[0] == 0.0 and near.roi[2] == 1032.0


@pytest.mark.parametrize("kw", [{"size_m": (0.2,)}, {"size_m": (0.2, -1.0)}, {"cov": [[1.0, 0.0], [0.0, -1.0]]},
                                {"rel_xy": (np.nan, 0.0)}, {"z_range_m": (0.5, 0.1)}, {"n_sigma": -1.0},
                                {"f_px": 0.0}])
def test_bad_arguments(kw):
    args = {"rel_xy": (3.0, 0.0), "cov": np.eye(2) * 0.1, "size_m": SIZE, **CAM, **kw}
    with pytest.raises(VisionError):
        predicted_region(args.pop("rel_xy"), args.pop("cov"), args.pop("size_m"), **args)
