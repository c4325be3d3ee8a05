"""Vision figures: COIL recognition vs cloud size, real blur kernels and Oxford (SIFT vs MoBIF),
Middlebury stereo, speed.

    python -m bench.vision [--quick] [--only coil|levin|oxford|middlebury|speed]

The COIL curve is also plotted to ``bench/out/vision_coil_curve.png`` (``_quick.png`` with
``--quick``).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import OUT_DIR as OUT  # noqa: E402
from bench._common import median, save, table  # noqa: E402
from wsrn.vision import (  # noqa: E402
    Recognizer,
    apply_motion_blur,
    build_cloud,
    extract,
    load_calibration,
    stereo_object_distance,
)
from wsrn.vision._evaluation import repeatability_and_matching_score  # noqa: E402
from wsrn.vision._stereo import read_pfm  # noqa: E402
from wsrn.vision._synthetic import cluttered_background, paste_object  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
COIL_OBJECTS = (5, 7, 9, 13, 14, 18, 24, 26, 39, 43, 45, 48, 49, 54, 55, 60, 62, 65, 71, 90)


COIL_CLOUD_ANGLES = tuple(range(0, 360, 30))
#: Every view between the cloud's views: 60 per object.
COIL_TEST_ANGLES = tuple(a for a in range(0, 360, 5) if a % 30)
COIL_PER_VIEW = (3, 5, 10, 20, 40)
#: The robot's case: the object farther than in its photo, partly hidden, motion-blurred.
ROBOT_SCALE = (0.5, 0.8)
ROBOT_OCCLUSION = 0.25
ROBOT_BLUR_PX = (3.0, 7.0)
FRAME = (240, 320)
#: The two set-ups compared: the earlier one and this issue's.
COIL_CONFIGS = {
    "before": {"cloud": {"selection": "spread"}, "rec": {"verification": "ransac"}},
    "after": {"cloud": {"selection": "clutter", "background_level": 55}, "rec": {"verification": "pose"}},
}
MIN_INLIERS = 3


def _coil_view(o: int, a: int) -> np.ndarray:
    img = cv2.imread(str(DATA / "coil" / f"obj{o}__{a}.png"))
    assert img is not None, (o, a)
    return img


#: The robot's case one factor (or two) at a time: (scale range, occlusion, blur range).
ROBOT_FACTORS = {
    "scale 0.5-0.8 only": (ROBOT_SCALE, 0.0, None),
    "occlusion 0.25 only": ((1.0, 1.0), ROBOT_OCCLUSION, None),
    "blur 3-7 px only": ((1.0, 1.0), 0.0, ROBOT_BLUR_PX),
    "scale + occlusion": (ROBOT_SCALE, ROBOT_OCCLUSION, None),
    "scale + blur": (ROBOT_SCALE, 0.0, ROBOT_BLUR_PX),
    "robot (all three)": (ROBOT_SCALE, ROBOT_OCCLUSION, ROBOT_BLUR_PX),
}


def _frame(img: np.ndarray, case: str, rng: np.random.Generator, mask: str = "silhouette") -> np.ndarray:
    """A test frame: the photo itself, pasted into clutter (scale 1), the robot's case, or a
    :data:`ROBOT_FACTORS` variant of it."""
    if case == "clean":
        return img
    if case in ROBOT_FACTORS:
        scale_range, occ, blur = ROBOT_FACTORS[case]
        scale = float(rng.uniform(*scale_range))
    else:
        scale = 1.0 if case == "clutter" else float(rng.uniform(*ROBOT_SCALE))
        occ = ROBOT_OCCLUSION if case == "robot" else 0.0
        blur = ROBOT_BLUR_PX if case == "robot" else None
    size = round(128 * scale)
    xy = (int(rng.integers(0, FRAME[1] - size)), int(rng.integers(0, FRAME[0] - size)))
    frame = paste_object(cluttered_background(FRAME, rng), img, scale, xy, occlusion=occ, rng=rng, mask=mask)[0]
    if blur is not None:
        frame = apply_motion_blur(frame, float(rng.uniform(*blur)), float(rng.uniform(0, np.pi)))
    return frame


def _coil_features(objects, angles, case: str, seed: int, mask: str = "silhouette", **params) -> list:
    """``[(object, Features, shape)]`` of the test frames (features extracted once, reused)."""
    rng = np.random.default_rng(seed)
    out = []
    for o in objects:
        for a in angles:
            f = _frame(_coil_view(o, a), case, rng, mask)
            out.append((o, extract(f, "sift", **params), f.shape))
    return out


def _score(rec: Recognizer, known: list, unknown: list) -> tuple[float, float]:
    """(top-1 on known objects' frames, false detections on unknown objects' frames)."""
    top1 = np.mean([rec.recognize_features(f, sh).best == f"obj{o}" for o, f, sh in known])
    false = np.mean([rec.recognize_features(f, sh).best is not None for _, f, sh in unknown])
    return float(top1), float(false)


def coil(quick: bool) -> dict:
    """COIL: clouds from views 30° apart, tested on all the views in between (issue 4 §3, §6).

    Clean photos, the photo pasted into a 320×240 clutter frame (scale 1), and the robot's
    case (scale 0.5–0.8, a quarter of the object's box occluded by clutter, 3–7 px motion
    blur); top-1 accuracy on 10 known objects and false detections on 10 unknown objects'
    frames of the same kind, against cloud size. ``--quick``: a quarter of the test views
    and three cloud sizes.
    """
    if not (DATA / "coil").is_dir():
        return {}
    known, unknown = COIL_OBJECTS[:10], COIL_OBJECTS[10:]
    angles = COIL_TEST_ANGLES[::4] if quick else COIL_TEST_ANGLES
    per_views = (3, 10, 40) if quick else COIL_PER_VIEW
    t0 = time.perf_counter()
    feats = {
        case: (_coil_features(known, angles, case, 10 + k), _coil_features(unknown, angles, case, 20 + k))
        for k, case in enumerate(("clean", "clutter", "robot"))
    }
    print(f"coil: {len(angles)} test views per object, features in {time.perf_counter() - t0:.0f} s", flush=True)
    rows = []
    for label, cfg in COIL_CONFIGS.items():
        for pv in per_views:
            clouds = [build_cloud([_coil_view(o, a) for a in COIL_CLOUD_ANGLES], f"obj{o}", per_view=pv,
                                  **cfg["cloud"]) for o in known]
            rec = Recognizer(clouds, min_inliers=MIN_INLIERS, **cfg["rec"])
            row = {"setup": label, "per_view": pv, "cloud_kB": float(max(c.nbytes for c in clouds) / 1e3)}
            for case, (kf, uf) in feats.items():
                row[f"top1_{case}"], row[f"false_{case}"] = _score(rec, kf, uf)
            rows.append(row)
            print(row, flush=True)
    ablation = coil_ablation(known, unknown, angles)
    factors = coil_robot_factors(known, unknown, COIL_TEST_ANGLES[::4])
    extras = coil_robot_extras(known, unknown, COIL_TEST_ANGLES[:: 6 if quick else 2])
    plot = _plot_coil(rows, quick)
    return {"curve": rows, "ablation": ablation, "robot_factors": factors, "robot_extras": extras,
            "plot": str(plot), "test_views_per_object": len(angles)}


#: Frame extraction for the small, blurred object: a lower DoG contrast threshold (default 0.04).
ROBOT_FEATURE_PARAMS = {"contrast_threshold": 0.02}
#: Motion blur (photo pixels) the clouds are given as ``virtual_blur_px`` for the robot's case.
ROBOT_VIRTUAL_BLUR_PX = 6.0


def coil_robot_extras(known, unknown, angles) -> list[dict]:
    """Setup "after" plus the two measures aimed at the robot's case, alone and together:
    frames extracted with :data:`ROBOT_FEATURE_PARAMS`, clouds with ``virtual_blur_px``."""
    frames = {}
    for k, case in enumerate(("clutter", "robot")):
        for fp_label, params in (("default", {}), ("low contrast", ROBOT_FEATURE_PARAMS)):
            frames[case, fp_label] = (_coil_features(known, angles, case, 70 + k, **params),
                                      _coil_features(unknown, angles, case, 80 + k, **params))
    cfg = COIL_CONFIGS["after"]
    rows = []
    for pv in (10, 20):
        for blur in (0.0, ROBOT_VIRTUAL_BLUR_PX):
            clouds = [build_cloud([_coil_view(o, a) for a in COIL_CLOUD_ANGLES], f"obj{o}", per_view=pv,
                                  virtual_blur_px=blur, **cfg["cloud"]) for o in known]
            for fp_label, params in (("default", {}), ("low contrast", ROBOT_FEATURE_PARAMS)):
                rec = Recognizer(clouds, min_inliers=MIN_INLIERS, feature_params=params, **cfg["rec"])
                row = {"per_view": pv, "virtual_blur_px": blur, "frame_features": fp_label,
                       "cloud_kB": float(max(c.nbytes for c in clouds) / 1e3)}
                for case in ("clutter", "robot"):
                    row[f"top1_{case}"], row[f"false_{case}"] = _score(rec, *frames[case, fp_label])
                rows.append(row)
                print(row, flush=True)
    return rows


def coil_robot_factors(known, unknown, angles, per_view: int = 20) -> list[dict]:
    """The robot's case taken apart: which of scale, occlusion and blur costs what (setup "after")."""
    cfg = COIL_CONFIGS["after"]
    clouds = [build_cloud([_coil_view(o, a) for a in COIL_CLOUD_ANGLES], f"obj{o}", per_view=per_view,
                          **cfg["cloud"]) for o in known]
    rec = Recognizer(clouds, min_inliers=MIN_INLIERS, **cfg["rec"])
    rows = []
    for k, case in enumerate(ROBOT_FACTORS):
        top1, false = _score(rec, _coil_features(known, angles, case, 50 + k),
                             _coil_features(unknown, angles, case, 60 + k))
        rows.append({"case": case, "per_view": per_view, "top1": top1, "false": false})
        print(rows[-1], flush=True)
    return rows


