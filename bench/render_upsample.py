"""Choosing the upsampling target of the predicted region on held-out rendered frames.

    python -m bench.render_upsample [--quick]

Development frames, not ``bench.render``'s: ``bench.render_threshold``'s seed (7) and kind of
frame (lit and still, no occluder) in ``bench.render``'s room (photo textures): each of the 10
known COIL objects at 2, 3, 4 and 5 m, and each of 10 unknown ones at 3, 4 and 5 m (nearer, the
expected size is over 125 px and the region is hardly upsampled). The robot's prior
(``bench.render.prior_region``: the radio estimate 0.5 m off per axis, its own seed) gives the
region and the expected size; recognition runs on the region upsampled by
``target / expected_size_px`` (in ``[1, MAX_UPSAMPLE]``) for several targets, given as
multiples of the clouds' recorded ``view_px`` (the photo size their middle distance stands
for), against the whole frame. Top-1 on the known objects, false detections (any object
reported) on the unknown ones. Its result set ``wsrn.vision._recognition.TARGET_VIEW_FACTOR`` (0.8).
"""

from __future__ import annotations

import time

import numpy as np

from bench._common import cli, save, table
from bench.render import (
    HEIGHT_M,
    OBJECTS,
    TEXTURES,
    Lighting,
    Motion,
    Recognizer,
    coil_dir,
    load_coil_appearance,
    prior_region,
    render_trial,
    robot_cloud,
    room_scene,
)
from bench.render_threshold import UNKNOWN
from wsrn.vision._recognition import MAX_UPSAMPLE

#: Targets as multiples of the clouds' recorded view size (0: the region, not upsampled).
FACTORS = (0.0, 0.6, 0.8, 1.0, 1.4)
#: Where the factor matters (nearer, the expected size is over 125 px: hardly upsampled); the
#: unknown objects (false detections) from 3 m on.
DISTANCES = (2.0, 3.0, 4.0, 5.0)
UNKNOWN_FROM_M = 3.0


def main(quick: bool = False) -> dict:
    coil = coil_dir()
    if coil is None:
        return {"skipped": "coil absent"}
    t_start = time.perf_counter()
    base = room_scene(coil, TEXTURES)  # bench.render's room (photo textures), render_threshold's seed
    print("textures:", base.textures, flush=True)
    apps = {o: load_coil_appearance(coil, o, HEIGHT_M) for o in OBJECTS + UNKNOWN}
    clouds = [robot_cloud(apps[o], f"obj{o}") for o in OBJECTS]
    rec = Recognizer(clouds, feature_params={"contrast_threshold": 0.02})
    view_px = float(np.median([c.build["view_px"] for c in clouds]))  # the factors' unit (the records')
    print("clouds' view_px", view_px, flush=True)
    rng = np.random.default_rng(7)
    prior_rng = np.random.default_rng(70)
    variants = ["whole frame", *(f"x{f:g}" for f in FACTORS)]
    trials = []
    distances = (4.0, 5.0) if quick else DISTANCES
    n = 3 if quick else len(OBJECTS)
    for d in distances:
        for kind, ids in (("known", OBJECTS[:n]), ("unknown", UNKNOWN[:n] if d >= UNKNOWN_FROM_M else ())):
            for o in ids:
                fr, _, (obj_xy, pose) = render_trial(base, apps[o], rng, d, Lighting(), Motion(), with_pose=True)
                pr, err = prior_region(obj_xy, pose, prior_rng)
                row = {"distance_m": d, "kind": kind, "object": o, "prior_error_m": err,
                       "expected_px": None if pr is None else pr.expected_size_px}
                target = f"obj{o}"
                cache: dict[float, object] = {}
                for var in variants:
                    t0 = time.perf_counter()
                    if var == "whole frame":
                        best = rec.recognize(fr.left).best
                    elif pr is None:
                        best = None
                    else:
                        f = float(var[1:])
                        u = 1.0 if f == 0 else float(np.clip(f * view_px / pr.expected_size_px, 1.0, MAX_UPSAMPLE))
                        key = round(u, 4)
                        if key not in cache:
                            cache[key] = rec.recognize(fr.left, roi=pr.roi, upsample=u).best
                        best = cache[key]
                    row[var] = (best == target) if kind == "known" else (best is not None)
                    row[var + " s"] = time.perf_counter() - t0
                trials.append(row)
                print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    rows = []
    for var in variants:
        r = {"variant": var, "target_px": "-" if var == "whole frame" else
             ("no upsampling" if var == "x0" else round(float(var[1:]) * view_px))}
        for d in distances:
            sel = [t for t in trials if t["distance_m"] == d and t["kind"] == "known"]
            r[f"top1 {d:g} m"] = float(np.mean([t[var] for t in sel]))
        known = [t for t in trials if t["kind"] == "known"]
        unknown = [t for t in trials if t["kind"] == "unknown"]
        r["top1 all"] = float(np.mean([t[var] for t in known]))
        r["false (unknown)"] = float(np.mean([t[var] for t in unknown]))
        r["s / frame"] = float(np.median([t[var + " s"] for t in trials]))
        rows.append(r)
    text = table(rows, list(rows[0]))
    print(text)
    out = {"rows": rows, "trials": trials, "markdown": text, "view_px": view_px,
           "wall_s": time.perf_counter() - t_start, "textures": base.textures}
    save("render_upsample" + ("_quick" if quick else ""), out)
    return out


if __name__ == "__main__":
    cli(main)
