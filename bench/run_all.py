"""Run every benchmark (``make bench``); results in bench/out/*.json, figures in docs/BENCHMARKS.md."""

from __future__ import annotations

import argparse
import importlib

BENCHES = [
    "channel_fit", "harvest_time", "ranging", "discovery", "sim_speed", "plaza", "table1", "table1_bounds",
    "mapping_cost", "vision", "vision_robot", "blur", "render_threshold", "render", "visual_fix", "transfer",
    "security", "faults", "stations", "mission", "sweep", "warehouse_scale",
    "sequence", "fuzz",
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer seeds")
    ap.add_argument("only", nargs="*", help="benchmarks to run (default: all)")
    args = ap.parse_args()
    for name in args.only or BENCHES:
        print(f"== {name}")
        mod = importlib.import_module(f"bench.{name}")
        mod.main(quick=args.quick) if name != "channel_fit" else mod.main()


if __name__ == "__main__":
    main()
