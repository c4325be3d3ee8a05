"""MoBIF's blur decision: calibrated "no blur", PSF recovery, predicted PSFs (issue 9 §2)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import shared_dataset
from tests.vision.test_features import synth
from wsrn.vision import (
    VisionError,
    _blur,
    analyse_blur,
    apply_motion_blur,
    estimate_motion_blur,
    extract,
    predicted_blur,
)
from wsrn.vision._features import _cluster_blur, _psf_regions


def _angle_err_deg(a: float, b: float) -> float:
    return float(abs((np.rad2deg(a - b) + 90.0) % 180.0 - 90.0))


# --------------------------------------------------------------------------- no blur


@pytest.mark.parametrize("seed", [2, 3, 4, 11])
def test_sharp_synthetic_images_say_no_blur(seed: int) -> None:
    img = synth(seed)
    assert estimate_motion_blur(img) == (0.0, 0.0)
    _, psfs, _ = _cluster_blur(img)
    assert psfs == []


def test_mobif_is_sift_on_a_sharp_image() -> None:
    img = synth(2)
    a, b = extract(img, "sift"), extract(img, "mobif")
    np.testing.assert_array_equal(a.keypoints, b.keypoints)
    np.testing.assert_array_equal(a.descriptors, b.descriptors)


def test_plain_and_weak_texture_abstain() -> None:
    flat = np.full((256, 256), 90, np.uint8)
    rng = np.random.default_rng(0)
    noise = np.clip(90 + rng.normal(0, 3, (256, 256)), 0, 255).astype(np.uint8)
    for img in (flat, noise):
        w = analyse_blur(img)
        assert not w.blurred().any()
        assert estimate_motion_blur(img) == (0.0, 0.0)
    # a plain image has no texture at all: every window abstains
    assert not analyse_blur(flat).decided().any()


def test_noise_sigma_recovers_added_noise() -> None:
    rng = np.random.default_rng(1)
    base = cv2.GaussianBlur(synth(5).astype(np.float32), (0, 0), 2.0)
    for sigma in (2.0, 5.0):
        img = np.clip(base + rng.normal(0, sigma, base.shape), 0, 255).astype(np.uint8)
        assert abs(_blur.noise_sigma(img) - sigma) < 0.35 * sigma


@pytest.mark.parametrize("name", ["coil", "oxford_affine", "middlebury"])
def test_sharp_real_images_say_no_blur(name: str) -> None:
    root = shared_dataset(name)
    if name == "coil":
        imgs = [cv2.imread(str(root / f"obj{o}__{a}.png"), cv2.IMREAD_GRAYSCALE) for o in (7, 13, 26) for a in (0, 120)]
        imgs += [cv2.resize(g, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC) for g in imgs]
    elif name == "oxford_affine":
        imgs = [cv2.imread(str(root / s / "img1.png"), cv2.IMREAD_GRAYSCALE) for s in ("leuven", "graf", "boat")]
    else:
        imgs = [cv2.imread(str(p / "im0.png"), cv2.IMREAD_GRAYSCALE) for p in sorted(root.iterdir()) if p.is_dir()]
    for img in imgs:
        assert estimate_motion_blur(img) == (0.0, 0.0)


# --------------------------------------------------------------------------- blur recovered


@pytest.mark.parametrize(("length", "angle_deg"), [(6.0, 10.0), (9.0, 45.0), (15.0, 120.0), (25.0, 0.0), (12.0, 90.0)])
def test_linear_blur_recovered(length: float, angle_deg: float) -> None:
    img = apply_motion_blur(synth(3), length, np.deg2rad(angle_deg))
    est_len, est_ang = estimate_motion_blur(img)
    assert abs(est_len - length) <= max(1.0, 0.1 * length), est_len
    assert _angle_err_deg(est_ang, np.deg2rad(angle_deg)) <= 3.0


@settings(max_examples=12, deadline=None)
@given(length=st.floats(8.0, 28.0), angle=st.floats(0.0, np.pi - 1e-6), seed=st.integers(0, 3))
def test_linear_blur_recovered_property(length: float, angle: float, seed: int) -> None:
    # below about 8 px the evidence in a 320 x 320 image can stay under the calibrated threshold
    img = apply_motion_blur(synth(20 + seed, 320, 320), length, angle)
    est_len, est_ang = estimate_motion_blur(img)
    assert est_len > 0, "a textured image blurred by >= 8 px must be declared blurred"
    assert abs(est_len - length) <= max(1.5, 0.12 * length)
    assert _angle_err_deg(est_ang, angle) <= 4.0


def test_regions_split_blurred_from_sharp() -> None:
    img = synth(6, 384, 768)
    half = img.copy()
    half[:, 384:] = apply_motion_blur(img, 14.0, 0.3)[:, 384:]
    labels, psfs, win = _cluster_blur(half)
    assert len(psfs) == 1
    length, angle = psfs[0]
    assert abs(length - 14.0) <= 1.5 and _angle_err_deg(angle, 0.3) <= 3.0
    left = win.centres_x < 300
    right = win.centres_x > 470
    assert (labels[:, left] == -1).all()
    assert (labels[:, right] == 0).all()


# --------------------------------------------------------------------------- known / predicted PSF


def test_psf_argument() -> None:
    img = apply_motion_blur(synth(4), 12.0, 0.5)
    a = extract(img, "mobif", psf=(12.0, 0.5))
    b = extract(img, "mobif", blur=(12.0, 0.5))
    np.testing.assert_array_equal(a.descriptors, b.descriptors)
    assert len(a) > 50
    c = extract(img, "mobif", psf=(0.0, 0.0))
    np.testing.assert_array_equal(c.descriptors, extract(img, "sift").descriptors)
    with pytest.raises(VisionError):
        extract(img, "sift", psf=(12.0, 0.5))
    with pytest.raises(VisionError):
        extract(img, "mobif", psf=np.zeros((5, 5, 2)))
    with pytest.raises(VisionError):
        extract(img, "mobif", adapt="magic")


def test_psf_map_regions() -> None:
    h, w = 200, 300
    m = np.zeros((h, w, 2))
    m[:, 150:, 0] = 10.0
    m[:, 150:, 1] = 1.0
    regions = _psf_regions(m, (h, w))
    assert len(regions) == 2
    (sharp_mask, sharp_psf), (blur_mask, blur_psf) = regions
    assert sharp_psf == (0.0, 0.0) and (sharp_mask[:, :150] == 255).all()
    assert abs(blur_psf[0] - 10.0) < 1e-6 and abs(blur_psf[1] - 1.0) < 1e-6 and (blur_mask[:, 150:] == 255).all()


def test_deconvolution_with_the_true_psf_restores_matches() -> None:
    sharp = synth(4)
    blurred = apply_motion_blur(sharp, 15.0, 1.2)
    ref = extract(sharp, "sift")
    from wsrn.vision import match_descriptors

    def correct(f) -> int:
        m = match_descriptors(ref.descriptors, f.descriptors)
        d = np.linalg.norm(ref.keypoints[m[:, 0], :2] - f.keypoints[m[:, 1], :2], axis=1)
        return int((d < 3.0).sum())

    assert correct(extract(blurred, "mobif", psf=(15.0, 1.2))) > 1.2 * correct(extract(blurred, "sift"))


def test_predicted_blur_rotation_and_translation() -> None:
    # rotation: omega t f pixels, horizontal, whatever the depth
    for depth in (0.5, 2.0, np.inf):
        length, angle = predicted_blur(0.0, 0.2, 0.05, 1000.0, depth)
        assert abs(float(length) - 10.0) < 1e-9 and float(angle) == 0.0
    # forward translation: radial, r v t / Z
    length, angle = predicted_blur(0.5, 0.0, 0.04, 1000.0, 2.0, (300.0, 400.0))
    assert abs(float(length) - 500.0 * 0.5 * 0.04 / 2.0) < 1e-9
    assert abs(float(angle) - np.arctan2(400.0, 300.0)) < 1e-9
    # at the principal point pure translation gives no blur
    assert float(predicted_blur(1.0, 0.0, 0.05, 1000.0, 1.0)[0]) == 0.0
    with pytest.raises(ValueError):
        predicted_blur(0.0, 0.1, 0.05, 1000.0, -1.0)


@settings(max_examples=30, deadline=None)
@given(v=st.floats(-1.0, 1.0), w=st.floats(-0.5, 0.5), t=st.floats(0.0, 0.1), z=st.floats(0.3, 20.0),
       x=st.floats(-500.0, 500.0), y=st.floats(-400.0, 400.0))
def test_predicted_blur_properties(v: float, w: float, t: float, z: float, x: float, y: float) -> None:
    length, angle = predicted_blur(v, w, t, 1000.0, z, (x, y))
    assert float(length) >= 0.0 and 0.0 <= float(angle) < np.pi
    # linear in the exposure time
    l2, a2 = predicted_blur(v, w, 2 * t, 1000.0, z, (x, y))
    assert abs(float(l2) - 2 * float(length)) <= 1e-6 * (1 + float(l2))


def test_predicted_blur_matches_the_renderer() -> None:
    """A rendered turning robot's frame: the predicted rotation blur agrees with the blind estimate."""
    from wsrn.camera import Lighting, Motion, Scene, StereoRig, render_stereo

    rig = StereoRig(width=384, height=288, f_px=400.0)
    scene = Scene(seed=3)
    light = Lighting(level=0.15, noise=False)
    omega = 0.6
    frame = render_stereo(scene, rig, (2.0, 2.0, 0.3), light, Motion(omega_rad_s=omega), rng=1)
    # the PSF of every pixel: (1 + x^2/f^2) omega t f, longer towards the image's sides
    yy, xx = np.mgrid[0 : rig.height, 0 : rig.width]
    xy = np.stack([xx - rig.cx, yy - rig.cy], axis=-1)
    length, angle = predicted_blur(0.0, omega, frame.exposure_s, rig.f_px, np.inf, xy)
    assert float(length.min()) == pytest.approx(omega * frame.exposure_s * rig.f_px, rel=1e-3)
    est = estimate_motion_blur(frame.left)
    assert est[0] > 0
    assert float(length.min()) - 1.0 <= est[0] <= float(length.max()) + 1.0
    assert _angle_err_deg(est[1], 0.0) <= 5.0  # horizontal, as predicted at the image centre
    assert float(angle[rig.height // 2, rig.width // 2]) == pytest.approx(0.0, abs=1e-2)
