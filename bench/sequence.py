"""Several frames, not one: top-1 and false detections against the number of frames.

    python -m bench.sequence [--quick]                  # the defaults: combined decision
    python -m bench.sequence --only keypoints [--quick] # the keypoint evidence model

**The defaults** (``main``; ``bench/out/sequence.json``, the calibrated model
``bench/out/sequence_combined_model.json``, the figure ``bench/out/sequence.png``): the robot
case of ``bench.vision_robot`` (issue 9 §6: 10 known COIL objects, the library's default
clouds from views 30° apart; 320×240 frames of real clutter, the object at 64–128 px, a
quarter of it occluded, every other frame motion-blurred 3–15 px). A sequence is 10 frames
of one object at consecutive in-between views (5° apart); its first ``K`` frames are the
sequence of length ``K``. Two kinds: ``independent`` (every frame drawn afresh by
``robot_frame``) and ``scene`` (``robot_scene``: one background and occluder, the object
drifting). ``SequenceRecognizer(Recognizer(clouds))``, the library's defaults
(:data:`~wsrn.vision._sequence.DEFAULT_COMBINED_MODEL`), decides; the same decision with the
thresholds this run calibrates (``fit_combined_model`` on the calibration split: sequences of
the absent objects 45 48 49 54 55, both kinds pooled) is what refits the default. Test: the
known objects' sequences and those of the absent objects 60 62 65 71 90, never calibrated on.
Compared: the bucket statistic (``statistic="buckets"``, the default before ``"top2"``; with
and without its sharpness weights) fitted on the same split, and the single-frame decision of
each frame (``majority``: the object the frames' own decisions name most often).

**The keypoint evidence model** (``--only keypoints``, ``bench/out/sequence_keypoints.json``,
the model ``bench/out/sequence_model.json``): the decision for clouds without exemplar
templates, on the robot case of ``bench.vision`` (clouds of 20 per view, clutter selection,
``virtual_blur_px=6``; frames 320×240 at scale 0.5–0.8, 25 % occluded, 3–7 px blur,
contrast threshold 0.02); evidence model and calibrated thresholds fitted on known objects'
frames at every third in-between view and sequences of the unknown objects 45 48 49 54 55;
measured on the known objects' and the unknown objects 60 62 65 71 90's sequences. The
bound threshold is ``log(10 / 0.02)``; the calibrated one the conformal quantile per length.
"""

from __future__ import annotations

import dataclasses
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bench._common import OUT_DIR as OUT  # noqa: E402
from bench._common import save, table  # noqa: E402
from bench.vision import (  # noqa: E402
    COIL_CLOUD_ANGLES,
    COIL_OBJECTS,
    COIL_TEST_ANGLES,
    DATA,
    FRAME,
    MIN_INLIERS,
    ROBOT_BLUR_PX,
    ROBOT_FEATURE_PARAMS,
    ROBOT_OCCLUSION,
    ROBOT_SCALE,
    ROBOT_VIRTUAL_BLUR_PX,
    _coil_view,
    _frame,
)
from wsrn.vision import Recognizer, VisionError, apply_motion_blur, build_cloud  # noqa: E402
from wsrn.vision._sequence import (  # noqa: E402
    DEFAULT_FALSE_ALARM,
    EvidenceModel,
    SequenceRecognizer,
    calibrate_threshold,
    detection_arrays,
    fit_evidence_model,
    frame_sharpness,
)
from wsrn.vision._synthetic import cluttered_background, paste_object  # noqa: E402

KNOWN = COIL_OBJECTS[:10]
UNKNOWN_CALIB = COIL_OBJECTS[10:15]
UNKNOWN_TEST = COIL_OBJECTS[15:]
FRAMES = (1, 3, 5, 10)
KINDS = ("independent", "scene")
PER_VIEW = 20
#: ``scene`` sequences: per-frame drift of the object (pixels, s.d. of the log scale).
DRIFT_PX = 4
DRIFT_LOG_SCALE = 0.03


