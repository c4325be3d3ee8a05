"""Feasibility study (issue 9 §6): exemplar whitened-HOG detection (:mod:`wsrn.vision._exemplar`)
as a second evidence channel beside the keypoint recognizer, on bench.vision_robot's case.

    python -m bench.exemplar_study [--test | --time]

What it measures, on the same frames, each decided with a threshold that gives ≤ 2 % false
detections on the *development* absent frames (the threshold is then kept for the test):

* the new channel alone (best object's background z-score of its best template window),
* the keypoint recognizer alone (``Recognizer(clouds)``: its own decision, unchanged),
* combinations: the exemplar score plus the colour log-likelihood ratio of the exemplar's box
  and the keypoint fit's inliers, and "keypoints, else exemplar".

Data discipline. Templates come only from each object's 12 cloud views (what ``build_cloud``
sees), pasted into the project's *synthetic* clutter (:mod:`wsrn.vision._synthetic`); the
background statistics (μ, Γ) from synthetic clutter too, never from the Oxford / Middlebury
photographs of the frames. Development frames: bench.vision_robot's generator with other
views and seeds (views 20°, 50°, … with seeds 2 / 102, and 25°, 55°, … with seeds 3 / 103;
200 + 200 frames); every choice (variant, weights, thresholds) is made on them. ``--test``
evaluates the chosen settings once on bench.vision_robot's own frames (views 5°, 35°, …,
seeds 1 / 101; 100 + 100 frames).

Time (``--time``, also part of ``--test``): the per-frame medians of the exemplar channel
(pyramid HOG + all templates + the boxes' colour) and of the keypoint recognizer, against one
plain OpenCV SIFT extraction, interleaved on the same test frames.

The records (keypoint evidence, every template's best score a frame) are cached under
``bench/out/exemplar``; the development's comparisons (other banks: ``VARIANTS``, other
decisions) were made on them (docs/BENCHMARKS.md "Exemplar study").
"""

from __future__ import annotations

import os
import pickle
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import OUT_DIR, save  # noqa: E402
from bench.vision_robot import (  # noqa: E402
    ABSENT,
    CLOUD_ANGLES,
    FRAME,
    KNOWN,
    ROBOT_BLUR_PX,
    ROBOT_SIZE_PX,
    TEST_ANGLES,
    TEST_STEP,
    coil_view,
    robot_frames,
)
from wsrn.vision import DescriptorCloud, Recognizer, apply_motion_blur, build_cloud  # noqa: E402
from wsrn.vision import _exemplar as ex  # noqa: E402
from wsrn.vision._colour import FrameColour  # noqa: E402
from wsrn.vision._synthetic import cluttered_background  # noqa: E402

OUT = OUT_DIR / "exemplar"
#: The false-detection budget (issue 9 §6).
FALSE_BUDGET = 0.02
#: Development frames: (views, known seed, absent seed).
DEV_SETS = ((TEST_ANGLES[3::TEST_STEP], 2, 102), (TEST_ANGLES[5::TEST_STEP], 3, 103))
TEST_SET = (TEST_ANGLES[::TEST_STEP], 1, 101)
#: Synthetic clutter for the template pastes (seeds far from any other use; the statistics'
#: are the library's, ``ex.STATS_SEEDS``).
PASTE_SEED = 60_000
N_PASTES = 16
#: Blur of the blurred pastes, template pixels (the frames' 3–15 px at 64–128 px objects is
#: 1.5–15 px at the template's 64 px).
PASTE_BLUR = (2.0, 12.0)


# ----------------------------------------------------------------------------- the channel

def clutter_statistics(cell: int = ex.CELL, n: int = ex.TEMPLATE_CELLS) -> ex.BackgroundStats:
    """μ, Γ from synthetic clutter frames, resized like the pyramid's levels and half of them
    motion-blurred like the robot's frames: the library's :func:`~wsrn.vision._exemplar.robot_statistics`
    (the same 60 seeds, frame size, object sizes and blur this study used to compute here)."""
    return ex.robot_statistics(cell, n)


def paste_backgrounds(k: int, side: int, seed: int) -> list[np.ndarray]:
    return [cluttered_background((side, side), seed + i) for i in range(k)]