def coil_ablation(known, unknown, angles, per_view: int = 10) -> list[dict]:
    """What each change contributes, at ``per_view`` descriptors a view, in clutter and the robot's case."""
    steps = [
        ("before (threshold paste mask)", "threshold", {"selection": "spread"}, "ransac"),
        ("+ silhouette paste mask", "silhouette", {"selection": "spread"}, "ransac"),
        ("+ pose verification", "silhouette", {"selection": "spread"}, "pose"),
        ("+ outline keypoints dropped", "silhouette", {"selection": "spread", "background_level": 55}, "pose"),
        ("+ clutter-survival selection", "silhouette", {"selection": "clutter", "background_level": 55}, "pose"),
    ]
    frames = {}
    for mask in ("threshold", "silhouette"):
        for k, case in enumerate(("clutter", "robot")):
            frames[mask, case] = (_coil_features(known, angles, case, 30 + k, mask),
                                  _coil_features(unknown, angles, case, 40 + k, mask))
    rows = []
    for label, mask, cloud_kw, ver in steps:
        clouds = [build_cloud([_coil_view(o, a) for a in COIL_CLOUD_ANGLES], f"obj{o}", per_view=per_view,
                              **cloud_kw) for o in known]
        rec = Recognizer(clouds, min_inliers=MIN_INLIERS, verification=ver)
        row = {"step": label, "per_view": per_view, "cloud_kB": float(max(c.nbytes for c in clouds) / 1e3)}
        for case in ("clutter", "robot"):
            row[f"top1_{case}"], row[f"false_{case}"] = _score(rec, *frames[mask, case])
        rows.append(row)
        print(row, flush=True)
    return rows


