"""Sweeps: the spec, the engine (local, inline, Dask), resuming, failures, Table 1 on it, the CLI."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from wsrn.errors import ConfigError, PathError
from wsrn.sweep import (
    COLUMNS,
    SweepSpec,
    Trial,
    parse_seeds,
    parse_sweep,
    plan_batches,
    read_results,
    run_sweep,
    summarise,
)

# Two cheap mappers (no dB-domain calibration needed): a simulation, a calibration, milliseconds each.
SMALL = {"sweep": {"seeds": "1-2"}, "grid": {"channels": ["multi"], "mapper": ["ekf", "mds"]}}


# ---------------------------------------------------------------------------------------- spec
def test_grid_is_crossed_in_order_with_defaults():
    spec = parse_sweep({"sweep": {"seeds": [3, 1]}, "grid": {"channels": ["single", "multi"],
                                                               "mapper": ["ekf", "graph"]}})
    assert len(spec) == 8
    first = spec.trials[0]
    assert (first.channels, first.mapper, first.seed) == ("single", "ekf", 3)
    assert [t.seed for t in spec.trials[:2]] == [3, 1]  # seeds innermost, in the file's order
    assert {t.scenario for t in spec.trials} == {"indoor"} and {t.explore for t in spec.trials} == {"path"}


def test_trials_tables_add_families_with_their_own_seeds_and_duplicates_run_once():
    spec = parse_sweep({"sweep": {"seeds": "1-2"}, "grid": {"mapper": "ekf"},
                        "trials": [{"mapper": "ekf", "seeds": [2, 5]}, {"mapper": "pf", "explore": "information"}]})
    seen = [(t.mapper, t.explore, t.seed) for t in spec.trials]
    assert seen == [("ekf", "path", 1), ("ekf", "path", 2), ("ekf", "path", 5),
                    ("pf", "information", 1), ("pf", "information", 2)]


def test_seed_ranges():
    assert parse_seeds("1-3,7", "x") == [1, 2, 3, 7]
    assert parse_seeds(4, "x") == [4]
    for bad in ("3-1", "a", [1, 1], [-1], True, "", 2.5):
        with pytest.raises(ConfigError):
            parse_seeds(bad, "x")


@pytest.mark.parametrize("data, where", [
    ({"grid": {"mapper": ["nope"]}}, "grid.mapper"),
    ({"grid": {"channels": "both"}}, "grid.channels"),
    ({"grid": {"loss": 1.0}}, "grid.loss"),
    ({"grid": {"stations": -1}}, "grid.stations"),
    ({"grid": {"colour": ["red"]}}, "grid.colour: unknown key"),
    ({"grid": {"mapper": ["ekf", "ekf"]}}, "listed twice"),
    ({"grid": {"scenario": "atlantis"}}, "grid.scenario"),
    ({"sweep": {"seeds": "1-2", "repeat": 3}, "grid": {}}, "sweep.repeat"),
    ({"sweep": {"seeds": "1"}}, "no trials"),
    ({"grid": {}, "extra": {}}, "unknown table [extra]"),
])
def test_bad_specs_name_the_key(data, where):
    with pytest.raises(ConfigError, match=r"spec\.toml: .*" + where.replace("[", r"\[").replace("]", r"\]")):
        parse_sweep(data, "spec.toml")


def test_identity_and_grouping():
    a = Trial(mapper="ekf", seed=1)
    assert a.trial_id == Trial(mapper="ekf", seed=1).trial_id
    assert a.trial_id != Trial(mapper="ekf", seed=2).trial_id != Trial(mapper="pf", seed=1).trial_id
    assert a.sim_key == Trial(mapper="pf", seed=1).sim_key  # one simulation for both mappers
    trials = [Trial(mapper=m, seed=s) for s in (1, 2, 3) for m in ("ekf", "pf")]
    batches = plan_batches(trials, workers=1, batch_size=2)
    assert [len(b) for b in batches] == [2, 1]
    assert all(g["mappers"] == ["ekf", "pf"] for b in batches for g in b)


# -------------------------------------------------------------------------------------- engine
def _direct_error(trial: Trial) -> float:
    """The same trial computed without the sweep machinery."""
    from wsrn.experiments._table1 import mode_config
    from wsrn.mapping import make_mapper
    from wsrn.mapping._from_run import observations_from_run, run_data_from_radio_run
    from wsrn.mission import calibration_model, simulate_radio

    cfg = mode_config(trial.scenario, trial.channels)
    run = run_data_from_radio_run(simulate_radio(cfg.resolve_scenario(), cfg, trial.seed))
    obs = observations_from_run(run, calibration_model(cfg, tour="path"))
    return float(np.nanmean(make_mapper(trial.mapper).locate(obs).errors(run.ground_truth())))


@pytest.fixture(scope="module")
def small_inline(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "small"
    return out, run_sweep(parse_sweep(SMALL, "small"), out, workers=1)


def test_rows_match_a_direct_computation(small_inline):
    out, res = small_inline
    assert [r["status"] for r in res.rows] == ["ok"] * 4
    assert res.ran == 4 and res.resumed == 0
    for r in res.rows:
        assert r["mapped"] == r["objects"] == 5 and r["discovered"] == 5
        assert r["stations_visited"] == 10 and r["samples"] > 0 and r["sim_time_s"] > 0
        assert r["error_m"] == pytest.approx(float(np.mean(r["object_errors_m"])))
    ekf1 = next(r for r in res.rows if r["mapper"] == "ekf" and r["seed"] == 1)
    assert ekf1["error_m"] == pytest.approx(_direct_error(Trial(mapper="ekf", channels="multi", seed=1)), abs=1e-12)
    table = read_results(out)
    assert list(table[0]) == list(COLUMNS)
    assert [r["trial_id"] for r in table] == [t.trial_id for t in parse_sweep(SMALL).trials]


def test_same_spec_same_bytes_and_resume_after_an_interruption(small_inline, tmp_path):
    out, _ = small_inline
    spec = parse_sweep(SMALL, "small")
    cut = tmp_path / "cut"
    calls = []

    def stop_after_first_batch(done, total, what):
        calls.append(done)
        if done > 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(SweepSpec(spec.trials, batch_size=1), cut, workers=1, progress=stop_after_first_batch)
    assert not (cut / "results.parquet").exists()
    assert len(list((cut / "parts").glob("part-*.parquet"))) == 1  # the finished batch is kept
    again = run_sweep(spec, cut, workers=1)
    assert (again.resumed, again.ran) == (2, 2)  # the interrupted batch's two trials are not run twice
    assert (cut / "results.parquet").read_bytes() == (out / "results.parquet").read_bytes()
    third = run_sweep(spec, cut, workers=1)
    assert (third.ran, third.resumed) == (0, 4)
    assert (cut / "results.parquet").read_bytes() == (out / "results.parquet").read_bytes()


def test_more_seeds_later_reuse_the_trials_done(small_inline, tmp_path):
    out, first = small_inline
    bigger = parse_sweep({**SMALL, "sweep": {"seeds": "1-3"}}, "small")
    import shutil

    shutil.copytree(out, tmp_path / "s")
    res = run_sweep(bigger, tmp_path / "s", workers=1)
    assert (res.resumed, res.ran) == (4, 2)
    assert [{c: r[c] for c in COLUMNS} for r in res.rows[:2]] == [{c: r[c] for c in COLUMNS} for r in first.rows[:2]]


def test_process_pool_gives_the_same_rows(small_inline):
    _, inline = small_inline
    res = run_sweep(parse_sweep(SMALL, "small"), None, workers=2)
    assert res.timing["executor"] == "processes" and res.workers == 2
    assert [{c: r[c] for c in COLUMNS} for r in res.rows] == [{c: r[c] for c in COLUMNS} for r in inline.rows]


def test_a_failing_mapper_is_a_row_not_a_crash(monkeypatch):
    import wsrn.mapping

    real = wsrn.mapping.make_mapper

    def flaky(name, **kw):
        if name == "mds":
            raise RuntimeError("mds exploded")
        return real(name, **kw)

    monkeypatch.setattr(wsrn.mapping, "make_mapper", flaky)
    res = run_sweep(parse_sweep({"sweep": {"seeds": 1}, "grid": {"mapper": ["ekf", "mds"]}}), None, workers=1)
    by = {r["mapper"]: r for r in res.rows}
    assert by["ekf"]["status"] == "ok" and math.isfinite(by["ekf"]["error_m"])
    assert by["mds"]["status"] == "error" and "mds exploded" in by["mds"]["message"]
    assert math.isnan(by["mds"]["error_m"])
    s = {x["mapper"]: x for x in summarise(res.rows)}
    assert s["mds"]["ok"] == 0 and math.isnan(s["mds"]["error_m"]) and s["ekf"]["ok"] == 1


def test_not_a_sweep_folder_is_refused(tmp_path):
    (tmp_path / "mine.txt").write_text("x")
    with pytest.raises(PathError, match="not a sweep folder"):
        run_sweep(parse_sweep(SMALL), tmp_path, workers=1)
    assert (tmp_path / "mine.txt").read_text() == "x" and not (tmp_path / "parts").exists()


def test_dask_local_cluster_gives_the_same_rows(small_inline):
    distributed = pytest.importorskip("distributed")
    _, inline = small_inline
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) \
            as cluster, distributed.Client(cluster) as client:
        res = run_sweep(parse_sweep(SMALL, "small"), None, scheduler=client)
    assert res.timing["executor"] == "dask"
    assert [{c: r[c] for c in COLUMNS} for r in res.rows] == [{c: r[c] for c in COLUMNS} for r in inline.rows]


def test_table1_runs_on_the_sweep_and_matches_a_direct_computation():
    from wsrn.experiments._table1 import run_table1

    rows, raw = run_table1(seeds=[2], scenarios=["indoor"], modes=["multi"], mappers=("ekf",), workers=1)
    assert len(rows) == 1 and rows[0].n == 1
    assert rows[0].mean_m == pytest.approx(_direct_error(Trial(mapper="ekf", channels="multi", seed=2)), abs=1e-12)
    assert raw["per_seed"][0]["ekf:per_object"] and "indoor/multi" in raw["ranging_models"]


# ----------------------------------------------------------------------------------------- CLI
def _wsrn(*args, cwd):
    return subprocess.run([sys.executable, "-m", "wsrn.cli", *args], cwd=cwd, capture_output=True, text=True)


def test_cli_sweep_writes_resumes_and_refuses(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nseeds = [1]\n[grid]\nmapper = ["ekf"]\n')
    r = _wsrn("sweep", str(spec), "--workers", "1", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "sweeps" / "s" / "results.parquet").is_file()
    assert "| ekf |" in (tmp_path / "sweeps" / "s" / "summary.md").read_text()
    assert "1 run now" in r.stdout
    r = _wsrn("sweep", str(spec), "--workers", "1", cwd=tmp_path)
    assert r.returncode == 0 and "0 run now, 1 found done" in r.stdout and "resuming" in r.stderr
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x").write_text("")
    r = _wsrn("sweep", str(spec), "--out", "other", "--workers", "1", cwd=tmp_path)
    assert r.returncode == 1 and r.stderr.strip().startswith("wsrn: error: other: exists and is not a sweep folder")
    spec.write_text('[grid]\nmapper = ["nope"]\n')
    r = _wsrn("sweep", str(spec), cwd=tmp_path)
    assert r.returncode == 2 and "grid.mapper" in r.stderr and "Traceback" not in r.stderr


def test_workers_die_with_a_killed_sweep(tmp_path):
    """A sweep killed outright (SIGKILL: no cleanup runs) leaves no orphaned worker process."""
    import os
    import signal
    import time

    if not sys.platform.startswith("linux"):
        pytest.skip("parent-death signal is Linux-only")
    script = tmp_path / "s.py"
    pids = tmp_path / "pids"
    script.write_text(
        "import os, sys, time\n"
        "from wsrn.sweep._engine import _Local\n"
        "def work(x):\n"
        "    open(sys.argv[1], 'a').write(f'{os.getpid()}\\n')\n"
        "    time.sleep(60)\n"
        "ex = _Local(2)\n"
        "list(ex.map_unordered(work, [1, 2]))\n")
    proc = subprocess.Popen([sys.executable, str(script), str(pids)])
    deadline = time.time() + 60
    while time.time() < deadline and (not pids.exists() or len(pids.read_text().split()) < 2):
        time.sleep(0.2)
    workers = [int(p) for p in pids.read_text().split()]
    assert len(workers) == 2
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 20
    alive = workers
    while alive and time.time() < deadline:
        time.sleep(0.2)
        alive = []
        for pid in workers:
            try:
                os.kill(pid, 0)
                with open(f"/proc/{pid}/stat") as f:
                    if f.read().split()[2] != "Z":
                        alive.append(pid)
            except (ProcessLookupError, FileNotFoundError):
                pass
    assert not alive, f"orphaned workers {alive}"
