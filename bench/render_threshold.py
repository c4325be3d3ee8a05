"""Choosing the recogniser's decision threshold on held-out rendered frames.

    python -m bench.render_threshold

Lit, still rendered frames (the scene of ``bench.render``, another seed): each of the 10 known
COIL objects and each of 10 unknown ones at 1, 2, 3 and 4 m; top-1 on the known ones and false
detections (any object reported) on the unknown ones, for ``min_inliers`` 3, 4 and 6. Its
result fixes ``min_inliers=4`` in ``bench.render``.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np

from bench._common import cli, save
from bench.render import (
    BASE_M,
    CLOUD_ANGLES,
    DATA,
    HEIGHT_M,
    OBJECTS,
    RIG,
    Lighting,
    Motion,
    PlacedObject,
    Recognizer,
    Scene,
    _trial_pose,
    build_cloud,
    builtin_scenario,
    load_coil_appearance,
    render_stereo,
)
from wsrn.vision import extract

UNKNOWN = (45, 48, 49, 54, 55, 60, 62, 65, 71, 90)
THRESHOLDS = (3, 4, 6)


def main(quick: bool = False) -> dict:
    coil = DATA / "coil"
    if not coil.is_dir():
        print("skipped: ../shared/data/coil is absent")
        return {"skipped": "coil absent"}
    t_start = time.perf_counter()
    base = Scene.from_scenario(builtin_scenario("indoor"), [load_coil_appearance(coil, OBJECTS[0], HEIGHT_M)],
                               seed=11, pedestals=False)
    lo, hi = base.room
    apps = {o: load_coil_appearance(coil, o, HEIGHT_M) for o in OBJECTS + UNKNOWN}
    clouds = []
    for o in OBJECTS:
        views = [cv2.resize(apps[o].views[int(a / 5)], None, fx=2.5, fy=2.5, interpolation=cv2.INTER_CUBIC)
                 for a in CLOUD_ANGLES]
        clouds.append(build_cloud(views, f"obj{o}", size_m=(0.2, 0.2, HEIGHT_M), per_view=10,
                                  distances=(1.0, 1.6, 2.5, 4.0), selection="clutter", background_level=55,
                                  virtual_blur_px=6.0))
    recs = {k: Recognizer(clouds, min_inliers=k, feature_params={"contrast_threshold": 0.02}) for k in THRESHOLDS}
    rng = np.random.default_rng(7)
    hits = {k: {"known": [], "unknown": []} for k in THRESHOLDS}
    for d in (1.0, 2.0) if quick else (1.0, 2.0, 3.0, 4.0):
        for kind, ids in (("known", OBJECTS), ("unknown", UNKNOWN)):
            for o in ids:
                obj_xy, pose = _trial_pose(rng, lo, hi, d, base.boxes)
                stand = (tuple(np.r_[obj_xy - 0.06, 0.0]), tuple(np.r_[obj_xy + 0.06, BASE_M]))
                placed = PlacedObject(apps[o], (float(obj_xy[0]), float(obj_xy[1]), BASE_M),
                                      float(rng.uniform(-math.pi, math.pi)), label=0)
                fr = render_stereo(base.with_objects([placed], [*base.boxes, stand]), RIG, pose, Lighting(),
                                   Motion(), rng=int(rng.integers(1 << 31)))
                f = extract(fr.left, "sift", contrast_threshold=0.02)
                for k, r in recs.items():
                    best = r.recognize_features(f, fr.left.shape).best
                    hits[k][kind].append(best == f"obj{o}" if kind == "known" else best is not None)
    rows = [{"min_inliers": k, "top1_known": float(np.mean(hits[k]["known"])),
             "false_detection_unknown": float(np.mean(hits[k]["unknown"]))} for k in THRESHOLDS]
    for r in rows:
        print(r)
    out = {"rows": rows, "wall_s": time.perf_counter() - t_start}
    save("render_threshold", out)
    return out


if __name__ == "__main__":
    cli(main)