def _clouds():
    return [build_cloud([_coil_view(o, a) for a in COIL_CLOUD_ANGLES], f"obj{o}", per_view=PER_VIEW,
                        selection="clutter", background_level=55, virtual_blur_px=ROBOT_VIRTUAL_BLUR_PX)
            for o in KNOWN]


def _views(start: int, k: int) -> list[int]:
    """``k`` consecutive in-between views from index ``start`` (wrapping), 5° apart."""
    n = len(COIL_TEST_ANGLES)
    return [COIL_TEST_ANGLES[(start + i) % n] for i in range(k)]


def _scene_frames(o: int, angles: list[int], rng: np.random.Generator) -> list[np.ndarray]:
    """One scene: a fixed clutter background and occluder, the object drifting a little, fresh blur."""
    bg = cluttered_background(FRAME, rng)
    scale = float(rng.uniform(*ROBOT_SCALE))
    size = round(128 * scale)
    x, y = int(rng.integers(0, FRAME[1] - size)), int(rng.integers(0, FRAME[0] - size))
    occ_seed = int(rng.integers(2**31))
    out = []
    for a in angles:
        scale = float(np.clip(scale * np.exp(rng.normal(0.0, DRIFT_LOG_SCALE)), *ROBOT_SCALE))
        size = round(128 * scale)
        x = int(np.clip(x + rng.integers(-DRIFT_PX, DRIFT_PX + 1), 0, FRAME[1] - size))
        y = int(np.clip(y + rng.integers(-DRIFT_PX, DRIFT_PX + 1), 0, FRAME[0] - size))
        f = paste_object(bg, _coil_view(o, a), scale, (x, y), occlusion=ROBOT_OCCLUSION,
                         rng=np.random.default_rng(occ_seed))[0]
        out.append(apply_motion_blur(f, float(rng.uniform(*ROBOT_BLUR_PX)), float(rng.uniform(0, np.pi))))
    return out


def _sequence(o: int, angles: list[int], kind: str, rng: np.random.Generator) -> list[np.ndarray]:
    if kind == "independent":
        return [_frame(_coil_view(o, a), "robot", rng) for a in angles]
    return _scene_frames(o, angles, rng)


def _run_frames(rec: Recognizer, frames: list[np.ndarray]) -> tuple[list, list[float]]:
    return [rec.recognize(f) for f in frames], [frame_sharpness(f) for f in frames]


def calibrate(rec: Recognizer, starts: list[int]) -> tuple[dict, dict, list]:
    """Fit the evidence model on the calibration split.

    "Present": the true cloud's count on independent robot frames of the known objects at
    every third in-between view; "absent": every other cloud on those frames, and every
    cloud on the frames of sequences (both kinds) of the calibration unknowns. Look-alikes:
    in those unknown sequences, the (sequence, cloud) pairs detected in two frames or more;
    their share (``(episodes + 0.5) / (pairs + 1)``) is the prior ``q``, their counts (all frames) the look-alike table.
    """
    rng = np.random.default_rng(900)
    present, absent = [], []
    n_frames = 0
    for o in KNOWN:
        for a in COIL_TEST_ANGLES[1::3]:
            r = rec.recognize(_frame(_coil_view(o, a), "robot", rng))
            n_frames += 1
            got = {d.object: d.inliers for d in r.detections}
            for name in rec.names:
                (present if name == f"obj{o}" else absent).append(got.get(name, 0))
    confuser, pairs, episodes, null_seqs = [], 0, 0, []
    for ki, kind in enumerate(KINDS):
        rng = np.random.default_rng(2000 + ki)
        for o in UNKNOWN_CALIB:
            for s in starts:
                frames = _sequence(o, _views(s, max(FRAMES)), kind, rng)
                recs = [rec.recognize(f) for f in frames]
                null_seqs.append((o, recs, [frame_sharpness(f) for f in frames]))
                n_frames += len(recs)
                inl = detection_arrays(recs, rec.names)[0]
                absent.extend(inl.ravel().tolist())
                for j in range(inl.shape[1]):
                    pairs += 1
                    if int((inl[:, j] >= rec.min_inliers).sum()) >= 2:
                        episodes += 1
                        confuser.extend(inl[:, j].tolist())
    q = (episodes + 0.5) / (pairs + 1)  # in (0, 1) even for a tiny calibration set
    model = fit_evidence_model(np.array(present), np.array(absent), confuser=np.array(confuser) if episodes else None,
                               confuser_prior=q if episodes else 0.0, min_inliers=rec.min_inliers,
                               feature_params=rec.feature_params,
                               note="bench.sequence calibration split, COIL robot case")
    hist = {"present": np.bincount(present).tolist(), "absent": np.bincount(absent).tolist(),
            "lookalike": np.bincount(confuser).tolist() if confuser else [], "lookalike_pairs": episodes,
            "null_pairs": pairs, "frames": n_frames}
    return model.to_dict(), hist, null_seqs


