"""Several frames, not one: evidence accumulated over a sequence (wsrn.vision._sequence, CLI --sequence)."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest

from tests.conftest import shared_dataset
from wsrn.cli import main
from wsrn.vision import Recognizer, apply_motion_blur, build_cloud
from wsrn.vision._features import VisionError
from wsrn.vision._recognition import Detection, Recognition
from wsrn.vision._sequence import (
    DEFAULT_MODEL,
    EvidenceModel,
    SequenceRecognizer,
    accumulate_evidence,
    calibrate_threshold,
    fit_evidence_model,
    frame_sharpness,
    sharpness_weights,
    threshold_for,
)
from wsrn.vision._synthetic import cluttered_background, paste_object

#: A model for the synthetic objects below (default frame features): weak detections (2-3
#: inliers) are what a patch of clutter gives a cloud frame after frame; 4+ is the object's.
SYN_MODEL = EvidenceModel(min_inliers=2, llr=(-0.4, 1.5, 3.0, 4.5, 6.0), pose_llr=1.0,
                          confuser_llr=(-0.9, 3.5, 3.0, 1.0, 0.0), confuser_prior=0.05)

# --------------------------------------------------------------------------- fixtures


def _object(seed: int) -> np.ndarray:
    return np.maximum(cluttered_background((128, 128), seed), 70).astype(np.uint8)


def _views(img: np.ndarray) -> list[np.ndarray]:
    return [cv2.warpAffine(img, cv2.getRotationMatrix2D((64.0, 64.0), a, 1.0), (128, 128), borderValue=(70, 70, 70))
            for a in (-10.0, 0.0, 10.0)]


@pytest.fixture(scope="module")
def synth():
    objs = {f"syn{i}": _object(100 + i) for i in range(3)}
    clouds = [build_cloud(_views(im), name, per_view=40, budget_bytes=200_000) for name, im in objs.items()]
    return objs, clouds


def _scene(obj: np.ndarray, n: int, seed: int, scale: float = 0.45, blur: float = 4.0) -> list[np.ndarray]:
    """One scene: fixed clutter and occluder, the object drifting a few pixels, fresh blur per frame."""
    rng = np.random.default_rng(seed)
    bg = cluttered_background((240, 320), rng)
    out = []
    for k in range(n):
        f, _ = paste_object(bg, obj, scale, (100 + 3 * k, 80 - 2 * k), occlusion=0.25, rng=np.random.default_rng(5))
        out.append(apply_motion_blur(f, blur, float(rng.uniform(0, np.pi))))
    return out


def _rec(*dets: tuple[str, int, tuple[float, float]]) -> Recognition:
    ds = [Detection(object=o, score=float(n), inliers=n, bbox=(c[0] - 5, c[1] - 5, c[0] + 5, c[1] + 5), centroid=c,
                    matches=n) for o, n, c in dets]
    ds.sort(key=lambda d: -d.score)
    return Recognition(best=ds[0].object if ds else None, detections=ds, n_keypoints=100)


# --------------------------------------------------------------------------- end to end, synthetic


def test_accumulation_beats_one_frame(synth):
    objs, clouds = synth
    frames = _scene(objs["syn1"], 6, seed=4)
    single = Recognizer(clouds, min_inliers=6)  # a per-frame decision
    assert sum(single.recognize(f).best == "syn1" for f in frames) <= 1
    seq = SequenceRecognizer.from_clouds(clouds, SYN_MODEL)
    one = seq.recognize(frames[:1])
    assert one.best is None and one.frames_used == 1
    dec = seq.recognize(frames)
    assert dec.best == "syn1" and dec.frames_used == 6
    assert dec.score >= dec.threshold == pytest.approx(math.log(3 / 0.02))
    assert dec.evidence["syn1"] > one.evidence["syn1"] + 10


def test_absent_object_stays_absent(synth):
    _, clouds = synth
    frames = _scene(_object(200), 8, seed=3)
    dec = SequenceRecognizer.from_clouds(clouds, SYN_MODEL).recognize(frames)
    assert dec.best is None and max(dec.evidence.values()) < dec.threshold


def test_blurred_frames_weigh_less(synth):
    objs, _ = synth
    sharp = paste_object(cluttered_background((240, 320), 11), objs["syn0"], 0.8, (60, 40))[0]
    blurred = apply_motion_blur(sharp, 7.0, 0.3)
    s_sharp, s_blur = frame_sharpness(sharp), frame_sharpness(blurred)
    assert s_blur < 0.7 * s_sharp
    # contrast does not change it
    dim = (sharp.astype(np.float32) * 0.4).astype(np.uint8)
    assert frame_sharpness(dim) == pytest.approx(s_sharp, rel=0.1)
    w = sharpness_weights([s_sharp, s_blur])
    assert w[0] == 1.0 and 0 < w[1] < 0.7
    # the same detection counts less in the blurred frame
    inl_sharp_hit = np.array([[4], [0]])
    inl_blur_hit = np.array([[0], [4]])
    e_sharp = accumulate_evidence(inl_sharp_hit, w, SYN_MODEL)[0]
    e_blur = accumulate_evidence(inl_blur_hit, w, SYN_MODEL)[0]
    assert e_blur < e_sharp
    # a frame far less sharp than the best is not used
    assert sharpness_weights([10.0, 1.0]).tolist() == [1.0, 0.0]
    assert sharpness_weights([0.0, 0.0]).tolist() == [1.0, 1.0]


# --------------------------------------------------------------------------- arrays


def test_evidence_accumulates_on_simulated_counts():
    """Counts drawn from the model's own present/absent histograms: more frames, more top-1, few false."""
    rng = np.random.default_rng(0)
    p_present = np.array([0.65, 0.15, 0.08, 0.05, 0.04, 0.03])  # not detected, 2, 3, 4, 5, 6+
    p_absent = np.array([0.985, 0.013, 0.0015, 0.0004, 0.0001, 0.0])

    def counts(p: np.ndarray, size) -> np.ndarray:  # bucket 0: not detected, bucket i: i + 1 inliers
        b = rng.choice(6, size=size, p=p)
        return np.where(b == 0, 0, b + 1)

    model = fit_evidence_model(counts(p_present, 20000), counts(p_absent, 200000), min_inliers=2, max_inliers=6)
    assert model.llr[0] < 0 < model.llr[1] < model.llr[-1]
    m, alpha = 10, 0.02
    thr = threshold_for(m, alpha)

    def sample(k: int, present: bool) -> np.ndarray:
        n = counts(p_absent, (k, m))
        if present:
            n[:, 0] = counts(p_present, k)
        return n

    def rates(k: int) -> tuple[float, float]:
        top1, false = [], []
        for _ in range(400):
            e = accumulate_evidence(sample(k, True), np.ones(k), model)
            top1.append(int(np.argmax(e)) == 0 and e.max() >= thr)
            false.append(accumulate_evidence(sample(k, False), np.ones(k), model).max() >= thr)
        return float(np.mean(top1)), float(np.mean(false))

    t1, f1 = rates(1)
    t5, f5 = rates(5)
    t10, f10 = rates(10)
    assert t1 < t5 < t10 and t10 > 0.4
    assert max(f1, f5, f10) <= alpha


