"""Stereo distance: calibration files, rectification, eq. 8, RANSAC, synthetic and Middlebury pairs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.conftest import shared_dataset
from wsrn.errors import WsrnError
from wsrn.vision._cloud import build_cloud
from wsrn.vision._stereo import (
    Rectifier,
    StereoCalibration,
    StereoError,
    depth_from_disparity,
    load_calibration,
    ransac_depth,
    read_pfm,
    save_calibration_toml,
    stereo_distance_json,
    stereo_object_distance,
)

H, W, F, B = 480, 640, 800.0, 0.1
MIDDLEBURY_TXT = """cam0=[ 999.421 0 294.182 ; 0 999.421 252.932 ; 0 0 1 ]
cam1=[ 999.421 0 326.96 ; 0 999.421 252.932 ; 0 0 1 ]
 doffs= 32.778
baseline= 193.001
width= 741
 height= 497
 ndisp= 70
"""
TOML_TXT = """baseline_m = 0.12
doffs_px = 4.0
width = 640
height = 480
[left]
fx = 800.0
fy = 801.0
cx = 320.0
cy = 240.0
[right]
fx = 800.0
fy = 801.0
cx = 324.0
cy = 240.0
"""


def _texture(h: int, w: int, seed: int) -> np.ndarray:
    img = np.random.default_rng(seed).random((h, w)).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 2.0)
    img = (img - img.min()) / (img.max() - img.min())
    return np.rint(img * 255).astype(np.uint8)


def _synthetic_pair(z_obj: float, z_bg: float, doffs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rectified pair: textured patch at depth z_obj over a textured plane at z_bg."""
    d_obj = round(B * F / z_obj - doffs)
    d_bg = round(B * F / z_bg - doffs)
    bg = _texture(H, W + 200, 1)
    patch = _texture(160, 160, 2)
    x0, y0 = 300, 160
    left = bg[:, :W].copy()
    right = bg[:, d_bg : d_bg + W].copy()
    left[y0 : y0 + 160, x0 : x0 + 160] = patch
    right[y0 : y0 + 160, x0 - d_obj : x0 - d_obj + 160] = patch
    return left, right, patch


def _calib(doffs: float = 0.0) -> StereoCalibration:
    k = np.array([[F, 0, 320.0], [0, F, 240.0], [0, 0, 1.0]])
    return StereoCalibration(K_left=k, K_right=k, baseline_m=B, width=W, height=H, doffs_px=doffs)


def test_eq8_with_doffs() -> None:
    assert depth_from_disparity(80.0, 800.0, 0.1) == pytest.approx(1.0)
    assert depth_from_disparity(70.0, 800.0, 0.1, doffs_px=10.0) == pytest.approx(1.0)
    # Middlebury: Z[mm] = baseline * f / (d + doffs)
    assert depth_from_disparity(40.0, 999.421, 0.193001, 32.778) == pytest.approx(0.193001 * 999.421 / 72.778)
    z = depth_from_disparity(np.array([10.0, -20.0]), 800.0, 0.1, 10.0)
    assert z[0] == pytest.approx(4.0) and np.isinf(z[1])


def test_ransac_rejects_outliers() -> None:
    z = np.r_[np.full(10, 2.0) + np.linspace(-0.02, 0.02, 10), [0.5, 5.0, 9.0]]
    mask = ransac_depth(z)
    assert mask[:10].all() and not mask[10:].any()
    assert ransac_depth(np.zeros(0)).size == 0


def test_spatial_ransac_prefers_a_compact_object_to_a_spread_wall() -> None:
    rng = np.random.default_rng(0)
    # 6 object features at 1.5 m within 20 px; 12 wall features at 4.5 m spread over the frame
    z = np.r_[np.full(6, 1.5) + rng.uniform(-0.01, 0.01, 6), np.full(12, 4.5) + rng.uniform(-0.02, 0.02, 12)]
    xy = np.r_[rng.uniform(200, 220, (6, 2)), rng.uniform(0, 640, (12, 2))]
    assert ransac_depth(z)[6:].all()  # depth only: the wall wins, 12 to 6
    mask = ransac_depth(z, xy=xy, extent_px_m=800 * 0.2)  # f = 800 px, a 0.2 m object
    assert mask[:6].all() and not mask[6:].any()
    with pytest.raises(StereoError, match="extent_px_m"):
        ransac_depth(z, xy=xy, extent_px_m=-1.0)


@pytest.mark.parametrize("doffs", [0.0, 10.0])
def test_synthetic_pair_distance(doffs: float) -> None:
    left, right, patch = _synthetic_pair(1.0, 4.0, doffs)
    cloud = build_cloud([patch], "obj", distances=(1.0,), per_view=300)
    res = stereo_object_distance(left, right, _calib(doffs), cloud)
    assert res.recognised
    err = abs(res.distance_m - 1.0)
    print(f"synthetic doffs={doffs}: distance {res.distance_m:.4f} m, error {err * 100:.2f} cm ({err * 100:.2f} %)")
    assert err < 0.02
    f = res.features
    assert f["both"] > 0 and f["background"] > 0
    assert f["left_only"] >= 0 and f["right_only"] >= 0
    assert f["both"] > f["left_only"] and f["both"] > f["right_only"]
    cx, cy = res.centroid_left
    assert 300 <= cx <= 460 and 160 <= cy <= 320
    out = stereo_distance_json(res)
    assert set(out) == {"recognised", "distance_m", "features"}
    assert set(out["features"]) == {"both", "left_only", "right_only", "background"}
    assert out["recognised"] is True and isinstance(out["distance_m"], float)


