"""The mission's visual fix on the indoor scenario, with the built-in object looks (no dataset).

    python -m bench.visual_fix [--quick]

The built-in indoor room, its five objects dressed by ``wsrn.camera.appearances_for`` (printed
boxes seeded by their MACs), each object's cloud built as its mote stores it
(``object_cloud``: 18 views 20 degrees apart at 1, 3, 5 m, 10 per image, 70 kB), one
``Recognizer`` holding all five. The robot stands ``d`` metres (rig centre to the object's
axis, on the floor plan) from an object, on a random side of it facing into the room, aimed at
it with a 3 degree (s.d.) error; lit (level 1) or dim (0.2), still or driving (0.3 m/s). Per
trial: one render and one ``object_fix``; the errors are against the drawn surface's depth
(what eq. 8 measures) and the bearing of the object's axis (and of its visible pixels'
centroid) from the left camera. Then the same on smaller rigs (clouds rebuilt for their focal
length), lit and still, and the time of each step.
"""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bench._common import cli, median, save, table  # noqa: E402
from wsrn.camera import (  # noqa: E402
    Lighting,
    Motion,
    Scene,
    StereoRig,
    appearances_for,
    builtin_appearance,
    object_cloud,
    render_stereo,
)
from wsrn.vision import Recognizer, object_fix  # noqa: E402
from wsrn.world import resolve_scenario, segments_cross_box  # noqa: E402

DISTANCES_M = (0.5, 1.0, 1.5, 2.0, 3.0)
#: Frame features: the contrast threshold measured best on rendered frames (bench.render).
FRAME_PARAMS = {"contrast_threshold": 0.02}
MIN_INLIERS = 4  # bench.render_threshold
CONDITIONS = {
    "lit, still": (Lighting(), Motion()),
    "dim, still": (Lighting(level=0.2), Motion()),
    "lit, driving": (Lighting(), Motion(v_m_s=0.3, max_subframe_shift_px=2.0, max_subframes=9)),
    "dim, driving": (Lighting(level=0.2), Motion(v_m_s=0.3, max_subframe_shift_px=2.0, max_subframes=9)),
}
#: Smaller rigs (same field of view): (width, height, f_px).
SMALL_RIGS = ((688, 519, 666.7), (516, 389, 500.0))


def _inside(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float) -> bool:
    return bool(np.all(p > lo - margin) and np.all(p < hi + margin))


def trial_pose(scene: Scene, rig: StereoRig, obj, distance: float, rng: np.random.Generator):
    """A robot pose ``distance`` from ``obj``'s axis (rig centre), facing it, clear of the
    furniture and the walls, with a free line of sight to the object's centre; ``None`` if none."""
    lo, hi = scene.room
    o = np.asarray(obj.position[:2], float)
    into_room = math.atan2(0.5 * (lo[1] + hi[1]) - o[1], 0.5 * (lo[0] + hi[0]) - o[0])
    top = np.r_[o, obj.position[2] + 0.5 * obj.appearance.height_m]
    furniture = scene.boxes[: len(scene.boxes) - sum(1 for x in scene.objects if x.position[2] > 0.02)]
    for _ in range(400):
        bearing = into_room + rng.uniform(-1.2, 1.2)
        heading = bearing + math.pi + rng.normal(0.0, math.radians(3.0))
        mid = o + distance * np.array([math.cos(bearing), math.sin(bearing)])
        robot = mid - rig.forward_m * np.array([math.cos(heading), math.sin(heading)])
        if not (np.all(robot > lo[:2] + 0.3) and np.all(robot < hi[:2] - 0.3)):
            continue
        if any(_inside(robot, b_lo[:2], b_hi[:2], 0.25) or _inside(mid, b_lo[:2], b_hi[:2], 0.05)
               for b_lo, b_hi in furniture):
            continue
        eye = np.r_[mid, rig.height_m]
        if any(bool(segments_cross_box(eye[None], top[None], b_lo, b_hi)[0]) for b_lo, b_hi in furniture):
            continue
        return float(robot[0]), float(robot[1]), float(heading)
    return None