def _per_frame_rule(recs: list, min_inliers: int = MIN_INLIERS) -> str | None:
    """The naive multi-frame rule: the object with most inliers in any frame, if >= ``min_inliers``."""
    best, top = None, min_inliers - 1
    for r in recs:
        for d in r.detections:
            if d.inliers > top:
                best, top = d.object, d.inliers
    return best


def _decide(seq: SequenceRecognizer, recs: list, sharp: list, weights: bool = True, pose: bool = True,
            lookalike: bool = True, thresholds: dict | None = None):
    """One decision; the ablations: equal weights, no pose bonus, no look-alike component;
    ``thresholds``: a calibrated threshold per sequence length instead of ``log(M / alpha)``."""
    saved = seq.use_pose, seq.model, seq.threshold
    seq.use_pose = pose
    if not lookalike:
        seq.model = dataclasses.replace(seq.model, confuser_prior=0.0)
    if thresholds is not None:
        seq.threshold = thresholds[len(recs)]
    try:
        return seq.decide(recs, sharp if weights else [1.0] * len(recs), min(FRAME))
    finally:
        seq.use_pose, seq.model, seq.threshold = saved


def evaluate(seq: SequenceRecognizer, data: dict, variants: dict) -> list[dict]:
    """Top-1 / wrong / false per kind and number of frames (the first ``k`` of each sequence)."""
    rows = []
    for kind in KINDS:
        known, unknown = data[kind]
        for k in FRAMES:
            row = {"kind": kind, "frames": k}
            for label, kw in variants.items():
                bk = [(o, _decide(seq, recs[:k], sharp[:k], **kw).best) for o, recs, sharp in known]
                bu = [_decide(seq, recs[:k], sharp[:k], **kw).best for _, recs, sharp in unknown]
                row[f"top1_{label}"] = float(np.mean([b == f"obj{o}" for o, b in bk]))
                row[f"wrong_{label}"] = float(np.mean([b not in (None, f"obj{o}") for o, b in bk]))
                row[f"false_{label}"] = float(np.mean([b is not None for b in bu]))
            # the per-frame rule (bench.vision's min_inliers=3) over the same frames
            row["top1_any_frame"] = float(np.mean([_per_frame_rule(recs[:k]) == f"obj{o}" for o, recs, _ in known]))
            row["false_any_frame"] = float(np.mean([_per_frame_rule(recs[:k]) is not None for _, recs, _ in unknown]))
            rows.append(row)
            print(row, flush=True)
    return rows