def exemplars(variant: str, cell: int = ex.CELL, n: int = ex.TEMPLATE_CELLS) -> tuple[list, list, list]:
    """The known objects' exemplar features ``x`` (cached): ``(xs, obj, view)``.

    ``sharp``: 16 sharp pastes a view; ``mixed``: half of them blurred; ``two``: a sharp and
    a blurred template a view."""
    path = OUT / f"exemplars_{variant}_c{cell}_n{n}.pkl"
    if path.exists():
        return pickle.loads(path.read_bytes())
    side = (n + 2) * cell
    rng = np.random.default_rng(PASTE_SEED + 1)
    xs, obj, view = [], [], []
    for oi, o in enumerate(KNOWN):
        for vi, a in enumerate(CLOUD_ANGLES):
            img = coil_view(o, a)
            bgs = paste_backgrounds(N_PASTES, side, PASTE_SEED + 100 * (oi * len(CLOUD_ANGLES) + vi))
            blurs = [float(rng.uniform(*PASTE_BLUR)) for _ in range(N_PASTES)]
            if variant in ("sharp", "two"):
                xs.append(ex.exemplar_mean(img, bgs, n, cell, (None,), rng))
                obj.append(oi)
                view.append(vi)
            if variant == "mixed":
                xs.append(ex.exemplar_mean(img, bgs, n, cell, [None if i % 2 == 0 else b for i, b in enumerate(blurs)],
                                           rng))
                obj.append(oi)
                view.append(vi)
            if variant == "two":
                xs.append(ex.exemplar_mean(img, bgs, n, cell, blurs, rng))
                obj.append(oi)
                view.append(vi)
    res = (xs, obj, view)
    path.write_bytes(pickle.dumps(res))
    return res


def _spec(variant: str) -> tuple[str, str, float, int, int]:
    """``"mixed"``, ``"two_obj"``, ``"mixed@lam0.03"``, ``"mixed@oct6"``, ``"mixed@q4"`` →
    (exemplars, negatives, λ, pyramid levels an octave, bits a quantised value)."""
    head, *opts = variant.split("@")
    base, _, neg = head.partition("_")
    lam, per_oct, bits = ex.LAMBDA, 4, 8
    for o in opts:
        if o.startswith("lam"):
            lam = float(o[3:])
        elif o.startswith("oct"):
            per_oct = int(o[3:])
        elif o.startswith("q"):
            bits = int(o[1:])
    return base, ("objects" if neg == "obj" else "background"), lam, per_oct, bits


def scales_of(variant: str) -> list[float]:
    return ex.pyramid_scales(ROBOT_SIZE_PX, per_octave=_spec(variant)[3])


def bank(variant: str, cell: int = ex.CELL, n: int = ex.TEMPLATE_CELLS, quantised: bool = True) -> ex.ExemplarBank:
    """The LDA templates, from the uint8-quantised exemplars (what the radio would carry).
    ``variant``: the exemplars' (:func:`exemplars`), with ``_obj`` the other known objects as
    the negative class (``ExemplarBank.from_exemplars(negatives="objects")``), ``@lamX`` the
    ridge λ, ``@octN`` N pyramid levels an octave (see :func:`_spec`)."""
    base, neg, lam, _, bits = _spec(variant)
    st = clutter_statistics(cell, n)
    xs, obj, view = exemplars(base, cell, n)
    if quantised:
        xs = [ex.dequantise(*ex.quantise(x, bits)) for x in xs]
    return ex.ExemplarBank.from_exemplars(xs, obj, view, st, lam, negatives=neg)


def bytes_per_object(variant: str, n: int = ex.TEMPLATE_CELLS) -> int:
    """Radio bytes of an object's exemplars: ``n·n·D`` values of ``bits`` (packed) and a
    float32 scale a template."""
    per_view = 2 if variant.startswith("two") else 1
    bits = _spec(variant)[4]
    return len(CLOUD_ANGLES) * per_view * (int(np.ceil(n * n * ex.N_FEATURES * bits / 8)) + 4)


