"""Several frames, not one: top-1 and false detections against the number of frames (COIL robot case).

    python -m bench.sequence [--quick]

Writes ``bench/out/sequence.json`` (``sequence_quick.json``), the fitted evidence model
``bench/out/sequence_model.json`` and the figure ``bench/out/sequence.png``.

Set-up (the robot case of ``bench.vision``): clouds of the 10 known COIL objects from views
30° apart (20 per view, clutter selection, ``virtual_blur_px=6``), frames 320×240 with the
object at scale 0.5–0.8, 25 % of its box occluded, 3–7 px motion blur, extracted with
contrast threshold 0.02. A sequence is ``K`` frames of one object at consecutive in-between
views (5° apart, the cloud's own views skipped). Two kinds:

* ``independent``: every frame drawn by ``bench.vision._frame`` (fresh clutter, placement,
  scale, occluder and blur): the frames share only the object and its viewpoint;
* ``scene``: one clutter background per sequence, the object drifting a few pixels and a few
  per cent in scale between frames, the same occluder, fresh blur per frame
  (``bench.vision``'s constants and ``wsrn.vision._synthetic``'s paste).

Split: the evidence model and the calibrated thresholds are fitted on *calibration* data
(known objects' frames at every third in-between view, sequences of unknown objects 45 48 49
54 55), with their own seeds; the figures are measured on *test* sequences of the known
objects and of the other unknown objects (60 62 65 71 90), never seen in calibration. The
bound threshold is ``log(10 / 0.02)`` (stated false-alarm rate 2 %); the calibrated one is the
conformal quantile per sequence length (``calibrate_threshold``); neither is tuned on the
test sequences.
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


def _plot(rows: list[dict], quick: bool):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for kind, c in (("independent", "tab:blue"), ("scene", "tab:red")):
        rs = [r for r in rows if r["kind"] == kind]
        ks = [r["frames"] for r in rs]
        ax1.plot(ks, [r["top1_evidence"] for r in rs], "-o", color=c, label=f"{kind}: evidence, log(M/alpha)")
        ax1.plot(ks, [r["top1_calibrated"] for r in rs], "--^", color=c, label=f"{kind}: evidence, calibrated")
        ax1.plot(ks, [r["top1_any_frame"] for r in rs], ":s", color=c, label=f"{kind}: any frame >= 3 inliers")
        ax2.plot(ks, [r["false_evidence"] for r in rs], "-o", color=c, label=f"{kind}: evidence, log(M/alpha)")
        ax2.plot(ks, [r["false_calibrated"] for r in rs], "--^", color=c, label=f"{kind}: evidence, calibrated")
        ax2.plot(ks, [r["false_any_frame"] for r in rs], ":s", color=c, label=f"{kind}: any frame >= 3 inliers")
    ax2.axhline(DEFAULT_FALSE_ALARM, color="grey", lw=0.8, ls="--", label="stated false-alarm rate")
    for ax, yl in ((ax1, "top-1 (known objects' sequences)"), (ax2, "false detections (unknown objects)")):
        ax.set_xlabel("frames per sequence")
        ax.set_xticks(FRAMES)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    ax1.set_ylim(-0.02, 1.02)
    ax2.legend(fontsize=7)
    fig.suptitle("COIL robot case: several frames of one object" + (" (quick subset)" if quick else ""))
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    p = OUT / ("sequence_quick.png" if quick else "sequence.png")
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


def _calibrated(scores: list[float]) -> float:
    """The conformal threshold, or just above the largest null score when there are too few (``--quick``)."""
    try:
        return calibrate_threshold(scores, DEFAULT_FALSE_ALARM)
    except VisionError:
        return float(np.nextafter(max(scores), np.inf))


def main(quick: bool = False) -> dict:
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
    plot = _plot(rows, quick)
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
    save("sequence" + ("_quick" if quick else ""), res)
    return res


if __name__ == "__main__":
    from bench._common import cli

    cli(main)
