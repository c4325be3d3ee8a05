"""What motes that die or reboot cost the mission: objects discovered, mapped, mapping error.

    python -m bench.faults [--quick]

``wsrn run --scenario indoor --until map`` (5 objects, 10 stations) with ``[faults]``
``die_fraction`` or ``reboot_fraction`` = 0, 0.2, 0.4 (1 or 2 of the 5 motes, at random moments
of 5-100 s), on seeds 1-4 (``--quick``: 1-2). For each: the share of objects discovered (heard
at least once), mapped (placed by the radio map) and the mean mapping error of the mapped ones,
and for reboots the share of rebooted motes re-synchronised and harvested again.
"""

from __future__ import annotations

import time

from bench._common import cli, save, table
from wsrn.mission import MissionParams, RunConfig, run_mission
from wsrn.mission._config import FaultParams


def one(kind: str, level: float, seed: int) -> dict:
    faults = FaultParams(**{f"{kind}_fraction": level}) if level else None
    cfg = RunConfig(scenario="indoor", mission=MissionParams(until="map"), faults=faults)
    t0 = time.perf_counter()
    s = run_mission(cfg, seed).summary()
    objs = s["objects"]
    errs = [o["map_error_m"] for o in objs if o["map_error_m"] is not None]
    f = s.get("faults", {})
    reb = f.get("rebooted", [])
    return {"discovered": sum(o["discovered_at_s"] is not None for o in objs) / len(objs),
            "mapped": len(errs) / len(objs), "error_m": sum(errs) / len(errs) if errs else float("nan"),
            "resynced": sum(r["resynchronised_at_s"] is not None and r["harvested_after"] for r in reb),
            "rebooted": len(reb), "samples": s["samples"], "complete": s["complete"],
            "wall_s": time.perf_counter() - t0}


def main(quick: bool = False) -> dict:
    seeds = [1, 2] if quick else [1, 2, 3, 4]
    rows = []
    for kind in ("die", "reboot"):
        for level in (0.0, 0.2, 0.4):
            res = [one(kind, level, s) for s in seeds]
            n = len(res)
            rows.append({"fault": f"{kind}_fraction", "level": level, "seeds": n,
                         "discovered": sum(r["discovered"] for r in res) / n,
                         "mapped": sum(r["mapped"] for r in res) / n,
                         "error_m": sum(r["error_m"] for r in res) / n,
                         "samples": sum(r["samples"] for r in res) / n,
                         "resynced": f"{sum(r['resynced'] for r in res)}/{sum(r['rebooted'] for r in res)}",
                         "complete": f"{sum(r['complete'] for r in res)}/{n}"})
    print(table(rows, ["fault", "level", "seeds", "discovered", "mapped", "error_m", "samples", "resynced",
                       "complete"]))
    out = {"rows": rows, "seeds": seeds}
    save("faults", out)
    return out


if __name__ == "__main__":
    cli(main)
