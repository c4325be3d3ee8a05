"""Real data: the mean beacon error of every mapper on Plaza1 (CMU, UWB ranges with ~+2.8 m bias).

    python -m bench.plaza

The mappers get only the odometry, the ranges and the first ground-truth pose. Errors are
raw and after the best rigid 2-D alignment of the estimated beacons onto the surveyed ones.
The graph's defaults choose the ranges' systematic error model from the data (BIC); the other
mappers' default rows get the ranges corrected by it, ``r' = (r - b) / (1 + s)``, as
``wsrn map --plaza DIR -a NAME`` does; every fixed model of the graph is measured too.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bench._common import cli, save, table  # noqa: E402
from wsrn.mapping import PAPER_PARAMS, make_mapper  # noqa: E402
from wsrn.mapping._graph import RANGE_ERROR_MODELS  # noqa: E402
from wsrn.mapping._plaza import align_rigid_2d, load_plaza  # noqa: E402
from wsrn.mapping._range_error import apply_range_error  # noqa: E402

PLAZA = Path(__file__).resolve().parents[2] / "shared" / "data" / "plaza1"


def score(res, truth):
    raw = float(np.mean(np.linalg.norm(res.positions - truth.object_xy, axis=1)))
    _, _, aligned = align_rigid_2d(res.positions, truth.object_xy)
    return raw, float(np.mean(np.linalg.norm(aligned - truth.object_xy, axis=1)))


def main(quick: bool = False) -> dict:
    if not PLAZA.is_dir():
        print(f"skipped: {PLAZA} not found")
        return {}
    obs, truth = load_plaza(PLAZA)
    rows = []

    def run(name, params, o, variant):
        t0 = time.perf_counter()
        res = make_mapper(name, **params).locate(o)
        raw, aligned = score(res, truth)
        rows.append({"mapper": name, "variant": variant, "raw_m": raw, "aligned_m": aligned,
                     "seconds": time.perf_counter() - t0})
        print(rows[-1], flush=True)
        return res

    # the defaults: the range error model chosen from the data (BIC), as `wsrn map --plaza DIR` does
    res = run("graph", {}, obs, "defaults (range error model chosen by BIC)")
    chosen = res.info["range_error_model"]
    for b, sc in RANGE_ERROR_MODELS:
        run("graph", {"bias": b, "scale": sc}, obs, f"fixed model: {RANGE_ERROR_MODELS[(b, sc)]}")
    corrected = apply_range_error(obs, chosen)
    for name in ("ekf", "pf", "mds"):
        run(name, {}, corrected, f"defaults: ranges corrected by the graph's {chosen['selected']} model")
        run(name, {}, obs, "uncorrected ranges (--range-error none)")
    run("mds", PAPER_PARAMS["mds"], corrected, "paper weights, corrected ranges")
    rows.append({"mapper": "mds-internode", "variant": "-", "note": "no beacon-beacon ranges in Plaza1"})
    print(table(rows, ["mapper", "variant", "raw_m", "aligned_m", "seconds", "note"]))
    out = {"rows": rows, "range_error_model": chosen}
    save("plaza", out)
    return out


if __name__ == "__main__":
    cli(main)
