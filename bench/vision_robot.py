"""The robot's case on COIL with real clutter (issue 9 §4, §6): single frames, the defaults
against a plain OpenCV SIFT baseline, and top-1 against the object's size in pixels.

    python -m bench.vision_robot [--quick | --only motion [--quick] | --only time]

Frames (``robot_frames``): a COIL view between the cloud's views (clouds from views 30° apart)
resized to 64–128 px, pasted at a random place into a 320×240 crop of a *real* photograph
(the Oxford affine and Middlebury images in ``shared/data``, randomly rescaled), a quarter of
the object's box covered by another crop of real photograph, and every other frame
motion-blurred (linear, 3–15 px, random direction). The clouds never see these photographs:
their clutter-survival selection uses the synthetic clutter of :mod:`wsrn.vision._synthetic`.
Known objects: COIL 5 … 43 (10); absent objects, for the false detections: 45 … 90 (10), the
same kind of frames.

Baseline: plain OpenCV SIFT (its defaults) keeping every descriptor of all 12 views of an
object (no byte budget); each view matched on its own (Lowe's ratio test 0.8), a RANSAC
similarity (``cv2.estimateAffinePartial2D``, 5 px); an object's score is its best view's
inlier count; detected at 4 inliers or more.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import OUT_DIR as OUT  # noqa: E402
from bench._common import save, table  # noqa: E402
from wsrn.vision import Recognizer, apply_motion_blur, build_cloud  # noqa: E402
from wsrn.vision._synthetic import occluder_box, paste_object  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
KNOWN = (5, 7, 9, 13, 14, 18, 24, 26, 39, 43)
ABSENT = (45, 48, 49, 54, 55, 60, 62, 65, 71, 90)
CLOUD_ANGLES = tuple(range(0, 360, 30))
TEST_ANGLES = tuple(a for a in range(0, 360, 5) if a % 30)
FRAME = (240, 320)
#: The robot's case (issue 9 §6).
ROBOT_SIZE_PX = (64, 128)
ROBOT_OCCLUSION = 0.25
ROBOT_BLUR_PX = (3.0, 15.0)
#: The size curve (issue 9 §4): object sizes in pixels.
SIZE_CURVE_PX = (40, 64, 96, 128)
BASELINE_RATIO = 0.8
BASELINE_RANSAC_PX = 5.0
BASELINE_MIN_INLIERS = 4


def coil_view(o: int, a: int) -> np.ndarray:
    img = cv2.imread(str(DATA / "coil" / f"obj{o}__{a}.png"))
    assert img is not None, (o, a)
    return img


_PHOTOS: list[np.ndarray] = []


def real_photos() -> list[np.ndarray]:
    """The real photographs the clutter is cropped from (Oxford affine, Middlebury)."""
    if not _PHOTOS:
        paths = sorted((DATA / "oxford_affine").glob("*/img*.png")) + sorted((DATA / "middlebury").glob("*/im[01].png"))
        for p in paths:
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is not None:
                _PHOTOS.append(img)
    return _PHOTOS


def real_clutter(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """A ``shape`` crop of a random real photograph, rescaled by 0.4–1.0 first."""
    photos = real_photos()
    img = photos[int(rng.integers(len(photos)))]
    h, w = shape
    s = float(rng.uniform(0.4, 1.0))
    s = max(s, h / img.shape[0], w / img.shape[1])
    ch, cw = int(np.ceil(h / s)), int(np.ceil(w / s))
    y, x = int(rng.integers(0, img.shape[0] - ch + 1)), int(rng.integers(0, img.shape[1] - cw + 1))
    return cv2.resize(img[y : y + ch, x : x + cw], (w, h), interpolation=cv2.INTER_AREA)


def robot_frame(img: np.ndarray, rng: np.random.Generator, size_px: float, blur_px: float | None,
                occlusion: float = ROBOT_OCCLUSION, info: list | None = None,
                psfs: list | None = None) -> np.ndarray:
    """One frame: ``img`` at ``size_px`` in real clutter, occluded, optionally motion-blurred
    (``psfs``, a list, receives its true ``(length, angle)`` or ``None``)."""
    scale = size_px / img.shape[1]
    size = round(img.shape[1] * scale)
    xy = (int(rng.integers(0, FRAME[1] - size)), int(rng.integers(0, FRAME[0] - size)))
    frame, bbox = paste_object(real_clutter(FRAME, rng), img, scale, xy)
    if info is not None:
        info.append((size / img.shape[1], xy, blur_px))
    if occlusion > 0:
        ox, oy, ow, oh = occluder_box(bbox, occlusion, rng)
        frame[oy : oy + oh, ox : ox + ow] = real_clutter((oh, ow), rng)
    if blur_px is not None:
        theta = float(rng.uniform(0, np.pi))
        frame = apply_motion_blur(frame, float(blur_px), theta)
    if psfs is not None:
        psfs.append(None if blur_px is None else (float(blur_px), theta))
    return frame


#: ``robot_scene``: per-frame drift of the object (pixels) and s.d. of its log size.
SCENE_DRIFT_PX = 4
SCENE_DRIFT_LOG_SIZE = 0.03


def robot_scene(o: int, angles, rng: np.random.Generator, blur=ROBOT_BLUR_PX,
                occlusion: float = ROBOT_OCCLUSION) -> list[np.ndarray]:
    """The frames of one scene of the robot case: one real-clutter background and one
    occluder for all of them, the object (COIL ``o`` at the views ``angles``, 64–128 px)
    drifting up to :data:`SCENE_DRIFT_PX` and ~3 % in size a frame, every other frame
    motion-blurred afresh (``blur`` a range, or None)."""
    bg = real_clutter(FRAME, rng)
    size = float(rng.uniform(*ROBOT_SIZE_PX))
    x, y = int(rng.integers(0, FRAME[1] - round(size))), int(rng.integers(0, FRAME[0] - round(size)))
    occ = occ_img = None
    out = []
    for i, a in enumerate(angles):
        size = float(np.clip(size * np.exp(rng.normal(0.0, SCENE_DRIFT_LOG_SIZE)), *ROBOT_SIZE_PX))
        side = round(size)
        x = int(np.clip(x + rng.integers(-SCENE_DRIFT_PX, SCENE_DRIFT_PX + 1), 0, FRAME[1] - side))
        y = int(np.clip(y + rng.integers(-SCENE_DRIFT_PX, SCENE_DRIFT_PX + 1), 0, FRAME[0] - side))
        img = coil_view(o, a)
        frame, bbox = paste_object(bg, img, size / img.shape[1], (x, y))
        if occlusion > 0:
            if occ is None:
                occ = occluder_box(bbox, occlusion, rng)
                occ_img = real_clutter((occ[3], occ[2]), rng)
            ox, oy, ow, oh = occ
            frame[oy : oy + oh, ox : ox + ow] = occ_img[: frame.shape[0] - oy, : frame.shape[1] - ox]
        if blur is not None and i % 2 == 1:
            frame = apply_motion_blur(frame, float(rng.uniform(*blur)), float(rng.uniform(0, np.pi)))
        out.append(frame)
    return out


def robot_frames(objects, angles, seed: int, size_px=ROBOT_SIZE_PX, blur=ROBOT_BLUR_PX,
                 occlusion: float = ROBOT_OCCLUSION, info: list | None = None,
                 psfs: list | None = None) -> list[tuple[int, bool, np.ndarray]]:
    """``[(object, blurred, frame)]``: every other frame blurred (``blur`` a range, or None).
    ``info`` (a list) receives ``(angle, size_px, (x, y), blur_px)`` of each frame, ``psfs``
    each frame's true linear PSF ``(length, angle)`` or ``None``."""
    rng = np.random.default_rng(seed)
    out = []
    k = 0
    for o in objects:
        for a in angles:
            s = float(rng.uniform(*size_px)) if isinstance(size_px, tuple) else float(size_px)
            blurred = blur is not None and k % 2 == 1
            b = float(rng.uniform(*blur)) if blurred else None
            out.append((o, blurred, robot_frame(coil_view(o, a), rng, s, b, occlusion, info, psfs)))
            k += 1
    return out


