"""The generated warehouse family warehouse-N (issue 10 §3)."""

from __future__ import annotations

import numpy as np
import pytest

from wsrn.errors import ScenarioError
from wsrn.world import builtin_scenario, family_name, load_scenario, resolve_scenario, save_scenario


@pytest.mark.parametrize("n", [100, 1000, 10_000])
def test_family_sizes_layout_and_determinism(n):
    sc = builtin_scenario(f"warehouse-{n}")
    assert sc.name == f"warehouse-{n}" and sc.n_objects == n
    shelves = [o for o in sc.obstacles if o.material == "metal"]
    assert len(shelves) >= 2
    pos = sc.object_positions()
    assert len({tuple(p) for p in pos}) == n  # one parcel per slot
    # every parcel sits on a shelf face, every station in an aisle (never inside a shelf)
    ys = np.array([0.5 * (o.lo[1] + o.hi[1]) for o in shelves])
    assert np.all(np.min(np.abs(pos[:, 1, None] - ys[None]), axis=1) == pytest.approx(0.55))
    st = np.array(sc.robot.stations)
    assert np.all(np.min(np.abs(st[:, 1, None] - ys[None]), axis=1) >= 1.5)
    assert 0.8 * n / 16 <= len(st) <= 2.0 * n / 16 + 12
    if n == 10_000:
        assert sc.environment.size_m[0] * sc.environment.size_m[1] <= 12_000
    assert builtin_scenario(f"warehouse-{n}") == sc


def test_family_round_trips_through_toml(tmp_path):
    sc = builtin_scenario("warehouse-300")
    save_scenario(sc, tmp_path / "w.toml")
    assert load_scenario(tmp_path / "w.toml") == sc == resolve_scenario("warehouse-300")


def test_family_names_and_bounds():
    assert family_name("warehouse", 500) == "warehouse-500"
    with pytest.raises(ScenarioError, match="fixed size"):
        family_name("indoor", 500)
    with pytest.raises(ScenarioError, match="100..10000"):
        builtin_scenario("warehouse-99")
    with pytest.raises(ScenarioError, match="100..10000"):
        builtin_scenario("warehouse-10001")
    assert builtin_scenario("warehouse").n_objects == 200  # the fixed warehouse is unchanged


def test_cli_objects(tmp_path, capsys):
    from wsrn.cli import main

    out = tmp_path / "w.toml"
    assert main(["scenarios", "--save", "warehouse", "--objects", "150", "--out", str(out)]) == 0
    assert load_scenario(out) == builtin_scenario("warehouse-150")
    from wsrn.cli import _run_config, build_parser

    args = build_parser().parse_args(["run", "--scenario", "warehouse", "--objects", "2000"])
    assert _run_config(args, {}).scenario == "warehouse-2000"
