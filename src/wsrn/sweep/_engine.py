"""Running a sweep: local processes or a Dask cluster, results in one Parquet table, resumable.

The trials are grouped by simulation (trials that differ only by mapper share one run, as in
Table 1) and the groups packed into batches, one task each, so that the per-task overhead of
the executor stays small against the work. Before the trials, each distinct ranging
calibration (scenario, channels, loss) is computed once, also as tasks.

With an output folder, every finished batch is written at once as its own Parquet file under
``parts/`` (written to a temporary name, then renamed: a part is there whole or not at all);
the table ``results.parquet`` (one row per trial of the spec, in the spec's order) is rebuilt
from the parts at the end. Interrupted and run again with the same folder, the sweep reads
the parts, skips every trial already there and runs the rest: no trial is lost or run twice.
Wall-clock times go to ``timing.json``, never into the results (same spec, same bytes).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wsrn._atomic import atomic_write
from wsrn.errors import PathError, WsrnError
from wsrn.sweep._spec import TRIAL_KEYS, SweepSpec, Trial
from wsrn.sweep._trial import RESULT_COLUMNS, calibrate_for, run_batch

__all__ = ["run_sweep", "SweepResult", "read_results", "COLUMNS", "plan_batches"]

#: Every column of results.parquet, in order.
COLUMNS = ("trial_id", *TRIAL_KEYS, "seed", *RESULT_COLUMNS)
RESULTS = "results.parquet"
PARTS = "parts"
_INT = {"stations", "seed", "objects", "discovered", "mapped", "stations_visited", "samples"}
_FLOAT = {"loss", "mean_burst", "error_m", "max_error_m", "sim_time_s"}


class SweepError(WsrnError):
    """A sweep that cannot run (its folder belongs to something else, the cluster is unreachable)."""


@dataclass
class SweepResult:
    """What a sweep did: the rows (in the spec's order) and how long it took."""

    rows: list[dict[str, Any]]
    ran: int  # trials run now
    resumed: int  # trials found done in the folder
    wall_s: float
    compute_s: float  # time spent inside the tasks (simulating and mapping), summed over tasks
    calibration_s: float
    workers: int
    tasks: int
    timing: dict[str, Any] = field(default_factory=dict)
    #: The ranging calibrations used, by (scenario, channels, loss, loss_model, mean_burst).
    calibrations: dict[tuple, dict[str, Any]] = field(default_factory=dict)

    @property
    def overhead(self) -> float:
        """Share of the workers' wall time not spent in trials: ``1 - compute / (wall x workers)``."""
        busy = (self.wall_s - self.calibration_s) * self.workers
        return max(0.0, 1.0 - self.compute_s / busy) if busy > 0 and self.tasks else math.nan


def _schema():
    import pyarrow as pa

    def kind(c: str):
        if c == "object_ids":
            return pa.list_(pa.string())
        if c == "object_errors_m":
            return pa.list_(pa.float64())
        if c in _INT:
            return pa.int64()
        if c in _FLOAT:
            return pa.float64()
        return pa.string()

    return pa.schema([(c, kind(c)) for c in COLUMNS])


def _write_table(rows: list[dict[str, Any]], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({c: [r.get(c) for r in rows] for c in COLUMNS}, schema=_schema())
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd")
    atomic_write(path, buf.getvalue().to_pybytes())


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results table (``results.parquet`` or a sweep folder), as dicts."""
    import pyarrow.parquet as pq

    p = Path(path)
    if p.is_dir():
        p = p / RESULTS
    if not p.is_file():
        raise PathError(f"{p}: no such results table")
    try:
        return pq.read_table(p).to_pylist()
    except Exception as exc:
        raise PathError(f"{p}: not a readable Parquet table ({exc})") from None


def _done_rows(out: Path) -> dict[str, dict[str, Any]]:
    """Rows already in the folder's parts, by trial id (a torn part cannot exist: renamed whole)."""
    import pyarrow.parquet as pq

    done: dict[str, dict[str, Any]] = {}
    parts = out / PARTS
    if not parts.is_dir():
        return done
    for f in sorted(parts.glob("part-*.parquet")):
        try:
            for r in pq.read_table(f).to_pylist():
                done[r["trial_id"]] = r
        except Exception as exc:
            raise SweepError(f"{f}: unreadable part of an earlier run ({exc}); delete it to run its trials again") \
                from None
    return done


def plan_batches(trials: list[Trial], workers: int, batch_size: int = 0) -> list[list[dict[str, Any]]]:
    """Groups (one simulation, its mappers) packed into batches of ``batch_size`` groups.

    ``batch_size = 0``: about eight batches per worker (load balance and resume granularity),
    at least one group each.
    """
    groups: dict[tuple, dict[str, Any]] = {}
    for t in trials:
        g = groups.setdefault(t.sim_key, {"trial": t.as_dict(), "mappers": [], "settings": [], "ids": [],
                                          "cal": t.calibration_key})
        g["mappers"].append(t.mapper)
        g["settings"].append(t.settings)
        g["ids"].append(t.trial_id)
    gl = list(groups.values())
    size = batch_size or max(1, math.ceil(len(gl) / (max(1, workers) * 8)))
    return [gl[i:i + size] for i in range(0, len(gl), size)]


def _die_with_parent() -> None:
    """In a worker: be sent SIGTERM when the sweep's process dies, however it dies (Linux prctl).

    Ctrl-C and errors terminate the workers from the parent (:meth:`_Local.close`); this covers a
    parent killed outright (SIGKILL, the OOM killer), which would otherwise leave them orphaned.
    Elsewhere a no-op.
    """
    import sys

    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # pragma: no cover - no prctl: best effort
        pass


class _Local:
    """Inline (one worker) or a process pool whose workers die with the sweep."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.pool = None
        if workers > 1:
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(max_workers=workers, initializer=_die_with_parent)

    def map_unordered(self, fn: Callable, items: list) -> Any:
        if self.pool is None:
            for i, it in enumerate(items):
                yield i, fn(it)
            return
        from concurrent.futures import as_completed

        futs = {self.pool.submit(fn, it): i for i, it in enumerate(items)}
        for f in as_completed(futs):
            yield futs[f], f.result()

    def close(self, abort: bool = False) -> None:
        if self.pool is None:
            return
        if abort:  # Ctrl-C or an error: no orphaned workers
            for p in list(getattr(self.pool, "_processes", {}).values()):
                p.terminate()
            self.pool.shutdown(wait=False, cancel_futures=True)
        else:
            self.pool.shutdown()


class _Dask:
    """An existing Dask cluster (a scheduler address, or a ``distributed.Client``)."""

    def __init__(self, scheduler: Any) -> None:
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - a declared dependency
            raise SweepError("--scheduler needs dask.distributed (pip install 'dask[distributed]')") from None
        if isinstance(scheduler, Client):
            self.client, self.own = scheduler, False
        else:
            try:
                self.client, self.own = Client(str(scheduler), timeout="10s"), True
            except (OSError, TimeoutError) as exc:
                raise SweepError(f"{scheduler}: cannot reach the Dask scheduler ({exc})") from None
        self.workers = max(1, sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values()))
        self._futs: list = []

    def map_unordered(self, fn: Callable, items: list) -> Any:
        from distributed import as_completed

        futs = [self.client.submit(fn, it, pure=False) for it in items]
        self._futs = futs
        index = {f.key: i for i, f in enumerate(futs)}
        for f in as_completed(futs):
            yield index[f.key], f.result()

    def close(self, abort: bool = False) -> None:
        if abort and self._futs:
            self.client.cancel(self._futs)
        if self.own:
            self.client.close()


def run_sweep(
    spec: SweepSpec,
    out: str | Path | None = None,
    workers: int = 2,
    scheduler: Any = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> SweepResult:
    """Run every trial of ``spec`` not already in ``out``; returns all of the spec's rows.

    Parameters
    ----------
    spec : SweepSpec
    out : path, optional
        The sweep's folder (created; an earlier run's parts there are reused). None: nothing
        written, nothing resumed.
    workers : int
        Local worker processes (1: in this process). Ignored with ``scheduler``.
    scheduler : str or distributed.Client, optional
        A Dask scheduler (``tcp://HOST:PORT``) or client: the tasks run on its workers.
    progress : callable(done, total, what), optional
    """
    t0 = time.perf_counter()
    if workers < 1:
        raise SweepError(f"workers must be >= 1, got {workers}")
    out_p = Path(out) if out is not None else None
    done: dict[str, dict[str, Any]] = {}
    if out_p is not None:
        if out_p.exists() and not out_p.is_dir():
            raise PathError(f"{out_p}: exists and is not a folder")
        if out_p.is_dir() and any(out_p.iterdir()) and not (out_p / PARTS).is_dir() \
                and not (out_p / "sweep.json").is_file():
            raise PathError(f"{out_p}: exists and is not a sweep folder; name a new or a sweep's folder")
        (out_p / PARTS).mkdir(parents=True, exist_ok=True)
        done = _done_rows(out_p)
        atomic_write(out_p / "sweep.json", json.dumps(
            {"source": spec.source, "spec_id": spec.spec_id, "trials": len(spec),
             "columns": {"trial values": list(TRIAL_KEYS) + ["seed"], **RESULT_COLUMNS}}, indent=1) + "\n")
    todo = [t for t in spec.trials if t.trial_id not in done]
    total = len(spec)
    resumed = total - len(todo)
    ex: Any = _Dask(scheduler) if scheduler is not None else _Local(workers if todo else 1)
    n_workers = ex.workers
    batches = plan_batches(todo, n_workers, spec.batch_size)
    compute = 0.0
    cal_s = 0.0
    cals: dict[tuple, dict[str, Any]] = {}
    finished = resumed
    if progress:
        progress(finished, total, "calibrating" if todo else "done")
    new_rows: dict[str, dict[str, Any]] = {}
    try:
        # the ranging calibrations, once each (as tasks: they are simulations too)
        cal_keys: dict[tuple, dict[str, Any]] = {}
        for b in batches:
            for g in b:
                entry = cal_keys.setdefault(g["cal"], {"trial": g["trial"], "rssi": False})
                entry["rssi"] |= "graph" in g["mappers"]
        tc = time.perf_counter()
        keys = list(cal_keys)
        for i, cal in ex.map_unordered(_calibrate_task, [cal_keys[k] for k in keys]):
            cals[keys[i]] = cal
        cal_s = time.perf_counter() - tc
        tasks = []
        for b in batches:
            tasks.append([{"trial": g["trial"], "mappers": g["mappers"], "settings": g["settings"], "ids": g["ids"],
                           "calibration": cals[g["cal"]]} for g in b])
        for i, (rows, seconds) in ex.map_unordered(run_batch, tasks):
            compute += seconds
            for r in rows:
                new_rows[r["trial_id"]] = r
            if out_p is not None:
                name = "part-" + _batch_id(tasks[i]) + ".parquet"
                _write_table(rows, out_p / PARTS / name)
            finished += len(rows)
            if progress:
                progress(finished, total, f"{rows[-1]['scenario']} seed {rows[-1]['seed']}" if rows else "")
    except BaseException:
        ex.close(abort=True)
        raise
    ex.close()
    allrows = {**done, **new_rows}
    ordered = [allrows[t.trial_id] for t in spec.trials]
    wall = time.perf_counter() - t0
    res = SweepResult(ordered, len(todo), resumed, wall, compute, cal_s, n_workers, len(batches), calibrations=cals)
    res.timing = {"wall_s": wall, "calibration_s": cal_s, "compute_s": compute, "workers": n_workers,
                  "tasks": len(batches), "trials_run": len(todo), "trials_resumed": resumed,
                  "overhead": res.overhead, "executor": "dask" if scheduler is not None else
                  ("processes" if n_workers > 1 else "inline")}
    if out_p is not None:
        _write_table(ordered, out_p / RESULTS)
        atomic_write(out_p / "timing.json", json.dumps(res.timing, indent=1) + "\n")
    return res


def _calibrate_task(entry: dict[str, Any]) -> dict[str, Any]:
    return calibrate_for(entry["trial"], entry["rssi"])


def _batch_id(task: list[dict[str, Any]]) -> str:
    import hashlib

    return hashlib.sha256("".join(i for g in task for i in g["ids"]).encode()).hexdigest()[:16]
