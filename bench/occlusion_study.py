"""Study (issue 9 §6): an exemplar score that can leave out the hidden part of the object.

    python -m bench.occlusion_study [--quick]

The robot's first sight of its target is often partly hidden (bench.vision_robot: a quarter of
every COIL frame; bench.render: 20-50 % of the object behind a low box or a post in 30 % of the
trials, and most of the misses at 3-4 m). The exemplar channel scores the whole window
(:func:`wsrn.vision._exemplar.detect`): the hidden cells then add whatever the occluder
looks like. Here the window is cut into 4 x 4 blocks of 2 x 2 cells, each block's share of
the LDA score computed once (the same products as the whole score), and a window scores the
best, over *visibility hypotheses*, of its visible blocks' score divided by their own null
standard deviation (``sqrt(w_V^T Σ_VV w_V)``: each hypothesis is then a z-score too):

* ``bands``: nothing hidden, or the top, bottom, left or right quarter or half;
* ``quarters``: nothing hidden, or one of the nine 2 x 2-block squares (a quarter of the window);
* ``both``: the two sets; ``penalty`` subtracted from every hypothesis but "nothing hidden".

Everything else is the library's default (:class:`wsrn.vision.Recognizer`, its clouds, its
combined decision at its threshold, 2.5). Development frames only (no test frames of any
other bench): bench.vision_robot's generator at views 20°, 50°, ... and 10°, 40°, ... (seeds
2 / 102; 200 known + 200 absent frames), and bench.render's lit room at 3 and 4 m with the
occluder in 60 % of the trials (seed 31337; 40 known objects + 20 unknown ones,
bench.render_threshold's). Reported: top-1 at the library's threshold, and at the threshold
that lets through 1 % / 2 % of the absent frames (COIL), the absent frames' highest log-odds.
Not the default: the figures are in docs/BENCHMARKS.md "Occlusion study".
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bench._common import save, table  # noqa: E402
from wsrn.vision import Recognizer  # noqa: E402
from wsrn.vision import _exemplar as ex  # noqa: E402

#: Blocks a window side (of ``TEMPLATE_CELLS / BLOCKS`` cells each).
BLOCKS = 4
VARIANTS = {"whole window (the library)": None, "bands": ("bands", 0.0), "quarters": ("quarters", 0.0),
            "bands + quarters, penalty 0.5": ("both", 0.5)}


def hypotheses(mode: str) -> np.ndarray:
    """``(H, BLOCKS, BLOCKS)`` bool, True where hidden; the first: nothing hidden."""
    out = [np.zeros((BLOCKS, BLOCKS), bool)]
    if mode in ("quarters", "both"):
        for i in range(BLOCKS - 1):
            for j in range(BLOCKS - 1):
                m = np.zeros((BLOCKS, BLOCKS), bool)
                m[i:i + 2, j:j + 2] = True
                out.append(m)
    if mode in ("bands", "both"):
        for k in (1, 2):
            for side in range(4):
                m = np.zeros((BLOCKS, BLOCKS), bool)
                (m[:k], m[-k:], m[:, :k], m[:, -k:])[side][...] = True
                out.append(m)
    return np.stack(out)


class RobustScorer:
    """The visibility-hypothesis score of a bank (see the module docstring); ``detect`` has
    :func:`wsrn.vision._exemplar.detect`'s signature and result."""

    def __init__(self, bank: ex.ExemplarBank, mode: str, penalty: float) -> None:
        d, c = ex.N_FEATURES, bank.n // BLOCKS
        self.bank, self.penalty, self.hid = bank, float(penalty), hypotheses(mode)
        t = bank.W.shape[1]
        w = bank.W.reshape(BLOCKS, c, BLOCKS, c, d, t).transpose(0, 2, 1, 3, 4, 5)
        self.w_blocks = np.ascontiguousarray(w.reshape(BLOCKS * BLOCKS, c * c * d, t))
        mu = np.asarray(ex.robot_statistics().mu, np.float64)
        # the bias b = -w . m split over the blocks (m: mu in every cell)
        self.b_blocks = (-np.einsum("bkt,k->bt", self.w_blocks.astype(np.float64), np.tile(mu, c * c))
                         ).astype(np.float32)
        sigma, _ = ex._robot_sigma(ex.LAMBDA)
        wf = bank.W.astype(np.float64)
        sd = np.empty((len(self.hid), t))
        for h, hid in enumerate(self.hid):
            vis = np.repeat(np.repeat(~hid, c, 0), c, 1).reshape(-1)
            wv = wf * np.repeat(vis, d)[:, None]
            sd[h] = np.sqrt(np.einsum("it,ij,jt->t", wv, sigma, wv))
        self.sd = sd.astype(np.float32)
        self.hidden = self.hid.reshape(len(self.hid), -1).astype(np.float32)

    def maps(self, feat: np.ndarray, bank: ex.ExemplarBank) -> np.ndarray:
        """:func:`wsrn.vision._exemplar.score_maps`' shape, ``(py, px, T)``: each window's
        best hypothesis z-score."""
        n, d, c = bank.n, ex.N_FEATURES, bank.n // BLOCKS
        if feat.shape[0] < n or feat.shape[1] < n:
            return np.zeros((0, 0, bank.W.shape[1]), np.float32)
        win = np.lib.stride_tricks.sliding_window_view(feat, (n, n), axis=(0, 1))
        py, px = win.shape[:2]
        cols = np.ascontiguousarray(win.transpose(0, 1, 3, 4, 2)).reshape(py * px, BLOCKS, c, BLOCKS, c, d)
        cols = cols.transpose(0, 1, 3, 2, 4, 5).reshape(py * px, BLOCKS * BLOCKS, c * c * d)
        s = np.einsum("pbk,bkt->pbt", cols, self.w_blocks) + self.b_blocks[None]
        vis = s.sum(1)[:, None, :] - np.einsum("hb,pbt->pht", self.hidden, s)
        z = vis / self.sd[None]
        z[:, 1:, :] -= self.penalty
        return z.max(1).reshape(py, px, -1)

    def detect(self, image, bank, scales, n_objects=None):
        """:func:`wsrn.vision._exemplar.detect` with this window score."""
        return _LIBRARY_DETECT(image, bank, scales, n_objects, maps=self.maps)


