"""Choosing the recogniser's decision threshold on held-out rendered frames.

    python -m bench.render_threshold

Lit, still rendered frames (the scene of ``bench.render``, another seed): each of the 10 known
COIL objects and each of 10 unknown ones at 1, 2, 3 and 4 m; top-1 on the known ones and false
detections (any object reported) on the unknown ones, for ``min_inliers`` 3, 4 and 6. Its
result fixes ``min_inliers=4`` in ``bench.render``. Also measured on the same frames: the
significance decision the clouds of ``build_cloud`` record (3 inliers, NFA <= 0.1), and the same
with guided matching (``Recognizer(guided=True)``, :mod:`wsrn.vision._guided`); all of these
with the keypoint decision alone (``exemplar=False``). Then the defaults: ``Recognizer(clouds)``,
the exemplar channel's combined decision (:mod:`wsrn.vision._exemplar`), and the previous
default, clouds built without templates (``exemplar=False``) with ``Recognizer(clouds)``.
Each frame's combined log-odds is kept (``margins``) so that the decision's false-detection
rate can be read at any threshold.
"""

from __future__ import annotations

import time

import numpy as np

from bench._common import cli, save
from bench.render import (
    HEIGHT_M,
    OBJECTS,
    Lighting,
    Motion,
    Recognizer,
    coil_dir,
    load_coil_appearance,
    render_trial,
    robot_cloud,
    room_scene,
)
from wsrn.vision import extract

UNKNOWN = (45, 48, 49, 54, 55, 60, 62, 65, 71, 90)
THRESHOLDS = (3, 4, 6)


def main(quick: bool = False) -> dict:
    coil = coil_dir()
    if coil is None:
        return {"skipped": "coil absent"}
    t_start = time.perf_counter()
    base = room_scene(coil)
    apps = {o: load_coil_appearance(coil, o, HEIGHT_M) for o in OBJECTS + UNKNOWN}
    clouds = [robot_cloud(apps[o], f"obj{o}") for o in OBJECTS]
    bare = [robot_cloud(apps[o], f"obj{o}", exemplar=False) for o in OBJECTS]
    ff = {"contrast_threshold": 0.02}
    kw = {"feature_params": ff, "exemplar": False}
    recs = {k: Recognizer(clouds, min_inliers=k, **kw) for k in THRESHOLDS}
    recs["3, NFA <= 0.1"] = Recognizer(clouds, min_inliers=3, max_log_nfa=-1.0, **kw)
    recs["3, NFA <= 0.1, guided"] = Recognizer(clouds, min_inliers=3, max_log_nfa=-1.0, guided=True, **kw)
    recs["previous default: clouds without templates, Recognizer(clouds)"] = Recognizer(bare)
    # the defaults' combined decision (Recognizer(clouds)), at its threshold and at any other:
    # its log-odds on every frame
    thr = Recognizer(clouds).exemplar_threshold
    scorer = Recognizer(clouds, exemplar_threshold=-1e9)
    margins: dict = {"known": [], "unknown": []}
    rng = np.random.default_rng(7)
    hits = {k: {"known": [], "unknown": []} for k in recs}
    for d in (1.0, 2.0) if quick else (1.0, 2.0, 3.0, 4.0):
        for kind, ids in (("known", OBJECTS), ("unknown", UNKNOWN)):
            for o in ids:
                fr, _ = render_trial(base, apps[o], rng, d, Lighting(), Motion())
                f = extract(fr.left, "sift", contrast_threshold=0.02)
                for k, r in recs.items():
                    best = r.recognize_features(f, fr.left.shape, image=fr.left).best
                    hits[k][kind].append(best == f"obj{o}" if kind == "known" else best is not None)
                det = scorer.recognize_features(f, fr.left.shape, image=fr.left).detections
                margins[kind].append({"object": o, "distance_m": d, "best": det[0].object if det else None,
                                      "log_odds": det[0].score if det else None})
    rows = [{"min_inliers": k, "top1_known": float(np.mean(hits[k]["known"])),
             "false_detection_unknown": float(np.mean(hits[k]["unknown"]))} for k in recs]
    rows.insert(0, {"min_inliers": f"defaults: Recognizer(clouds), exemplar channel (log-odds >= {thr:g})",
                    "top1_known": float(np.mean([m["log_odds"] is not None and m["log_odds"] >= thr
                                                 and m["best"] == f"obj{m['object']}" for m in margins["known"]])),
                    "false_detection_unknown": float(np.mean([m["log_odds"] is not None and m["log_odds"] >= thr
                                                              for m in margins["unknown"]]))})
    for r in rows:
        print(r)
    out = {"rows": rows, "exemplar_threshold": thr,
           "cloud_bytes": [c.nbytes for c in clouds], "bare_cloud_bytes": [c.nbytes for c in bare],
           "margins": margins, "wall_s": time.perf_counter() - t_start}
    save("render_threshold", out)
    return out


if __name__ == "__main__":
    cli(main)
