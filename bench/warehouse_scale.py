"""Warehouse scale (issue 10 §3-4): the generated family warehouse-N along its fixed tour --
simulated seconds per wall second, objects discovered, links evaluated, dormancy, peak memory
-- and the mapping of what was simulated (wall time and peak memory per mapper).

    python -m bench.warehouse_scale                 # N = 100 (whole tour), 1000 (first 60 s)
    python -m bench.warehouse_scale --big           # and 10,000 (first UNTIL_S[10000] s)
    python -m bench.warehouse_scale --quick         # N = 100 only
    python -m bench.warehouse_scale --one 1000 --until 30 --wake 20   # one case, printed as JSON

Each size runs in a fresh process (``--one``), so that its peak RSS (getrusage: the
interpreter and imports included) is its own. The radio half is ``simulate_radio`` with the
defaults (``cull="auto"``, ``dormancy="auto"``) unless ``--wake`` / ``--no-cull`` say otherwise.
Mapping: the run's ranges (eq. 2 inverted with the scenario's nominal eq. 1: ``P0 = Ptx -
PL(d0)``, its exponent, sigma from its shadowing and temporal fading) mapped by ``mds`` and by
``graph`` with the error model fixed (``bias="none", scale="none"``: one LM run).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time

from bench._common import save, table

#: Simulated seconds measured per size (None: the whole tour).
UNTIL_S: dict[int, float | None] = {100: None, 1000: 60.0, 10_000: 0.5}
#: Mappers run on what was simulated (name, options); none for runs cut before their first harvest.
MAPPERS = (("mds", {}), ("graph", {"bias": "none", "scale": "none"}))


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def one(n: int, seed: int = 1, until_s: float | None = None, wake: float | str | None = "auto",
        cull: float | str | None = "auto", mappers: bool = True) -> dict:
    """Simulate warehouse-``n`` (and map it) in this process."""
    from wsrn.mission import RunConfig
    from wsrn.mission._radio_run import _cull, _wake_radius, simulate_radio

    cfg = RunConfig(scenario=f"warehouse-{n}")
    sc = cfg.resolve_scenario()
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    run = simulate_radio(sc, cfg, seed, cull=cull, until_s=until_s, dormancy=wake)
    wall = time.perf_counter() - t0
    heard = sum(1 for v in run.discovered_at_s().values() if v is not None)
    synced = sum(1 for v in run.first_synced_s().values() if v is not None)
    dormant = sum(m.dormant_cycles for m in run.motes)
    cycles = sum(m.hellos_sent for m in run.motes)
    row = {"objects": n, "stations": len(sc.robot.stations), "cull_m": _cull(sc, cull),
           "wake_m": _wake_radius(sc, wake), "until_s": until_s, "stations_done": len(run.harvests),
           "sim_s": round(run.sim_time_s, 1), "wall_s": round(wall, 1),
           "sim_per_wall": round(run.sim_time_s / wall, 3), "heard": heard, "synced": synced,
           "all_discovered": heard == n and synced == n, "samples": len(run.samples),
           "frames": run.medium.frames_on_air, "links_evaluated": run.medium.links_evaluated,
           "dormant_share": round(dormant / cycles, 3) if cycles else 0.0,
           "sim_peak_rss_mb": round(_rss_mb(), 0), "sim_rss_rise_mb": round(_rss_mb() - rss0, 0)}
    if mappers and run.harvests:
        row.update(_map(run, sc))
    return row


def _map(run, sc) -> dict:
    from wsrn.mapping import PathLossModel, make_mapper
    from wsrn.mapping._from_run import observations_from_run, run_data_from_radio_run

    r = sc.radio
    tx = sc.objects[0].tx_power_dbm
    model = PathLossModel(p0_dbm=tx - r.path_loss_d0_db, eta=r.path_loss_exponent,
                          sigma_db=math.hypot(r.shadowing_sigma_db, r.temporal_sigma_db), d0_m=r.d0_m)
    data = run_data_from_radio_run(run)
    obs = observations_from_run(data, model)
    truth = data.ground_truth()
    out: dict = {"ranges": len(obs.ranges.range_m), "object_ranges": len(obs.object_ranges.range_m)}
    for name, kw in MAPPERS:
        before = _rss_mb()
        t0 = time.perf_counter()
        res = make_mapper(name, **kw).locate(obs)
        wall = time.perf_counter() - t0
        err = [e for e in res.errors(truth) if math.isfinite(e)]
        out[f"{name}_s"] = round(wall, 2)
        out[f"{name}_rss_rise_mb"] = round(_rss_mb() - before, 0)
        out[f"{name}_error_m"] = round(sum(err) / len(err), 2) if err else None
        out[f"{name}_placed"] = len(err)
    out["peak_rss_mb"] = round(_rss_mb(), 0)
    return out


def _subprocess(n: int, until_s: float | None, wake: str | None, timeout_s: float) -> dict:
    cmd = [sys.executable, "-m", "bench.warehouse_scale", "--one", str(n)]
    if until_s is not None:
        cmd += ["--until", str(until_s)]
    if wake is not None:
        cmd += ["--wake", wake]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=True)
    except subprocess.TimeoutExpired:
        return {"objects": n, "until_s": until_s, "wall_s": f"> {timeout_s:.0f} (killed)"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(quick: bool = False, big: bool = False, timeout_s: float = 1800.0) -> dict:
    sizes = [100] if quick else [100, 1000] + ([10_000] if big else [])
    rows = []
    for n in sizes:
        rows.append(_subprocess(n, UNTIL_S[n], None, timeout_s))
        print(rows[-1], flush=True)
    cols = list(dict.fromkeys(k for r in rows for k in r))
    print(table([{k: r.get(k, "") for k in cols} for r in rows], cols))
    out = {"rows": rows}
    save("warehouse_scale", out)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--big", action="store_true", help="also N = 10,000 (its first UNTIL_S[10000] s)")
    ap.add_argument("--one", type=int, help="one size in this process; prints its row as JSON")
    ap.add_argument("--until", type=float, help="with --one: simulated seconds (default: the whole tour)")
    ap.add_argument("--wake", help="with --one: wake radius in m, 'auto' (default) or 'none'")
    ap.add_argument("--no-map", action="store_true", help="with --one: skip the mappers")
    ap.add_argument("--timeout", type=float, default=1800.0, help="per size, s")
    a = ap.parse_args()
    if a.one is not None:
        w: float | str | None = "auto" if a.wake in (None, "auto") else (None if a.wake == "none" else float(a.wake))
        print(json.dumps(one(a.one, until_s=a.until, wake=w, mappers=not a.no_map)))
    else:
        main(a.quick, a.big, a.timeout)
