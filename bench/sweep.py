"""Sweep throughput (inline, 2 local processes, a Dask LocalCluster) and the indoor Table 1 sweep's time.

    python -m bench.sweep [--quick]

Throughput: the same spec (indoor, both ranging modes, ekf + mds + graph, 10 seeds: 60 trials,
20 simulations) on each executor; trials per second counted without the calibrations (timed
apart), overhead = the share of the workers' time not spent inside the trials. Then the indoor
Table 1 sweep as ``wsrn experiment table1 --scenarios indoor`` runs it (5 mappers x 2 modes x
30 seeds, calibrations included) on 2 workers: the issue's goal is under 2 minutes.
"""

from __future__ import annotations

import time

from bench._common import cli, save


def _spec(seeds: int):
    from wsrn.sweep import parse_sweep

    return parse_sweep({"sweep": {"seeds": f"1-{seeds}"},
                        "grid": {"channels": ["single", "multi"], "mapper": ["ekf", "mds", "graph"]}}, "bench")


def _measure(label: str, res) -> dict:
    t = res.timing
    run_s = t["wall_s"] - t["calibration_s"]
    n = t["trials_run"]
    out = {"executor": label, "workers": t["workers"], "trials": n, "tasks": t["tasks"], "wall_s": t["wall_s"],
           "calibration_s": t["calibration_s"], "trials_wall_s": run_s, "trials_per_s": n / run_s if run_s else None,
           "compute_s": t["compute_s"], "overhead": t["overhead"],
           "overhead_per_trial_ms": 1000 * max(0.0, run_s * t["workers"] - t["compute_s"]) / n if n else None}
    print(f"{label:>22}: {n} trials in {run_s:.1f} s (+ calibration {t['calibration_s']:.1f} s) = "
          f"{out['trials_per_s']:.2f} trials/s, overhead {100 * t['overhead']:.1f} % "
          f"({out['overhead_per_trial_ms']:.0f} ms per trial)")
    return out


def _cold() -> None:
    """Forget this process's calibrations: each executor (and the Table 1 run) starts cold."""
    from wsrn.mission._calibration import _cached

    _cached.cache_clear()


def main(quick: bool = False) -> dict:
    from wsrn.experiments._table1 import run_table1
    from wsrn.sweep import run_sweep

    spec = _spec(3 if quick else 10)
    rows = []
    _cold()
    rows.append(_measure("inline (1 process)", run_sweep(spec, None, workers=1)))
    _cold()
    rows.append(_measure("2 local processes", run_sweep(spec, None, workers=2)))
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - a declared dependency
        Client = None
    if Client is not None:
        _cold()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            rows.append(_measure("Dask LocalCluster (2)", run_sweep(spec, None, scheduler=client)))
    seeds = 5 if quick else 30
    _cold()
    t0 = time.perf_counter()
    table, _ = run_table1(range(1, seeds + 1), scenarios=("indoor",), workers=2)
    t1 = time.perf_counter() - t0
    print(f"indoor Table 1 sweep (5 mappers x 2 modes x {seeds} seeds, 2 workers): {t1:.1f} s")
    out = {"throughput": rows, "table1_indoor": {"seeds": seeds, "trials": 5 * 2 * seeds, "wall_s": t1,
                                                 "rows": [r.as_dict() for r in table]}}
    save("sweep", out)
    return out


if __name__ == "__main__":
    cli(main)
