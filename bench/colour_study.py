"""Which colour evidence the combined decision adds (issue 9 §6; a study, not in run_all).

    python -m bench.colour_study [--quick]

The exemplar channel's decision adds, per object, a colour term of the template's window to
its z-score (``wsrn.vision._exemplar.evidence``). This study re-decides the library's own
recognitions on development frames of ``bench.vision_robot``'s generator (not its test
frames: views 20°, 50° … and 10°, 40° …, seeds 2 / 102, "A"; 25°, 55° … and 15°, 45° …,
seeds 3 / 103, "B"; 200 known + 200 absent frames each) with other colour terms, from the same
z-scores, windows and pose-fit inliers:

* the window's mean colour log-likelihood ratio (``FrameColour.llr``, the term before),
* the histogram intersection of the window's middle with the object's colours
  (``FrameColour.intersection``) for several middles and weights,
* with and without the unknown object's competitor (``UNKNOWN_EVIDENCE``).

Each row: top-1 at the threshold that passes 1 % and 2 % of the absent frames (the
threshold is then chosen by ``bench.exemplar_threshold``), and the blurred half at 2 %.
"""

from __future__ import annotations

import time

import numpy as np

from bench._common import cli, save

INNERS = (0.4, 0.5, 0.6, 0.7, 0.8, 1.0)
WEIGHTS = (2.0, 4.0, 6.0, 8.0)
UNKNOWNS = (-np.inf, 8.0, 10.0, 12.0)


def _sets(quick: bool):
    from bench.vision_robot import TEST_ANGLES

    a = TEST_ANGLES[3::6] + (() if quick else TEST_ANGLES[1::6])
    b = TEST_ANGLES[4::6] + TEST_ANGLES[2::6]
    return {"A": (a, 2, 102)} if quick else {"A": (a, 2, 102), "B": (b, 3, 103)}


def collect(angles, seed: int, objects) -> list[dict]:
    """Per frame: each object's z, inliers, mean LLR of its window and the intersections of
    its window's middles (``INNERS``), from one run of the library's recognizer."""
    from bench.vision_robot import _clouds, robot_frames
    from wsrn.vision import Recognizer
    from wsrn.vision import _exemplar as ex
    from wsrn.vision._colour import FrameColour

    rec = Recognizer(_clouds())
    k = len(rec.clouds)
    seen: dict = {}
    orig_evidence, orig_inter = ex.evidence, FrameColour.intersection

    def spy_evidence(z, colour, inliers):
        seen["z"], seen["inliers"] = np.array(z, float), np.array(inliers, float)
        return orig_evidence(z, colour, inliers)

    def spy_inter(fc, model, box, inner=None):
        o = next(i for i, m in enumerate(rec.colour_models) if m is model)
        seen["llr"][o] = fc.llr(o, model, box)
        seen["inter"][o] = [orig_inter(fc, model, box, s) for s in INNERS]
        return orig_inter(fc, model, box) if inner is None else orig_inter(fc, model, box, inner)

    ex.evidence, FrameColour.intersection = spy_evidence, spy_inter
    try:
        rows = []
        for o, blurred, frame in robot_frames(objects, angles, seed):
            seen.clear()
            seen["llr"], seen["inter"] = np.full(k, np.nan), np.full((k, len(INNERS)), np.nan)
            rec.recognize(frame)
            rows.append({"object": f"obj{o}", "blurred": bool(blurred), **{key: v for key, v in seen.items()}})
        return rows, rec.names
    finally:
        ex.evidence, FrameColour.intersection = orig_evidence, orig_inter


def decide(rows: list[dict], names: list[str], colour, weight: float, unknown: float) -> tuple[list, np.ndarray]:
    """``(best object names, log-odds)`` of each frame with colour term ``colour(row)``."""
    from wsrn.vision import _exemplar as ex

    best, lo = [], []
    for r in rows:
        if "z" not in r:
            best.append(None)
            lo.append(-np.inf)
            continue
        z = np.where(np.isfinite(r["z"]), r["z"], -1e9)
        e = z + weight * np.nan_to_num(colour(r)) + ex.W_INLIERS * np.minimum(r["inliers"], ex.INLIER_CAP)
        b, m = ex.posterior_margin(e, unknown=unknown)
        best.append(names[b])
        lo.append(m)
    return best, np.asarray(lo)


def rates(known: list[dict], absent: list[dict], names, colour, weight, unknown) -> dict:
    kb, kl = decide(known, names, colour, weight, unknown)
    _, al = decide(absent, names, colour, weight, unknown)
    right = np.array([b == r["object"] for b, r in zip(kb, known)])
    blurred = np.array([r["blurred"] for r in known])
    top = np.sort(al)[::-1]
    out = {"rank1": float(right.mean())}
    for pct in (1, 2):
        thr = np.nextafter(top[int(len(al) * pct / 100)], np.inf)
        hit = right & (kl >= thr)
        out[f"top1_at_{pct}pct"] = float(hit.mean())
        out[f"threshold_{pct}pct"] = float(thr)
        if pct == 2:
            out["blurred_at_2pct"] = float(hit[blurred].mean())
    return out


def main(quick: bool = False) -> dict:
    from bench.render import coil_dir
    from bench.vision_robot import ABSENT, KNOWN

    if coil_dir() is None:
        return {"skipped": "coil absent"}
    t0 = time.perf_counter()
    data = {}
    for s, (angles, sk, sa) in _sets(quick).items():
        kr, names = collect(angles, sk, KNOWN)
        ar, _ = collect(angles, sa, ABSENT)
        data[s] = (kr, ar)
    variants = {"no colour": (lambda r: 0.0, 0.0, -np.inf),
                "0.5 x mean LLR of the window (before)": (lambda r: r["llr"], 0.5, -np.inf),
                "0.5 x mean LLR, unknown 8": (lambda r: r["llr"], 0.5, 8.0)}
    for i, inner in enumerate(INNERS):
        for w in WEIGHTS:
            variants[f"{w:g} x intersection, middle {inner:g}"] = (lambda r, i=i: r["inter"][:, i], w, -np.inf)
    i6 = INNERS.index(0.6)
    for u in UNKNOWNS[1:]:
        variants[f"6 x intersection, middle 0.6, unknown {u:g}"] = (lambda r: r["inter"][:, i6], 6.0, u)
    rows = []
    for label, (colour, w, u) in variants.items():
        row = {"variant": label}
        for s, (kr, ar) in data.items():
            row[s] = rates(kr, ar, names, colour, w, u)
        rows.append(row)
        print(label, {s: {k: round(v, 3) for k, v in row[s].items() if not k.startswith("threshold")} for s in data})
    res = {"rows": rows, "frames": {s: [len(kr), len(ar)] for s, (kr, ar) in data.items()},
           "wall_s": time.perf_counter() - t0}
    save("colour_study", res)
    return res


if __name__ == "__main__":
    cli(main)
