"""Running trials: one simulation per group of trials that differ only by mapper.

These functions run in worker processes (local or Dask), so they take and return plain data:
trials as dicts, calibrated models as dicts, rows as dicts.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import replace
from typing import Any

import numpy as np

from wsrn.sweep._spec import Trial

__all__ = ["run_config", "calibrate_for", "run_group", "run_batch", "RESULT_COLUMNS"]

#: The result columns of every row (after the trial's own values and its id).
RESULT_COLUMNS: dict[str, str] = {
    "status": "ok, or error (then message says what)",
    "error_m": "mean distance between estimated and true object positions (m), over the mapped objects",
    "max_error_m": "largest object error (m)",
    "objects": "objects in the scenario",
    "discovered": "objects the robot heard",
    "mapped": "objects the mapper placed",
    "stations_visited": "stations harvested",
    "samples": "RSSI samples collected",
    "sim_time_s": "simulated mission time (s)",
    "message": "why the trial failed (empty when ok)",
    "object_ids": "the scenario's objects (list)",
    "object_errors_m": "each object's error (m; NaN where not placed), in object_ids' order (list)",
}


def run_config(trial: Trial):
    """The :class:`~wsrn.mission.RunConfig` of a trial (Table 1's mode config, loss, policy)."""
    from wsrn.experiments._table1 import mode_config
    from wsrn.mission import MissionParams
    from wsrn.radio._loss import LossParams

    cfg = mode_config(trial.scenario, trial.channels)
    if trial.loss > 0:
        model = trial.loss_model
        burst = trial.mean_burst if model == "gilbert-elliott" else 1.0
        cfg = replace(cfg, loss=LossParams(model=model, rate=trial.loss, mean_burst=burst))
    return replace(cfg, mission=MissionParams(explore=trial.explore, until="map", stations=trial.stations))


def calibrate_for(trial: dict[str, Any], rssi: bool) -> dict[str, Any]:
    """The ranging calibration of a trial's scenario, channels and loss (as in Table 1).

    ``{"ranges": eq. (2)'s model, "rssi": the dB-domain model (eq. 1') or None}``, as dicts.
    """
    from wsrn.mission import calibration_model

    cfg = run_config(Trial(**trial))
    cfg = replace(cfg, mission=type(cfg.mission)())
    out = {"ranges": calibration_model(cfg, tour="path").to_dict(), "rssi": None}
    if rssi:
        out["rssi"] = calibration_model(cfg, tour="both").to_dict()
    return out


def _simulate(trial: Trial, model: Any) -> Any:
    """The trial's run as :class:`~wsrn.mapping.RunData` (truth included, for scoring)."""
    from wsrn.mapping._from_run import run_data_from_radio_run
    from wsrn.mission import Mission, simulate_radio

    cfg = run_config(trial)
    if trial.explore == "path" and trial.stations == 0:  # the paper's run, exactly as Table 1's
        return run_data_from_radio_run(simulate_radio(cfg.resolve_scenario(), cfg, trial.seed))
    result = Mission(cfg, trial.seed, ranging=model).run()
    run = run_data_from_radio_run(result.radio)
    run.summary["stations"] = [v.as_dict() for v in result.stations]
    return run


def run_group(group: dict[str, Any]) -> list[dict[str, Any]]:
    """Simulate once and map with every mapper of the group: one row per trial.

    ``group``: ``{"trial": dict (a Trial's values, any mapper), "mappers": [names], "ids":
    [trial ids], "calibration": calibrate_for's dict}``. A failure (of the simulation or of
    one mapper) becomes a row with ``status = "error"`` and its message; it does not stop the
    sweep.
    """
    from wsrn.mapping import PAPER_PARAMS, PathLossModel, make_mapper
    from wsrn.mapping._from_run import observations_from_run

    base = dict(group["trial"])
    cal = group["calibration"]
    model = PathLossModel.from_dict(cal["ranges"])
    rssi = PathLossModel.from_dict(cal["rssi"]) if cal.get("rssi") else None
    rows: list[dict[str, Any]] = []

    def row(mapper: str, tid: str, **res: Any) -> dict[str, Any]:
        out = {**base, "mapper": mapper, "trial_id": tid}
        out.update({k: (math.nan if k.endswith("_m") or k.endswith("_s") else 0) for k in RESULT_COLUMNS})
        out.update(status="ok", message="", object_ids=[], object_errors_m=[])
        out.update(res)
        return out

    try:
        run = _simulate(Trial(**{**base, "mapper": group["mappers"][0]}), model)
        obs = observations_from_run(run, model, rssi_model=rssi)
        truth = run.ground_truth()
    except Exception as exc:  # the simulation failed: every trial of the group says why
        msg = f"{type(exc).__name__}: {exc}"
        return [row(m, t, settings=s, status="error", message=msg)
                for m, s, t in zip(group["mappers"], group["settings"], group["ids"])]
    common = {
        "objects": len(run.object_ids),
        "discovered": int(len(set(run.tx[run.tx != "robot"]) | set(run.rx[run.rx != "robot"]))),
        "stations_visited": len(run.summary.get("stations", [])),
        "samples": len(run.time_s),
        "sim_time_s": float(run.summary.get("sim_time_s", math.nan)),
        "object_ids": [str(i) for i in obs.object_ids],
    }
    for name, settings, tid in zip(group["mappers"], group["settings"], group["ids"]):
        try:
            params = PAPER_PARAMS.get(name, {}) if settings == "paper" else {}
            res = make_mapper(name, **params).locate(obs)
            err = np.asarray(res.errors(truth), float)
            ok = np.isfinite(err)
            rows.append(row(name, tid, **common, settings=settings, mapped=int(ok.sum()), mapper_s=res.seconds,
                            error_m=float(err[ok].mean()) if ok.any() else math.nan,
                            max_error_m=float(err[ok].max()) if ok.any() else math.nan,
                            object_errors_m=[float(e) for e in err]))
        except Exception as exc:
            last = traceback.extract_tb(exc.__traceback__)[-1]
            rows.append(row(name, tid, **common, settings=settings, status="error",
                            message=f"{type(exc).__name__}: {exc} ({last.filename.rsplit('/', 1)[-1]}:{last.lineno})"))
    return rows


def run_batch(groups: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], float]:
    """Run several groups in one task; returns the rows and the compute time spent (s)."""
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for g in groups:
        rows.extend(run_group(g))
    return rows, time.perf_counter() - t0