class Baseline:
    """Plain OpenCV SIFT: every descriptor of every view, per-view ratio test + RANSAC similarity."""

    def __init__(self, objects, angles=CLOUD_ANGLES) -> None:
        self.sift = cv2.SIFT_create()
        self.bf = cv2.BFMatcher(cv2.NORM_L2)
        self.views = []
        for o in objects:
            for a in angles:
                g = cv2.cvtColor(coil_view(o, a), cv2.COLOR_BGR2GRAY)
                kps, desc = self.sift.detectAndCompute(g, None)
                if desc is not None and len(kps) >= 2:
                    self.views.append((f"obj{o}", np.float32([k.pt for k in kps]), desc))
        self.n_desc = sum(v[2].shape[0] for v in self.views)

    def scores(self, frame: np.ndarray) -> dict[str, int]:
        g = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        kps, desc = self.sift.detectAndCompute(g, None)
        out: dict[str, int] = {}
        if desc is None or len(kps) < 2:
            return out
        fxy = np.float32([k.pt for k in kps])
        for name, vxy, vdesc in self.views:
            good = [m[0] for m in self.bf.knnMatch(vdesc, desc, k=2)
                    if len(m) == 2 and m[0].distance < BASELINE_RATIO * m[1].distance]
            n = 0
            if len(good) >= 2:
                src = vxy[[m.queryIdx for m in good]]
                dst = fxy[[m.trainIdx for m in good]]
                cv2.setRNGSeed(0)
                mat, mask = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC,
                                                        ransacReprojThreshold=BASELINE_RANSAC_PX)
                if mat is not None and mask is not None:
                    n = len(np.unique(np.round(dst[mask.ravel().astype(bool)], 1), axis=0))
            out[name] = max(out.get(name, 0), n)
        return out