def test_featureless_pair_not_recognised() -> None:
    _, _, patch = _synthetic_pair(1.0, 4.0, 0.0)
    cloud = build_cloud([patch], "obj", distances=(1.0,), per_view=300)
    flat = np.full((H, W), 128, np.uint8)
    res = stereo_object_distance(flat, flat, _calib(), cloud)
    assert not res.recognised and res.distance_m is None
    assert stereo_distance_json(res) == {
        "recognised": False,
        "distance_m": None,
        "features": {"both": 0, "left_only": 0, "right_only": 0, "background": 0},
    }


def test_rectifier_identity_and_remap() -> None:
    rect = Rectifier(_calib(3.0))
    assert rect.identity and rect.doffs_px == 3.0 and rect.f_px == F
    img = _texture(H, W, 5)
    lo, ro = rect.rectify(img, img)
    assert lo is img and ro is img
    with pytest.raises(StereoError, match="size"):
        rect.rectify(img[:100], img)
    # a small rotation: real maps, computed once, zero-disparity principal points
    rvec = np.array([0.0, 0.02, 0.0])
    k = np.array([[F, 0, 320.0], [0, F, 240.0], [0, 0, 1.0]])
    cal = StereoCalibration(k, k, B, W, H, R=cv2.Rodrigues(rvec)[0], dist_left=np.array([0.01, 0, 0, 0, 0.0]))
    rect = Rectifier(cal)
    assert not rect.identity and rect.doffs_px == pytest.approx(0.0, abs=1e-6)
    assert rect.baseline_m == pytest.approx(B, rel=1e-6)
    lo, ro = rect.rectify(img, img)
    assert lo.shape == img.shape and lo.dtype == img.dtype and not np.array_equal(lo, img)


def test_load_middlebury_calib(tmp_path) -> None:
    p = tmp_path / "calib.txt"
    p.write_text(MIDDLEBURY_TXT)
    cal = load_calibration(p)
    assert cal.f_px == pytest.approx(999.421)
    assert cal.K_right[0, 2] == pytest.approx(326.96)
    assert cal.doffs_px == pytest.approx(32.778)
    assert cal.baseline_m == pytest.approx(0.193001)
    assert (cal.width, cal.height) == (741, 497)
    assert cal.is_rectified()
    np.testing.assert_allclose(cal.T, [-0.193001, 0, 0])


def test_load_toml_and_round_trip(tmp_path) -> None:
    p = tmp_path / "stereo.toml"
    p.write_text(TOML_TXT)
    cal = load_calibration(p)
    assert cal.baseline_m == 0.12 and cal.doffs_px == 4.0 and cal.K_left[1, 1] == 801.0
    assert (cal.width, cal.height) == (640, 480)
    q = tmp_path / "out.toml"
    save_calibration_toml(cal, q)
    back = load_calibration(q)
    np.testing.assert_allclose(back.K_left, cal.K_left)
    np.testing.assert_allclose(back.K_right, cal.K_right)
    np.testing.assert_allclose(back.T, cal.T)
    assert back.doffs_px == cal.doffs_px and back.baseline_m == cal.baseline_m
    # doffs defaults to right.cx - left.cx
    p.write_text(TOML_TXT.replace("doffs_px = 4.0\n", "").replace("cx = 324.0", "cx = 330.0"))
    assert load_calibration(p).doffs_px == pytest.approx(10.0)


@pytest.mark.parametrize("field", ["cam0", "cam1", "doffs", "baseline", "width", "height"])
def test_middlebury_missing_field(tmp_path, field: str) -> None:
    p = tmp_path / "calib.txt"
    lines = [ln for ln in MIDDLEBURY_TXT.splitlines() if ln.split("=")[0].strip() != field]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(StereoError, match=rf"calib\.txt.*'{field}'") as exc:
        load_calibration(p)
    assert isinstance(exc.value, WsrnError) and isinstance(exc.value, ValueError)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("baseline_m = 0.12\n", "", "baseline_m"),
        ("width = 640\n", "", "width"),
        ("fx = 800.0\nfy = 801.0\ncx = 324.0", "fy = 801.0\ncx = 324.0", "right.fx"),
        ("cy = 240.0\n[right]", "[right]", "left.cy"),
        ("baseline_m = 0.12", "baseline_m = -1.0", "baseline_m"),
        ("height = 480", 'height = "tall"', "height"),
    ],
)
def test_toml_missing_or_invalid_field(tmp_path, old: str, new: str, field: str) -> None:
    p = tmp_path / "bad.toml"
    assert old in TOML_TXT
    p.write_text(TOML_TXT.replace(old, new, 1))
    with pytest.raises(StereoError, match=rf"bad\.toml.*{field}"):
        load_calibration(p)