def truth_bearings(frame, rig: StereoRig, pose, obj) -> tuple[float, float | None]:
    """Bearing (left camera, counter-clockwise positive) of the object's axis and of its visible
    pixels' mean column."""
    cl, _ = rig.camera_centres(pose)
    rel = np.asarray(obj.position[:2]) - cl[:2]
    fwd = np.array([math.cos(pose[2]), math.sin(pose[2])])
    right = np.array([math.sin(pose[2]), -math.cos(pose[2])])
    axis = math.atan2(-(rel @ right), rel @ fwd)
    cols = np.nonzero(frame.labels_left == obj.label)[1]
    vis = math.atan2(rig.cx - float(cols.mean()), rig.f_px) if cols.size else None
    return axis, vis


def run_trials(scene, rig, recognizer, names, conditions, distances, seeds, rng) -> list[dict]:
    calib = rig.calibration()
    rows = []
    for cond, (light, motion) in conditions.items():
        for i_d, d in enumerate(distances):
            for s in range(seeds):
                k = (s + i_d) % len(scene.objects)
                obj = scene.objects[k]
                pose = trial_pose(scene, rig, obj, d, rng)
                if pose is None:
                    continue
                t0 = time.perf_counter()
                fr = render_stereo(scene, rig, pose, light, motion, rng=int(rng.integers(1 << 31)))
                t_render = time.perf_counter() - t0
                t0 = time.perf_counter()
                fx = object_fix(fr.left, fr.right, calib, recognizer, names[k])
                t_fix = time.perf_counter() - t0
                truth = next((t for t in fr.objects if t.label == obj.label), None)
                axis, vis = truth_bearings(fr, rig, pose, obj)
                row = {"condition": cond, "distance_m": d, "object": names[k], "pose": pose,
                       "visible_fraction": 0.0 if truth is None else truth.visible_fraction,
                       "surface_depth_m": None if truth is None else truth.surface_depth_m,
                       "subframes": fr.subframes, "render_s": t_render, "fix_s": t_fix,
                       "recognised": fx.recognised, "measured": fx.distance_m is not None, "inliers": fx.inliers,
                       "n_both": fx.n_both, "distance_m_est": fx.distance_m, "bearing_rad": fx.bearing_rad,
                       "sigma_range_m": fx.sigma_range_m, "sigma_bearing_rad": fx.sigma_bearing_rad,
                       "truth_bearing_axis": axis, "truth_bearing_visible": vis}
                if fx.distance_m is not None and truth is not None:
                    row["depth_err_cm"] = 100 * (fx.distance_m - truth.surface_depth_m)
                    row["bearing_err_axis_deg"] = math.degrees(fx.bearing_rad - axis)
                    row["bearing_err_visible_deg"] = None if vis is None else math.degrees(fx.bearing_rad - vis)
                    if fx.bbox_left is not None:  # the alternative: the detection box's centre
                        u = 0.5 * (fx.bbox_left[0] + fx.bbox_left[2])
                        row["bbox_bearing_err_axis_deg"] = math.degrees(math.atan2(rig.cx - u, rig.f_px) - axis)
                rows.append(row)
                print({k_: (round(v, 3) if isinstance(v, float) else v) for k_, v in row.items() if k_ != "pose"},
                      flush=True)
    return rows


