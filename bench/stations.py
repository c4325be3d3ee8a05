"""Where to measure: graph error against the number of stations, fixed path vs information gain.

    python -m bench.stations [--quick]     (same as `wsrn experiment stations`)

Indoor and outdoor, single channel and multichannel (Table 1's modes), 30 seeds (5 with
--quick), each mission to ``until="map"`` with the scenario's station budget; the batch
factor graph maps the first k stations of each run; the paper's four mappers map the full
fixed-path runs (Table 1's runs). Writes bench/out/stations.json and
docs/figures/stations_<scenario>_<mode>.png.
"""

from __future__ import annotations

import time
from pathlib import Path

from bench._common import cli, save
from wsrn.experiments._stations import format_station_goals, plot_station_curves, run_station_curves, summarise_curves

FIGURES = Path(__file__).resolve().parent.parent / "docs" / "figures"


def main(quick: bool = False) -> dict:
    t0 = time.perf_counter()
    records = run_station_curves(range(1, 6 if quick else 31), workers=2)
    summary = summarise_curves(records)
    text = format_station_goals(summary)
    print(text)
    figures = [str(p.relative_to(FIGURES.parent.parent)) for p in plot_station_curves(summary, FIGURES)]
    out = {"summary": summary, "markdown": text, "figures": figures, "records": records,
           "wall_s": time.perf_counter() - t0}
    save("stations", out)
    return out


if __name__ == "__main__":
    cli(main)
