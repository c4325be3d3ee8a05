"""Wall time (and, at scale, peak memory) of each mapper against n objects and m stations.

    python -m bench.mapping_cost [--quick] [--only grid|scale] [--mappers ekf,mds,...]

Two parts:

* ``grid``: n in 5 / 50 / 500, m in 10 / 100 / 1000, every object within 15 m ranged from each
  station (the paper's O(m n^3) against O(n m L)).
* ``scale``: n = m = 300 / 1,000 / 3,000 / 10,000 (``--quick``: 300 / 1,000), a sparse
  problem: every object ranged from the ~6 stations within 4 m, object-object ranges within 4 m (~7 a
  object). Each (mapper, n) runs in a fresh process (one at a time), which reports its wall
  time, the peak RSS of the process (``resource.getrusage``, so C++ allocations of GTSAM and
  SuperLU count) and how much the mapping raised it above the problem's own peak.

A case is skipped (and marked) when the mapper's time measured on the previous, smaller case
extrapolates beyond the budget with the mapper's nominal complexity (the EKF: O(R n^2) for R
ranges, its covariance update per range; the other mappers: linear in the pairs, the graph
(R + F)^1.2); in the scale part the two smallest sizes are always measured.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from bench._common import save, table  # noqa: E402
from wsrn.mapping import make_mapper  # noqa: E402
from wsrn.mapping._synthetic import synthetic_problem  # noqa: E402

BUDGET_S = 120.0
#: Nominal complexity in (n, m): used only to decide what to skip.
COMPLEXITY = {"ekf": lambda n, m: m * n**3, "pf": lambda n, m: n * m, "mds": lambda n, m: n * m,
              "mds-internode": lambda n, m: n * m + n * n, "graph": lambda n, m: (n + m) ** 1.5}

#: The scale part: mapper label -> (registry name, options).
SCALE_MAPPERS = {"ekf": ("ekf", {}), "pf": ("pf", {}), "mds": ("mds", {}),
                 "mds-internode": ("mds-internode", {}),
                 "mds-internode jacobi": ("mds-internode", {"sweep": "jacobi"}), "graph": ("graph", {}),
                 "graph fixed model": ("graph", {"bias": "none", "scale": "none"}),
                 "graph fixed model mds start": ("graph", {"bias": "none", "scale": "none", "init": "mds"})}
SCALE_BUDGET_S = 240.0
SCALE_RANGE_M = 4.0
#: Nominal cost in (n, ranges R, object pairs F) for the skip rule.
SCALE_COMPLEXITY = {"ekf": lambda n, r, f: r * n**2, "pf": lambda n, r, f: r, "mds": lambda n, r, f: r,
                    "mds-internode": lambda n, r, f: r + f, "mds-internode jacobi": lambda n, r, f: r + f,
                    "graph": lambda n, r, f: (r + f) ** 1.2, "graph fixed model": lambda n, r, f: (r + f) ** 1.2,
                    "graph fixed model mds start": lambda n, r, f: (r + f) ** 1.2}


def _scale_problem(n: int):
    return synthetic_problem(n, n, seed=1, range_sigma_ln=0.1, odometry_noise=0.02, max_range_m=SCALE_RANGE_M,
                             internode=True, full_cover=True)


def _one(label: str, n: int) -> dict:
    """Run one mapper on the n-object scale problem in this process; print a JSON line."""
    import resource

    import numpy as np

    obs, truth = _scale_problem(n)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    name, kw = SCALE_MAPPERS[label]
    t0 = time.perf_counter()
    res = make_mapper(name, **kw).locate(obs)
    dt = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    err = np.abs(res.errors(truth))
    out = {"mapper": label, "n": n, "m": n, "ranges": len(obs.ranges), "object_ranges": len(obs.object_ranges),
           "seconds": dt, "peak_rss_mb": rss1, "mapping_rss_mb": max(0.0, rss1 - rss0),
           "mean_error_m": float(np.nanmean(err)), "median_error_m": float(np.nanmedian(err)),
           "placed": int(np.sum(np.isfinite(err))), "iterations": res.info.get("iterations")}
    print(json.dumps(out), flush=True)
    return out


def scale(quick: bool = False, mappers: list[str] | None = None) -> list[dict]:
    ns = (300, 1000) if quick else (300, 1000, 3000, 10000)
    sizes = {}
    for n in ns:
        obs, _ = _scale_problem(n)
        sizes[n] = (len(obs.ranges), len(obs.object_ranges))
    rows: list[dict] = []
    for label, cost in SCALE_COMPLEXITY.items():
        if mappers and label not in mappers:
            continue
        prev = None
        for n in ns:
            r, f = sizes[n]
            if prev is not None and n > ns[1]:  # the two smallest sizes are always measured
                pn, pt = prev
                est = pt * cost(n, r, f) / cost(pn, *sizes[pn])
                if est > SCALE_BUDGET_S:
                    rows.append({"mapper": label, "n": n, "m": n, "ranges": r, "seconds": None,
                                 "note": f"skipped (~{est:.0f} s extrapolated from n = {pn})"})
                    print(f"{label:22s} n={n:6d} skipped (~{est:.0f} s)", flush=True)
                    prev = (pn, pt)
                    continue
            proc = subprocess.run([sys.executable, "-m", "bench.mapping_cost", "--one", label, str(n)],
                                  capture_output=True, text=True, timeout=4 * SCALE_BUDGET_S)
            if proc.returncode != 0:
                rows.append({"mapper": label, "n": n, "m": n, "seconds": None, "note": "failed: "
                             + proc.stderr.strip().splitlines()[-1][:200]})
                print(rows[-1], flush=True)
                break
            row = json.loads(proc.stdout.strip().splitlines()[-1])
            row["note"] = ""
            rows.append(row)
            prev = (n, row["seconds"])
            print(f"{label:22s} n={n:6d} {row['seconds']:8.2f} s  peak RSS {row['peak_rss_mb']:7.0f} MB "
                  f"(+{row['mapping_rss_mb']:.0f})  error {row['mean_error_m']:.2f} m  it {row['iterations']}",
                  flush=True)
    return rows


def grid(quick: bool = False) -> list[dict]:
    ns = (5, 50) if quick else (5, 50, 500)
    ms = (10, 100) if quick else (10, 100, 1000)
    rows = []
    last: dict[str, tuple[int, int, float]] = {}
    for n in ns:
        for m in ms:
            obs, truth = synthetic_problem(n, m, seed=1, range_sigma_ln=0.1, odometry_noise=0.02,
                                           max_range_m=15.0, internode=True)
            for name in COMPLEXITY:
                prev = last.get(name)
                if prev is not None:
                    pn, pm, pt = prev
                    est = pt * COMPLEXITY[name](n, m) / COMPLEXITY[name](pn, pm)
                    if est > BUDGET_S:
                        note = f"skipped (~{est:.0f} s)"
                        rows.append({"mapper": name, "n": n, "m": m, "seconds": None, "note": note})
                        continue
                t0 = time.perf_counter()
                res = make_mapper(name).locate(obs)
                dt = time.perf_counter() - t0
                err = float(abs(res.errors(truth)).mean())
                last[name] = (n, m, dt)
                rows.append({"mapper": name, "n": n, "m": m, "seconds": dt, "mean_error_m": err, "note": ""})
                print(f"{name:14s} n={n:4d} m={m:5d} {dt:8.3f} s  error {err:.2f} m", flush=True)
    return rows


def main(quick: bool = False, only: str | None = None, mappers: list[str] | None = None) -> dict:
    out: dict = {"budget_s": BUDGET_S, "scale_budget_s": SCALE_BUDGET_S}
    if only in (None, "grid"):
        out["rows"] = grid(quick)
        print(table(out["rows"], ["mapper", "n", "m", "seconds", "mean_error_m", "note"]))
    if only in (None, "scale"):
        out["scale"] = scale(quick, mappers)
        print(table(out["scale"], ["mapper", "n", "m", "ranges", "seconds", "peak_rss_mb", "mapping_rss_mb",
                                   "mean_error_m", "placed", "note"]))
    tag = "" if only is None else f"_{only}"
    tag += "" if not mappers else "_" + "_".join(m.replace(" ", "-") for m in mappers)
    save(f"mapping_cost{tag}", out)
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer cases")
    ap.add_argument("--only", choices=("grid", "scale"))
    ap.add_argument("--mappers", help="comma-separated labels of the scale part (default: all)")
    ap.add_argument("--one", nargs=2, metavar=("MAPPER", "N"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        _one(a.one[0], int(a.one[1]))
    else:
        main(a.quick, a.only, a.mappers.split(",") if a.mappers else None)
