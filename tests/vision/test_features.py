"""Features: SIFT and MoBIF on synthetic images with known homographies and blur."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.conftest import shared_dataset
from wsrn.vision import (
    Features,
    VisionError,
    apply_motion_blur,
    estimate_motion_blur,
    extract,
    load_features,
    motion_blur_kernel,
    save_features,
)
from wsrn.vision._evaluation import repeatability_and_matching_score

TOL_PX = 3.0


def synth(seed: int, h: int = 480, w: int = 640) -> np.ndarray:
    """Random blobs and boxes on grey, lightly smoothed, with a little noise."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 128, np.float32)
    for _ in range(400):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        r, v = int(rng.integers(3, 25)), float(rng.integers(0, 256))
        if rng.random() < 0.6:
            cv2.circle(img, (x, y), r, v, -1)
        else:
            cv2.rectangle(img, (x, y), (int(x + r * rng.uniform(0.5, 2)), y + r), v, -1)
    img = cv2.GaussianBlur(img, (0, 0), 1.0) + rng.normal(0, 2, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def scores(f1: Features, f2: Features, h: np.ndarray, shape2: tuple, ratio: float = 0.8) -> tuple[float, float]:
    """(repeatability, matching score) of f1 -> f2 under homography h, Mikolajczyk-style."""
    return repeatability_and_matching_score(f1, f2, h, shape2, ratio, TOL_PX)


H_TEST = np.array([[0.95, 0.12, 20.0], [-0.10, 0.97, 30.0], [1e-5, -2e-5, 1.0]])


@pytest.mark.parametrize("method", ["sift", "mobif"])
def test_homography_repeatability_and_matching(method: str) -> None:
    img = synth(1)
    warped = cv2.warpPerspective(img, H_TEST, (img.shape[1], img.shape[0]), borderMode=cv2.BORDER_REFLECT)
    f1, f2 = extract(img, method), extract(warped, method)
    assert f1.keypoints.shape[1] == 5 and f1.descriptors.shape == (len(f1), 128)
    assert f1.descriptors.dtype == np.uint8 and f1.keypoints.dtype == np.float32
    rep, ms = scores(f1, f2, H_TEST, warped.shape)
    print(f"{method}: n={len(f1)}/{len(f2)} repeatability={rep:.3f} matching score={ms:.3f}")
    assert rep > 0.5
    assert ms > 0.3


def test_mobif_equals_sift_without_blur() -> None:
    img = synth(2)
    assert estimate_motion_blur(img) == (0.0, 0.0)
    a, b = extract(img, "sift"), extract(img, "mobif")
    np.testing.assert_array_equal(a.keypoints, b.keypoints)
    np.testing.assert_array_equal(a.descriptors, b.descriptors)


@pytest.mark.parametrize(("length", "angle_deg"), [(8.0, 45.0), (15.0, 30.0), (20.0, 80.0), (12.0, 150.0), (20.0, 0.0)])
def test_estimate_motion_blur_recovers_psf(length: float, angle_deg: float) -> None:
    img = apply_motion_blur(synth(3), length, np.deg2rad(angle_deg))
    est_len, est_ang = estimate_motion_blur(img)
    diff = abs((np.rad2deg(est_ang) - angle_deg + 90.0) % 180.0 - 90.0)
    assert diff <= 10.0, (est_ang, angle_deg)
    assert abs(est_len - length) <= 0.25 * length, (est_len, length)


def test_motion_blur_kernel() -> None:
    k = motion_blur_kernel(9.0, 0.0)
    assert k.dtype == np.float32 and k.shape[0] % 2 == 1
    assert abs(float(k.sum()) - 1.0) < 1e-5
    assert np.count_nonzero(k.sum(axis=1) > 1e-3) <= 2  # horizontal: one or two rows
    assert motion_blur_kernel(0.5, 1.0).shape == (1, 1)
    with pytest.raises(VisionError):
        motion_blur_kernel(-1.0, 0.0)


def test_mobif_vs_sift_on_motion_blur() -> None:
    sharp = synth(4)
    results = {}
    for length, ang in ((12.0, 30.0), (18.0, 100.0)):
        blurred = apply_motion_blur(sharp, length, np.deg2rad(ang))
        eye = np.eye(3)
        for method in ("sift", "mobif"):
            _, ms = scores(extract(sharp, method), extract(blurred, method), eye, blurred.shape)
            results[(length, method)] = ms
    print("matching score sharp->blurred:", {f"L={k[0]:g} {k[1]}": round(v, 3) for k, v in results.items()})
    # measured (seed 4): L=12 sift 0.549 / mobif 0.526; L=18 sift 0.464 / mobif 0.492.
    # MoBIF wins on the longer blur only; on the shorter one it stays within 10 % of SIFT.
    assert results[(18.0, "mobif")] >= results[(18.0, "sift")]
    assert results[(12.0, "mobif")] >= 0.9 * results[(12.0, "sift")]


def test_npz_round_trip(tmp_path) -> None:
    f = extract(synth(5, 200, 240), "sift")
    path = tmp_path / "f.npz"
    save_features(path, f)
    g = load_features(path)
    np.testing.assert_array_equal(f.keypoints, g.keypoints)
    np.testing.assert_array_equal(f.descriptors, g.descriptors)


def test_invalid_inputs(tmp_path) -> None:
    for bad in (np.zeros((0, 0), np.uint8), np.zeros((5, 5, 5, 5)), np.full((50, 50), 2.0), "img", np.zeros((8, 8))):
        with pytest.raises(VisionError):
            extract(bad)  # type: ignore[arg-type]
    with pytest.raises(VisionError, match="unknown feature method"):
        extract(synth(6, 64, 64), "surf")
    corrupt = tmp_path / "bad.npz"
    corrupt.write_bytes(b"not a zip file")
    with pytest.raises(VisionError, match="bad.npz"):
        load_features(corrupt)
    with pytest.raises(VisionError, match="missing.npz"):
        load_features(tmp_path / "missing.npz")
    assert isinstance(VisionError("x"), ValueError)


def test_colour_and_float_inputs() -> None:
    gray = synth(7, 160, 200)
    bgr = np.dstack([gray] * 3)
    a, b, c = extract(gray), extract(bgr), extract(gray.astype(np.float64) / 255.0)
    assert len(a) == len(b) == len(c) > 0


def test_mobif_on_a_full_size_frame() -> None:
    """A blurred 1032 x 778 frame (the paper's size) gives well-formed features (speed: bench.vision)."""
    img = apply_motion_blur(synth(8, 778, 1032), 10.0, 0.7)
    f = extract(img, "mobif")
    assert len(f) > 100
    assert f.keypoints.shape == (len(f), 5) and f.descriptors.shape == (len(f), 128)
    assert f.descriptors.dtype == np.uint8
    x, y = f.keypoints[:, 0], f.keypoints[:, 1]
    assert (x >= 0).all() and (x < 1032).all() and (y >= 0).all() and (y < 778).all()


def test_oxford_bikes_mobif_vs_sift() -> None:
    root = shared_dataset("oxford_affine") / "bikes"
    if not root.is_dir():
        pytest.skip(f"bikes sequence not found at {root}")
    img1 = cv2.imread(str(root / "img1.png"), cv2.IMREAD_GRAYSCALE)
    feats = {m: extract(img1, m) for m in ("sift", "mobif")}
    table = {}
    for i in range(2, 7):
        img = cv2.imread(str(root / f"img{i}.png"), cv2.IMREAD_GRAYSCALE)
        h = np.loadtxt(root / f"H1to{i}p")
        for m in ("sift", "mobif"):
            table[(i, m)] = scores(feats[m], extract(img, m), h, img.shape)[1]
    print("bikes matching score:", {f"1->{k[0]} {k[1]}": round(v, 3) for k, v in table.items()})
    # bikes is defocus blur (isotropic), not motion blur: MoBIF should stay close to SIFT
    for i in range(2, 7):
        assert table[(i, "mobif")] >= 0.8 * table[(i, "sift")] - 0.02