def summarise(trials: list[dict], keys: tuple[str, ...]) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for t in trials:
        groups.setdefault(tuple(t[k] for k in keys), []).append(t)
    out = []
    for key, sel in groups.items():
        ok = [t for t in sel if "depth_err_cm" in t]
        r = dict(zip(keys, key))
        r.update({"trials": len(sel), "visible": median([t["visible_fraction"] for t in sel]),
                  "recognised": float(np.mean([t["recognised"] for t in sel])),
                  "measured": len(ok) / len(sel),
                  "median_abs_depth_cm": median([abs(t["depth_err_cm"]) for t in ok]),
                  "max_abs_depth_cm": max([abs(t["depth_err_cm"]) for t in ok], default=float("nan")),
                  "median_abs_bearing_axis_deg": median([abs(t["bearing_err_axis_deg"]) for t in ok]),
                  "median_abs_bearing_visible_deg": median([abs(t["bearing_err_visible_deg"]) for t in ok
                                                            if t["bearing_err_visible_deg"] is not None]),
                  "median_abs_bbox_bearing_axis_deg": median([abs(t["bbox_bearing_err_axis_deg"]) for t in ok
                                                              if "bbox_bearing_err_axis_deg" in t]),
                  "median_sigma_bearing_deg": median([math.degrees(t["sigma_bearing_rad"]) for t in ok]),
                  "bearing_within_2sigma": (float(np.mean([abs(math.radians(t["bearing_err_axis_deg"]))
                                                           <= 2 * t["sigma_bearing_rad"] for t in ok]))
                                            if ok else float("nan")),
                  "depth_within_2sigma": (float(np.mean([abs(t["depth_err_cm"]) <= 200 * t["sigma_range_m"]
                                                         for t in ok])) if ok else float("nan")),
                  "median_sigma_range_cm": median([100 * t["sigma_range_m"] for t in ok]),
                  "render_s": median([t["render_s"] for t in sel]), "fix_s": median([t["fix_s"] for t in sel])})
        out.append(r)
    return out


def build(scenario, rig: StereoRig, **cloud_options) -> tuple[Scene, Recognizer, list[str], dict]:
    apps = appearances_for(scenario)
    scene = Scene.from_scenario(scenario, apps, seed=0)
    names = [o.name for o in scenario.objects]
    t0 = time.perf_counter()
    clouds = [object_cloud(a, name=n, f_px=rig.f_px, **cloud_options) for a, n in zip(apps, names)]
    t_clouds = time.perf_counter() - t0
    rec = Recognizer(clouds, min_inliers=MIN_INLIERS, feature_params=FRAME_PARAMS)
    info = {"cloud_build_s_each": t_clouds / len(clouds), "cloud_kB": [round(c.nbytes / 1e3, 1) for c in clouds],
            "cloud_descriptors": [len(c) for c in clouds]}
    print(info, flush=True)
    return scene, rec, names, info


#: The configuration recommended for the mission (fast): the small rig and spread-selection clouds.
MISSION_RIG = (516, 389, 500.0)


def mission_block(seeds: int, rng: np.random.Generator, selection: str = "clutter") -> dict:
    """The fast configuration (:data:`MISSION_RIG`, clouds with ``selection``), lit and still and
    dim and driving at 1-2 m; saved as ``visual_fix_mission_<selection>``."""
    w, h, f = MISSION_RIG
    rig = StereoRig(width=w, height=h, f_px=f)
    scenario = resolve_scenario("indoor")
    scene, rec, names, info = build(scenario, rig, selection=selection)
    trials = run_trials(scene, rig, rec, names, CONDITIONS, (1.0, 1.5, 2.0), seeds, rng)
    rows = [{"rig": f"{w}x{h}", "cloud": selection, **r} for r in summarise(trials, ("condition", "distance_m"))]
    out = {"rows": rows, "trials": trials, "clouds": info}
    save(f"visual_fix_mission_{selection}", out)
    return out


