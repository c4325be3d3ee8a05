"""MoBIF's blur decision (tracker issue 9 §2): false blur on sharp images, PSF error, recognition.

    python -m bench.blur [--quick]

Writes ``bench/out/blur.json`` (``blur_quick.json`` with ``--quick``) and prints markdown tables:

1. **False-blur rate** on sharp real images (COIL ×1 and ×2 upsampled, Oxford ``leuven``,
   ``graf``, ``boat`` and ``bikes`` img1, Middlebury): the share of deciding windows that declare
   blur, of images where MoBIF would change anything (any blurred region), and of images where
   the global :func:`~wsrn.vision.estimate_motion_blur` reports blur. The threshold
   (:data:`wsrn.vision._blur.Z_THRESHOLD`) was chosen on the *calibration* split (COIL objects
   45–90, views 0°, 30°, …; Oxford img1–3; Middlebury im0); the *held-out* split is the rest.
   Also the rate at which each threshold would flag the calibration images.
2. **PSF error** of the blind estimate: synthetic linear blur of known length and angle
   (seeded) on Oxford crops and COIL ×2 views, and the 8 Levin et al. kernels on COIL ×2
   (truth: the kernel's equivalent linear PSF, second moments); detection rate, median length
   and angle errors over the detections.
3. **Recognition top-1** on COIL ×2 in-between views (clouds from the sharp views 30° apart,
   20 per view, as ``bench.vision --only levin``): sharp, linear blur of 5, 9, 15 px (seeded
   angles), the 8 Levin kernels; SIFT, MoBIF (blind), MoBIF (predicted PSF: the true PSF with
   10 % length and 3° angle error standing for odometry; for the Levin kernels the kernel's
   equivalent linear PSF, an oracle: a robot cannot predict hand shake).
4. **Oxford bikes**: correct matches (ratio test 0.8, 3 px under the homography) per pair 1–k.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import save, table  # noqa: E402
from bench.vision import kernel_linear_psf  # noqa: E402
from wsrn.vision import (  # noqa: E402
    Recognizer,
    _blur,  # noqa: E402
    apply_motion_blur,
    build_cloud,
    estimate_motion_blur,
    extract,
)
from wsrn.vision._evaluation import project  # noqa: E402
from wsrn.vision._features import _cluster_blur, match_descriptors  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
KNOWN = (5, 7, 9, 13, 14, 18, 24, 26, 39, 43)
UNKNOWN = (45, 48, 49, 54, 55, 60, 62, 65, 71, 90)
CLOUD_ANGLES = tuple(range(0, 360, 30))
TEST_ANGLES = tuple(a for a in range(0, 360, 5) if a % 30)
LINEAR_PX = (5.0, 9.0, 15.0)
#: Odometry error of the predicted PSF (relative length, angle in degrees; standard deviations).
PREDICTION_ERROR = (0.10, 3.0)
MIN_INLIERS = 3
UPSAMPLE = 2
THRESHOLDS = (8.0, 10.0, 11.0, 12.0, 13.0, 14.0, 16.0)


def _coil(o: int, a: int, up: int = UPSAMPLE) -> np.ndarray:
    g = cv2.imread(str(DATA / "coil" / f"obj{o}__{a}.png"), cv2.IMREAD_GRAYSCALE)
    assert g is not None, (o, a)
    return cv2.resize(g, None, fx=up, fy=up, interpolation=cv2.INTER_CUBIC) if up > 1 else g


def _grey(path: Path) -> np.ndarray:
    g = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert g is not None, path
    return g


def _levin() -> list[np.ndarray]:
    from wsrn.camera import load_blur_kernel

    d = DATA / "motion_blur_kernels_levin09"
    return [load_blur_kernel(d / f"kernel_{k:02d}.csv") for k in range(1, 9)] if d.is_dir() else []


def _convolve(grey: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    from scipy.signal import convolve2d

    out = convolve2d(grey.astype(np.float64), kernel, mode="same", boundary="symm")
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _angle_err_deg(a: float, b: float) -> float:
    return float(abs((np.rad2deg(a - b) + 90.0) % 180.0 - 90.0))


# --------------------------------------------------------------------------- 1. false blur


def _sharp_sets(quick: bool) -> dict[str, tuple[str, list[np.ndarray]]]:
    """``{name: (split, images)}`` of sharp real images."""
    step = 60 if quick else 30
    sets: dict[str, tuple[str, list[np.ndarray]]] = {}
    if (DATA / "coil").is_dir():
        for up in (1, 2):
            sets[f"COIL x{up} (objects 45-90)"] = ("calibration", [_coil(o, a, up) for o in UNKNOWN
                                                                    for a in range(0, 360, step)])
            sets[f"COIL x{up} (objects 5-43)"] = ("held-out", [_coil(o, a, up) for o in KNOWN
                                                                for a in range(15, 360, step)])
    ox = DATA / "oxford_affine"
    if ox.is_dir():
        seqs = ("leuven", "graf", "boat")
        sets["Oxford img1-3"] = ("calibration", [_grey(ox / s / f"img{i}.png") for s in seqs for i in (1, 2, 3)])
        sets["Oxford img4-6 + bikes img1"] = ("held-out", [_grey(ox / s / f"img{i}.png") for s in seqs
                                                           for i in (4, 5, 6)] + [_grey(ox / "bikes" / "img1.png")])
    mb = DATA / "middlebury"
    if mb.is_dir():
        scenes = sorted(p for p in mb.iterdir() if p.is_dir())
        sets["Middlebury im0"] = ("calibration", [_grey(s / "im0.png") for s in scenes])
        sets["Middlebury im1"] = ("held-out", [_grey(s / "im1.png") for s in scenes])
    return sets


def false_blur(quick: bool) -> dict:
    rows, sweep_z = [], {}
    for name, (split, images) in _sharp_sets(quick).items():
        win_flags, img_flags, glob_flags, zmax = [], [], [], []
        for im in images:
            labels, psfs, win = _cluster_blur(im)
            d = win.decided()
            win_flags.append(win.blurred()[d])
            img_flags.append(bool(psfs))
            glob_flags.append(estimate_motion_blur(im)[0] > 0)
            zmax.append(float(win.z[d].max()) if d.any() else 0.0)
        wf = np.concatenate(win_flags)
        rows.append({"set": name, "split": split, "images": len(images), "windows": int(wf.size),
                     "false_windows": float(wf.mean()) if wf.size else 0.0,
                     "false_images_mobif": float(np.mean(img_flags)),
                     "false_images_global": float(np.mean(glob_flags)),
                     "max_z": float(max(zmax))})
        sweep_z[name] = (split, zmax)
        print(rows[-1], flush=True)
    sweep = []
    for t in THRESHOLDS:
        row = {"z_threshold": t}
        for name, (_split, zmax) in sweep_z.items():
            row[name] = float(np.mean(np.array(zmax) > t))
        sweep.append(row)
    return {"rows": rows, "threshold": _blur.Z_THRESHOLD, "min_texture": _blur.MIN_TEXTURE,
            "image_rate_by_threshold": sweep}


# --------------------------------------------------------------------------- 2. PSF error


def psf_error(quick: bool) -> list[dict]:
    rng = np.random.default_rng(9)
    bases: list[tuple[str, np.ndarray]] = []
    ox = DATA / "oxford_affine"
    if ox.is_dir():
        for s in ("leuven", "graf", "boat"):
            im = _grey(ox / s / "img1.png")
            bases.append((f"oxford {s}", im[100:484, 100:612]))
    if (DATA / "coil").is_dir():
        bases += [(f"coil {o}", _coil(o, 0)) for o in KNOWN[:: 2 if quick else 1]]
    rows = []
    lengths = (5.0, 9.0, 15.0, 25.0) if quick else (4.0, 5.0, 7.0, 9.0, 12.0, 15.0, 20.0, 25.0)
    for family in ("oxford", "coil"):
        imgs = [im for n, im in bases if n.startswith(family)]
        if not imgs:
            continue
        for length in lengths:
            det, el, ea = [], [], []
            for im in imgs:
                for _ in range(2 if quick else 4):
                    th = float(rng.uniform(0, np.pi))
                    est = estimate_motion_blur(apply_motion_blur(im, length, th))
                    det.append(est[0] > 0)
                    if est[0] > 0:
                        el.append(abs(est[0] - length))
                        ea.append(_angle_err_deg(est[1], th))
            rows.append(_err_row(f"{family} linear", f"{length:g} px", det, el, ea))
            print(rows[-1], flush=True)
    kernels = _levin()
    coil_imgs = [im for n, im in bases if n.startswith("coil")]
    for k, kern in enumerate(kernels, 1):
        truth = kernel_linear_psf(kern)
        det, el, ea = [], [], []
        for im in coil_imgs:
            est = estimate_motion_blur(_convolve(im, kern))
            det.append(est[0] > 0)
            if est[0] > 0:
                el.append(abs(est[0] - truth[0]))
                ea.append(_angle_err_deg(est[1], truth[1]))
        row = _err_row("coil Levin", f"{k:02d} ({truth[0]:.1f} px, {np.rad2deg(truth[1]):.0f} deg)", det, el, ea)
        rows.append(row)
        print(row, flush=True)
    return rows


def _err_row(family: str, case: str, det: list, el: list, ea: list) -> dict:
    return {"images": family, "blur": case, "n": len(det), "detected": float(np.mean(det)),
            "median_length_err_px": float(np.median(el)) if el else None,
            "median_angle_err_deg": float(np.median(ea)) if ea else None}


# --------------------------------------------------------------------------- 3. recognition


def _fn(method: str):
    return lambda img: (lambda f: (f.keypoints, f.descriptors))(extract(img, method))


def recognition(quick: bool) -> list[dict]:
    if not (DATA / "coil").is_dir():
        return []
    t0 = time.perf_counter()
    clouds = {m: [build_cloud([_coil(o, a) for a in CLOUD_ANGLES], f"obj{o}", per_view=20, selection="spread",
                              background_level=55, extract_fn=_fn(m), method=m) for o in KNOWN]
              for m in ("sift", "mobif")}
    recs = {"sift": Recognizer(clouds["sift"], min_inliers=MIN_INLIERS),
            "mobif": Recognizer(clouds["mobif"], min_inliers=MIN_INLIERS, method="mobif")}
    print(f"recognition: clouds in {time.perf_counter() - t0:.0f} s", flush=True)
    angles = TEST_ANGLES[::12] if quick else TEST_ANGLES[::3]
    rng = np.random.default_rng(17)
    conditions: list[tuple[str, object]] = [("sharp", None)]
    conditions += [(f"linear {length:g} px", length) for length in LINEAR_PX]
    conditions += [(f"Levin {k:02d}", kern) for k, kern in enumerate(_levin(), 1)]
    rows = []
    for label, blur in conditions:
        hits = {"sift": [], "mobif_blind": [], "mobif_predicted": []}
        for o in KNOWN:
            for a in angles:
                g = _coil(o, a)
                if blur is None:
                    img, psf = g, (0.0, 0.0)
                elif isinstance(blur, float):
                    th = float(rng.uniform(0, np.pi))
                    img = apply_motion_blur(g, blur, th)
                    psf = (blur * (1 + PREDICTION_ERROR[0] * rng.standard_normal()),
                           th + np.deg2rad(PREDICTION_ERROR[1]) * rng.standard_normal())
                else:
                    img, psf = _convolve(g, blur), kernel_linear_psf(blur)
                for key, feats, rec in (("sift", extract(img, "sift"), recs["sift"]),
                                        ("mobif_blind", extract(img, "mobif"), recs["mobif"]),
                                        ("mobif_predicted", extract(img, "mobif", psf=psf), recs["mobif"])):
                    hits[key].append(rec.recognize_features(feats, img.shape).best == f"obj{o}")
        row = {"condition": label, "views": len(hits["sift"])}
        row.update({f"top1_{k}": float(np.mean(v)) for k, v in hits.items()})
        rows.append(row)
        print(row, flush=True)
    return rows


# --------------------------------------------------------------------------- 4. Oxford bikes


def bikes() -> list[dict]:
    d = DATA / "oxford_affine" / "bikes"
    if not d.is_dir():
        return []
    img1 = _grey(d / "img1.png")
    f1 = {m: extract(img1, m) for m in ("sift", "mobif")}
    rows = []
    for k in range(2, 7):
        img = _grey(d / f"img{k}.png")
        h = np.loadtxt(d / f"H1to{k}p")
        row = {"pair": f"1-{k}", "global_blur": [round(v, 2) for v in estimate_motion_blur(img)]}
        for m in ("sift", "mobif"):
            f2 = extract(img, m)
            mt = match_descriptors(f1[m].descriptors, f2.descriptors, 0.8)
            p = project(h, f1[m].keypoints[mt[:, 0], :2].astype(np.float64)) if len(mt) else np.zeros((0, 2))
            ok = np.linalg.norm(p - f2.keypoints[mt[:, 1], :2], axis=1) < 3.0 if len(mt) else np.zeros(0, bool)
            row[f"{m}_correct"] = int(ok.sum())
            row[f"{m}_keypoints"] = len(f2)
        rows.append(row)
        print(row, flush=True)
    return rows


def main(quick: bool = False) -> dict:
    t0 = time.perf_counter()
    res = {"false_blur": false_blur(quick), "psf_error": psf_error(quick), "recognition": recognition(quick),
           "bikes": bikes()}
    res["wall_s"] = time.perf_counter() - t0
    fb = res["false_blur"]
    for rows in (fb["rows"], fb["image_rate_by_threshold"], res["psf_error"], res["recognition"], res["bikes"]):
        if rows:
            print()
            print(table(rows, list(dict.fromkeys(k for r in rows for k in r))))
    save("blur" + ("_quick" if quick else ""), res)
    return res


if __name__ == "__main__":
    from bench._common import cli

    cli(main)
