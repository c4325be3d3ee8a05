"""How far the factor graph is from the Table 1 target (graph <= 0.7 x best of the other four), and why.

On exactly the simulated runs and calibration of ``run_table1`` (``bench/table1.py``), for each
case (indoor / outdoor x single / multichannel) and seed:

1. **baseline**: the five mappers' mean object error, as Table 1, and the ratio
   graph / best of ekf, pf, mds, mds-internode ("best4");
2. **truth init**: the graph started at the TRUE object positions (the initial guess of every
   solve is replaced by the truth), so it ends in the local optimum nearest the truth;
3. **true odometry**: the graph fed odometry increments rebuilt from the run's true path,
   with tiny sigmas;
4. **both oracles** together, for the losses huber (the default), tukey, none and for
   Gaussian ranges (``range_noise='gaussian'``): an oracle MAP bound of this estimator;
5. **synthetic control**: the ranges replaced by iid log-normal draws with the calibrated
   sigma around the true 3-D distances, on the same geometry (the graph's own model is then
   exact): graph and the other four mappers on those ranges, and the ratio.

All ratios are to the best of the four other mappers on the same data (real or synthetic).

    python -m bench.table1_bounds [--quick]      (--quick: seeds 1..5 instead of 1..30)
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from bench._common import cli, save, table
from wsrn.experiments._table1 import CALIBRATION_SEEDS, _simulate
from wsrn.mapping import PAPER_PARAMS, PathLossModel, make_mapper
from wsrn.mapping._from_run import calibrate, observations_from_run
from wsrn.mapping._graph import FactorGraphMapper
from wsrn.mapping._observations import Odometry, poses_at

CASES = (("indoor", "single"), ("indoor", "multi"), ("outdoor", "single"), ("outdoor", "multi"))
OTHERS = ("ekf", "pf", "mds", "mds-internode")
MAPPERS = (*OTHERS, "graph")
LOSSES = {"huber": {}, "tukey": {"robust": "tukey"}, "none": {"robust": "none"},
          "gaussian": {"range_noise": "gaussian"}}


class TruthInitGraph(FactorGraphMapper):
    """The factor graph with every solve started at the true object positions (an oracle)."""

    def __init__(self, truth_xy: np.ndarray, **kw: Any) -> None:
        super().__init__(**kw)
        self.truth_xy = np.asarray(truth_xy, float)

    def _global_guesses(self, p, with_bias: bool) -> np.ndarray:
        b = super()._global_guesses(p, with_bias)
        p.guess[:] = self.truth_xy
        return b


def true_odometry(obs, run):
    """``obs`` with its odometry increments rebuilt from the run's true path (tiny sigmas)."""
    tp = run.truth_path
    od = obs.odometry
    t = np.concatenate([[obs.t0_s], od.time_s])
    p = poses_at(tp[:, 0], tp[:, 1:4], t)
    p[0] = obs.initial_pose
    dxy = np.diff(p[:, :2], axis=0)
    dh = np.diff(np.unwrap(p[:, 2]))
    head = p[:-1, 2] + 0.5 * dh
    sgn = np.sign(np.cos(head) * dxy[:, 0] + np.sin(head) * dxy[:, 1] + 1e-15)
    return replace(obs, odometry=Odometry(od.time_s, sgn * np.hypot(dxy[:, 0], dxy[:, 1]), dh, 1e-3, 1e-4, 1e-4))


def synthetic_ranges(obs, run, sigma_ln: float, rng: np.random.Generator):
    """``obs`` with iid log-normal ranges (``sigma_ln``) around the true 3-D distances, same geometry."""
    rr, oi = obs.ranges, obs.object_ranges
    tp, xyz = run.truth_path, run.object_truth_xyz()
    pos = poses_at(tp[:, 0], tp[:, 1:4], rr.time_s)[:, :2]
    dz = xyz[rr.object_index, 2] - run.summary["robot"]["antenna_height_m"]
    d = np.sqrt(np.sum((pos - xyz[rr.object_index, :2]) ** 2, axis=1) + dz**2)
    r = np.maximum(d * np.exp(sigma_ln * rng.standard_normal(len(d))), 0.2)
    dd = np.linalg.norm(xyz[oi.i] - xyz[oi.j], axis=1)
    ro = np.maximum(dd * np.exp(sigma_ln * rng.standard_normal(len(dd))), 0.2)
    return replace(obs, ranges=replace(rr, range_m=r, sigma_m=np.maximum(0.05, r * sigma_ln)),
                   object_ranges=replace(oi, range_m=ro, sigma_m=np.maximum(0.05, ro * sigma_ln)))


def _err(mapper, obs, truth) -> float:
    return float(np.nanmean(mapper.locate(obs).errors(truth)))