_LIBRARY_DETECT = ex.detect


def _margins(rec: Recognizer, frames) -> list[tuple[str | None, float]]:
    """``(named object, log-odds)`` of each frame's evidence (the best object, whatever its log-odds)."""
    out = []
    for f in frames:
        e = rec.recognize(f).evidence
        if e is None or not np.isfinite(e).any():
            out.append((None, -np.inf))
            continue
        b, m = ex.posterior_margin(np.asarray(e))
        out.append((rec.names[b], m))
    return out


def _score(known: list, truth: list[str], absent: list, thr: float) -> dict:
    hits = np.array([b == t and m >= thr for (b, m), t in zip(known, truth)])
    return {"top1": float(hits.mean()), "false": float(np.mean([m >= thr for _, m in absent]))}


def _run(rec: Recognizer, variant, sets: dict) -> dict:
    orig = ex.detect
    if variant is not None:
        ex.detect = RobustScorer(rec._bank, *variant).detect
    try:
        t0 = time.perf_counter()
        out = {}
        for name, (known, truth, blurred, absent) in sets.items():
            km, am = _margins(rec, known), _margins(rec, absent)
            r = {**_score(km, truth, am, rec.exemplar_threshold),
                 "top1_subset": float(np.mean([b == t and m >= rec.exemplar_threshold
                                               for (b, m), t, s in zip(km, truth, blurred) if s])),
                 "absent_max": float(max(m for _, m in am))}
            top = sorted((m for _, m in am), reverse=True)
            for pct in (1, 2):
                k = int(len(am) * pct / 100)
                r[f"top1_at_{pct}pct"] = _score(km, truth, am, top[k] + 1e-9)["top1"]
            out[name] = r
        out["s"] = time.perf_counter() - t0
        return out
    finally:
        ex.detect = orig


def coil_set(quick: bool):
    from bench.vision_robot import ABSENT, KNOWN, TEST_ANGLES, _clouds, robot_frames

    angles = TEST_ANGLES[3::6] + (() if quick else TEST_ANGLES[1::6])
    kf, af = robot_frames(KNOWN, angles, 2), robot_frames(ABSENT, angles, 102)
    return Recognizer(_clouds()), ([f for _, _, f in kf], [f"obj{o}" for o, _, _ in kf], [b for _, b, _ in kf],
                                   [f for _, _, f in af])


def rendered_set(quick: bool):
    from bench.render import HEIGHT_M, OBJECTS, TEXTURES, coil_dir, render_trial, robot_cloud, room_scene
    from bench.render_threshold import UNKNOWN
    from wsrn.camera import Lighting, Motion, load_coil_appearance

    coil = coil_dir()
    base = room_scene(coil, TEXTURES)
    apps = {o: load_coil_appearance(coil, o, HEIGHT_M) for o in OBJECTS + UNKNOWN}
    rng = np.random.default_rng(31337)
    known, truth, occluded, absent = [], [], [], []
    for d in (3.0, 4.0):
        for _ in range(1 if quick else 2):
            for o in OBJECTS:
                fr, occ = render_trial(base, apps[o], rng, d, Lighting(), Motion(), occlusion_prob=0.6)
                known.append(fr.left)
                truth.append(f"obj{o}")
                occluded.append(occ)
        for o in UNKNOWN:
            fr, _ = render_trial(base, apps[o], rng, d, Lighting(), Motion(), occlusion_prob=0.6)
            absent.append(fr.left)
    rec = Recognizer([robot_cloud(apps[o], f"obj{o}") for o in OBJECTS], feature_params={"contrast_threshold": 0.02})
    return rec, (known, truth, occluded, absent)


def main(quick: bool = False) -> dict:
    from bench.render import coil_dir

    if coil_dir() is None:
        return {"skipped": "coil absent"}
    t0 = time.perf_counter()
    rec_c, coil = coil_set(quick)
    rec_r, rend = rendered_set(quick)
    rows = []
    for label, variant in VARIANTS.items():
        a = _run(rec_c, variant, {"coil": coil})
        b = _run(rec_r, variant, {"rendered": rend})
        c, r = a["coil"], b["rendered"]
        rows.append({"variant": label, "coil_top1": c["top1"], "coil_blurred": c["top1_subset"],
                     "coil_false": c["false"], "coil_top1_at_1pct": c["top1_at_1pct"],
                     "coil_top1_at_2pct": c["top1_at_2pct"], "coil_absent_max": c["absent_max"],
                     "rendered_top1": r["top1"], "rendered_occluded": r["top1_subset"],
                     "rendered_false": r["false"], "rendered_absent_max": r["absent_max"],
                     "s_coil": a["s"], "s_rendered": b["s"]})
        print(rows[-1], flush=True)
    text = table(rows, list(rows[0]))
    print(text)
    out = {"rows": rows, "markdown": text, "frames": {"coil_known": len(coil[0]), "coil_absent": len(coil[3]),
                                                     "rendered_known": len(rend[0]), "rendered_absent": len(rend[3]),
                                                     "rendered_occluded": int(sum(rend[2]))},
           "wall_s": time.perf_counter() - t0}
    save("occlusion_study" + ("_quick" if quick else ""), out)
    return out


if __name__ == "__main__":
    main("--quick" in sys.argv[1:])
