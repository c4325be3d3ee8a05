"""Monte Carlo sweeps: a grid of trials (scenario x mapper x channels x loss x policy x seed),
run on local processes or an existing Dask cluster, results in one Parquet table, resumable.

>>> from wsrn.sweep import load_sweep, run_sweep          # doctest: +SKIP
>>> res = run_sweep(load_sweep("examples/sweep-small.toml"), out="sweeps/small", workers=2)
"""

from wsrn.sweep._engine import COLUMNS, SweepError, SweepResult, plan_batches, read_results, run_sweep
from wsrn.sweep._spec import TRIAL_KEYS, SweepSpec, Trial, load_sweep, parse_seeds, parse_sweep
from wsrn.sweep._summary import summarise

__all__ = ["COLUMNS", "SweepError", "SweepResult", "SweepSpec", "TRIAL_KEYS", "Trial", "load_sweep", "parse_seeds",
           "parse_sweep", "plan_batches", "read_results", "run_sweep", "summarise"]