def calibration_frames(seed: int = PASTE_SEED + 7) -> list[tuple[int, np.ndarray]]:
    """Synthetic robot frames for the templates' calibration: each known object's cloud
    views (the exemplars' own photos) at 64–128 px in *synthetic* clutter, a quarter hidden by
    synthetic clutter, every other one motion-blurred 3–15 px: ``[(object index, frame)]``."""
    from wsrn.vision._synthetic import occluder_box, paste_object

    rng = np.random.default_rng(seed)
    out = []
    for oi, o in enumerate(KNOWN):
        for vi, a in enumerate(CLOUD_ANGLES):
            img = coil_view(o, a)
            size = float(rng.uniform(*ROBOT_SIZE_PX))
            sc = size / img.shape[1]
            sz = round(img.shape[1] * sc)
            xy = (int(rng.integers(0, FRAME[1] - sz)), int(rng.integers(0, FRAME[0] - sz)))
            frame, bbox = paste_object(cluttered_background(FRAME, rng), img, sc, xy)
            ox, oy, ow, oh = occluder_box(bbox, 0.25, rng)
            frame[oy : oy + oh, ox : ox + ow] = cluttered_background((oh, ow), rng)
            if vi % 2:
                frame = apply_motion_blur(frame, float(rng.uniform(*ROBOT_BLUR_PX)), float(rng.uniform(0, np.pi)))
            out.append((oi, frame))
    return out


def calibration(bn: str, b: ex.ExemplarBank, scales) -> tuple[np.ndarray, np.ndarray]:
    """Each template's mean and s.d. of its best score over the calibration frames of the
    *other* objects (cached): the exemplar-SVM-style per-template calibration."""
    path = OUT / f"calib_{bn}.npz"
    if path.exists():
        z = np.load(path)
        return z["m"], z["sd"]
    frames = calibration_frames()
    sc = np.stack([ex.detect_templates(f, b, scales, len(KNOWN))["score"] for _, f in frames])  # (N, T)
    fo = np.array([o for o, _ in frames])
    m = np.array([sc[fo != b.obj[t], t].mean() for t in range(sc.shape[1])])
    sd = np.array([sc[fo != b.obj[t], t].std() for t in range(sc.shape[1])])
    np.savez(path, m=m, sd=sd)
    return m, sd


# ----------------------------------------------------------------------------- frames

def clouds(budget: int | None = None) -> list[DescriptorCloud]:
    """The known objects' clouds at the library's defaults (``budget``: a smaller byte
    budget, what is left of 70 kB beside the exemplars), cached."""
    d = OUT / ("clouds" if budget is None else f"clouds_{budget}")
    out = []
    for o in KNOWN:
        p = d / f"obj{o}.cloud"
        if p.exists():
            out.append(DescriptorCloud.load(p))
        else:
            kw = {} if budget is None else {"budget_bytes": int(budget)}
            c = build_cloud([coil_view(o, a) for a in CLOUD_ANGLES], f"obj{o}", **kw)
            d.mkdir(parents=True, exist_ok=True)
            c.save(p)
            out.append(c)
    return out


def _box_llr(fc: FrameColour, models, box_per_obj: np.ndarray) -> np.ndarray:
    out = np.full(len(models), np.nan)
    for o, m in enumerate(models):
        if m is not None and np.all(np.isfinite(box_per_obj[o])):
            v = fc.llr(o, m, tuple(box_per_obj[o]))
            out[o] = np.nan if v is None else v
    return out


def kp_records(name: str, frames, rec: Recognizer) -> list[dict]:
    """Per frame: the keypoint recognizer's decision and time, and its per-object evidence
    (pose-fit inliers, the fit's box, that box's colour LLR), cached by ``name``."""
    path = OUT / f"kp_{name}.pkl"
    if path.exists():
        return pickle.loads(path.read_bytes())
    k = len(rec.names)
    out = []
    for i, (o, blurred, f) in enumerate(frames):
        r: dict = {"object": int(o), "blurred": bool(blurred)}
        t0 = time.perf_counter()
        feats = rec.extract_frame(f)
        recog = rec.recognize_features(feats, f.shape, image=f)
        r["t_kp"] = time.perf_counter() - t0
        r["kp_best"] = recog.best
        inl = np.zeros(k)
        kbox = np.full((k, 4), np.nan)
        for ev in rec._evidence(feats, f.shape[:2]):
            oo = ev["object"]
            inl[oo] = ev["inliers"].size
            if ev["m"] is not None and ev["inliers"].size:
                kbox[oo] = rec._fit_box(oo, ev["m"], ev["view"], feats.keypoints[ev["inliers"], :2])
        r["kp_inl"] = inl
        r["kp_llr"] = _box_llr(FrameColour(f), rec.colour_models, kbox)
        r["kp_box"] = kbox
        out.append(r)
        if i % 50 == 0:
            print(f"  keypoints {name} {i}/{len(frames)}", flush=True)
    path.write_bytes(pickle.dumps(out))
    return out


