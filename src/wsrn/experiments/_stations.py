"""Where to measure: the graph's map error against the number of stations, fixed path vs chosen.

For each scenario, ranging mode (Table 1's single channel / multichannel) and seed, the mission
runs until its map is built (``until="map"``) with the station budget of the scenario, once
with the paper's fixed path (``explore="path"``) and once choosing each station by expected
information gain (``explore="information"``). The factor graph (:class:`FactorGraphMapper`,
batch, its defaults as in Table 1) then maps the first ``k`` stations of each run, for every
``k`` up to the budget; the greedy policy does not look ahead, so the first ``k`` stations of a
run are exactly the run a budget of ``k`` would have made. The paper's four mappers map the
full fixed-path runs, the same runs as Table 1's, for the ratio the issue asks for.

The ranges (eq. 2) and the mission's online map are calibrated as in Table 1
(:func:`wsrn.mission.calibration_model`, ``tour="path"``); the batch graph's likelihood is the
dB-domain model (eq. 1', ``tour="both"``), as in Table 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

__all__ = ["run_station_curves", "truncate_run", "PAPER_MAPPERS", "summarise_curves", "format_station_goals",
           "plot_station_curves"]

PAPER_MAPPERS = ("ekf", "pf", "mds", "mds-internode")


def truncate_run(run: Any, k: int) -> Any:
    """The :class:`~wsrn.mapping.RunData` of a run's first ``k`` stations (samples and odometry).

    The odometry is cut where the ``k``-th station's harvest ends (the robot has not moved on).
    """
    st = run.summary["stations"]
    if not 1 <= k <= len(st):
        raise ValueError(f"k must be in 1..{len(st)}, got {k}")
    mask = run.station < k
    end = float(run.time_s[mask].max()) if mask.any() else float(st[k - 1]["arrived_s"])
    odo = run.odometry[run.odometry[:, 0] <= end + 1e-9]
    summary = dict(run.summary)
    summary["stations"] = st[:k]
    return replace(run, time_s=run.time_s[mask], station=run.station[mask], tx=run.tx[mask], rx=run.rx[mask],
                   channel=run.channel[mask], rssi_dbm=run.rssi_dbm[mask], odometry=odo, summary=summary)


def _mode_config(scenario: str, mode: str, policy: str, budget: int | None):
    from wsrn.experiments._table1 import mode_config
    from wsrn.mission import MissionParams

    cfg = mode_config(scenario, mode)
    return replace(cfg, mission=MissionParams(explore=policy, until="map", stations=budget or 0))


def _one(args: tuple) -> dict[str, Any]:
    scenario, mode, policy, seed, budget, paper = args
    from wsrn.mapping import PAPER_PARAMS, make_mapper
    from wsrn.mapping._from_run import observations_from_run, run_data_from_radio_run
    from wsrn.mission import Mission, calibration_model

    cfg = _mode_config(scenario, mode, policy, budget)
    model = calibration_model(cfg, tour="path")  # eq. (2)'s ranges: Table 1's calibration
    rssi_model = calibration_model(cfg, tour="both")  # the dB-domain model (eq. 1'): the graph's likelihood
    result = Mission(cfg, seed, ranging=model).run()
    run = run_data_from_radio_run(result.radio)
    run.summary["stations"] = [v.as_dict() for v in result.stations]
    truth = run.ground_truth()
    n = len(result.stations)
    curve = []
    for k in range(1, n + 1):
        part = truncate_run(run, k)
        try:
            obs = observations_from_run(part, model, rssi_model=rssi_model)
            res = make_mapper("graph", covariances=False).locate(obs)
            curve.append(float(np.nanmean(res.errors(truth))))
        except Exception:  # too few ranges to map at all: no point on the curve
            curve.append(math.nan)
    online = [v.map_error_m if v.map_error_m is not None else math.nan for v in result.stations]
    out: dict[str, Any] = {"scenario": scenario, "mode": mode, "policy": policy, "seed": seed, "graph": curve,
                           "online": online,
                           "path_m": float(sum(v.path_m or 0.0 for v in result.stations)),
                           "sim_time_s": result.radio.sim_time_s}
    if paper:
        obs = observations_from_run(run, model)
        for name in PAPER_MAPPERS:
            out[name] = float(np.nanmean(make_mapper(name, **PAPER_PARAMS.get(name, {})).locate(obs).errors(truth)))
    return out


def run_station_curves(
    seeds: Iterable[int] = range(1, 31),
    scenarios: Iterable[str] = ("indoor", "outdoor"),
    modes: Iterable[str] = ("multi", "single"),
    policies: Iterable[str] = ("path", "information"),
    budget: int | None = None,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """One record per (scenario, mode, policy, seed): the graph's error after each station."""
    from wsrn.mission import calibration_model

    jobs = []
    for sc in scenarios:
        for mode in modes:
            for tour in ("path", "both"):  # warm the cache before forking
                calibration_model(_mode_config(sc, mode, "path", budget), tour=tour)
            for policy in policies:
                for seed in seeds:
                    jobs.append((sc, mode, policy, int(seed), budget, policy == "path"))
    out: list[dict[str, Any]] = []
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            for r in ex.map(_one, jobs):
                out.append(r)
                if progress:
                    progress(len(out), len(jobs))
    else:
        for job in jobs:
            out.append(_one(job))
            if progress:
                progress(len(out), len(jobs))
    return out


def _ci(v: np.ndarray) -> tuple[float, float]:
    """Mean and 95 % half-interval (Student t, as Table 1's) of the finite values."""
    from wsrn.experiments._table1 import _t95

    v = v[np.isfinite(v)]
    if len(v) == 0:
        return math.nan, math.nan
    if len(v) == 1:
        return float(v[0]), math.nan
    return float(v.mean()), float(_t95(len(v)) * v.std(ddof=1) / math.sqrt(len(v)))


