"""Warehouse scale (issue 10 §3-4): simulated seconds per wall second of the generated family
warehouse-N along its fixed tour, objects discovered, and the medium's culling range.

    python -m bench.warehouse_scale            # N = 100 (whole tour), 1000 (first 60 s)
    python -m bench.warehouse_scale --big      # and 10,000 (first 20 s)
    python -m bench.warehouse_scale --quick    # N = 100 only

One process, one seed. N = 100 simulates the whole tour; the larger ones the first
``UNTIL_S`` simulated seconds of it (the rate, not the whole tour: see docs/BENCHMARKS.md).
"""

from __future__ import annotations

import argparse
import resource
import time

from bench._common import save, table
from wsrn.mission import RunConfig
from wsrn.mission._radio_run import _cull, simulate_radio

#: Simulated seconds measured per size (None: the whole tour).
UNTIL_S = {100: None, 1000: 60.0, 10_000: 20.0}


def one(n: int, seed: int = 1, cull: str | None = "auto", until_s: float | None = None) -> dict:
    cfg = RunConfig(scenario=f"warehouse-{n}")
    sc = cfg.resolve_scenario()
    t0 = time.perf_counter()
    run = simulate_radio(sc, cfg, seed, cull=cull, until_s=until_s)
    wall = time.perf_counter() - t0
    heard = sum(1 for v in run.discovered_at_s().values() if v is not None)
    synced = sum(1 for v in run.first_synced_s().values() if v is not None)
    return {"objects": n, "stations": len(sc.robot.stations), "cull_m": _cull(sc, cull),
            "until_s": until_s, "stations_done": len(run.harvests),
            "sim_s": round(run.sim_time_s, 1), "wall_s": round(wall, 1),
            "sim_per_wall": round(run.sim_time_s / wall, 3), "heard": heard, "synced": synced,
            "samples": len(run.samples), "frames": run.medium.frames_on_air,
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 0)}


def main(quick: bool = False, big: bool = False) -> dict:
    sizes = [100] if quick else [100, 1000] + ([10_000] if big else [])
    rows = []
    for n in sizes:
        rows.append(one(n, until_s=UNTIL_S[n]))
        print(rows[-1], flush=True)
    print(table(rows, list(rows[0])))
    out = {"rows": rows}
    save("warehouse_scale", out)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--big", action="store_true", help="also N = 10,000 (long)")
    a = ap.parse_args()
    main(a.quick, a.big)
