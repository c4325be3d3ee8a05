"""A sweep's specification: the trials it runs, read from TOML and checked whole.

A sweep file has a ``[sweep]`` table (the seeds, optionally the batch size), a ``[grid]`` table
whose lists are crossed (every combination is a trial family), and optional ``[[trials]]``
tables, each one more family with its own values (lists crossed too) and optionally its own
``seeds``. Every key has a default, so ``[grid] mapper = ["ekf", "graph"]`` alone is a sweep::

    [sweep]
    seeds = "1-30"            # or a list: [1, 2, 3]

    [grid]
    scenario = ["indoor"]     # a built-in scenario, or a scenario TOML file
    channels = ["single", "multi"]   # Table 1's ranging modes
    mapper = ["ekf", "pf", "mds", "mds-internode", "graph"]
    settings = ["default"]    # the mappers' defaults, or "paper": the paper's own settings
    explore = ["path"]        # "path" (the scenario's stations) or "information"
    stations = [0]            # station budget; 0: the scenario's number
    loss = [0.0]              # extra frame loss rate on every link
    loss_model = ["independent"]     # or "gilbert-elliott" (then mean_burst)
    mean_burst = [1.0]

A trial is one (family values, seed); its identity (:attr:`Trial.trial_id`) is a hash of its
values, so a sweep re-run with more seeds or mappers recognises the trials it already did.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from wsrn._limits import MAX_SWEEP_TRIALS
from wsrn.errors import ConfigError

__all__ = ["Trial", "SweepSpec", "load_sweep", "parse_sweep", "parse_seeds", "TRIAL_KEYS"]

EXPLORE = ("path", "information")
SETTINGS = ("default", "paper")
LOSS_MODELS = ("independent", "gilbert-elliott")


@dataclass(frozen=True)
class Trial:
    """One trial: a mission mapped by one mapper."""

    scenario: str = "indoor"
    channels: str = "multi"
    mapper: str = "graph"
    settings: str = "default"
    explore: str = "path"
    stations: int = 0
    loss: float = 0.0
    loss_model: str = "independent"
    mean_burst: float = 1.0
    seed: int = 1

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def trial_id(self) -> str:
        """Stable identity of the trial (16 hex digits of SHA-256 over its values)."""
        return _digest(self.as_dict())

    @property
    def sim_key(self) -> tuple:
        """What the simulation depends on: everything but the mapper (one run, many mappers)."""
        return tuple(getattr(self, f.name) for f in fields(self) if f.name not in ("mapper", "settings"))

    @property
    def calibration_key(self) -> tuple:
        """What the ranging calibration depends on: scenario, channels and loss."""
        return (self.scenario, self.channels, self.loss, self.loss_model, self.mean_burst)


#: The values a trial varies, with their defaults (in the results table's column order): the
#: fields of :class:`Trial` but the seed.
TRIAL_KEYS: dict[str, Any] = {f.name: f.default for f in fields(Trial) if f.name != "seed"}


def _digest(d: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SweepSpec:
    """The trials of a sweep, in order (families in file order, then values, then seeds)."""

    trials: tuple[Trial, ...]
    batch_size: int = 0  # simulations per task; 0: chosen from the number of trials and workers
    source: str = ""

    @property
    def spec_id(self) -> str:
        return _digest({"trials": [t.trial_id for t in self.trials]})

    def __len__(self) -> int:
        return len(self.trials)


def parse_seeds(value: Any, where: str) -> list[int]:
    """``"1-30"``, ``"1-5,9"``, an int or a list of ints; every seed an int >= 0."""
    out: list[int] = []
    if isinstance(value, bool):
        raise ConfigError(f"{where}: expected seeds (a list of ints or a range like \"1-30\"), got {value!r}")
    if isinstance(value, int):
        value = [value]
    if isinstance(value, str):
        for part in value.split(","):
            part = part.strip()
            try:
                if "-" in part:
                    a, b = (int(x) for x in part.split("-", 1))
                    if b < a:
                        raise ValueError
                    if b - a + 1 + len(out) > MAX_SWEEP_TRIALS:  # before the list is made
                        raise ConfigError(f"{where}: {part!r}: more than {MAX_SWEEP_TRIALS:,} seeds")
                    out.extend(range(a, b + 1))
                else:
                    out.append(int(part))
            except ValueError as exc:
                if isinstance(exc, ConfigError):
                    raise
                raise ConfigError(f"{where}: {part!r} is not a seed or a range like \"1-30\"") from None
    elif isinstance(value, list):
        if len(value) > MAX_SWEEP_TRIALS:
            raise ConfigError(f"{where}: more than {MAX_SWEEP_TRIALS:,} seeds")
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"{where}: seeds must be ints, got {v!r}")
            out.append(v)
    else:
        raise ConfigError(f"{where}: expected seeds (a list of ints or a range like \"1-30\"), got {value!r}")
    if not out:
        raise ConfigError(f"{where}: no seeds")
    bad = [s for s in out if s < 0]
    if bad:
        raise ConfigError(f"{where}: seeds must be >= 0, got {bad[0]}")
    if len(set(out)) != len(out):
        raise ConfigError(f"{where}: a seed is listed twice")
    return out


def _check_value(key: str, v: Any, where: str) -> Any:
    from wsrn.experiments._table1 import MODES
    from wsrn.registry import MAPPER_MODULES

    def fail(what: str) -> ConfigError:
        return ConfigError(f"{where}.{key}: {what}, got {v!r}")

    if key in ("scenario", "channels", "mapper", "settings", "explore", "loss_model") and not isinstance(v, str):
        raise fail("expected a string")
    if key == "channels" and v not in MODES:
        raise fail(f"expected one of {', '.join(MODES)}")
    if key == "mapper" and v not in MAPPER_MODULES:
        raise fail(f"unknown mapper (known: {', '.join(MAPPER_MODULES)})")
    if key == "settings" and v not in SETTINGS:
        raise fail(f"expected one of {', '.join(SETTINGS)}")
    if key == "explore" and v not in EXPLORE:
        raise fail(f"expected one of {', '.join(EXPLORE)}")
    if key == "loss_model" and v not in LOSS_MODELS:
        raise fail(f"expected one of {', '.join(LOSS_MODELS)}")
    if key == "stations":
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise fail("expected an int >= 0 (0: the scenario's number of stations)")
    if key in ("loss", "mean_burst"):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise fail("expected a number")
        try:
            v = float(v)
        except OverflowError:
            raise fail("must be a finite number") from None
        if key == "loss" and not 0.0 <= v < 1.0:
            raise fail("must be in [0, 1)")
        if key == "mean_burst" and not v >= 1.0:
            raise fail("must be >= 1 frame")
    return v


def _check_scenario(name: str, where: str, base: Path | None) -> str:
    from wsrn.mission import RunConfig

    path = Path(name)
    if name.endswith(".toml") and base is not None and not path.is_absolute():
        path = base / path
        name = str(path)
    try:
        RunConfig(scenario=name).resolve_scenario()
    except ConfigError as exc:
        raise ConfigError(f"{where}.scenario: {exc}") from None
    return name


def _family(table: dict[str, Any], where: str, base: Path | None) -> list[dict[str, Any]]:
    values: dict[str, list[Any]] = {}
    for key, v in table.items():
        if key == "seeds":
            continue
        if key not in TRIAL_KEYS:
            raise ConfigError(f"{where}.{key}: unknown key (known: {', '.join(TRIAL_KEYS)}, seeds)")
        vs = v if isinstance(v, list) else [v]
        if not vs:
            raise ConfigError(f"{where}.{key}: empty list")
        checked = [_check_value(key, x, where) for x in vs]
        if key == "scenario":
            checked = [_check_scenario(x, where, base) for x in checked]
        if len(set(checked)) != len(checked):
            raise ConfigError(f"{where}.{key}: a value is listed twice")
        values[key] = checked
    keys = list(TRIAL_KEYS)
    lists = [values.get(k, [TRIAL_KEYS[k]]) for k in keys]
    n = math.prod(len(v) for v in lists)
    if n > MAX_SWEEP_TRIALS:  # before the product is made
        raise ConfigError(f"{where}: {n:,} combinations; a sweep runs at most {MAX_SWEEP_TRIALS:,} trials")
    return [dict(zip(keys, combo)) for combo in itertools.product(*lists)]


def parse_sweep(data: dict[str, Any], source: str = "sweep", base: Path | None = None) -> SweepSpec:
    """A :class:`SweepSpec` from a parsed TOML document (see the module docstring)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a TOML document")
    for key in data:
        if key not in ("sweep", "grid", "trials"):
            raise ConfigError(f"{source}: unknown table [{key}] (known: [sweep], [grid], [[trials]])")
    sw = data.get("sweep", {})
    if not isinstance(sw, dict):
        raise ConfigError(f"{source}: sweep: expected a table")
    for key in sw:
        if key not in ("seeds", "batch_size"):
            raise ConfigError(f"{source}: sweep.{key}: unknown key (known: seeds, batch_size)")
    seeds = parse_seeds(sw.get("seeds", [1]), f"{source}: sweep.seeds")
    batch = sw.get("batch_size", 0)
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 0:
        raise ConfigError(f"{source}: sweep.batch_size: expected an int >= 0 (0: automatic), got {batch!r}")
    families: list[tuple[list[dict[str, Any]], list[int]]] = []
    grid = data.get("grid")
    trials = data.get("trials", [])
    if grid is not None:
        if not isinstance(grid, dict):
            raise ConfigError(f"{source}: grid: expected a table")
        families.append((_family(grid, f"{source}: grid", base), seeds))
    if not isinstance(trials, list) or not all(isinstance(t, dict) for t in trials):
        raise ConfigError(f"{source}: trials: expected [[trials]] tables")
    for i, t in enumerate(trials):
        where = f"{source}: trials[{i}]"
        s = parse_seeds(t["seeds"], f"{where}.seeds") if "seeds" in t else seeds
        families.append((_family(t, where, base), s))
    if not families:
        raise ConfigError(f"{source}: no trials: give a [grid] table or [[trials]] tables")
    n = sum(len(combos) * len(ss) for combos, ss in families)
    if n > MAX_SWEEP_TRIALS:
        raise ConfigError(f"{source}: {n:,} trials (combinations times seeds); a sweep runs at most "
                          f"{MAX_SWEEP_TRIALS:,}")
    out: list[Trial] = []
    seen: set[str] = set()
    for combos, ss in families:
        for combo in combos:
            for seed in ss:
                t = Trial(**combo, seed=seed)
                if t.trial_id not in seen:  # a trial named twice runs once
                    seen.add(t.trial_id)
                    out.append(t)
    return SweepSpec(tuple(out), batch, source)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file; a ConfigError names the file and the key."""
    from wsrn.config import load_toml

    p = Path(path)
    return parse_sweep(load_toml(p), str(p), base=p.parent)