def bank_records(name: str, frames, bn: str, b: ex.ExemplarBank, models, scales) -> list[dict]:
    """Per frame: every template's best score and box, and the colour LLR of the box under
    its object's model (cached by ``name`` and ``bn``)."""
    path = OUT / f"bank2_{bn}_{name}.pkl"
    if path.exists():
        return pickle.loads(path.read_bytes())
    out = []
    for i, (_, _, f) in enumerate(frames):
        t0 = time.perf_counter()
        d = ex.detect_templates(f, b, scales, len(KNOWN))
        t = time.perf_counter() - t0
        fc = FrameColour(f)
        llr = np.array([np.nan if models[o] is None else (fc.llr(int(o), models[o], tuple(bx)) or np.nan)
                        for o, bx in zip(b.obj, d["box"])])
        mllr = np.array([np.nan if models[o] is None else (fc.llr(int(o), models[o], tuple(bx)) or np.nan)
                         for o, bx in enumerate(d["margin_box"])])
        out.append({"t": t, **d, "llr": llr, "margin_llr": mllr})
        if i % 50 == 0:
            print(f"  bank {bn} {name} {i}/{len(frames)}", flush=True)
    path.write_bytes(pickle.dumps(out))
    return out


def frames_of(views, seed_k: int, seed_a: int) -> tuple[list, list]:
    return robot_frames(KNOWN, views, seed_k), robot_frames(ABSENT, views, seed_a)


# ----------------------------------------------------------------------------- decisions

def merge(kp: list[dict], banks: dict[str, list[dict]], tobj: dict[str, np.ndarray]) -> list[dict]:
    """The keypoint records with each bank's per-object best template: ``{bn}_score`` (K,),
    ``{bn}_box`` (K, 4), ``{bn}_llr`` (K,), and the per-template arrays ``{bn}_t``."""
    out = []
    k = len(KNOWN)
    for j, r in enumerate(kp):
        r = dict(r)
        for bn, recs in banks.items():
            b = recs[j]
            score = np.full(k, -np.inf)
            box = np.zeros((k, 4))
            llr = np.zeros(k)
            for o in range(k):
                sel = np.flatnonzero(tobj[bn] == o)
                t = sel[np.argmax(b["score"][sel])]
                score[o], box[o], llr[o] = b["score"][t], b["box"][t], b["llr"][t]
            r[f"{bn}_score"], r[f"{bn}_box"], r[f"{bn}_llr"] = score, box, llr
            r[f"{bn}_t"] = b["score"]
            r[f"{bn}_margin"], r[f"{bn}_mbox"], r[f"{bn}_mllr"] = b["margin"], b["margin_box"], b["margin_llr"]
            r[f"t_{bn}"] = b["t"]
        out.append(r)
    return out


def decide(scores: np.ndarray) -> tuple[int, float]:
    o = int(np.argmax(scores))
    return o, float(scores[o])


def threshold_for(absent_best, budget: float = FALSE_BUDGET) -> float:
    """The lowest threshold with at most ``budget`` of the absent frames at or above it."""
    s = np.sort(np.asarray(absent_best))[::-1]
    allowed = int(np.floor(budget * len(s) + 1e-9))
    return float(np.nextafter(s[allowed], np.inf)) if allowed < len(s) else -np.inf


def _summary(hits, known, absent_det) -> dict:
    return {"top1": float(np.mean(hits)),
            "sharp": float(np.mean([h for h, r in zip(hits, known) if not r["blurred"]])),
            "blurred": float(np.mean([h for h, r in zip(hits, known) if r["blurred"]])),
            "false": float(np.mean(absent_det))}


def rates(known: list[dict], absent: list[dict], score_fn, thr: float) -> dict:
    """top-1 / sharp / blurred / false of "the best-scoring object, if its score ≥ thr"."""
    hits = []
    for r in known:
        o, s = decide(score_fn(r))
        hits.append(s >= thr and o == KNOWN.index(r["object"]))
    return _summary(hits, known, [decide(score_fn(r))[1] >= thr for r in absent])


def rank1(known: list[dict], score_fn) -> float:
    return float(np.mean([decide(score_fn(r))[0] == KNOWN.index(r["object"]) for r in known]))


def kp_rates(known: list[dict], absent: list[dict]) -> dict:
    hits = [r["kp_best"] == f"obj{r['object']}" for r in known]
    return _summary(hits, known, [r["kp_best"] is not None for r in absent])