def _one_seed(args: tuple[str, str, int, dict]) -> dict[str, float]:
    """Every variant on one seed of one case (deterministic: the same run as ``run_table1``'s)."""
    scenario, mode, seed, model_dict = args
    model = PathLossModel.from_dict(model_dict)
    run = _simulate(scenario, mode, seed)
    obs = observations_from_run(run, model)
    truth = run.ground_truth()
    txy = truth.object_xy
    out = {name: _err(make_mapper(name, **PAPER_PARAMS.get(name, {})), obs, truth) for name in MAPPERS}
    out["truth_init"] = _err(TruthInitGraph(txy, covariances=False), obs, truth)
    odo = true_odometry(obs, run)
    out["true_odometry"] = _err(FactorGraphMapper(covariances=False), odo, truth)
    for loss, kw in LOSSES.items():
        out[f"both:{loss}"] = _err(TruthInitGraph(txy, covariances=False, **kw), odo, truth)
    syn = synthetic_ranges(obs, run, model.log_range_sigma(), np.random.default_rng(seed))
    out["syn:graph"] = _err(FactorGraphMapper(covariances=False), syn, truth)
    for name in OTHERS:
        out[f"syn:{name}"] = _err(make_mapper(name, **PAPER_PARAMS.get(name, {})), syn, truth)
    return out


def main(quick: bool = False) -> dict:
    t0 = time.perf_counter()
    seeds = list(range(1, 6 if quick else 31))
    with ProcessPoolExecutor(max_workers=2) as ex:
        cal = {case: list(ex.map(_simulate, *zip(*[(*case, s) for s in CALIBRATION_SEEDS]))) for case in CASES}
        models = {case: calibrate(runs) for case, runs in cal.items()}
        del cal
        jobs = [(*case, s, models[case].to_dict()) for case in CASES for s in seeds]
        results = list(ex.map(_one_seed, jobs))
    per_seed = [{"scenario": j[0], "mode": j[1], "seed": j[2], **r} for j, r in zip(jobs, results)]
    keys = list(results[0])
    rows, md_rows = [], []
    for sc, mode in CASES:
        recs = [r for r in per_seed if (r["scenario"], r["mode"]) == (sc, mode)]
        m = {k: float(np.mean([r[k] for r in recs])) for k in keys}
        best4 = min(m[k] for k in OTHERS)
        syn_best4 = min(m[f"syn:{k}"] for k in OTHERS)
        row = {"case": f"{sc} {mode}", "seeds": len(recs), "sigma_ln": models[(sc, mode)].log_range_sigma(),
               "mean_m": m, "best4_m": best4, "ratio": m["graph"] / best4,
               "ratio_truth_init": m["truth_init"] / best4, "ratio_true_odometry": m["true_odometry"] / best4,
               "ratio_both": {loss: m[f"both:{loss}"] / best4 for loss in LOSSES},
               "syn_best4_m": syn_best4, "syn_ratio": m["syn:graph"] / syn_best4}
        rows.append(row)
        md_rows.append({
            "case": row["case"], "ekf": m["ekf"], "pf": m["pf"], "mds": m["mds"], "mds-int": m["mds-internode"],
            "graph": m["graph"], "ratio": row["ratio"],
            "truth-init": f"{m['truth_init']:.3f} ({row['ratio_truth_init']:.2f})",
            "true-odometry": f"{m['true_odometry']:.3f} ({row['ratio_true_odometry']:.2f})",
            "both": m["both:huber"], "ratio-both": row["ratio_both"]["huber"],
            **{f"both {loss}": row["ratio_both"][loss] for loss in LOSSES if loss != "huber"},
            "syn graph": m["syn:graph"], "syn best4": syn_best4, "syn ratio": row["syn_ratio"],
        })
    cols = list(md_rows[0])
    for r in md_rows:  # metres with 3 decimals, ratios with 2
        for c in cols:
            if isinstance(r[c], float):
                r[c] = f"{r[c]:.2f}" if "ratio" in c or c.startswith("both ") else f"{r[c]:.3f}"
    text = table(md_rows, cols)
    wall = time.perf_counter() - t0
    print(text)
    print(f"\nseeds {seeds[0]}..{seeds[-1]}; metres; ratios to the best of ekf/pf/mds/mds-internode on the same data "
          f"('both <loss>': both oracles with that loss; 'syn': iid log-normal ranges); wall {wall:.0f} s")
    out = {"seeds": seeds, "rows": rows, "markdown": text, "wall_s": wall,
           "ranging_models": {f"{a}/{b}": mdl.to_dict() for (a, b), mdl in models.items()}, "per_seed": per_seed}
    save("table1_bounds", out)
    return out


if __name__ == "__main__":
    cli(main)