def _best(scores: dict[str, float], threshold: float) -> str | None:
    if not scores:
        return None
    name, s = max(scores.items(), key=lambda kv: (kv[1], kv[0]))
    return name if s >= threshold else None


def evaluate(rec, known_frames, absent_frames, rec_kw: dict | None = None) -> dict:
    """top-1 (all, sharp, blurred), false detections and per-frame timing of a recognizer."""
    rec_kw = rec_kw or {}
    hits, blurred_hits, sharp_hits = [], [], []
    t = []
    for o, bl, f in known_frames:
        t0 = time.perf_counter()
        best = rec.recognize(f, **rec_kw).best
        t.append(time.perf_counter() - t0)
        ok = best == f"obj{o}"
        hits.append(ok)
        (blurred_hits if bl else sharp_hits).append(ok)
    false = [rec.recognize(f, **rec_kw).best is not None for _, _, f in absent_frames]
    return {"top1": float(np.mean(hits)), "top1_sharp": float(np.mean(sharp_hits)) if sharp_hits else None,
            "top1_blurred": float(np.mean(blurred_hits)) if blurred_hits else None,
            "false": float(np.mean(false)), "s_per_frame": float(np.median(t))}


def evaluate_baseline(base: Baseline, known_frames, absent_frames) -> dict:
    hits, blurred_hits, sharp_hits = [], [], []
    for o, bl, f in known_frames:
        ok = _best(base.scores(f), BASELINE_MIN_INLIERS) == f"obj{o}"
        hits.append(ok)
        (blurred_hits if bl else sharp_hits).append(ok)
    false = [_best(base.scores(f), BASELINE_MIN_INLIERS) is not None for _, _, f in absent_frames]
    return {"top1": float(np.mean(hits)), "top1_sharp": float(np.mean(sharp_hits)) if sharp_hits else None,
            "top1_blurred": float(np.mean(blurred_hits)) if blurred_hits else None,
            "false": float(np.mean(false))}


def sift_time(frames) -> float:
    """Median time of one plain OpenCV SIFT extraction of a frame."""
    sift = cv2.SIFT_create()
    t = []
    for _, _, f in frames:
        t0 = time.perf_counter()
        sift.detectAndCompute(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), None)
        t.append(time.perf_counter() - t0)
    return float(np.median(t))


#: ``wsrn cloud build``'s defaults are the library's (trained selection, 1–5 m ladder, 6 px blur).
CLOUD_DEFAULTS: dict = {}
#: Test views per object: every ``TEST_STEP``-th of the 60 in-between views (quick: 2x sparser).
TEST_STEP = 6


def _clouds(**kw) -> list:
    return [build_cloud([coil_view(o, a) for a in CLOUD_ANGLES], f"obj{o}", **{**CLOUD_DEFAULTS, **kw})
            for o in KNOWN]


def size_curve(rec: Recognizer, angles, seed: int = 300) -> list[dict]:
    """Top-1 / false against the object's size (sharp, occluded, real clutter), on the whole
    frame and on a region around the object (the radio map's guess: the object's box grown by
    its size on each side) upsampled for the expected size."""
    rows = []
    for k, px in enumerate(SIZE_CURVE_PX):
        info_k: list = []
        info_a: list = []
        kf = robot_frames(KNOWN, angles, seed + k, size_px=float(px), blur=None, info=info_k)
        af = robot_frames(ABSENT, angles, seed + 50 + k, size_px=float(px), blur=None, info=info_a)
        row = {"size_px": px}
        row.update({f"{key}_frame": v for key, v in evaluate(rec, kf, af).items() if key in ("top1", "false")})

        def roi_eval(frames, info):
            out = []
            for (o, _, f), (sc, xy, _) in zip(frames, info):
                side = 128 * sc
                roi = (xy[0] - side, xy[1] - side, xy[0] + 2 * side, xy[1] + 2 * side)
                out.append((o, rec.recognize(f, roi=roi, expected_size_px=side).best))
            return out

        rk, ra = roi_eval(kf, info_k), roi_eval(af, info_a)
        row["top1_roi"] = float(np.mean([b == f"obj{o}" for o, b in rk]))
        row["false_roi"] = float(np.mean([b is not None for _, b in ra]))
        rows.append(row)
        print(row, flush=True)
    return rows