def timings() -> dict:
    """One of each step, timed (run first, alone): a look, a cloud of each selection, a render
    (still; dim and driving) and an ``object_fix``, on the full and the mission rig."""
    sc = resolve_scenario("indoor")
    t0 = time.perf_counter()
    apps = [builtin_appearance(f"t{o.name}", o.mac + 1, o.size_m) for o in sc.objects]
    out: dict = {"look_s": (time.perf_counter() - t0) / len(apps)}
    scene = Scene.from_scenario(sc, apps, seed=0)
    for w, h, f in ((1032, 778, 1000.0), MISSION_RIG):
        rig, key = StereoRig(width=w, height=h, f_px=f), f"{w}x{h}"
        for sel in ("clutter", "spread"):
            t0 = time.perf_counter()
            object_cloud(apps[0], name=f"timing-{sel}", f_px=f, selection=sel)
            out[f"{key} cloud {sel} s"] = time.perf_counter() - t0
        rec = Recognizer([object_cloud(apps[0], name="timing-clutter", f_px=f, selection="clutter")],
                         min_inliers=MIN_INLIERS, feature_params=FRAME_PARAMS)
        pose = trial_pose(scene, rig, scene.objects[0], 1.5, np.random.default_rng(0))
        for cond in ("lit, still", "dim, driving"):
            t0 = time.perf_counter()
            fr = render_stereo(scene, rig, pose, *CONDITIONS[cond])
            out[f"{key} render {cond} s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            object_fix(fr.left, fr.right, rig.calibration(), rec, "timing-clutter")
            out[f"{key} fix {cond} s"] = time.perf_counter() - t0
    print(out, flush=True)
    return out


def main(quick: bool = False) -> dict:
    t_start = time.perf_counter()
    timing = timings()
    scenario = resolve_scenario("indoor")
    seeds = 2 if quick else 5
    rng = np.random.default_rng(2012)
    rig = StereoRig()
    t0 = time.perf_counter()
    appearances_for(scenario)
    t_looks = time.perf_counter() - t0
    scene, rec, names, info = build(scenario, rig)
    conditions = {k: CONDITIONS[k] for k in (("lit, still", "dim, driving") if quick else CONDITIONS)}
    trials = run_trials(scene, rig, rec, names, conditions, DISTANCES_M, seeds, rng)
    rows = summarise(trials, ("condition", "distance_m"))
    small_rows, small_info = [], {}
    for w, h, f in SMALL_RIGS[-1:] if quick else SMALL_RIGS:
        small = StereoRig(width=w, height=h, f_px=f)
        s_scene, s_rec, s_names, s_info = build(scenario, small)
        small_info[f"{w}x{h}"] = s_info
        st = run_trials(s_scene, small, s_rec, s_names, {"lit, still": CONDITIONS["lit, still"]},
                        (1.0, 1.5, 2.0), seeds, rng)
        for r in summarise(st, ("condition", "distance_m")):
            small_rows.append({"rig": f"{w}x{h}", **r})
        trials += [{**t, "rig": f"{w}x{h}"} for t in st]
    # the cheaper cloud (one extraction per image instead of seven): spatially spread keypoints
    _, f_rec, _, f_info = build(scenario, rig, selection="spread")
    ft = run_trials(scene, rig, f_rec, names, {"lit, still": CONDITIONS["lit, still"]}, (1.0, 2.0, 3.0), seeds, rng)
    spread_rows = [{"cloud": "spread", **r} for r in summarise(ft, ("condition", "distance_m"))]
    trials += [{**t, "cloud": "spread"} for t in ft]
    mission = mission_block(seeds, rng)
    mission_spread = mission_block(seeds, rng, "spread")
    cols = ["condition", "distance_m", "trials", "visible", "recognised", "measured", "median_abs_depth_cm",
            "max_abs_depth_cm", "median_abs_bearing_axis_deg", "median_abs_bearing_visible_deg",
            "median_abs_bbox_bearing_axis_deg", "median_sigma_bearing_deg", "bearing_within_2sigma",
            "median_sigma_range_cm", "depth_within_2sigma", "render_s",
            "fix_s"]
    text = "\n\n".join([table(rows, cols), table(small_rows, ["rig", *cols]), table(spread_rows, ["cloud", *cols]),
                         table(mission["rows"] + mission_spread["rows"], ["rig", "cloud", *cols])])
    print(text)
    out = {"timings": timing, "rows": rows, "small_rig_rows": small_rows, "trials": trials, "markdown": text,
           "looks_s_all": t_looks, "clouds": info, "small_rig_clouds": small_info,
           "spread_rows": spread_rows, "spread_clouds": f_info,
           "wall_s": time.perf_counter() - t_start}
    save("visual_fix", out)
    return out


if __name__ == "__main__":
    cli(main)