def _plot_coil(rows: list[dict], quick: bool) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    colours = {"clean": "tab:blue", "clutter": "tab:orange", "robot": "tab:red"}
    for label, style in (("before", "--"), ("after", "-")):
        rs = [r for r in rows if r["setup"] == label]
        kb = [r["cloud_kB"] for r in rs]
        for case, c in colours.items():
            ax1.plot(kb, [r[f"top1_{case}"] for r in rs], style, marker="o", color=c, label=f"{case}, {label}")
            ax2.plot(kb, [r[f"false_{case}"] for r in rs], style, marker="o", color=c, label=f"{case}, {label}")
    for ax, yl in ((ax1, "top-1 accuracy (known objects)"), (ax2, "false detections (unknown objects)")):
        ax.axvline(70, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("cloud size (kB, largest of the 10; per_view 3 … 40)")
        ax.set_ylabel(yl)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    ax1.legend(fontsize=7, ncol=2)
    fig.suptitle("COIL: clouds from views 30° apart, tested on every view in between"
                 + (" (quick subset)" if quick else ""))
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    p = OUT / ("vision_coil_curve_quick.png" if quick else "vision_coil_curve.png")
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


def oxford(quick: bool) -> list[dict]:
    d = DATA / "oxford_affine"
    if not d.is_dir():
        return []
    rows = []
    for seq in ("bikes",) if quick else ("bikes", "leuven", "graf", "boat"):
        img1 = cv2.imread(str(d / seq / "img1.png"))
        f1 = {m: extract(img1, m) for m in ("sift", "mobif")}
        for k in range(2, 7):
            img = cv2.imread(str(d / seq / f"img{k}.png"))
            h = np.loadtxt(d / seq / f"H1to{k}p")
            row = {"sequence": seq, "pair": f"1-{k}"}
            for m in ("sift", "mobif"):
                rep, ms = repeatability_and_matching_score(f1[m], extract(img, m), h, img.shape)
                row[f"{m}_repeatability"], row[f"{m}_matching_score"] = rep, ms
            rows.append(row)
            print(row, flush=True)
    return rows


LEVIN_DIR = "motion_blur_kernels_levin09"
#: COIL views are 128×128 and the kernels 13–27 px: views are upsampled by this before blurring
#: (the object as seen from closer), for the clouds as well as the test views.
LEVIN_UPSAMPLE = 2


def _levin_kernels() -> list[np.ndarray]:
    from wsrn.camera import load_blur_kernel

    return [load_blur_kernel(DATA / LEVIN_DIR / f"kernel_{k:02d}.csv") for k in range(1, 9)]


def _grey_up(img: np.ndarray) -> np.ndarray:
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return cv2.resize(g, None, fx=LEVIN_UPSAMPLE, fy=LEVIN_UPSAMPLE, interpolation=cv2.INTER_CUBIC)


def _blur(grey: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``scipy.signal.convolve2d(mode="same")`` on the grey image, symmetric borders."""
    from scipy.signal import convolve2d

    out = convolve2d(grey.astype(np.float64), kernel, mode="same", boundary="symm")
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _kernel_shift(kernel: np.ndarray) -> np.ndarray:
    """Homography of the blur: ``convolve2d(mode="same")`` moves the content by the kernel's
    centroid offset from its centre (the Levin kernels are not centred)."""
    ys, xs = np.mgrid[0 : kernel.shape[0], 0 : kernel.shape[1]]
    w = kernel / kernel.sum()
    dx = float((xs * w).sum() - (kernel.shape[1] - 1) / 2)
    dy = float((ys * w).sum() - (kernel.shape[0] - 1) / 2)
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def kernel_linear_psf(kernel: np.ndarray) -> tuple[float, float]:
    """The linear motion PSF with the kernel's second moments: ``(length_px, angle_rad)``.

    A uniform segment of length ``L`` has variance ``L**2 / 12`` along itself, so ``L`` is
    ``sqrt(12 * λmax)`` of the kernel's weighted covariance and the angle that of its main
    axis (image coordinates, y down, in ``[0, pi)``), the convention of
    :func:`~wsrn.vision.extract`'s ``blur``.
    """
    ys, xs = np.mgrid[0 : kernel.shape[0], 0 : kernel.shape[1]].astype(np.float64)
    w = kernel / kernel.sum()
    mx, my = (xs * w).sum(), (ys * w).sum()
    cov = np.array([[((xs - mx) ** 2 * w).sum(), ((xs - mx) * (ys - my) * w).sum()],
                    [((xs - mx) * (ys - my) * w).sum(), ((ys - my) ** 2 * w).sum()]])
    vals, vecs = np.linalg.eigh(cov)
    v = vecs[:, int(np.argmax(vals))]
    return float(np.sqrt(12.0 * vals.max())), float(np.arctan2(v[1], v[0]) % np.pi)


def levin(quick: bool) -> dict:
    """The 8 real camera-shake kernels of Levin et al. 2009 on COIL: MoBIF vs SIFT (issue 4 §6).

    (a) repeatability and matching score of the blurred view's features against the sharp
    view's (ground truth: the kernel's centroid shift); (b) top-1 recognition of blurred
    in-between views (clean photos, no clutter) with clouds built from the sharp views, and
    false detections on blurred views of the unknown objects. Views are grey and upsampled
    ×2 (see :data:`LEVIN_UPSAMPLE`). Methods: ``sift``; ``mobif`` (estimates the blur
    itself, the cloud built with it too); ``mobif_psf``: MoBIF told the kernel's
    equivalent linear PSF (:func:`kernel_linear_psf`; an oracle, not what a robot has), with
    the SIFT cloud (a sharp photo has no blur to adapt to).
    """
    if not (DATA / LEVIN_DIR).is_dir() or not (DATA / "coil").is_dir():
        return {}
    kernels = _levin_kernels()
    known, unknown = COIL_OBJECTS[:10], COIL_OBJECTS[10:]
    rep_angles = (0, 180) if quick else (0, 90, 180, 270)
    test_angles = COIL_TEST_ANGLES[::12] if quick else COIL_TEST_ANGLES[::3]
    built = ("sift", "mobif")
    methods = ("sift", "mobif", "mobif_psf")
    fn = {m: (lambda img, m=m: (lambda f: (f.keypoints, f.descriptors))(extract(img, m))) for m in built}
    clouds = {
        m: [build_cloud([_grey_up(_coil_view(o, a)) for a in COIL_CLOUD_ANGLES], f"obj{o}", per_view=20,
                        selection="spread", background_level=55, extract_fn=fn[m], method=m) for o in known]
        for m in built
    }
    recs = {m: Recognizer(clouds[m], min_inliers=MIN_INLIERS, method=m) for m in built}
    recs["mobif_psf"] = recs["sift"]
    sharp_rep = {(o, a): _grey_up(_coil_view(o, a)) for o in known for a in rep_angles}
    sharp_f = {m: {k: extract(v, m) for k, v in sharp_rep.items()} for m in built}
    sharp_f["mobif_psf"] = sharp_f["sift"]
    rows = []
    for ki, kernel in enumerate([None, *kernels]):
        row: dict = {"kernel": "none (sharp)" if kernel is None else f"{ki:02d} ({kernel.shape[0]}x{kernel.shape[1]})"}
        psf = kernel_linear_psf(kernel) if kernel is not None else (0.0, 0.0)
        if kernel is not None:
            row["linear_psf_px_rad"] = [round(psf[0], 2), round(psf[1], 3)]

        def feats(img: np.ndarray, m: str, psf: tuple[float, float] = psf):
            return extract(img, "mobif", blur=psf) if m == "mobif_psf" else extract(img, m)

        # the blurred images, once per kernel for all methods
        blurred_rep = {} if kernel is None else {k: _blur(v, kernel) for k, v in sharp_rep.items()}
        tests = []
        for objs in (known, unknown):
            for o in objs:
                for a in test_angles:
                    g = _grey_up(_coil_view(o, a))
                    tests.append((o, objs is known, g if kernel is None else _blur(g, kernel)))
        for m in methods:
            if kernel is not None:
                h = _kernel_shift(kernel)
                rep, ms = zip(*(repeatability_and_matching_score(sharp_f[m][k], feats(blurred_rep[k], m), h,
                                                                 v.shape) for k, v in sharp_rep.items()))
                row[f"{m}_repeatability"], row[f"{m}_matching_score"] = float(np.mean(rep)), float(np.mean(ms))
            top1, false = [], []
            for o, is_known, g in tests:
                r = recs[m].recognize_features(feats(g, m), g.shape)
                if is_known:
                    top1.append(r.best == f"obj{o}")
                else:
                    false.append(r.best is not None)
            row[f"{m}_top1"], row[f"{m}_false"] = float(np.mean(top1)), float(np.mean(false))
        rows.append(row)
        print(row, flush=True)
    return {"rows": rows, "upsample": LEVIN_UPSAMPLE, "test_views_per_object": len(test_angles),
            "repeatability_views": len(sharp_rep)}


def middlebury() -> list[dict]:
    d = DATA / "middlebury"
    if not d.is_dir():
        return []
    rows = []
    for scene in sorted(p for p in d.iterdir() if p.is_dir()):
        left, right = cv2.imread(str(scene / "im0.png")), cv2.imread(str(scene / "im1.png"))
        calib = load_calibration(scene / "calib.txt")
        h, w = left.shape[:2]
        crop = left[h // 2 - 120: h // 2 + 120, w // 2 - 120: w // 2 + 120]
        cloud = build_cloud([crop], scene.name, distances=(1.0,), per_view=60, selection="spread")
        res = stereo_object_distance(left, right, calib, cloud)
        gt = read_pfm(scene / "disp0GT.pfm")
        truth = None
        if gt is not None and res.inlier_left_xy is not None and len(res.inlier_left_xy):
            xy = np.round(res.inlier_left_xy).astype(int)
            disp = gt[np.clip(xy[:, 1], 0, h - 1), np.clip(xy[:, 0], 0, w - 1)]
            disp = disp[np.isfinite(disp)]
            if len(disp):
                truth = calib.baseline_m * calib.f_px / (float(np.mean(disp)) + calib.doffs_px)
        row = {"scene": scene.name, "recognised": res.recognised, "distance_m": res.distance_m, "truth_m": truth,
               **res.features}
        if truth and res.distance_m:
            row["error_cm"] = 100 * (res.distance_m - truth)
            row["error_pct"] = 100 * (res.distance_m - truth) / truth
        rows.append(row)
        print(row, flush=True)
    return rows


def speed() -> dict:
    rng = np.random.default_rng(1)
    frame = cv2.resize(cluttered_background((389, 516), rng), (1032, 778))
    cloud_src = [cluttered_background((128, 128), np.random.default_rng(10 + i)) for i in range(18)]
    cloud = build_cloud(cloud_src, "obj", budget_bytes=70_000, per_view=40)
    rec = Recognizer([cloud])
    out = {"cloud_bytes": cloud.nbytes}
    for label, fn in (("opencv_sift_extract", lambda: cv2.SIFT_create().detectAndCompute(
                          cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), None)),
                      ("wsrn_sift_recognize", lambda: rec.recognize(frame)),
                      ("wsrn_mobif_extract", lambda: extract(frame, "mobif"))):
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        out[label + "_s"] = median(ts)
    out["recognize_over_sift"] = out["wsrn_sift_recognize_s"] / out["opencv_sift_extract_s"]
    out["mobif_over_sift"] = out["wsrn_mobif_extract_s"] / out["opencv_sift_extract_s"]
    print(out)
    return out


PARTS = ("coil", "levin", "oxford", "middlebury", "speed")


def main(quick: bool = False, only: str | None = None) -> dict:
    """Run the vision figures (all parts, or ``only`` one); save ``bench/out/vision[_PART][_quick].json``."""
    run = {
        "coil": lambda: coil(quick),
        "levin": lambda: levin(quick),
        "oxford": lambda: oxford(quick),
        "middlebury": middlebury,
        "speed": speed,
    }
    res = {k: run[k]() for k in PARTS if only in (None, k)}
    coil_res = res.get("coil") or {}
    levin_res = res.get("levin") or {}
    for rows in (coil_res.get("curve"), coil_res.get("ablation"), coil_res.get("robot_factors"),
                 coil_res.get("robot_extras"),
                 levin_res.get("rows"), res.get("oxford"),
                 res.get("middlebury")):
        if rows:
            print(table(rows, list(dict.fromkeys(k for r in rows for k in r))))
    save("vision" + (f"_{only}" if only else "") + ("_quick" if quick else ""), res)
    return res


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "))
    ap.add_argument("--quick", action="store_true", help="a subset of the views and cloud sizes")
    ap.add_argument("--only", choices=PARTS, help="run one part")
    args = ap.parse_args()
    main(args.quick, args.only)