def _plot(curve: list[dict], quick: bool) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    px = [r["size_px"] for r in curve]
    ax.plot(px, [r["top1_frame"] for r in curve], "o-", label="top-1, whole frame")
    ax.plot(px, [r["top1_roi"] for r in curve], "s-", label="top-1, region + upsampling")
    ax.plot(px, [r["false_frame"] for r in curve], "o--", color="grey", label="false, whole frame")
    ax.plot(px, [r["false_roi"] for r in curve], "s--", color="k", label="false, region")
    ax.set_xlabel("object size in the frame (px)")
    ax.set_ylabel("rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("COIL in real clutter, 25 % occluded, sharp" + (" (quick)" if quick else ""))
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    p = OUT / ("vision_robot_size_quick.png" if quick else "vision_robot_size.png")
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


#: The odometry error of the "predicted" PSF (relative length, angle in degrees; s.d.), as bench.blur.
PREDICTION_ERROR = (0.10, 3.0)


def blurred_half(clouds, known_frames, known_psfs, absent_frames, absent_psfs, seed: int = 9) -> list[dict]:
    """The blurred half of the robot case: the defaults (SIFT), MoBIF blind and MoBIF with the
    predicted PSF (the true linear PSF with :data:`PREDICTION_ERROR`), all against the same
    (SIFT) clouds; top-1 on the known objects' blurred frames, false on the absent ones'."""
    rng = np.random.default_rng(seed)

    def predicted(p):
        return (p[0] * (1 + PREDICTION_ERROR[0] * rng.standard_normal()),
                p[1] + np.deg2rad(PREDICTION_ERROR[1]) * rng.standard_normal())

    kb = [(f, predicted(p)) for (o, _, f), p in zip(known_frames, known_psfs) if p is not None]
    names = [f"obj{o}" for (o, _, _), p in zip(known_frames, known_psfs) if p is not None]
    ab = [(f, predicted(p)) for (_, _, f), p in zip(absent_frames, absent_psfs) if p is not None]
    sift, blind = Recognizer(clouds), Recognizer(clouds, method="mobif")
    rows = []
    for label, rec, use_psf in (("wsrn defaults (SIFT)", sift, False), ("MoBIF blind", blind, False),
                                ("MoBIF, predicted PSF", sift, True)):
        t = []

        def best(f, p, rec=rec, use_psf=use_psf, t=t):
            t0 = time.perf_counter()
            b = rec.recognize(f, psf=p if use_psf else None).best
            t.append(time.perf_counter() - t0)
            return b

        hits = [best(f, p) == n for (f, p), n in zip(kb, names)]
        false = [best(f, p) is not None for f, p in ab]
        rows.append({"method": label, "frames": len(kb), "top1_blurred": float(np.mean(hits)),
                     "false_blurred": float(np.mean(false)), "s_per_frame": float(np.median(t))})
        print(rows[-1], flush=True)
    return rows


def _test_frames(quick: bool) -> tuple[list, list, list, list]:
    """The known and absent objects' robot frames and their PSFs: ``(kf, kp, af, ap)``."""
    angles = TEST_ANGLES[:: TEST_STEP * (2 if quick else 1)]
    kp: list = []
    ap: list = []
    kf = robot_frames(KNOWN, angles, 1, psfs=kp)
    af = robot_frames(ABSENT, angles, 101, psfs=ap)
    return kf, kp, af, ap


def main_motion(quick: bool = False) -> dict:
    """``--only motion``: the blurred half alone (same frames as :func:`main`)."""
    t0 = time.perf_counter()
    kf, kp, af, ap = _test_frames(quick)
    rows = blurred_half(_clouds(), kf, kp, af, ap)
    print(table(rows, list(rows[0])))
    res = {"blurred_half": rows, "wall_s": time.perf_counter() - t0}
    save("vision_robot_motion" + ("_quick" if quick else ""), res)
    return res


def interleaved_time(n: int = 40) -> dict:
    """``--only time``: median seconds a frame of one plain OpenCV SIFT extraction, of
    ``Recognizer(clouds).recognize`` (the defaults: exemplar channel), of the same clouds with
    ``exemplar=False`` and of the previous default (clouds without templates), interleaved frame
    by frame on the first ``n`` known test frames so that all four see the same machine load."""
    t0 = time.perf_counter()
    kf = _test_frames(False)[0][:n]
    clouds = _clouds()
    recs = {"defaults_s": Recognizer(clouds), "keypoints_only_s": Recognizer(clouds, exemplar=False),
            "previous_default_s": Recognizer(_clouds(exemplar=False))}
    sift = cv2.SIFT_create()
    t: dict = {"opencv_sift_s": [], **{k: [] for k in recs}}
    for _, _, f in kf:
        a = time.perf_counter()
        sift.detectAndCompute(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), None)
        t["opencv_sift_s"].append(time.perf_counter() - a)
        for k, r in recs.items():
            a = time.perf_counter()
            r.recognize(f)
            t[k].append(time.perf_counter() - a)
    out = {k: float(np.median(v)) for k, v in t.items()}
    out.update({k.replace("_s", "_over_sift"): out[k] / out["opencv_sift_s"] for k in recs})
    out["frames"] = len(kf)
    out["wall_s"] = time.perf_counter() - t0
    print(out)
    save("vision_robot_time", out)
    return out


