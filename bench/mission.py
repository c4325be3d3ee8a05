"""The whole mission, as `make demo` runs it: outcomes, errors and wall time over seeds.

    python -m bench.mission [--quick]

The built-in indoor and outdoor scenarios with the default configuration (information policy,
the scenario's station budget, the built-in looks, the 516x389 rig), seeds 1-5 (1-2 with
--quick), each mission run to its run folder as `wsrn run` does (report and MCAP included), one
at a time; wall time per mission on this machine. ``WSRN_BENCH_PRIOR=1``: the visual search first in
the region the radio estimate predicts (``[vision] prior = true``, issue 9 §4; off by default).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bench._common import cli, median, save, table
from wsrn.mission import RunConfig, VisionParams, run_mission_to_dir

PRIOR = os.environ.get("WSRN_BENCH_PRIOR", "0") == "1"


def main(quick: bool = False) -> dict:
    seeds = range(1, 3 if quick else 6)
    rows, per_seed = [], []
    for scenario in ("indoor", "outdoor"):
        walls, approach, maps, fused, outcomes = [], [], [], [], []
        for seed in seeds:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                _, summary = run_mission_to_dir(RunConfig(scenario=scenario, vision=VisionParams(prior=PRIOR)), seed,
                                                Path(tmp) / "run")
                wall = time.perf_counter() - t0
            objs = summary["objects"]
            walls.append(wall)
            outcomes += [o["outcome"] for o in objs]
            approach += [o["approach_error_m"] for o in objs if o["approach_error_m"] is not None]
            maps += [o["map_error_m"] for o in objs if o["map_error_m"] is not None]
            fused += [o["fused_error_m"] for o in objs if o["fused_error_m"] is not None]
            per_seed.append({"scenario": scenario, "seed": seed, "wall_s": wall,
                             "sim_time_s": summary["sim_time_s"], "headline": summary["headline"],
                             "outcomes": {o["name"]: o["outcome"] for o in objs}})
            print(f"{scenario} seed {seed}: {wall:.1f} s, {summary['headline']}", flush=True)
        a = np.array(approach, float)
        rows.append({
            "scenario": scenario, "seeds": len(seeds), "objects": len(outcomes),
            "approached": f"{outcomes.count('approached')}/{len(outcomes)}",
            "within 10 cm": f"{int(np.sum(a < 0.10))}/{len(outcomes)}",
            "approach mean / max (cm)": f"{100 * a.mean():.1f} / {100 * a.max():.1f}" if a.size else "-",
            "map error (m)": round(float(np.mean(maps)), 2) if maps else None,
            "fused error (m)": round(float(np.mean(fused)), 2) if fused else None,
            "wall median / max (s)": f"{median(walls):.1f} / {max(walls):.1f}",
            "other outcomes": ", ".join(sorted({o for o in outcomes if o != "approached"})) or "-",
        })
    text = table(rows, list(rows[0]))
    print(text)
    out = {"rows": rows, "markdown": text, "per_seed": per_seed}
    save("mission" + ("_prior" if PRIOR else "") + ("_quick" if quick else ""), out)
    return out


if __name__ == "__main__":
    cli(main)