def _plot(rows: list[dict], quick: bool, series: list[tuple[str, str, str]], title: str, name: str,
          null_label: str = "unknown objects"):
    """Top-1 and false detections against the frames per sequence, a line per kind and
    ``(row key suffix, line style, label)`` of ``series``; saved as ``bench/out/NAME[_quick].png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for kind, c in (("independent", "tab:blue"), ("scene", "tab:red")):
        rs = [r for r in rows if r["kind"] == kind]
        ks = [r["frames"] for r in rs]
        for key, style, label in series:
            ax1.plot(ks, [r[f"top1_{key}"] for r in rs], style, color=c, label=f"{kind}: {label}")
            ax2.plot(ks, [r[f"false_{key}"] for r in rs], style, color=c, label=f"{kind}: {label}")
    ax2.axhline(DEFAULT_FALSE_ALARM, color="grey", lw=0.8, ls="--", label="stated false-alarm rate")
    for ax, yl in ((ax1, "top-1 (known objects' sequences)"), (ax2, f"false detections ({null_label})")):
        ax.set_xlabel("frames per sequence")
        ax.set_xticks(FRAMES)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    ax1.set_ylim(-0.02, 1.02)
    ax2.legend(fontsize=7)
    fig.suptitle(title + (" (quick subset)" if quick else ""))
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    p = OUT / (f"{name}_quick.png" if quick else f"{name}.png")
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


def _calibrated(scores: list[float]) -> float:
    """The conformal threshold, or just above the largest null score when there are too few (``--quick``)."""
    try:
        return calibrate_threshold(scores, DEFAULT_FALSE_ALARM)
    except VisionError:
        return float(np.nextafter(max(scores), np.inf))


def main_keypoints(quick: bool = False) -> dict:
    """``--only keypoints``: the keypoint evidence model (clouds without templates)."""
    if not (DATA / "coil").is_dir():
        print(f"bench.sequence: COIL not found under {DATA}; skipped")
        return {}
    t0 = time.perf_counter()
    clouds = _clouds()
    rec = Recognizer(clouds, min_inliers=2, feature_params=ROBOT_FEATURE_PARAMS)
    n_start = 3 if quick else 12
    starts = [round(i * len(COIL_TEST_ANGLES) / n_start) for i in range(n_start)]
    model_d, hist, null_seqs = calibrate(rec, starts)
    model = EvidenceModel.from_dict(model_d)
    print("model", model_d, hist, f"{time.perf_counter() - t0:.0f} s", flush=True)
    seq = SequenceRecognizer(rec, model, false_alarm=DEFAULT_FALSE_ALARM)
    # the conformal threshold per sequence length, from the calibration unknowns' sequences
    thresholds = {k: _calibrated([_decide(seq, recs[:k], sharp[:k]).score for _, recs, sharp in null_seqs])
                  for k in FRAMES}
    print("calibrated thresholds", thresholds, flush=True)
    null_starts = starts if quick else [round(i * len(COIL_TEST_ANGLES) / (2 * n_start)) for i in range(2 * n_start)]
    kmax = max(FRAMES)
    data = {}
    for ki, kind in enumerate(KINDS):
        rng = np.random.default_rng(1000 + ki)
        known = [(o, *_run_frames(rec, _sequence(o, _views(s, kmax), kind, rng))) for o in KNOWN for s in starts]
        unknown = [(o, *_run_frames(rec, _sequence(o, _views(s, kmax), kind, rng)))
                   for o in UNKNOWN_TEST for s in null_starts]
        data[kind] = (known, unknown)
        print(f"{kind}: {len(known)} known + {len(unknown)} unknown sequences of {kmax} frames, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    variants = {"evidence": {}, "calibrated": {"thresholds": thresholds}, "equal_weights": {"weights": False},
                "no_pose": {"pose": False}, "no_lookalike": {"lookalike": False}}
    rows = evaluate(seq, data, variants)
    plot = _plot(rows, quick, [("evidence", "-o", "evidence, log(M/alpha)"),
                               ("calibrated", "--^", "evidence, calibrated"),
                               ("any_frame", ":s", "any frame >= 3 inliers")],
                 "COIL robot case: several frames of one object", "sequence_keypoints")
    cols = ["kind", "frames", "top1_evidence", "wrong_evidence", "false_evidence", "top1_calibrated",
            "wrong_calibrated", "false_calibrated", "top1_equal_weights",
            "false_equal_weights", "top1_no_pose", "false_no_pose", "top1_no_lookalike", "false_no_lookalike",
            "top1_any_frame", "false_any_frame"]
    print(table(rows, cols))
    res = {"rows": rows, "model": model_d, "calibration_counts": hist, "threshold": seq.threshold,
           "calibrated_thresholds": thresholds, "calibration_null_sequences": len(null_seqs),
           "false_alarm": seq.false_alarm,
           "sequences": {k: {"known": len(v[0]), "unknown": len(v[1])} for k, v in data.items()},
           "plot": str(plot), "wall_s": time.perf_counter() - t0}
    model.save(OUT / ("sequence_model_quick.json" if quick else "sequence_model.json"))
    save("sequence_keypoints" + ("_quick" if quick else ""), res)
    return res


# --------------------------------------------------------------------------- the defaults

#: Stated false-alarm rates the combined model is calibrated for.
COMBINED_RATES = (0.01, 0.02, 0.05, 0.1)


def _robot_sequence(o: int, start: int, kind: str, rng: np.random.Generator) -> list[np.ndarray]:
    from bench import vision_robot as vr

    n = len(vr.TEST_ANGLES)
    angles = [vr.TEST_ANGLES[(start + i) % n] for i in range(max(FRAMES))]
    if kind == "independent":
        return [vr.robot_frame(vr.coil_view(o, a), rng, float(rng.uniform(*vr.ROBOT_SIZE_PX)),
                               float(rng.uniform(*vr.ROBOT_BLUR_PX)) if i % 2 else None)
                for i, a in enumerate(angles)]
    return vr.robot_scene(o, angles, rng)


def _starts(n: int) -> list[int]:
    from bench.vision_robot import TEST_ANGLES

    return [round(i * len(TEST_ANGLES) / n) for i in range(n)]


def _majority(recs: list) -> str | None:
    """The object the frames' own decisions name most often (ties: the first named)."""
    names = [r.best for r in recs if r.best is not None]
    if not names:
        return None
    return max(dict.fromkeys(names), key=names.count)