def test_lookalike_saturates_but_strong_frames_pass():
    k = 10
    weak = np.full((k, 1), 2)
    cen = np.tile(np.array([[[100.0, 80.0]]]), (k, 1, 1))
    naive = EvidenceModel(min_inliers=2, llr=SYN_MODEL.llr)
    assert accumulate_evidence(weak, np.ones(k), naive, cen, 240)[0] > 10
    e_weak = accumulate_evidence(weak, np.ones(k), SYN_MODEL, cen, 240)[0]
    assert e_weak < math.log(1 / SYN_MODEL.confuser_prior)
    strong = np.full((k, 1), 5)
    assert accumulate_evidence(strong, np.ones(k), SYN_MODEL, cen, 240)[0] > 30


def test_pose_consistency_is_a_bonus_only():
    model = EvidenceModel(min_inliers=2, llr=(-0.4, 1.5, 3.0), pose_llr=1.0)
    inl = np.array([[3], [3], [3]])
    together = np.array([[[50.0, 50.0]], [[52.0, 49.0]], [[55.0, 53.0]]])
    apart = np.array([[[10.0, 10.0]], [[200.0, 150.0]], [[300.0, 20.0]]])
    e0 = accumulate_evidence(inl, np.ones(3), model)[0]
    assert accumulate_evidence(inl, np.ones(3), model, together, 240)[0] == pytest.approx(e0 + 2.0)
    assert accumulate_evidence(inl, np.ones(3), model, apart, 240)[0] == pytest.approx(e0)


