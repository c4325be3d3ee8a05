"""Rendered stereo scenes: stereo distance at 1-5 m and recognition in the robot's case.

    python -m bench.render [--quick | --only lit [--rounds N] | --only motion [--quick]]

``--only lit``: each object twice per distance (20 trials); ``--rounds 1``: once, the frames of
the 10-trial tables measured before issue 9 §4.

The indoor room of the built-in scenario (clutter-textured walls, floor and furniture), a COIL
object standing at a random place in it, the robot's 1032 x 778 stereo rig (f = 1000 px,
b = 12 cm) looking at it from a chosen distance and a random side (so the view drawn is
usually *between* the cloud's views, 30 degrees apart), aimed with a random error of a few
degrees. Conditions: a normally lit, still robot; a dim room (level 0.05: 66 ms exposure,
gain 3) with the robot driving (0.3 m/s, turning 0.15 rad/s) during the exposure; and camera
shake with each of Levin et al.'s 8 real kernels; some trials with a box occluding part of the
object. Needs ../shared/data/coil (and the Levin kernels for the shake condition).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import cli, median, save, table  # noqa: E402
from wsrn.camera import (  # noqa: E402
    Lighting,
    Motion,
    PlacedObject,
    Scene,
    StereoRig,
    load_blur_kernel,
    load_coil_appearance,
    render_stereo,
)
from wsrn.vision import Recognizer, build_cloud, extract, predicted_region, stereo_object_distance  # noqa: E402
from wsrn.world import builtin_scenario, segments_cross_box  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
#: The 10 "known" objects of the vision bench (COIL-100 ids), 0.25 m tall.
OBJECTS = (5, 7, 9, 13, 14, 18, 24, 26, 39, 43)
HEIGHT_M = 0.25
#: The object stands on a 12 cm square stand, its base 0.45 m above the floor (the rig's axes at 0.6 m).
BASE_M = 0.45
CLOUD_ANGLES = range(0, 360, 30)
#: The room's textures in ``main`` (docs/rendering.md): "auto" (real photographs when ../shared/data
#: has them, else the synthetic clutter), "photo" or "synthetic"; ``WSRN_BENCH_TEXTURES=synthetic``
#: gives the table measured before issue 9 §5.
TEXTURES = os.environ.get("WSRN_BENCH_TEXTURES", "auto")
RIG = StereoRig()  # 1032 x 778, f 1000 px, b 0.12 m, axes 0.6 m above the floor


def _conditions(quick: bool) -> dict[str, tuple[Lighting, Motion, tuple[float, ...], int]]:
    """Condition -> (light, motion, distances, number of objects)."""
    all_d = (1.0, 2.0, 3.0, 5.0) if quick else (1.0, 1.5, 2.0, 3.0, 4.0, 5.0)
    out = {
        "lit, still": (Lighting(), Motion(), all_d, 4 if quick else len(OBJECTS)),
        "dim, driving": (Lighting(level=0.05), Motion(v_m_s=0.3, omega_rad_s=0.15, max_subframe_shift_px=2.0,
                                                      max_subframes=12), all_d, 4 if quick else 5),
    }
    kdir = DATA / "motion_blur_kernels_levin09"
    if kdir.is_dir():
        for i in (1, 4) if quick else range(1, 9):
            out[f"shake k{i}"] = (Lighting(), Motion(shake_kernel=load_blur_kernel(kdir / f"kernel_{i:02d}.csv")),
                                  (1.5,), 4 if quick else 5)
    return out


def _trial_pose(rng: np.random.Generator, room_lo, room_hi, distance: float, furniture):
    """An object position and a robot pose ``distance`` from it (optical axes' depth), both in the
    room, the object clear of the furniture and seen past it."""
    for _ in range(1000):
        obj = rng.uniform(room_lo[:2] + 0.5, room_hi[:2] - 0.5)
        bearing = rng.uniform(-math.pi, math.pi)
        heading = bearing + math.pi + rng.normal(0.0, math.radians(4.0))
        # place the rig centre at `distance` from the object along the bearing
        rig = obj + (distance + 0.0) * np.array([math.cos(bearing), math.sin(bearing)])
        robot = rig - RIG.forward_m * np.array([math.cos(heading), math.sin(heading)])
        if not (np.all(robot > room_lo[:2] + 0.3) and np.all(robot < room_hi[:2] - 0.3)):
            continue
        eye = np.r_[rig, RIG.height_m]
        top = np.r_[obj, BASE_M + HEIGHT_M]
        blocked = any(bool(segments_cross_box(eye[None], top[None], lo, hi)[0])
                      or bool(segments_cross_box(np.r_[obj, 0.0][None], top[None], lo - 0.1, hi + 0.1)[0])
                      for lo, hi in furniture)
        if not blocked:
            return obj, (float(robot[0]), float(robot[1]), float(heading))
    raise RuntimeError(f"no pose {distance} m from an object fits in the room")


#: The robot's prior of the object (``bench.render``'s "prior" variant, issue 9 §4): the radio
#: map's estimate, the true position plus a Gaussian error of this s.d. per axis (m): 0.71 m
#: RMS, 0.59 m median (the mission's radio gate and search floors, 0.5 and 0.7 m, are of this
#: size); the robot knows its own pose (the frame's aim error stays in the frame).
PRIOR_SIGMA_M = 0.5
#: The heights the object may occupy, relative to the rig's axes (0.6 m above the floor): it
#: stands on something between the floor and 1 m high (here a 0.45 m stand).
PRIOR_Z_RANGE_M = (-RIG.height_m, 1.0 + HEIGHT_M - RIG.height_m)


def prior_region(obj_xy, pose, rng: np.random.Generator, sigma_m: float = PRIOR_SIGMA_M):
    """The predicted region of the object in the left frame from a radio estimate ``sigma_m``
    (per axis) off (:func:`wsrn.vision.predicted_region`), and the estimate's error (m)."""
    err = rng.normal(0.0, sigma_m, 2)
    est = np.asarray(obj_xy, float) + err
    cam = RIG.camera_centres(pose)[0][:2]
    th = float(pose[2])
    d = est - cam
    rel = (d[0] * math.cos(th) + d[1] * math.sin(th), -d[0] * math.sin(th) + d[1] * math.cos(th))
    pr = predicted_region(rel, np.eye(2) * sigma_m**2, (0.2, 0.2, HEIGHT_M), f_px=RIG.f_px,
                          principal_point=(RIG.cx, RIG.cy), image_size=(RIG.width, RIG.height),
                          z_range_m=PRIOR_Z_RANGE_M)
    return pr, float(np.hypot(*err))


def _occluder(obj_xy: np.ndarray, pose, rng: np.random.Generator):
    """A box between the robot and the object hiding its lower part or a side (20-50 %)."""
    toward = np.array([pose[0], pose[1]]) - obj_xy
    toward /= np.linalg.norm(toward)
    side = np.array([-toward[1], toward[0]])
    c = obj_xy + 0.35 * toward
    if rng.random() < 0.5:  # a low box in front: hides the bottom
        h = BASE_M + float(rng.uniform(0.25, 0.45)) * HEIGHT_M
        lo = np.r_[np.minimum(c - 0.2 * side, c + 0.2 * side) - 0.03, 0.0]
        hi = np.r_[np.maximum(c - 0.2 * side, c + 0.2 * side) + 0.03, h]
    else:  # a post at one side
        off = float(rng.choice([-1, 1])) * 0.06
        p = c + off * side
        lo, hi = np.r_[p - 0.04, 0.0], np.r_[p + 0.04, 1.5]
    return (tuple(lo), tuple(hi))


#: The mission's order ([vision] prior): the predicted region first, the whole frame where it
#: gave no detection (derived from the two variants' rows of the same frame).
PRIOR_THEN_WHOLE = "sift, prior then whole frame"


def prior_then_whole(whole: dict, prior: dict) -> dict:
    """One frame's row for :data:`PRIOR_THEN_WHOLE`: the prior variant's where it detected
    something, else the whole frame's (timings: the prior's, plus the whole frame's then)."""
    assert whole["method"] == "sift" and prior["method"] == "sift, prior"
    seen = prior["recognised_top1"] or prior["false_best"]
    row = dict(prior if seen else whole, method=PRIOR_THEN_WHOLE, upsample=prior["upsample"])
    if not seen:
        row["recognize_s"] = prior["recognize_s"] + whole["recognize_s"]
    return row


def _summarise(sel: list[dict]) -> dict:
    """Recognition rates and stereo errors (cm and % of the true distance) over some trials."""
    r = {"trials": len(sel),
         "top1": float(np.mean([t["recognised_top1"] for t in sel])),
         "wrong_object": float(np.mean([t["false_best"] for t in sel])),
         "detected": float(np.mean([t["detected"] for t in sel]))}
    for key in ("depth_only", "spatial", "detected"):
        ok = [t for t in sel if t[f"{key}_error_cm"] is not None]
        r[f"{key}_measured"] = len(ok) / len(sel)
        r[f"{key}_median_abs_cm"] = median([abs(t[f"{key}_error_cm"]) for t in ok])
        r[f"{key}_median_abs_pct"] = median([abs(t[f"{key}_error_cm"]) / t["truth_depth_m"] for t in ok])
        r[f"{key}_within_10pct"] = sum(abs(t[f"{key}_error_cm"]) <= 10 * t["truth_depth_m"] for t in ok) / len(sel)
    r["detected_median_abs_surface_cm"] = median([abs(t["detected_surface_error_cm"]) for t in sel
                                                  if t["detected_surface_error_cm"] is not None])
    # of the trials where the object was detected: measured from the box match, within 3 % of the axis
    det = [t for t in sel if t["detected"]]
    r["detected_by_box"] = (sum(t.get("detected_distance_source") == "box" for t in det) / len(det)) if det else None
    # the axis' depth (the surface's plus the profile's quarter width and depth), and the
    # surface's own distance against the axis (what eq. 8 alone gives)
    for name, key in (("detected_within_3pct_axis", "detected_axis_error_cm"),
                      ("detected_surface_within_3pct_axis", "detected_error_cm")):
        r[name] = (sum(t.get(key) is not None and abs(t[key]) <= 3 * t["truth_depth_m"] for t in det)
                   / len(det)) if det else None
    r["detected_axis_median_abs_cm"] = median([abs(t["detected_axis_error_cm"]) for t in det
                                               if t.get("detected_axis_error_cm") is not None])
    return r


def coil_dir() -> Path | None:
    """The COIL folder, or ``None`` (with a message) when ../shared/data has none."""
    coil = DATA / "coil"
    if not coil.is_dir():
        print("skipped: ../shared/data/coil is absent")
        return None
    return coil


def room_scene(coil: Path, textures: str = "synthetic") -> Scene:
    """The benches' scene: the built-in indoor room and its furniture, no objects yet."""
    return Scene.from_scenario(builtin_scenario("indoor"), [load_coil_appearance(coil, OBJECTS[0], HEIGHT_M)],
                               seed=11, pedestals=False, textures=textures)


#: Cloud options per descriptor. SIFT: "informative" = survives a paste into clutter (outline
#: keypoints on the black background dropped) plus blurred copies; MoBIF (the descriptor meant
#: for blur): the spread selection, no blurred copies.
CLOUD_OPTIONS = {
    "sift": {"selection": "clutter", "background_level": 55, "virtual_blur_px": 6.0},
    "mobif": {"selection": "spread", "background_level": 55},
}


def profile_size(app) -> tuple[float, float, float]:
    """The object's profile as its mote states it: length and breadth (the widest and the
    narrowest of its views: a convex object's extents along two perpendicular directions are
    the widths seen across them) and height. Only the axis' depth reads the first two
    (:func:`wsrn.vision.axis_offset_m`); the spatial RANSAC's extent is the largest side, the
    0.25 m height here."""
    return float(np.max(app.widths_m)), float(np.min(app.widths_m)), HEIGHT_M


def robot_cloud(app, name: str, method: str = "sift", **build_options):
    """An object's cloud for this rig, from its views 30 degrees apart.

    The photographs stand for about 2.5 m from the rig (a 0.25 m object ~100 px at f = 1000 px);
    upsampled x2.5 they stand for 1 m, and the virtual distances 1, 1.6, 2.5, 4 m cover what the
    robot sees (the paper: photos at 1, 3 and 5 m).
    """
    views = [cv2.resize(app.views[int(a / 5)], None, fx=2.5, fy=2.5, interpolation=cv2.INTER_CUBIC)
             for a in CLOUD_ANGLES]
    return build_cloud(views, name, size_m=profile_size(app), per_view=10, distances=(1.0, 1.6, 2.5, 4.0),
                       method=method, **{**CLOUD_OPTIONS[method], **build_options})


def render_trial(base: Scene, app, rng: np.random.Generator, distance: float, light: Lighting, motion: Motion,
                 occlusion_prob: float = 0.0, with_pose: bool = False):
    """One object on its stand at a random place, the robot ``distance`` from it: (frame, occluded),
    and with ``with_pose`` the object's position and the robot's pose (x, y, heading)."""
    lo, hi = base.room
    obj_xy, pose = _trial_pose(rng, lo, hi, distance, base.boxes)
    occluded = bool(rng.random() < occlusion_prob) if occlusion_prob > 0 else False
    stand = (tuple(np.r_[obj_xy - 0.06, 0.0]), tuple(np.r_[obj_xy + 0.06, BASE_M]))
    boxes = [*base.boxes, stand] + ([_occluder(obj_xy, pose, rng)] if occluded else [])
    placed = PlacedObject(app, (float(obj_xy[0]), float(obj_xy[1]), BASE_M), float(rng.uniform(-math.pi, math.pi)),
                          label=0)
    fr = render_stereo(base.with_objects([placed], boxes), RIG, pose, light, motion, rng=int(rng.integers(1 << 31)))
    return (fr, occluded, (obj_xy, pose)) if with_pose else (fr, occluded)


def main(quick: bool = False, only: str | None = None, rounds: int | None = None) -> dict:
    """All conditions, or ``only="lit"``: the lit, still frames alone (SIFT).

    On the lit, still frames also the "sift, prior" variant: the same frames, recognised in the
    region the robot's radio estimate predicts (:func:`prior_region`, 0.5 m off per axis), cropped
    and upsampled for the expected size; its stereo distance from both images' regions at the
    same factor. ``rounds``: each object this many times per distance on the lit frames
    (default 2 with ``only="lit"``: 20 trials per distance, else 1).
    """
    if rounds is None:
        rounds = 2 if only == "lit" else 1
    coil = coil_dir()
    if coil is None:
        return {"skipped": "coil absent"}
    t_start = time.perf_counter()
    base = room_scene(coil, TEXTURES)
    print("textures:", base.textures, flush=True)
    apps = {o: load_coil_appearance(coil, o, HEIGHT_M) for o in OBJECTS}
    methods = ("sift",) if quick or only == "lit" else ("sift", "mobif")
    clouds = {(m, o): robot_cloud(apps[o], f"obj{o}", m) for m in methods for o in OBJECTS}
    frame_params = {"sift": {"contrast_threshold": 0.02}, "mobif": {}}
    # the library's decision, from the clouds' build records (3 inliers with NFA <= 0.1, or 2 with
    # the object's colours; both chosen on held-out rendered frames, bench.render_threshold)
    recognizers = {m: Recognizer([clouds[(m, o)] for o in OBJECTS], method=m, feature_params=frame_params[m])
                   for m in methods}
    print({f"{m} obj{o}": round(c.nbytes / 1e3, 1) for (m, o), c in clouds.items()}, "kB", flush=True)
    conditions = _conditions(quick)
    if only == "lit":
        conditions = {"lit, still": conditions["lit, still"]}
    rng = np.random.default_rng(2012)
    prior_rng = np.random.default_rng(2014)  # the radio estimate's error: its own stream, the frames unchanged
    sift = cv2.SIFT_create()
    calib = RIG.calibration()
    max_disp = RIG.f_px * RIG.baseline_m / 0.5  # nothing nearer than 0.5 m
    trials = []
    for cond, (light, motion, distances, n_objects) in conditions.items():
        for d in distances:
            for o in OBJECTS[:n_objects] * (rounds if cond == "lit, still" else 1):
                t0 = time.perf_counter()
                fr, occluded, (obj_xy, pose) = render_trial(base, apps[o], rng, d, light, motion, occlusion_prob=0.3,
                                                            with_pose=True)
                t_render = time.perf_counter() - t0
                prior, prior_err = prior_region(obj_xy, pose, prior_rng)
                truth = next((t for t in fr.objects if t.label == 0), None)
                if truth is None:
                    continue
                t0 = time.perf_counter()
                sift.detectAndCompute(cv2.cvtColor(fr.left, cv2.COLOR_BGR2GRAY), None)
                t_cv_sift = time.perf_counter() - t0
                target = f"obj{o}"
                for var in [*methods, *(["sift, prior"] if cond == "lit, still" else [])]:
                    m = var.split(",")[0]
                    if m == "mobif" and cond == "lit, still":
                        continue  # MoBIF is for blur; SIFT's case is the still frame
                    if var == "sift, prior":
                        if prior is None:
                            continue  # never here: the estimate is always in front of the robot
                        # the region the prior predicts, upsampled for the expected size; the right
                        # image's region shifted by the disparities the nearest depth allows
                        t0 = time.perf_counter()
                        x0, y0, x1, y1 = prior.roi
                        fl, img_l, imap = recognizers[m].region_features(fr.left, roi=prior.roi,
                                                                         expected_size_px=prior.expected_size_px)
                        t_extract = time.perf_counter() - t0
                        t0 = time.perf_counter()
                        rec = recognizers[m].recognize_features(fl, fr.left.shape, image=img_l, image_map=imap)
                        t_rec = time.perf_counter() - t0 + t_extract
                        dmax = RIG.f_px * RIG.baseline_m / prior.near_m
                        fr_r = recognizers[m].region_features(fr.right, roi=(max(0.0, x0 - dmax), y0, x1, y1),
                                                              upsample=imap[0])[0]
                        feats = (fl, fr_r)
                        t_extract *= 2
                    else:
                        t0 = time.perf_counter()
                        feats = (extract(fr.left, m, **frame_params[m]), extract(fr.right, m, **frame_params[m]))
                        t_extract = time.perf_counter() - t0
                        t0 = time.perf_counter()
                        rec = recognizers[m].recognize_features(feats[0], fr.left.shape, image=fr.left)
                        t_rec = time.perf_counter() - t0 + t_extract / 2  # one image's extraction + matching
                    det = next((x for x in rec.detections if x.object == target), None)
                    row = {"condition": cond, "method": var, "distance_m": d, "object": o, "occluded": occluded,
                           "visible_fraction": truth.visible_fraction, "truth_depth_m": truth.depth_m,
                           "surface_depth_m": truth.surface_depth_m, "view_deg": truth.view * 5,
                           "subframes": fr.subframes, "render_s": t_render, "cv_sift_s": t_cv_sift,
                           "recognize_s": t_rec, "recognised_top1": rec.best == target, "detected": det is not None,
                           "false_best": rec.best not in (None, target), "prior_error_m": prior_err,
                           "upsample": imap[0] if var == "sift, prior" else 1.0}
                    # stereo: the paper's depth-only RANSAC over all matches (timed: the whole
                    # pipeline, extraction included); ours with the object's extent (spatial);
                    # recognise-then-measure inside the detection's box
                    t0 = time.perf_counter()
                    plain = stereo_object_distance(fr.left, fr.right, calib, clouds[(m, o)], method=m,
                                                   max_disparity_px=max_disp, features=feats)
                    row["stereo_s"] = t_extract + time.perf_counter() - t0  # the whole pair, extraction included
                    results = {"depth_only": plain,
                               "spatial": stereo_object_distance(fr.left, fr.right, calib, clouds[(m, o)], method=m,
                                                                 max_disparity_px=max_disp, spatial=True,
                                                                 features=feats),
                               "detected": None if det is None else stereo_object_distance(
                                   fr.left, fr.right, calib, clouds[(m, o)], method=m, max_disparity_px=max_disp,
                                   spatial=True, region=det.bbox, features=feats)}
                    row["detected_distance_source"] = None if results["detected"] is None else \
                        results["detected"].distance_source
                    for key, res in results.items():
                        dist = None if res is None else res.distance_m
                        row[f"{key}_distance_m"] = dist
                        row[f"{key}_error_cm"] = None if dist is None else 100 * (dist - truth.depth_m)
                        row[f"{key}_surface_error_cm"] = None if dist is None else 100 * (dist - truth.surface_depth_m)
                        axis = None if res is None else res.axis_distance_m
                        row[f"{key}_axis_error_cm"] = None if axis is None else 100 * (axis - truth.depth_m)
                    trials.append(row)
                    print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
                if cond == "lit, still" and trials[-1]["method"] == "sift, prior":
                    trials.append(prior_then_whole(trials[-2], trials[-1]))
    rows = []
    for cond, (_, _, distances, _) in conditions.items():
        for m in [*methods, "sift, prior", PRIOR_THEN_WHOLE]:
            for d in distances:
                sel = [t for t in trials if t["condition"] == cond and t["method"] == m and t["distance_m"] == d]
                if sel:
                    rows.append({"condition": cond, "method": m, "distance_m": d, **_summarise(sel)})
    cols = ["condition", "method", "distance_m", "trials", "top1", "wrong_object", "detected",
            "detected_median_abs_cm", "detected_median_abs_pct", "detected_median_abs_surface_cm",
            "detected_within_10pct", "detected_axis_median_abs_cm", "detected_within_3pct_axis",
            "detected_surface_within_3pct_axis", "detected_by_box", "spatial_within_10pct",
            "depth_only_within_10pct"]
    text = table(rows, cols)
    print(text)
    speed = {}
    for m in [*methods, "sift, prior"]:
        sel = [t for t in trials if t["method"] == m and t["condition"] != "dim, driving"]
        if sel:
            speed[m] = {"cv_sift_one_image_s": median([t["cv_sift_s"] for t in sel]),
                        "recognize_s": median([t["recognize_s"] for t in sel]),
                        "stereo_pair_s": median([t["stereo_s"] for t in sel]),
                        "recognize_over_cv_sift": median([t["recognize_s"] / t["cv_sift_s"] for t in sel]),
                        "stereo_pair_over_cv_sift": median([t["stereo_s"] / t["cv_sift_s"] for t in sel])}
    print("speed", speed)
    out = {"rows": rows, "trials": trials, "markdown": text, "rig": RIG.__dict__, "speed": speed,
           "render_s_median": median([t["render_s"] for t in trials]), "wall_s": time.perf_counter() - t_start,
           "textures": base.textures}
    save(("render" if base.textures == "synthetic" else f"render_{base.textures}") + ("_lit" if only == "lit" else ""),
         out)
    return out


# --------------------------------------------------------------------------- --only motion


#: ``--only motion``: the dim, driving condition (issue 9 §2: the blur the robot's own motion predicts).
MOTION_DISTANCES = (1.0, 1.5, 2.0, 3.0)
MOTION_RANGE_ERROR = 0.2  # the radio map's range to the target: relative error (s.d.)


def motion_main(quick: bool = False) -> dict:
    """SIFT, MoBIF (blind) and MoBIF with the PSF predicted from the robot's motion on the dim,
    driving frames at 1-3 m, all against the SIFT clouds (frames at contrast 0.02, 4 inliers,
    the keypoint decision), and the library's defaults on the same frames (``defaults``:
    ``Recognizer(clouds).recognize(left)``, the exemplar channel and combined decision;
    ``defaults_predicted_range``: the same with the predicted PSF for its keypoints).

    "predicted": :class:`wsrn.vision._blur.EgoMotion` from the renderer's (v, omega) and the
    frame's exposure, the rig's f and mounting offset, the translation part at the nominal 2 m
    depth; "predicted + range": at the target's true depth with a 20 % (s.d.) error, standing
    for the radio map's range.
    """
    from wsrn.vision._blur import EgoMotion

    coil = coil_dir()
    if coil is None:
        return {"skipped": "coil absent"}
    t_start = time.perf_counter()
    base = room_scene(coil)
    apps = {o: load_coil_appearance(coil, o, HEIGHT_M) for o in OBJECTS}
    clouds = {o: robot_cloud(apps[o], f"obj{o}", "sift") for o in OBJECTS}
    rec = Recognizer([clouds[o] for o in OBJECTS], method="sift", feature_params={"contrast_threshold": 0.02},
                     min_inliers=4, exemplar=False)
    rec_default = Recognizer([clouds[o] for o in OBJECTS])
    light, motion = Lighting(level=0.05), Motion(v_m_s=0.3, omega_rad_s=0.15, max_subframe_shift_px=2.0,
                                                 max_subframes=12)
    n_objects = 3 if quick else 5  # 5 objects x 4 distances: about 15 min on the shared 2-core VM
    rng = np.random.default_rng(2013)
    calib = RIG.calibration()
    max_disp = RIG.f_px * RIG.baseline_m / 0.5
    variants = ("sift", "mobif_blind", "mobif_predicted", "mobif_predicted_range", "defaults",
                "defaults_predicted_range")
    trials = []
    for d in MOTION_DISTANCES:
        for o in OBJECTS[:n_objects]:
            fr, occluded = render_trial(base, apps[o], rng, d, light, motion, occlusion_prob=0.3)
            truth = next((t for t in fr.objects if t.label == 0), None)
            if truth is None:
                continue
            rng_err = float(rng.standard_normal())
            target = f"obj{o}"
            for var in variants:
                t0 = time.perf_counter()
                if var.startswith("defaults"):
                    ego = None if var == "defaults" else EgoMotion(
                        motion.v_m_s, motion.omega_rad_s, fr.exposure_s, f_px=RIG.f_px,
                        principal_point=(RIG.cx, RIG.cy), forward_m=RIG.forward_m,
                        depth_m=max(0.3, truth.depth_m * (1 + MOTION_RANGE_ERROR * rng_err)))
                    r = rec_default.recognize(fr.left, motion=ego)
                    t_ex = time.perf_counter() - t0
                    det = next((x for x in r.detections if x.object == target), None)
                    st = None if det is None else stereo_object_distance(
                        fr.left, fr.right, calib, clouds[o], max_disparity_px=max_disp, spatial=True,
                        region=det.bbox)
                    feats = None
                elif var == "sift":
                    feats = [rec.extract_frame(im) for im in (fr.left, fr.right)]
                elif var == "mobif_blind":
                    feats = [extract(im, "mobif", contrast_threshold=0.02) for im in (fr.left, fr.right)]
                else:
                    depth = None if var == "mobif_predicted" else max(0.3, truth.depth_m * (1 + MOTION_RANGE_ERROR
                                                                                           * rng_err))
                    ego = EgoMotion(motion.v_m_s, motion.omega_rad_s, fr.exposure_s, f_px=RIG.f_px,
                                    principal_point=(RIG.cx, RIG.cy), forward_m=RIG.forward_m, depth_m=depth)
                    feats = [rec.extract_frame(im, motion=ego) for im in (fr.left, fr.right)]
                if feats is not None:
                    t_ex = (time.perf_counter() - t0) / 2
                    r = rec.recognize_features(feats[0], fr.left.shape)
                    det = next((x for x in r.detections if x.object == target), None)
                    st = None if det is None else stereo_object_distance(
                        fr.left, fr.right, calib, clouds[o], max_disparity_px=max_disp, spatial=True,
                        region=det.bbox, features=tuple(feats))
                dist = None if st is None else st.distance_m
                row = {"method": var, "distance_m": d, "object": o, "occluded": occluded,
                       "exposure_s": fr.exposure_s, "truth_depth_m": truth.depth_m, "extract_s": t_ex,
                       "recognised_top1": r.best == target, "false_best": r.best not in (None, target),
                       "inliers": 0 if det is None else det.inliers,
                       "distance_source": None if st is None else st.distance_source,
                       "error_cm": None if dist is None else 100 * (dist - truth.depth_m),
                       "axis_error_cm": None if st is None or st.axis_distance_m is None
                       else 100 * (st.axis_distance_m - truth.depth_m)}
                trials.append(row)
                print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    rows = []
    for var in variants:
        for d in MOTION_DISTANCES:
            sel = [t for t in trials if t["method"] == var and t["distance_m"] == d]
            if not sel:
                continue
            ok = [t for t in sel if t["error_cm"] is not None]
            rows.append({"method": var, "distance_m": d, "trials": len(sel),
                         "top1": float(np.mean([t["recognised_top1"] for t in sel])),
                         "wrong_object": float(np.mean([t["false_best"] for t in sel])),
                         "median_inliers": median([t["inliers"] for t in sel]),
                         "within_10pct": sum(abs(t["error_cm"]) <= 10 * t["truth_depth_m"] for t in ok) / len(sel),
                         # of the recognitions: the axis' depth within 3 % of the axis
                         "axis_within_3pct": (sum(t["axis_error_cm"] is not None and abs(t["axis_error_cm"])
                                                  <= 3 * t["truth_depth_m"] for t in sel if t["recognised_top1"])
                                              / n_rec) if (n_rec := sum(t["recognised_top1"] for t in sel)) else None,
                         "extract_s": median([t["extract_s"] for t in sel])})
        sel = [t for t in trials if t["method"] == var]
        rows.append({"method": var, "distance_m": "1-3", "trials": len(sel),
                     "top1": float(np.mean([t["recognised_top1"] for t in sel])),
                     "wrong_object": float(np.mean([t["false_best"] for t in sel]))})
    text = table(rows, ["method", "distance_m", "trials", "top1", "wrong_object", "median_inliers", "within_10pct",
                        "axis_within_3pct", "extract_s"])
    print(text)
    out = {"rows": rows, "trials": trials, "markdown": text, "wall_s": time.perf_counter() - t_start}
    save("render_motion" + ("_quick" if quick else ""), out)
    return out


if __name__ == "__main__":
    import sys

    if sys.argv[1:3] == ["--only", "motion"]:  # python -m bench.render --only motion [--quick]
        motion_main("--quick" in sys.argv[3:])
    elif sys.argv[1:3] == ["--only", "lit"]:  # python -m bench.render --only lit [--rounds N]: the lit, still frames
        rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else None
        main(only="lit", rounds=rounds)
    else:
        cli(main)