def main(quick: bool = False) -> dict:
    """The defaults: the combined decision over the robot case's sequences."""
    from bench import vision_robot as vr
    from wsrn.vision._sequence import DEFAULT_COMBINED_MODEL, fit_combined_model

    if not (vr.DATA / "coil").is_dir():
        print(f"bench.sequence: COIL not found under {vr.DATA}; skipped")
        return {}
    t0 = time.perf_counter()
    rec = Recognizer(vr._clouds())
    seq = SequenceRecognizer(rec)
    known_starts = _starts(3 if quick else 12)
    known_calib_starts = [s + 2 for s in known_starts]  # other views, other frames
    null_starts = _starts(6 if quick else 24)
    calib_objs, test_objs = vr.ABSENT[:5], vr.ABSENT[5:]
    data: dict = {}
    for ki, kind in enumerate(KINDS):
        for split, objs, starts, seed in (("known", vr.KNOWN, known_starts, 3100),
                                          ("known_calib", vr.KNOWN, known_calib_starts, 3400),
                                          ("calib", calib_objs, null_starts, 3200),
                                          ("null", test_objs, null_starts, 3300)):
            rng = np.random.default_rng(seed + ki)
            seqs = []
            for o in objs:
                for st in starts:
                    frames = _robot_sequence(o, st, kind, rng)
                    seqs.append((o, [rec.recognize(f) for f in frames], [frame_sharpness(f) for f in frames]))
            data[(kind, split)] = seqs
            print(f"{kind} {split}: {len(seqs)} sequences, {time.perf_counter() - t0:.0f} s", flush=True)
    nan_row = [np.nan] * len(rec.names)

    def ev_of(recs) -> np.ndarray:
        return np.array([r.evidence if r.evidence is not None else nan_row for r in recs], dtype=np.float64)

    arrays = {}
    for (kind, split), seqs in data.items():  # the per-frame evidence, for studies of other decisions
        arrays[f"{kind}_{split}_evidence"] = np.array([ev_of(recs) for _, recs, _ in seqs])
        arrays[f"{kind}_{split}_sharpness"] = np.array([sharp for _, _, sharp in seqs])
        arrays[f"{kind}_{split}_object"] = np.array([o for o, _, _ in seqs])
        arrays[f"{kind}_{split}_best"] = np.array([[r.best or "" for r in recs] for _, recs, _ in seqs])
    OUT.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT / ("sequence_evidence_quick.npz" if quick else "sequence_evidence.npz"),
                        names=np.array(rec.names), **arrays)
    col = {n: j for j, n in enumerate(rec.names)}
    known_fit = [(ev_of(r), s, col[f"obj{o}"]) for kind in KINDS
                 for o, r, s in data[(kind, "known_calib")]]
    null_fit = [(ev_of(r), s) for kind in KINDS for _, r, s in data[(kind, "calib")]]
    rates = [a for a in COMBINED_RATES if int(np.ceil(1 / a)) - 1 <= len(null_fit)]  # what the split can calibrate
    fitted = fit_combined_model(known_fit, null_fit, FRAMES, rates,
                                note="bench.sequence calibration split (known objects at other views, absent "
                                     "objects 45 48 49 54 55; both kinds), COIL robot case of bench.vision_robot, "
                                     "default clouds")
    print("fitted", fitted.to_dict(), flush=True)
    buckets = fit_combined_model(known_fit, null_fit, FRAMES, rates, note=fitted.note, statistic="buckets")
    deciders = {"defaults": (seq, True), "refit": (SequenceRecognizer(rec, fitted), True),
                "buckets": (SequenceRecognizer(rec, buckets), True),
                "buckets_equal_weights": (SequenceRecognizer(rec, buckets), False)}
    rows = []
    for kind in KINDS:
        for k in FRAMES:
            row: dict = {"kind": kind, "frames": k}
            for label, (dec, weights) in deciders.items():
                def best(recs, sharp, dec=dec, weights=weights, k=k):
                    return dec.decide(recs[:k], sharp[:k] if weights else [1.0] * k, min(vr.FRAME)).best

                bk = [(o, best(r, s)) for o, r, s in data[(kind, "known")]]
                bu = [best(r, s) for _, r, s in data[(kind, "null")]]
                row[f"top1_{label}"] = float(np.mean([b == f"obj{o}" for o, b in bk]))
                row[f"wrong_{label}"] = float(np.mean([b not in (None, f"obj{o}") for o, b in bk]))
                row[f"false_{label}"] = float(np.mean([b is not None for b in bu]))
            row["top1_majority"] = float(np.mean([_majority(r[:k]) == f"obj{o}" for o, r, _ in data[(kind, "known")]]))
            row["false_majority"] = float(np.mean([_majority(r[:k]) is not None for _, r, _ in data[(kind, "null")]]))
            rows.append(row)
            print(row, flush=True)
    plot = _plot(rows, quick, [("defaults", "-o", "defaults"), ("majority", ":s", "most named by single frames")],
                 "COIL robot case: several frames, combined decision", "sequence", "absent objects")
    cols = ["kind", "frames", "top1_defaults", "wrong_defaults", "false_defaults", "top1_refit", "false_refit",
            "top1_buckets", "false_buckets", "top1_buckets_equal_weights", "false_buckets_equal_weights",
            "top1_majority", "false_majority"]
    print(table(rows, cols))
    res = {"rows": rows, "model": fitted.to_dict(), "buckets_model": buckets.to_dict(),
           "default_model": DEFAULT_COMBINED_MODEL.to_dict(),
           "false_alarm": DEFAULT_FALSE_ALARM,
           "sequences": {f"{k[0]}/{k[1]}": len(v) for k, v in data.items()}, "plot": str(plot),
           "wall_s": time.perf_counter() - t0}
    fitted.save(OUT / ("sequence_combined_model_quick.json" if quick else "sequence_combined_model.json"))
    save("sequence" + ("_quick" if quick else ""), res)
    return res


if __name__ == "__main__":
    import sys

    from bench._common import cli

    if sys.argv[1:3] == ["--only", "keypoints"]:  # python -m bench.sequence --only keypoints [--quick]
        main_keypoints("--quick" in sys.argv[3:])
    else:
        cli(main)