def test_decide_names_the_best_and_counts_frames():
    seq = SequenceRecognizer(Recognizer([_cloud("a"), _cloud("b")], min_inliers=2, feature_params={}), SYN_MODEL)
    recs = [_rec(("a", 5, (50.0, 50.0)), ("b", 2, (200.0, 30.0))), _rec(("a", 4, (52.0, 51.0))), _rec()]
    dec = seq.decide(recs, [1.0, 0.9, 0.1], 240)
    assert dec.best == "a" and dec.frames_used == 2 and dec.weights[2] == 0.0
    assert dec.score == dec.evidence["a"] > dec.evidence["b"]
    with pytest.raises(VisionError):
        seq.decide(recs, [1.0], 240)
    with pytest.raises(VisionError):
        seq.decide([], [], 240)


def _cloud(name: str):
    return build_cloud(_views(_object(300 + ord(name))), name, per_view=10)


# --------------------------------------------------------------------------- model and parameters


def test_model_roundtrip_and_validation(tmp_path):
    p = tmp_path / "m.json"
    SYN_MODEL.save(p)
    assert EvidenceModel.load(p) == SYN_MODEL
    assert EvidenceModel.from_dict(DEFAULT_MODEL.to_dict()) == DEFAULT_MODEL
    with pytest.raises(VisionError, match="non-decreasing"):
        EvidenceModel(min_inliers=2, llr=(0.0, 2.0, 1.0))
    with pytest.raises(VisionError, match="confuser_llr"):
        EvidenceModel(min_inliers=2, llr=(0.0, 1.0), confuser_prior=0.1)
    with pytest.raises(VisionError, match="min_inliers"):
        EvidenceModel(min_inliers=1, llr=(0.0, 1.0))
    p.write_text("{not json")
    with pytest.raises(VisionError, match="cannot read"):
        EvidenceModel.load(p)
    with pytest.raises(VisionError):
        threshold_for(10, 1.5)
    with pytest.raises(VisionError):
        accumulate_evidence(np.zeros((3, 2)), np.ones(2), SYN_MODEL)


def test_recognizer_must_match_the_model(synth):
    _, clouds = synth
    with pytest.raises(VisionError, match="min_inliers"):
        SequenceRecognizer(Recognizer(clouds, min_inliers=6, feature_params={}), SYN_MODEL)
    with pytest.raises(VisionError, match="feature_params"):
        SequenceRecognizer(Recognizer(clouds, min_inliers=2, feature_params={"contrast_threshold": 0.03}),
                           DEFAULT_MODEL)
    with pytest.raises(VisionError, match="evidence model"):
        SequenceRecognizer.from_clouds(clouds, SYN_MODEL, recognizer_params={"min_inliers": 3})


# --------------------------------------------------------------------------- CLI


@pytest.fixture(scope="module")
def cli_files(synth, tmp_path_factory):
    objs, clouds = synth
    base = tmp_path_factory.mktemp("seq")
    cloud_args = []
    for c in clouds:
        p = base / f"{c.name}.cloud"
        c.save(p)
        cloud_args += ["--cloud", str(p)]
    imgs = []
    for k, f in enumerate(_scene(objs["syn1"], 4, seed=4)):
        p = base / f"f{k}.png"
        cv2.imwrite(str(p), f)
        imgs.append(str(p))
    model = base / "syn.json"
    SYN_MODEL.save(model)
    return base, cloud_args, imgs, model