def test_malformed_middlebury_matrix(tmp_path) -> None:
    p = tmp_path / "calib.txt"
    p.write_text(MIDDLEBURY_TXT.replace("0 0 1 ]\ncam1", "]\ncam1"))
    with pytest.raises(StereoError, match="cam0"):
        load_calibration(p)


def _read_pfm(path) -> np.ndarray:
    return read_pfm(path)


#: Measured |error| of the distance against ground truth at the matched features, with a
#: 240x240 central crop of the left image as the object: Motorcycle -1.0 cm (0.46 %),
#: Piano -0.2 cm (0.08 %), Adirondack -18.5 cm (7.2 %: repetitive slats give a wrong
#: consensus among few pairs). Bounds are the measured errors with a margin.
MIDDLEBURY_BOUND_PCT = {"Motorcycle": 2.0, "Piano": 2.0, "Adirondack": 10.0}


@pytest.mark.parametrize("scene", ["Motorcycle", "Piano", "Adirondack"])
def test_middlebury_distance(scene: str) -> None:
    root = shared_dataset("middlebury") / scene
    if not root.is_dir():
        pytest.skip(f"scene {scene} absent")
    cal = load_calibration(root / "calib.txt")
    left = cv2.imread(str(root / "im0.png"))
    right = cv2.imread(str(root / "im1.png"))
    gt = _read_pfm(root / "disp0GT.pfm")
    h, w = left.shape[:2]
    half = 120
    crop = left[h // 2 - half : h // 2 + half, w // 2 - half : w // 2 + half]
    cloud = build_cloud([crop], scene, distances=(1.0,), per_view=300)
    rect = Rectifier(cal)
    assert rect.identity
    res = stereo_object_distance(left, right, rect, cloud)
    assert res.recognised
    xy = np.rint(res.inlier_left_xy).astype(int)
    g = gt[xy[:, 1], xy[:, 0]]
    g = g[np.isfinite(g)]
    assert g.size >= 4
    z_gt = depth_from_disparity(float(g.mean()), cal.f_px, cal.baseline_m, cal.doffs_px)
    err = res.distance_m - z_gt
    pct = abs(err) / z_gt * 100
    print(f"{scene}: {res.distance_m:.3f} m vs GT {z_gt:.3f} m: {err * 100:+.1f} cm ({pct:.2f} %), {res.features}")
    assert pct < MIDDLEBURY_BOUND_PCT[scene]
    assert res.features["both"] > 0 and res.features["background"] > 0


def test_pfm_round_trip(tmp_path) -> None:
    from wsrn.vision._stereo import write_pfm

    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    a[0, 0] = np.inf
    write_pfm(tmp_path / "d.pfm", a)
    b = read_pfm(tmp_path / "d.pfm")
    assert b.dtype == np.float32 and np.array_equal(a, b)
    with pytest.raises(StereoError, match="2-D"):
        write_pfm(tmp_path / "e.pfm", np.zeros(3))


def test_box_disparity_finds_a_sub_pixel_shift():
    import cv2

    from wsrn.vision._stereo import box_disparity

    rng = np.random.default_rng(8)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)).astype(np.float32), (0, 0), 1.5)
    background = cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)).astype(np.float32), (0, 0), 1.5)
    left = background.copy()
    left[80:160, 140:220] = tex[80:160, 140:220]  # the object, in front of the background
    d = 23.4
    right = cv2.warpAffine(background, np.float32([[1, 0, -3.0], [0, 1, 0]]), (320, 240))  # the far background
    obj = cv2.warpAffine(tex, np.float32([[1, 0, -d], [0, 1, 0]]), (320, 240))
    inside = np.pad(np.ones((80, 80), np.float32), ((80, 80), (140, 100)))
    m = cv2.warpAffine(inside, np.float32([[1, 0, -d], [0, 1, 0]]), (320, 240)) > 0.5
    right[m] = obj[m]
    disp, ncc = box_disparity(left, right, (130, 70, 230, 170), max_disparity_px=60)
    assert disp == pytest.approx(d, abs=0.25) and ncc > 0.9
    # a colour pair gives the same; a search too short for the shift, or a flat box, gives nothing
    bgr = [np.repeat(np.clip(im, 0, 255).astype(np.uint8)[..., None], 3, axis=2) for im in (left, right)]
    assert box_disparity(*bgr, (130, 70, 230, 170), max_disparity_px=60)[0] == pytest.approx(d, abs=0.3)
    assert box_disparity(left, right, (130, 70, 230, 170), max_disparity_px=10) is None
    assert box_disparity(np.full((240, 320), 90.0), right, (130, 70, 230, 170), max_disparity_px=60) is None
    with pytest.raises(StereoError, match="box must be finite"):
        box_disparity(left, right, (10, 10, 5, 20), max_disparity_px=60)