def summarise_curves(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and 95 % interval of the curves; the issue's two goals per case."""
    cases: dict[tuple[str, str], dict[str, Any]] = {}
    for sc, mode in dict.fromkeys((r["scenario"], r["mode"]) for r in records):
        case: dict[str, Any] = {}
        for policy in ("path", "information"):
            recs = [r for r in records if (r["scenario"], r["mode"], r["policy"]) == (sc, mode, policy)]
            if not recs:
                continue
            n = min(len(r["graph"]) for r in recs)
            arr = np.array([r["graph"][:n] for r in recs], float)
            stats = [_ci(arr[:, k]) for k in range(n)]
            onl = [_ci(np.array([r["online"][k] for r in recs], float)) for k in range(n)]
            case[policy] = {"stations": list(range(1, n + 1)), "mean_m": [s[0] for s in stats],
                            "ci95_m": [s[1] for s in stats], "online_mean_m": [s[0] for s in onl],
                            "online_ci95_m": [s[1] for s in onl], "seeds": len(recs)}
        path_recs = [r for r in records if (r["scenario"], r["mode"], r["policy"]) == (sc, mode, "path")]
        if path_recs and all(m in path_recs[0] for m in PAPER_MAPPERS):
            four = {m: _ci(np.array([r[m] for r in path_recs], float)) for m in PAPER_MAPPERS}
            best = min(four, key=lambda m: four[m][0])
            case["paper_mappers"] = {m: {"mean_m": v[0], "ci95_m": v[1]} for m, v in four.items()}
            case["best_of_four"] = {"mapper": best, "mean_m": four[best][0]}
        if "path" in case and "information" in case:
            path_final = case["path"]["mean_m"][-1]
            info = case["information"]["mean_m"]
            reach = next((k + 1 for k, e in enumerate(info) if e <= path_final), None)
            case["goals"] = {
                "path_final_m": path_final,
                "information_final_m": info[-1],
                "information_stations_to_reach_path_final": reach,
                "half_budget": len(info) / 2,
                "half_budget_met": reach is not None and reach <= len(info) / 2,
            }
            if "best_of_four" in case:
                ratio = info[-1] / case["best_of_four"]["mean_m"]
                case["goals"]["information_over_best_of_four"] = ratio
                case["goals"]["ratio_met"] = ratio <= 0.6
        cases[(sc, mode)] = case
    return {f"{sc}/{mode}": c for (sc, mode), c in cases.items()}


def format_station_goals(summary: dict[str, Any]) -> str:
    """Markdown: per case, the final errors, the stations ``information`` needs, the ratio."""
    lines = ["| case | path, final (m) | information, final (m) | information at half budget (m) | "
             "stations to reach path's final | best of four (m) | information / best of four | "
             "online iSAM2 final: path / information (m) |",
             "|---|---|---|---|---|---|---|---|"]
    for case, c in summary.items():
        if "goals" not in c:
            continue
        g = c["goals"]
        info, path = c["information"], c["path"]
        half = max(1, int(len(info["mean_m"]) // 2))
        best = c.get("best_of_four", {})
        reach = g["information_stations_to_reach_path_final"]
        lines.append(
            f"| {case} | {path['mean_m'][-1]:.2f} ± {path['ci95_m'][-1]:.2f} | "
            f"{info['mean_m'][-1]:.2f} ± {info['ci95_m'][-1]:.2f} | "
            f"{info['mean_m'][half - 1]:.2f} ± {info['ci95_m'][half - 1]:.2f} ({half}) | "
            f"{reach if reach is not None else 'never'} of {len(info['mean_m'])} | "
            + (f"{best['mean_m']:.2f} ({best['mapper']}) | {g['information_over_best_of_four']:.2f} |"
               if best else "- | - |")
            + f" {path['online_mean_m'][-1]:.2f} / {info['online_mean_m'][-1]:.2f} |")
    return "\n".join(lines)


def plot_station_curves(summary: dict[str, Any], out_dir) -> list:
    """One PNG per case: mean error against stations, 95 % bands, path vs information."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for case, c in summary.items():
        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        for policy, colour in (("path", "tab:grey"), ("information", "tab:blue")):
            if policy not in c:
                continue
            k = np.array(c[policy]["stations"])
            m = np.array(c[policy]["mean_m"], float)
            e = np.nan_to_num(np.array(c[policy]["ci95_m"], float))
            ax.plot(k, m, "o-", color=colour, label=f"{policy}: batch graph ({c[policy]['seeds']} seeds)")
            ax.fill_between(k, m - e, m + e, color=colour, alpha=0.2)
            ax.plot(k, c[policy]["online_mean_m"], "s--", color=colour, ms=3, lw=1, label=f"{policy}: online iSAM2")
        if "best_of_four" in c:
            b = c["best_of_four"]
            ax.axhline(b["mean_m"], color="tab:red", ls="--", lw=1, label=f"best of the paper's four ({b['mapper']})")
            ax.axhline(0.6 * b["mean_m"], color="tab:red", ls=":", lw=1, label="0.6 x best of four")
        ax.set_xlabel("stations")
        ax.set_ylabel("graph: mean object error (m)")
        ax.set_ylim(0, None)
        scen, mode = case.split("/")
        ax.set_title(f"{scen}, {'single channel' if mode == 'single' else 'multichannel'}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        p = out_dir / f"stations_{case.replace('/', '_')}.png"
        fig.savefig(p, dpi=110, metadata={"Software": None})
        plt.close(fig)
        paths.append(p)
    return paths