def test_cli_sequence_json_schema(cli_files, capsys):
    base, clouds, imgs, model = cli_files
    assert main(["recognize", *clouds, "--sequence", *imgs, "--evidence-model", str(model), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"results", "sequence"}
    assert [r["image"] for r in out["results"]] == imgs
    for r in out["results"]:
        assert set(r) == {"image", "best", "detections", "evidence", "candidate"}  # as `wsrn recognize`
        assert r["evidence"] is None and r["candidate"] is None  # the keypoint model: no channel
        for d in r["detections"]:
            assert set(d) == {"object", "score", "inliers", "bbox", "log_nfa", "colour_llr", "exemplar_z"}
            assert d["inliers"] >= 6
    q = out["sequence"]
    assert {"best", "frames_used", "score"} <= set(q)
    assert q["best"] == "syn1" and q["frames_used"] == 4 and q["score"] >= q["threshold"]
    assert q["false_alarm"] == 0.02 and set(q["evidence"]) == {"syn0", "syn1", "syn2"} and len(q["weights"]) == 4
    # the text form ends with the sequence line
    assert main(["recognize", *clouds, "--sequence", *imgs, "--evidence-model", str(model)]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("sequence of 4 frames")


def test_cli_without_sequence_is_unchanged(cli_files, capsys):
    _, clouds, imgs, _ = cli_files
    assert main(["recognize", *clouds, *imgs[:2], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"results"} and len(out["results"]) == 2


@pytest.mark.parametrize(
    "extra, rc, message",
    [
        (["--false-alarm", "0.1"], 2, "need --sequence"),
        (["--sequence", "--false-alarm", "1.5"], 2, "--false-alarm must be in (0, 1)"),
        (["--sequence", "--evidence-model", "/nonexistent/m.json"], 1, "m.json: no such file"),
        (["--sequence", "/nonexistent/frame.png"], 1, "frame.png: no such image"),
    ],
)
def test_cli_sequence_errors_are_one_line(cli_files, capsys, extra, rc, message):
    _, clouds, imgs, _ = cli_files
    assert main(["recognize", *clouds, *extra, *imgs[:2]]) == rc
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


# --------------------------------------------------------------------------- COIL (real data)


def test_coil_sequence_with_default_model():
    """Three COIL clouds, a scene of object 39 (scale 0.6, blur 4 px), and one of an unknown object."""
    from wsrn.vision._synthetic import paste_object as paste

    coil = shared_dataset("coil")

    def view(o: int, a: int) -> np.ndarray:
        return cv2.imread(str(coil / f"obj{o}__{a}.png"))

    clouds = [build_cloud([view(o, a) for a in range(0, 360, 30)], f"obj{o}", per_view=20, background_level=55)
              for o in (13, 39, 43)]
    seq = SequenceRecognizer.from_clouds(clouds, DEFAULT_MODEL)
    rng = np.random.default_rng(4)

    def scene(o: int) -> list[np.ndarray]:
        bg = cluttered_background((240, 320), rng)
        return [apply_motion_blur(paste(bg, view(o, a), 0.6, (90 + 2 * k, 60))[0], 4.0, float(rng.uniform(0, np.pi)))
                for k, a in enumerate((10, 15, 20, 25, 35))]

    assert seq.recognize(scene(39)).best == "obj39"
    assert seq.recognize(scene(60)).best is None


def test_calibrated_threshold_is_conformal():
    rng = np.random.default_rng(1)
    null = rng.normal(size=199)
    thr = calibrate_threshold(null, 0.02)
    # ceil(0.98 * 200) = 196th smallest: 3 of the 199 calibration scores reach it
    assert (null >= thr).sum() == 3 and thr > np.sort(null)[195]
    fresh = rng.normal(size=(400, 199))
    assert np.mean(fresh >= thr) <= 0.03
    with pytest.raises(VisionError, match="need at least 49"):
        calibrate_threshold(null[:40], 0.02)
    # ties: a score equal to the order statistic never passes
    assert calibrate_threshold(np.zeros(100), 0.1) > 0.0


# --------------------------------------------------------------------------- the combined decision

from tests.vision.test_exemplar import _object as _plain_object  # noqa: E402
from wsrn.vision._sequence import (  # noqa: E402
    DEFAULT_COMBINED_MODEL,
    LOG_ODDS_EDGES,
    CombinedEvidenceModel,
    fit_combined_model,
    frame_log_odds,
    load_evidence_model,
    recognize_sequence,
)

#: Buckets at 1 and 3 nats: "not detected", [1, 3), >= 3; no look-alikes.
TINY_TABLE = EvidenceModel(min_inliers=2, llr=(-0.5, 1.0, 4.0), absent_detect=0.05)
TINY = CombinedEvidenceModel(evidence=TINY_TABLE, edges=(1.0, 3.0), frames=(1, 4), false_alarms=(0.01, 0.1),
                             thresholds=((3.0, 2.0), (2.0, 1.0)))


def test_frame_log_odds_against_the_other_objects():
    e = np.array([[4.0, 0.0, -1.0], [np.nan, np.nan, np.nan], [2.0, -np.inf, 1.0]])
    # with the single-frame decision's unknown competitor: its posterior_margin
    from wsrn.vision._exemplar import UNKNOWN_EVIDENCE, posterior_margin

    lo_u = frame_log_odds(e + UNKNOWN_EVIDENCE, UNKNOWN_EVIDENCE)
    assert lo_u[0, 0] == pytest.approx(posterior_margin(e[0] + UNKNOWN_EVIDENCE)[1])
    assert lo_u[0, 0] == pytest.approx(4.0 - np.log(np.exp(0.0) + np.exp(-1.0) + 1.0))
    lo = frame_log_odds(e)  # against the known objects alone (the default)
    assert lo[0, 0] == pytest.approx(4.0 - np.log(np.exp(0.0) + np.exp(-1.0)))
    assert lo[0, 2] == pytest.approx(-1.0 - np.log(np.exp(4.0) + np.exp(0.0)))
    assert np.isnan(lo[1]).all()  # no channel on that frame
    # an unscored object counts as the frame's least likely one (1.0 here)
    assert lo[2, 1] == pytest.approx(1.0 - np.log(np.exp(2.0) + np.exp(1.0)))
    # with two objects the log-odds are opposite
    two = frame_log_odds(np.array([[2.5, 0.5]]))
    assert two[0, 0] == pytest.approx(2.0) and two[0, 1] == pytest.approx(-2.0)
    with pytest.raises(VisionError, match="M >= 2"):
        frame_log_odds(e[:, :1])
    with pytest.raises(VisionError, match=r"\+inf"):
        frame_log_odds(np.array([[np.inf, 0.0]]))


def test_combined_model_buckets_thresholds_and_files(tmp_path):
    assert TINY.counts(np.array([-5.0, 0.99, 1.0, 2.9, 3.0, 50.0, np.nan])).tolist() == [0, 0, 2, 2, 3, 3, 0]
    assert TINY.threshold(1, 0.01) == 3.0 and TINY.threshold(4, 0.1) == 1.0
    assert TINY.threshold(2, 0.01) == pytest.approx(2.5)  # halfway in log K
    assert TINY.threshold(100, 0.01) == 2.0 and TINY.threshold(1, math.sqrt(0.001)) == pytest.approx(2.5)
    with pytest.raises(VisionError, match="calibrated for false-alarm rates 0.01 to 0.1"):
        TINY.threshold(1, 0.2)
    with pytest.raises(VisionError, match="must not increase"):
        CombinedEvidenceModel(evidence=TINY_TABLE, edges=(1.0, 3.0), frames=(1,), false_alarms=(0.01, 0.1),
                              thresholds=((1.0,), (2.0,)))
    with pytest.raises(VisionError, match="frames must be increasing"):
        CombinedEvidenceModel(evidence=TINY_TABLE, edges=(1.0, 3.0), frames=(3, 1), false_alarms=(0.1,),
                              thresholds=((1.0, 1.0),))
    with pytest.raises(VisionError, match="3 values"):
        CombinedEvidenceModel(evidence=SYN_MODEL, edges=(1.0, 3.0), frames=(1,), false_alarms=(0.1,),
                              thresholds=((1.0,),))
    p = tmp_path / "c.json"
    TINY.save(p)
    assert load_evidence_model(p) == TINY
    SYN_MODEL.save(p)
    assert load_evidence_model(p) == SYN_MODEL
    p.write_text('{"kind": "combined", "frames": [1]}')
    with pytest.raises(VisionError, match="c.json: combined evidence model: bad field"):
        load_evidence_model(p)
    # the default covers the stated rate and every length, and its file round-trips
    assert DEFAULT_COMBINED_MODEL.threshold(7, 0.02) > 0 and DEFAULT_COMBINED_MODEL.edges == LOG_ODDS_EDGES
    assert CombinedEvidenceModel.from_dict(DEFAULT_COMBINED_MODEL.to_dict()) == DEFAULT_COMBINED_MODEL


def _synthetic_sequences(rng: np.random.Generator, n: int, k: int, m: int, present: bool):
    """Evidence of ``n`` sequences of ``k`` frames over ``m`` objects: noise, and (``present``)
    object 0 clearly ahead in about half of the frames."""
    out = []
    for _ in range(n):
        e = rng.normal(0.0, 1.0, (k, m))
        if present:
            e[rng.random(k) < 0.5, 0] += 5.0
        out.append((e, np.ones(k)))
    return out


def test_fit_combined_model_tables_and_conformal_thresholds():
    rng = np.random.default_rng(3)
    known = [(e, s, 0) for e, s in _synthetic_sequences(rng, 60, 5, 4, True)]
    null = _synthetic_sequences(rng, 199, 5, 4, False)
    m = fit_combined_model(known, null, frames=(1, 5), false_alarms=(0.02, 0.1), unknown=-np.inf)
    assert m.evidence.llr[-1] > 2 > m.evidence.llr[0] and m.evidence.llr[0] < 0
    # the same sequences on the decision's scale (an unknown object at UNKNOWN_EVIDENCE): the same
    # model, its unknown stored and saved
    from wsrn.vision._exemplar import UNKNOWN_EVIDENCE

    big = 60.0  # far above the unknown object: its term vanishes
    mu = fit_combined_model([(e + big, s, t) for e, s, t in known], [(e + big, s) for e, s in null],
                            frames=(1, 5), false_alarms=(0.02, 0.1))
    assert mu.unknown == UNKNOWN_EVIDENCE and mu.thresholds == m.thresholds and mu.evidence == m.evidence
    assert CombinedEvidenceModel.from_dict(mu.to_dict()) == mu and m.to_dict()["unknown"] is None
    with pytest.raises(VisionError, match="unknown must be"):
        CombinedEvidenceModel(evidence=m.evidence, edges=m.edges, frames=m.frames, false_alarms=m.false_alarms,
                              thresholds=m.thresholds, unknown=float("nan"))
    for j, k in enumerate((1, 5)):
        sc = np.array([m.scores(e[:k], s[:k])[0].max() for e, s in null])
        assert (sc >= m.thresholds[0][j]).sum() <= 4  # conformal: ceil(0.98 * 200) = 196th of 199
        assert (sc >= m.thresholds[1][j]).sum() <= 20
    assert all(a >= b for a, b in zip(*m.thresholds))
    # held-out: five frames find the object far more often than one, at the stated rate
    fresh_known = _synthetic_sequences(rng, 100, 5, 4, True)
    fresh_null = _synthetic_sequences(rng, 400, 5, 4, False)

    def named(seqs, k):
        out = []
        for e, s in seqs:
            ev, used = m.scores(e[:k], s[:k])
            out.append(int(np.argmax(ev)) if ev.max() >= m.threshold(used, 0.02) else None)
        return out

    assert np.mean([b == 0 for b in named(fresh_known, 5)]) > np.mean([b == 0 for b in named(fresh_known, 1)]) + 0.2
    assert np.mean([b is not None for b in named(fresh_null, 5)]) <= 0.04
    with pytest.raises(VisionError, match="need at least 99"):
        fit_combined_model(known, null[:50], frames=(1,), false_alarms=(0.01,))
    with pytest.raises(VisionError, match="at least 10 frames"):
        fit_combined_model(known, null, frames=(1, 10), false_alarms=(0.1,))


def test_top2_statistic_sums_the_two_best_frames():
    """statistic="top2": each object's two highest per-frame log-odds over the frames used
    (weight > 0, with evidence); its thresholds are calibrated for it, and it round-trips."""
    m = dataclasses.replace(TINY, statistic="top2")
    e = np.array([[4.0, 0.0], [1.0, 2.0], [np.nan, np.nan], [3.0, -1.0], [9.0, -9.0]])
    lo = frame_log_odds(e)  # two objects: +-(e0 - e1)
    sc, used = m.scores(e, np.array([1.0, 1.0, 1.0, 1.0, 0.0]))  # the last frame not used (weight 0)
    assert used == 3 and sc.tolist() == pytest.approx([lo[0, 0] + lo[3, 0], lo[1, 1] + lo[0, 1]])
    one, used1 = m.scores(e[:1], np.ones(1))
    assert used1 == 1 and one.tolist() == pytest.approx(lo[0].tolist())
    none, used0 = m.scores(e[2:3], np.ones(1))
    assert used0 == 0
    assert CombinedEvidenceModel.from_dict(m.to_dict()) == m and TINY.to_dict()["statistic"] == "buckets"
    # a model saved before the statistic and the unknown object existed loads as it was fitted
    old = {k: v for k, v in m.to_dict().items() if k not in ("statistic", "unknown")}
    legacy = CombinedEvidenceModel.from_dict(old)
    assert legacy.statistic == "buckets" and legacy.unknown == -math.inf
    with pytest.raises(VisionError, match="statistic must be one of"):
        dataclasses.replace(TINY, statistic="mean")
    # fitted: its thresholds are the top2 scores' conformal quantiles over the null sequences
    rng = np.random.default_rng(4)
    known = [(e, s, 0) for e, s in _synthetic_sequences(rng, 40, 5, 3, True)]
    null = _synthetic_sequences(rng, 199, 5, 3, False)
    f = fit_combined_model(known, null, frames=(1, 5), false_alarms=(0.02,), unknown=-np.inf)
    assert f.statistic == "top2"
    sc5 = np.array([f.scores(e, s)[0].max() for e, s in null])
    assert (sc5 >= f.thresholds[0][1]).sum() <= 4 < (sc5 >= f.thresholds[0][1] - 0.5).sum()


def _erec(best: str | None, evidence: tuple[float, ...] | None) -> Recognition:
    return Recognition(best=best, detections=[], n_keypoints=10, evidence=evidence)


def test_combined_sequence_decision(exemplar_clouds):
    rec = Recognizer(exemplar_clouds)
    seq = SequenceRecognizer(rec, TINY, false_alarm=0.1)
    assert seq.mode == "combined" and seq.names == ["obj0", "obj1"]
    # log-odds 2 (bucket [1, 3)): llr 1.0, below one frame's threshold 2.0
    one = seq.decide([_erec(None, (1.0, -1.0))], [1.0], 240)
    assert one.best is None and one.score == pytest.approx(1.0) and one.threshold == 2.0 and one.mode == "combined"
    # three such frames (two without the channel): 3.0 nats against 3 frames' threshold
    three = seq.decide([_erec(None, (1.0, -1.0))] * 3 + [_erec(None, None)] * 2, [1.0] * 5, 240)
    assert three.frames_used == 3 and three.threshold == pytest.approx(TINY.threshold(3, 0.1))
    assert three.best == "obj0" and three.score == pytest.approx(3.0)
    # obj1 is "not detected" in those frames: 3 x the miss ratio
    miss = math.log1p(-(1 - (1 - 0.05) * math.exp(-0.5))) - math.log1p(-0.05)
    assert three.evidence["obj1"] == pytest.approx(3 * miss)
    none = seq.decide([_erec(None, None)], [1.0], 240)
    assert none.best is None and none.frames_used == 0 and none.score == -math.inf
    with pytest.raises(VisionError, match="2 objects"):
        seq.decide([_erec(None, (1.0, 0.0, 0.0))], [1.0], 240)
    # the clouds choose the decision; a combined model needs the channel
    assert SequenceRecognizer(rec).model is DEFAULT_COMBINED_MODEL
    assert SequenceRecognizer.from_clouds(exemplar_clouds).mode == "combined"
    assert SequenceRecognizer.from_clouds(exemplar_clouds, recognizer_params={"exemplar": False}).mode == "keypoints"
    with pytest.raises(VisionError, match="runs the exemplar channel"):
        SequenceRecognizer(Recognizer(exemplar_clouds, exemplar=False), TINY)
    with pytest.raises(VisionError, match="calibrated for false-alarm rates"):
        SequenceRecognizer(rec, TINY, false_alarm=0.5)


def test_combined_sequence_end_to_end(exemplar_clouds, tmp_path):
    """A scene of obj1, small and blurred, seen in 5 frames; a scene of clutter alone."""
    seq = SequenceRecognizer.from_clouds(exemplar_clouds)
    bg = cluttered_background((240, 320), 51)
    rng = np.random.default_rng(2)
    frames = [apply_motion_blur(paste_object(bg, _plain_object(1), 0.6, (120 + 3 * k, 70))[0], 5.0,
                                float(rng.uniform(0, np.pi))) for k in range(5)]
    dec = seq.recognize(frames)
    assert dec.best == "obj1" and dec.frames_used >= 3 and dec.score >= dec.threshold
    assert all(r.evidence is not None and len(r.evidence) == 2 for r in dec.recognitions)
    assert seq.recognize([cluttered_background((240, 320), 60 + k) for k in range(5)]).best is None
    # the CLI's JSON: per-image results are each frame's own decision
    paths = []
    for k, f in enumerate(frames):
        paths.append(str(tmp_path / f"f{k}.png"))
        cv2.imwrite(paths[-1], f)
    cloud_paths = []
    for c in exemplar_clouds:
        cloud_paths.append(str(tmp_path / f"{c.name}.cloud"))
        c.save(cloud_paths[-1])
    out = recognize_sequence(paths, cloud_paths)
    assert out["sequence"]["mode"] == "combined" and out["sequence"]["best"] == "obj1"
    single = Recognizer(exemplar_clouds)
    assert [r["best"] for r in out["results"]] == [single.recognize(cv2.imread(p)).best for p in paths]
    # each image's result is `wsrn recognize`'s, evidence and candidate included
    for r, p in zip(out["results"], paths):
        want = {"image": p, **single.result_json(single.recognize(cv2.imread(p)))}
        assert set(r) == set(want) and r["best"] == want["best"]
        assert r["candidate"]["object"] == want["candidate"]["object"]
        assert r["candidate"]["log_odds"] == pytest.approx(want["candidate"]["log_odds"], abs=0.01)
        assert r["evidence"] == pytest.approx(want["evidence"], abs=0.01)
    assert all(r["candidate"]["object"] == "obj1" for r in out["results"])
    kp = recognize_sequence(paths, cloud_paths, exemplar=False)
    assert kp["sequence"]["mode"] == "keypoints"
