"""The paper's Table 1: mean localisation error of each mapper, single vs multichannel.

For each scenario (``indoor``, ``outdoor``) and ranging mode, missions are simulated for many
seeds; every mapper maps the same runs; the per-run mean error over the objects is averaged
over seeds, with a 95 % confidence interval (Student t).

* **single channel**: every round on the discovery channel (26), repeated 4 times per station;
* **multichannel**: 4 maximally spaced channels (26, 21, 16, 11), one round each.

Both modes collect the same number of samples per station (the paper's point: multichannel
ranging takes about the time single-channel ranging needs to average the fast fading). The
ranging model (eq. 1: P0, eta, per-object offsets) is calibrated on separate runs of the same
scenario (seeds from 1000 up), in the same mode, with the true distances known.
The ``graph`` mapper also gets the dB-domain model (eq. 1': the reverberant floor and a
distance-dependent std, fitted on the same seeds' fixed-path and lattice tours) and uses its
likelihood on the RSSI itself (``FactorGraphMapper``, ``range_noise="rssi"``); the paper's four
map eq. (2)'s ranges.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

__all__ = ["PAPER_TABLE1", "MODES", "Table1Row", "run_table1", "mode_config"]

#: Bardella et al. 2012, Table 1 (real testbed, 5 nodes), metres.
PAPER_TABLE1: dict[tuple[str, str], dict[str, float]] = {
    ("indoor", "single"): {"ekf": 3.16, "pf": 3.44, "mds": 1.92, "mds-internode": 1.95},
    ("indoor", "multi"): {"ekf": 1.25, "pf": 1.90, "mds": 1.32, "mds-internode": 0.87},
    ("outdoor", "single"): {"ekf": 2.37, "pf": 1.82, "mds": 1.88, "mds-internode": 1.87},
    ("outdoor", "multi"): {"ekf": 1.14, "pf": 0.80, "mds": 0.95, "mds-internode": 0.90},
}

MODES = {"single": {"n_channels": 1, "repeats": 4}, "multi": {"n_channels": 4, "repeats": 1}}
CALIBRATION_SEEDS = (1000, 1001, 1002, 1003)


@dataclass
class Table1Row:
    scenario: str
    mode: str
    mapper: str
    mean_m: float
    ci95_m: float
    n: int
    paper_m: float | None

    def as_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "mode": self.mode, "mapper": self.mapper, "mean_m": self.mean_m,
                "ci95_m": self.ci95_m, "seeds": self.n, "paper_m": self.paper_m}


def mode_config(scenario: str, mode: str):
    from wsrn.mission import RunConfig
    from wsrn.protocol._params import HarvestParams, ProtocolParams

    h = HarvestParams(**MODES[mode])
    return RunConfig(scenario=scenario, protocol=replace(ProtocolParams(), harvest=h))


def _simulate(scenario: str, mode: str, seed: int):
    from wsrn.mapping._from_run import run_data_from_radio_run
    from wsrn.mission import simulate_radio

    cfg = mode_config(scenario, mode)
    return run_data_from_radio_run(simulate_radio(cfg.resolve_scenario(), cfg, seed))


def _t95(n: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, max(1, n - 1)))


def run_table1(
    seeds: Iterable[int] = range(1, 31),
    scenarios: Iterable[str] = ("indoor", "outdoor"),
    modes: Iterable[str] = ("single", "multi"),
    mappers: Iterable[str] = ("ekf", "pf", "mds", "mds-internode", "graph"),
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    scheduler: Any = None,
) -> tuple[list[Table1Row], dict[str, Any]]:
    """Run the experiment on the sweep machinery (:func:`wsrn.sweep.run_sweep`).

    One trial per (scenario, mode, mapper, seed), the paper's four with the paper's own
    settings (``settings="paper"``); the mappers of one (scenario, mode, seed) map the same
    run. The observations also carry the dB-domain model (eq. 1', calibrated on the same
    seeds' fixed-path and lattice tours, :func:`wsrn.mission.calibration_model`), which the
    ``graph`` mapper uses for its likelihood; the paper's four map eq. (2)'s ranges (the fixed
    path's straight calibration). ``scheduler``: a Dask scheduler address or client (else
    ``workers`` local processes). Returns the table rows and the raw per-seed errors.
    """
    from wsrn.sweep import SweepSpec, Trial, run_sweep

    seeds, scenarios, modes, mappers = list(seeds), list(scenarios), list(modes), tuple(mappers)
    trials = [Trial(scenario=sc, channels=mode, mapper=m, settings="paper", seed=int(seed))
              for sc in scenarios for mode in modes for seed in seeds for m in mappers]
    res = run_sweep(SweepSpec(tuple(trials), source="table1"), workers=workers, scheduler=scheduler,
                    progress=(lambda done, total, what: progress(done, total)) if progress else None)
    bad = [r for r in res.rows if r["status"] != "ok"]
    if bad:
        r = bad[0]
        raise RuntimeError(f"table1: {r['scenario']} {r['channels']} seed {r['seed']} {r['mapper']}: {r['message']}")
    raw: dict[str, Any] = {"per_seed": [], "ranging_models": {
        f"{k[0]}/{k[1]}": cal["ranges"] for k, cal in res.calibrations.items()}}
    by_run: dict[tuple, dict[str, Any]] = {}
    for r in res.rows:
        rec = by_run.setdefault((r["scenario"], r["channels"], r["seed"]), {
            "scenario": r["scenario"], "mode": r["channels"], "seed": r["seed"]})
        rec[r["mapper"]] = r["error_m"]
        rec[f"{r['mapper']}:seconds"] = r.get("mapper_s", math.nan)
        rec[f"{r['mapper']}:per_object"] = list(r["object_errors_m"])
        rec["object_ids"] = list(r["object_ids"])
    raw["per_seed"] = list(by_run.values())
    rows = []
    for sc in scenarios:
        for mode in modes:
            for name in mappers:
                vals = np.array([r[name] for r in raw["per_seed"] if r["scenario"] == sc and r["mode"] == mode], float)
                vals = vals[np.isfinite(vals)]
                n = len(vals)
                mean = float(vals.mean()) if n else math.nan
                ci = float(_t95(n) * vals.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
                rows.append(Table1Row(sc, mode, name, mean, ci, n, PAPER_TABLE1.get((sc, mode), {}).get(name)))
    return rows, raw


def _object_names(scenario: str) -> dict[str, str]:
    """Object id -> name in a built-in scenario (the plots' labels)."""
    from wsrn.errors import ConfigError
    from wsrn.world import builtin_scenario

    try:
        return {o.id: o.name for o in builtin_scenario(scenario).objects}
    except ConfigError:  # not a built-in: the ids' last digits label the bars
        return {}


def plot_per_object_errors(raw: dict[str, Any], out_dir, mappers: Iterable[str]) -> list:
    """Fig. 5b/c: per-object error of every mapper, mean over the seeds, one figure per case."""
    from pathlib import Path

    from wsrn.report import plot_errors

    out = []
    cases = dict.fromkeys((r["scenario"], r["mode"]) for r in raw["per_seed"])
    for sc, mode in cases:
        recs = [r for r in raw["per_seed"] if (r["scenario"], r["mode"]) == (sc, mode)]
        names = _object_names(sc)
        labels = [names.get(oid, oid[-4:]) for oid in recs[0]["object_ids"]]
        errors, intervals = {}, {}
        for m in mappers:
            per = np.array([r[f"{m}:per_object"] for r in recs], float)
            errors[m] = np.nanmean(per, axis=0)
            n = np.sum(np.isfinite(per), axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):  # one seed: no interval (NaN)
                sd = np.array([np.nanstd(c, ddof=1) if k > 1 else np.nan for c, k in zip(per.T, n)])
                intervals[m] = np.array([_t95(int(k)) for k in n]) * sd / np.sqrt(np.maximum(n, 1))
        label = "single channel" if mode == "single" else "multichannel"
        n = len(recs)
        what = f"mean per-object error over {n} seeds, 95 % confidence intervals" if n > 1 else \
            "per-object error, one seed"
        best = min(mappers, key=lambda m: float(np.nanmean(errors[m])) if np.any(np.isfinite(errors[m])) else np.inf)
        head = f"{sc}, {label}, seeds {recs[0]['seed']}-{recs[-1]['seed']}" if n > 1 else \
            f"{sc}, {label}, seed {recs[0]['seed']}"
        title = f"{head}: {what}; best {best} {float(np.nanmean(errors[best])):.2f} m"
        for ext in ("png", "svg"):
            out.append(plot_errors(errors, labels, Path(out_dir) / f"errors_{sc}_{mode}.{ext}", title, intervals))
    return out


def format_table1(rows: list[Table1Row]) -> str:
    """Markdown table: one line per scenario/mode, one column per mapper, paper in brackets."""
    mappers = list(dict.fromkeys(r.mapper for r in rows))
    lines = ["| case | " + " | ".join(mappers) + " |", "|---|" + "---|" * len(mappers)]
    cases = list(dict.fromkeys((r.scenario, r.mode) for r in rows))
    for sc, mode in cases:
        cells = []
        for m in mappers:
            r = next(x for x in rows if (x.scenario, x.mode, x.mapper) == (sc, mode, m))
            paper = f" (paper {r.paper_m:.2f})" if r.paper_m is not None else ""
            ci = f" ± {r.ci95_m:.2f}" if math.isfinite(r.ci95_m) else ""  # one seed: no interval
            cells.append(f"{r.mean_m:.2f}{ci}{paper}")
        label = f"{sc}, {'single channel' if mode == 'single' else 'multichannel'}"
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
