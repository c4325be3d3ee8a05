"""The exemplar channel's decision threshold, on development frames of both kinds (issue 9 §6).

    python -m bench.exemplar_threshold

The combined decision's log-odds (``Recognizer(clouds, exemplar_threshold=-1e9)``: every
frame's best object and its log-odds) of the library's default clouds on

* ``bench.exemplar_study``'s development frames of ``bench.vision_robot``'s generator (200 known
  + 200 absent COIL frames, other views and seeds than the bench's test frames), and
* development rendered frames of ``bench.render_threshold``'s scene (its 10 known and 10 unknown
  objects at 1–4 m, another seed than its held-out frames: 40 + 40).

For each, the lowest threshold with at most 2 % of the absent (unknown) frames at or above it,
and the same on the two pooled (240 absent frames), which rounded up to 0.1 is the default
(:data:`wsrn.vision._exemplar.DEFAULT_THRESHOLD`): 40 rendered frames alone cannot resolve 2 %
(one frame is 2.5 %).
"""

from __future__ import annotations

import time

import numpy as np

from bench._common import cli, save

#: The rendered development frames' seed (bench.render_threshold's held-out frames use 7).
RENDER_DEV_SEED = 8
FALSE_BUDGET = 0.02


def threshold_for(absent: list[float], budget: float = FALSE_BUDGET) -> float:
    """The lowest threshold with at most ``budget`` of ``absent`` at or above it."""
    s = np.sort(np.asarray(absent, dtype=np.float64))[::-1]
    allowed = int(np.floor(budget * len(s) + 1e-9))
    return float(np.nextafter(s[allowed], np.inf)) if allowed < len(s) else -np.inf


def _coil() -> dict:
    from bench.exemplar_study import DEV_SETS, frames_of
    from bench.vision_robot import _clouds
    from wsrn.vision import Recognizer

    rec = Recognizer(_clouds(), exemplar_threshold=-1e9)
    out: dict = {"known": [], "absent": []}
    for views, sk, sa in DEV_SETS:
        kf, af = frames_of(views, sk, sa)
        for kind, frames in (("known", kf), ("absent", af)):
            for o, _, f in frames:
                d = rec.recognize(f).detections
                out[kind].append({"object": int(o), "best": d[0].object if d else None,
                                  "log_odds": d[0].score if d else -np.inf})
    return out


def _rendered() -> dict:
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
    from bench.render_threshold import UNKNOWN
    from wsrn.vision import extract

    coil = coil_dir()
    base = room_scene(coil)
    apps = {o: load_coil_appearance(coil, o, HEIGHT_M) for o in OBJECTS + UNKNOWN}
    rec = Recognizer([robot_cloud(apps[o], f"obj{o}") for o in OBJECTS], exemplar_threshold=-1e9)
    rng = np.random.default_rng(RENDER_DEV_SEED)
    out: dict = {"known": [], "absent": []}
    for d in (1.0, 2.0, 3.0, 4.0):
        for kind, ids in (("known", OBJECTS), ("absent", UNKNOWN)):
            for o in ids:
                fr, _ = render_trial(base, apps[o], rng, d, Lighting(), Motion())
                f = extract(fr.left, "sift", contrast_threshold=0.02)
                det = rec.recognize_features(f, fr.left.shape, image=fr.left).detections
                out[kind].append({"object": int(o), "distance_m": d, "best": det[0].object if det else None,
                                  "log_odds": det[0].score if det else -np.inf})
    return out


def _rates(rec: dict, thr: float) -> dict:
    hit = [r["log_odds"] >= thr and r["best"] == f"obj{r['object']}" for r in rec["known"]]
    return {"top1": float(np.mean(hit)), "false": float(np.mean([r["log_odds"] >= thr for r in rec["absent"]]))}


def main(quick: bool = False) -> dict:
    from wsrn.vision._exemplar import DEFAULT_THRESHOLD

    t0 = time.perf_counter()
    sets = {"coil_development": _coil(), "rendered_development": _rendered()}
    thr = {k: threshold_for([r["log_odds"] for r in v["absent"]]) for k, v in sets.items()}
    thr["pooled"] = threshold_for([r["log_odds"] for v in sets.values() for r in v["absent"]])
    chosen = float(np.ceil(thr["pooled"] * 10 - 1e-9) / 10)
    res = {"thresholds": thr, "chosen": chosen, "default": DEFAULT_THRESHOLD,
           "at_chosen": {k: _rates(v, chosen) for k, v in sets.items()},
           "at_default": {k: _rates(v, DEFAULT_THRESHOLD) for k, v in sets.items()},
           "records": sets, "wall_s": time.perf_counter() - t0}
    print({k: res[k] for k in ("thresholds", "chosen", "default", "at_chosen", "at_default", "wall_s")})
    save("exemplar_threshold", res)
    return res


if __name__ == "__main__":
    cli(main)
