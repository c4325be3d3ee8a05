"""What each fault costs the mission: objects discovered, mapped, mapping error, against its intensity.

    python -m bench.faults [--quick]

``wsrn run --scenario indoor --until map`` (5 objects, 10 stations) with one ``[faults]`` option
at a time, on seeds 1-4 (``--quick``: 1-2):

* ``die_fraction``, ``reboot_fraction`` = 0, 0.2, 0.4 (1 or 2 of the 5 motes, at random moments
  of 5-100 s);
* ``drift_ppm`` = 0, 100, 300, 1000, with the guard sized from it (``drift``) and with the
  configured 5 ms guard (``drift-small-guard``, ``size_guard = false``);
* ``battery_mAh`` = 0.1, 0.07, 0.05, 0.03 (the charge left at the start; the mission draws
  about 0.12 mAh from each mote), intensity ``1 / battery_mAh``;
* ``wifi_duty`` = 0, 0.3, 0.6, 0.9 on the 802.15.4 channels under Wi-Fi 1, 6 and 11 (11-14,
  16-19, 21-24; bursts of 2 ms mean at -50 dBm), without (``wifi``) and with the harvest's
  channel avoidance (``wifi+avoid``, ``avoid_loss_above = 0.3``).

For each: the share of objects discovered (heard at least once), mapped (placed by the radio
map), the mean mapping error of the mapped ones, the samples, and the fault's own count
(reboots re-SYNCed and harvested; drift: slots missed / recovered; batteries: motes flat; Wi-Fi:
channels avoided). Means over the seeds. Writes ``bench/out/faults.json`` and the figure
``bench/out/faults.png`` (``docs/figures/faults.png``).
"""

from __future__ import annotations

import math
import time
from typing import Any

from bench._common import OUT_DIR, cli, save, table
from wsrn.mission import MissionParams, RunConfig, run_mission
from wsrn.mission._config import FaultParams
from wsrn.protocol._params import HarvestParams, ProtocolParams
from wsrn.radio._interference import wifi_overlap

WIFI = wifi_overlap(1) + wifi_overlap(6) + wifi_overlap(11)

#: fault -> (intensity levels, the FaultParams and avoidance of a level, the intensity axis' label)
FAULTS: dict[str, tuple[tuple[float, ...], Any, str]] = {
    "die_fraction": ((0.0, 0.2, 0.4), lambda x: ({"die_fraction": x}, None), "share of motes"),
    "reboot_fraction": ((0.0, 0.2, 0.4), lambda x: ({"reboot_fraction": x}, None), "share of motes"),
    "drift": ((0.0, 100.0, 300.0, 1000.0), lambda x: ({"drift_ppm": x}, None), "drift (ppm)"),
    "drift-small-guard": ((0.0, 100.0, 300.0, 1000.0), lambda x: ({"drift_ppm": x, "size_guard": False}, None),
                          "drift (ppm)"),
    "battery": ((0.0, 10.0, 1 / 0.07, 20.0, 1 / 0.03),
                lambda x: ({"battery_mAh": 1.0 / x} if x else {}, None),
                "1 / charge at the start (1/mAh; 0: no limit)"),
    "wifi": ((0.0, 0.3, 0.6, 0.9), lambda x: ({"wifi_channels": WIFI, "wifi_duty": x}, None), "Wi-Fi duty"),
    "wifi+avoid": ((0.0, 0.3, 0.6, 0.9), lambda x: ({"wifi_channels": WIFI, "wifi_duty": x}, 0.3), "Wi-Fi duty"),
}


def one(faults: dict[str, Any], avoid: float | None, seed: int) -> dict[str, Any]:
    fp = FaultParams(**faults) if faults else None
    cfg = RunConfig(scenario="indoor", mission=MissionParams(until="map"), faults=fp,
                    protocol=ProtocolParams(harvest=HarvestParams(avoid_loss_above=avoid)))
    t0 = time.perf_counter()
    s = run_mission(cfg, seed).summary()
    objs = s["objects"]
    errs = [o["map_error_m"] for o in objs if o["map_error_m"] is not None]
    f = s.get("faults", {})
    reb = f.get("rebooted", [])
    drift = f.get("drift", {})
    out = {"discovered": sum(o["discovered_at_s"] is not None for o in objs) / len(objs),
           "mapped": len(errs) / len(objs), "error_m": sum(errs) / len(errs) if errs else float("nan"),
           "samples": s["samples"], "complete": s["complete"], "wall_s": time.perf_counter() - t0,
           "resynced": sum(r["resynchronised_at_s"] is not None and r["harvested_after"] for r in reb),
           "rebooted": len(reb),
           "slots_missed": drift.get("slots_missed", 0),
           "recovered": drift.get("recovered_in_same_harvest", 0) + drift.get("recovered_by_rediscovery", 0),
           "flat": f.get("battery", {}).get("flat", 0),
           "avoided": len(s.get("channel_avoidance", {}).get("avoided", []))}
    return out