def kp_else(known, absent, score_fn, thr) -> dict:
    """The keypoint recognizer's detection where it has one, else the exemplar's decision."""
    def best(r):
        if r["kp_best"] is not None:
            return r["kp_best"]
        o, s = decide(score_fn(r))
        return f"obj{KNOWN[o]}" if s >= thr else None
    return _summary([best(r) == f"obj{r['object']}" for r in known], known, [best(r) is not None for r in absent])


def kp_else_threshold(absent, score_fn) -> float:
    """Threshold of the exemplar decision so that keypoints-else-exemplar stays ≤ 2 % false."""
    kp_false = sum(r["kp_best"] is not None for r in absent)
    rest = [decide(score_fn(r))[1] for r in absent if r["kp_best"] is None]
    allowed = int(np.floor(FALSE_BUDGET * len(absent) + 1e-9)) - kp_false
    s = np.sort(rest)[::-1]
    if allowed < 0:
        return np.inf
    return float(np.nextafter(s[allowed], np.inf)) if allowed < len(s) else -np.inf


# ----------------------------------------------------------------------------- main

#: The banks the development compared (``records(DEV_SETS, "dev", VARIANTS)``; see BENCHMARKS).
VARIANTS = ("sharp", "mixed", "two", "sharp_obj", "two_obj", "mixed@lam0.003", "mixed@lam0.03", "mixed@oct6")


def _setup(variants=VARIANTS, budget: int | None = None):
    rec = Recognizer(clouds(budget))
    banks = {v: bank(v) for v in variants}
    return rec, banks


def records(sets, tag: str, variants=VARIANTS, budget: int | None = None) -> tuple[list[dict], list[dict]]:
    """Merged records of the known and the absent frames of ``sets`` (``budget``: the
    keypoint recognizer on clouds of that byte budget)."""
    rec, banks = _setup(variants, budget)
    tobj = {bn: b.obj for bn, b in banks.items()}
    known, absent = [], []
    for j, (views, sk, sa) in enumerate(sets):
        kf, af = frames_of(views, sk, sa)
        for frames, acc, kind in ((kf, known, "known"), (af, absent, "absent")):
            name = f"{tag}{j}_{kind}"
            kp = kp_records(name if budget is None else f"{name}_b{budget}", frames, rec)
            br = {bn: bank_records(name, frames, bn, b, rec.colour_models, scales_of(bn)) for bn, b in banks.items()}
            acc += merge(kp, br, tobj)
    return known, absent


def posterior_margin(s: np.ndarray) -> np.ndarray:
    """The best object's log-odds against the other known objects (softmax over objects):
    ``s_best − log Σ_{o ≠ best} exp(s_o)`` at the best object, ``-inf`` elsewhere. An absent
    object resembles several known ones about equally; a known object stands out."""
    o = int(np.argmax(s))
    rest = np.delete(s, o)
    top = rest.max()
    out = np.full(len(s), -np.inf)
    out[o] = s[o] - (top + np.log(np.exp(rest - top).sum()))
    return out


#: What the development frames chose (docs/BENCHMARKS.md "Exemplar study"): the bank (half of
#: the 16 pastes blurred, λ = 0.01, 4 levels an octave), the colour and the inlier weights.
BANK = "mixed"
W_COLOUR = 0.5
W_INLIERS = 0.5
INLIER_CAP = 6


def evidence(r: dict, bn: str, colour: float = W_COLOUR, inliers: float = W_INLIERS) -> np.ndarray:
    """Per object: exemplar z-score + ``colour`` · LLR of its box + ``inliers`` · min(pose-fit
    inliers, 6)."""
    return (r[f"{bn}_score"] + colour * np.nan_to_num(r[f"{bn}_llr"])
            + inliers * np.minimum(r["kp_inl"], INLIER_CAP))


def decisions(bn: str) -> dict:
    """The compared decisions: name → score function (the best object and its score)."""
    return {
        "exemplar alone": lambda r: posterior_margin(r[f"{bn}_score"]),
        "exemplar + colour": lambda r: posterior_margin(evidence(r, bn, inliers=0.0)),
        "exemplar + colour + keypoint inliers": lambda r: posterior_margin(evidence(r, bn)),
    }