def main(quick: bool = False) -> dict:
    """The robot case (defaults vs the OpenCV baseline), the size curve, the speed ratio."""
    if not (DATA / "coil").is_dir():
        return {}
    t0 = time.perf_counter()
    angles = TEST_ANGLES[:: TEST_STEP * (2 if quick else 1)]
    kf, kp, af, ap = _test_frames(quick)
    clouds = _clouds()
    rec = Recognizer(clouds)
    res = {"exemplar": rec.exemplar, "exemplar_threshold": rec.exemplar_threshold,
           "cloud_bytes": [c.nbytes for c in clouds],
           "exemplar_bytes": [0 if c.exemplars is None else c.exemplars.nbytes for c in clouds],
           "frames_known": len(kf), "frames_absent": len(af), "cloud_kB": max(c.nbytes for c in clouds) / 1e3,
           "recognizer": {"min_inliers": rec.min_inliers, "feature_params": rec.feature_params},
           "cloud_build": clouds[0].build}
    rows = [{"method": "wsrn defaults (exemplar channel + combined decision)", **evaluate(rec, kf, af)}]
    print(rows[-1], flush=True)
    rows.append({"method": "the same clouds, keypoints alone (Recognizer(exemplar=False))",
                 **evaluate(Recognizer(clouds, exemplar=False), kf, af)})
    print(rows[-1], flush=True)
    bare = _clouds(exemplar=False)
    rows.append({"method": "clouds without templates (cloud build --no-exemplar), keypoints: the previous default",
                 "cloud_kB": max(c.nbytes for c in bare) / 1e3, **evaluate(Recognizer(bare), kf, af)})
    print(rows[-1], flush=True)
    base = Baseline(KNOWN)
    rows.append({"method": f"OpenCV SIFT baseline ({base.n_desc} descriptors)", **evaluate_baseline(base, kf, af)})
    print(rows[-1], flush=True)
    t_sift = sift_time(kf)
    res["speed"] = {"opencv_sift_s": t_sift, "recognize_s": rows[0]["s_per_frame"],
                    "recognize_over_sift": rows[0]["s_per_frame"] / t_sift,
                    "keypoints_only_s": rows[1]["s_per_frame"],
                    "keypoints_only_over_sift": rows[1]["s_per_frame"] / t_sift,
                    "previous_default_s": rows[2]["s_per_frame"],
                    "previous_default_over_sift": rows[2]["s_per_frame"] / t_sift}
    res["robot"] = rows
    res["blurred_half"] = blurred_half(clouds, kf, kp, af, ap)
    res["size_curve"] = size_curve(rec, angles)
    res["plot"] = str(_plot(res["size_curve"], quick))
    res["wall_s"] = time.perf_counter() - t0
    print(table(rows, list(dict.fromkeys(k for r in rows for k in r))))
    print(table(res["size_curve"], list(res["size_curve"][0])))
    print(res["speed"])
    save("vision_robot" + ("_quick" if quick else ""), res)
    return res


if __name__ == "__main__":
    import sys

    from bench._common import cli

    if sys.argv[1:3] == ["--only", "motion"]:  # python -m bench.vision_robot --only motion [--quick]
        main_motion("--quick" in sys.argv[3:])
    elif sys.argv[1:3] == ["--only", "time"]:  # python -m bench.vision_robot --only time
        interleaved_time()
    else:
        cli(main)