def _detail(kind: str, res: list[dict[str, Any]]) -> str:
    tot = lambda k: sum(r[k] for r in res)  # noqa: E731
    if kind == "reboot_fraction":
        return f"{tot('resynced')}/{tot('rebooted')} re-SYNCed and harvested"
    if kind.startswith("drift"):
        return f"{tot('slots_missed')} slots missed, {tot('recovered')} recovered"
    if kind == "battery":
        return f"{tot('flat')} motes flat"
    if kind.startswith("wifi"):
        return f"{tot('avoided')} channels avoided" if kind == "wifi+avoid" else ""
    return ""


def main(quick: bool = False) -> dict:
    seeds = [1, 2] if quick else [1, 2, 3, 4]
    t0 = time.perf_counter()
    cache: dict[str, list[dict[str, Any]]] = {}
    rows = []
    for kind, (levels, make, axis) in FAULTS.items():
        for level in levels:
            faults, avoid = make(level) if level else ({}, None)
            key = repr((sorted(faults.items()), avoid))
            if key not in cache:
                cache[key] = [one(faults, avoid, s) for s in seeds]
            res = cache[key]
            n = len(res)
            errs = [r["error_m"] for r in res if not math.isnan(r["error_m"])]
            rows.append({"fault": kind, "level": round(1.0 / level, 3) if kind == "battery" and level else level,
                         "intensity": level, "axis": axis, "seeds": n,
                         "discovered": sum(r["discovered"] for r in res) / n,
                         "mapped": sum(r["mapped"] for r in res) / n,
                         "error_m": sum(errs) / len(errs) if errs else float("nan"),
                         "samples": sum(r["samples"] for r in res) / n,
                         "detail": _detail(kind, res),
                         "complete": f"{sum(r['complete'] for r in res)}/{n}"})
    wall = time.perf_counter() - t0
    print(table(rows, ["fault", "level", "seeds", "discovered", "mapped", "error_m", "samples", "detail",
                       "complete"]))
    print(f"{wall:.0f} s")
    out = {"rows": rows, "seeds": seeds, "wall_s": wall}
    save("faults", out)
    _figure(rows, quick)
    return out


def _figure(rows: list[dict[str, Any]], quick: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("die_fraction", "reboot_fraction"), ("drift", "drift-small-guard"), ("battery",),
              ("wifi", "wifi+avoid")]
    fig, axes = plt.subplots(3, len(panels), figsize=(4 * len(panels), 9), sharey="row")
    for j, kinds in enumerate(panels):
        top, mid, bottom = axes[0, j], axes[1, j], axes[2, j]
        for kind, style in zip(kinds, ("-", "--")):
            rs = [r for r in rows if r["fault"] == kind]
            x = [r["intensity"] for r in rs]
            top.plot(x, [r["discovered"] for r in rs], "o" + style, color="tab:blue", label=f"{kind}: discovered")
            top.plot(x, [r["mapped"] for r in rs], "s" + style, color="tab:green", label=f"{kind}: mapped")
            mid.plot(x, [r["error_m"] for r in rs], "o" + style, color="tab:red", label=f"{kind}: error")
            bottom.plot(x, [r["samples"] for r in rs], "o" + style, color="tab:gray", label=f"{kind}: samples")
            bottom.set_xlabel(rs[0]["axis"])
        top.set_ylim(0, 1.05)
        bottom.set_ylim(0, None)
        top.legend(fontsize=7, loc="lower left")
        mid.legend(fontsize=7, loc="upper left")
        bottom.legend(fontsize=7, loc="lower left")
    axes[0, 0].set_ylabel("share of the 5 objects")
    axes[1, 0].set_ylabel("mean mapping error (m)")
    axes[2, 0].set_ylabel("RSSI samples")
    fig.suptitle("indoor --until map, means over seeds " + ("1-2" if quick else "1-4"))
    fig.tight_layout()
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT_DIR / ("faults_quick.png" if quick else "faults.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    cli(main)