def evaluate_sets(known, absent, bn: str, thresholds: dict | None = None) -> tuple[list[dict], dict]:
    """Rows of top-1 / sharp / blurred / false for the keypoint recognizer and each decision;
    the thresholds are set here (≤ 2 % false) unless given (the development set's)."""
    rows = [{"method": "keypoint recognizer (Recognizer(clouds), its own decision)", **kp_rates(known, absent)}]
    thr_out = {}
    for name, fn in decisions(bn).items():
        thr = threshold_for([decide(fn(r))[1] for r in absent]) if thresholds is None else thresholds[name]
        thr_out[name] = thr
        rows.append({"method": f"{name} [{bn}]", "rank1": rank1(known, fn), **rates(known, absent, fn, thr),
                     "threshold": thr})
    fn = decisions(bn)["exemplar + colour"]
    key = "keypoints, else exemplar + colour"
    thr = kp_else_threshold(absent, fn) if thresholds is None else thresholds[key]
    thr_out[key] = thr
    rows.append({"method": f"{key} [{bn}]", **kp_else(known, absent, fn, thr), "threshold": thr})
    return rows, thr_out


def _print(title: str, rows: list[dict]) -> None:
    print(f"\n{title}")
    for r in rows:
        vals = "  ".join(f"{k} {r[k]:.3f}" for k in ("rank1", "top1", "sharp", "blurred", "false") if k in r)
        print(f"  {r['method']:70s} {vals}")


def timing(frames, bn: str = BANK, n: int = 40) -> dict:
    """Median seconds a frame of one plain OpenCV SIFT extraction, the exemplar channel
    (pyramid HOG, every template, the colour LLR of the boxes) and the keypoint recognizer,
    interleaved frame by frame so that all three see the same machine load."""
    rec, banks = _setup((bn,))
    b, scales = banks[bn], scales_of(bn)
    sift = cv2.SIFT_create()
    t = {"opencv_sift_s": [], "exemplar_s": [], "keypoint_recognizer_s": []}
    for _, _, f in frames[:n]:
        t0 = time.perf_counter()
        sift.detectAndCompute(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), None)
        t1 = time.perf_counter()
        d = ex.detect_templates(f, b, scales, len(KNOWN))
        fc = FrameColour(f)
        for o, bx in zip(b.obj, d["box"]):
            if rec.colour_models[o] is not None:
                fc.llr(int(o), rec.colour_models[o], tuple(bx))
        t2 = time.perf_counter()
        rec.recognize(f)
        t3 = time.perf_counter()
        for k, v in zip(t, (t1 - t0, t2 - t1, t3 - t2)):
            t[k].append(v)
    out = {k: float(np.median(v)) for k, v in t.items()}
    s = out["opencv_sift_s"]
    out.update({"exemplar_over_sift": out["exemplar_s"] / s, "keypoint_over_sift": out["keypoint_recognizer_s"] / s,
                "both_over_sift": (out["exemplar_s"] + out["keypoint_recognizer_s"]) / s})
    return out


def main(test: bool = False) -> dict:
    t0 = time.perf_counter()
    budget = 70_000 - bytes_per_object(f"{BANK}@q4")
    res: dict = {"bytes_per_object": {v: bytes_per_object(v) for v in (BANK, f"{BANK}@q4")},
                 "cloud_budget_beside_q4": budget}
    setups = {"full clouds (69.9 kB) + 8-bit exemplars": (BANK, None),
              f"within 70 kB: clouds of {budget} B + 4-bit exemplars": (f"{BANK}@q4", budget)}
    thresholds = {}
    for label, (bn, bud) in setups.items():
        dk, da = records(DEV_SETS, "dev", (bn,), bud)
        rows, thresholds[label] = evaluate_sets(dk, da, bn)
        res.setdefault("development", {})[label] = rows
        _print(f"development ({len(dk)} + {len(da)} frames), {label}", rows)
    if test:
        for label, (bn, bud) in setups.items():
            tk, ta = records((TEST_SET,), "test", (bn,), bud)
            rows, _ = evaluate_sets(tk, ta, bn, thresholds[label])
            res.setdefault("test", {})[label] = rows
            _print(f"TEST, bench.vision_robot's frames ({len(tk)} + {len(ta)}), development thresholds, {label}",
                   rows)
            if bud is None:
                res["time"] = timing(frames_of(*TEST_SET)[0], bn)
                print("\ntime per frame (median, interleaved on the same frames):",
                      {k: round(v, 4) for k, v in res["time"].items()})
    res["wall_s"] = time.perf_counter() - t0
    save("exemplar_study" + ("_test" if test else ""), res)
    return res


if __name__ == "__main__":
    if "--time" in sys.argv[1:]:  # the timing alone: python -m bench.exemplar_study --time
        print(timing(frames_of(*TEST_SET)[0]))
    else:
        main("--test" in sys.argv[1:])
