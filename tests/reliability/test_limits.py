"""Issue 11, section 3: every numeric input has a stated range, checked where it enters, with an
error naming the user's field; sizes are bounded before allocation."""

from __future__ import annotations

from dataclasses import replace

import pytest

from wsrn._limits import MAX_OBJECTS, MAX_RENDEZVOUS_S, MAX_REPEATS, check_range
from wsrn.config import from_dict, load_toml
from wsrn.errors import ConfigError, PathError, ProtocolError, ScenarioError
from wsrn.mission import RunConfig, load_run_config
from wsrn.protocol._params import DiscoveryParams
from wsrn.world import SmartObject, builtin_scenario


def _cfg(tmp_path, text: str):
    p = tmp_path / "run.toml"
    p.write_text(text)
    return load_run_config(p)


@pytest.mark.parametrize("text, message", [
    # a hang at simulated time 0 before
    ("[protocol.discovery]\ntable_expiry_s = 0\n", "protocol.discovery.table_expiry_s: must be in (0, 86400] s, got 0"),
    # a SimPy traceback before
    ("[protocol.discovery]\ntable_expiry_s = -5\n", "protocol.discovery.table_expiry_s: must be in (0, 86400] s"),
    ("[protocol.discovery]\ntable_expiry_s = 0.5\n", "protocol.discovery.table_expiry_s: must be >= tc_s = 1 s"),
    # 0 samples with exit 0 before
    ("[protocol.discovery]\nrendezvous_guard_s = -10\n", "protocol.discovery.rendezvous_guard_s: must be in [0, 1] s"),
    ("[protocol.discovery]\nrendezvous_guard_s = 0.9\n[protocol.harvest]\nt_timeout_s = 0.5\nswitch_s = 0.01\n",
     "protocol.discovery.rendezvous_guard_s: must be < harvest.t_timeout_s = 0.5 s"),
    # MemoryError or never before
    ("[protocol.harvest]\nrepeats = 1000000000\n", f"protocol.harvest.repeats: must be in 1..{MAX_REPEATS}"),
    ("[protocol.discovery]\ntc_s = 1e9\n", "protocol.discovery.tc_s: must be in (0, 3600] s"),
    ("[protocol.discovery]\ntc_s = 3500\ntable_expiry_s = 4000\n",
     "protocol.discovery.rendezvous_wait_cycles: rendezvous_wait_cycles * tc_s"),
    ("[protocol.transfer]\nmax_requests = 1e12\n", "protocol.transfer.max_requests: must be in 1..100000"),
    ("[mission]\ndiscover_timeout_s = 1e15\n", "mission.discover_timeout_s: must be in (0, 86400] s"),
    ("[mission]\nstations = 100000000\n", "mission.stations: must be in 0..10000"),
    ("[mission]\ncandidate_spacing_m = 1e-9\n", "mission.candidate_spacing_m: must be in [0.05, 100] m"),
    # a 40 GB allocation before
    ("[camera]\nwidth = 100000\n", "camera.width: must be in 64..4096 px, got 100000"),
    ("[vision]\nmin_inliers = 2\n", "vision.min_inliers: must be in 3..10000"),
])
def test_a_bad_value_is_refused_naming_the_file_and_the_users_field(tmp_path, text, message):
    with pytest.raises(ConfigError) as exc:
        _cfg(tmp_path, text)
    msg = str(exc.value)
    assert msg.startswith(str(tmp_path / "run.toml") + ": ")
    assert message in msg


def test_valid_edges_are_accepted(tmp_path):
    cfg = _cfg(tmp_path, "[protocol.discovery]\ntable_expiry_s = 1\nrendezvous_guard_s = 0\n"
                         "[protocol.harvest]\nrepeats = 100\n[camera]\nwidth = 4096\n")
    assert cfg.protocol.harvest.repeats == MAX_REPEATS and cfg.camera.width == 4096


def test_the_dataclasses_check_on_direct_construction_too():
    with pytest.raises(ValueError, match=r"^table_expiry_s: must be in \(0, 86400\] s, got 0"):
        DiscoveryParams(table_expiry_s=0)


def test_check_range_refuses_nan_and_infinity():
    for v in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError, match="x: must be"):
            check_range("x", v, 0)
    with pytest.raises(ValueError, match="must be a number"):
        check_range("x", "1")
    check_range("x", 0, 0, 1)


def test_a_scenario_bounds_its_object_count_before_the_run():
    sc = builtin_scenario("indoor")
    objs = tuple(replace(sc.objects[0], mac=1 + i, name=f"o{i}") for i in range(MAX_OBJECTS + 1))
    with pytest.raises(ScenarioError, match=r"objects: at most 10,000 .*got 10,001"):
        replace(sc, objects=objs)


def test_a_scenario_bounds_its_size(tmp_path):
    with pytest.raises(ConfigError, match="environment.size_m: every side must be in"):
        from_dict(type(builtin_scenario("indoor").environment), {"size_m": [1e9, 1, 1]}, "environment")


def test_a_mission_without_objects_is_refused_before_it_runs(tmp_path):
    from wsrn.mission import Mission
    from wsrn.world import save_scenario

    sc = replace(builtin_scenario("indoor"), objects=())
    save_scenario(sc, tmp_path / "empty.toml")
    with pytest.raises(ScenarioError, match="objects: a mission needs at least one smart object"):
        Mission(RunConfig(scenario=str(tmp_path / "empty.toml")), 1)


def test_a_rendezvous_beyond_what_a_sync_carries_names_the_users_fields():
    from types import SimpleNamespace

    from wsrn.mission._body import plan_rendezvous

    node = SimpleNamespace(env=SimpleNamespace(now=5.0), rendezvous=SimpleNamespace(plan=lambda t: planned.append(t)))
    planned: list[float] = []
    plan_rendezvous(node, 10.0, 1.2)
    assert planned == [5.0 + 10.0 + 1.2]
    with pytest.raises(ProtocolError, match=r"protocol.discovery.rendezvous_wait_cycles \* tc_s .*\(robot.stations\)"):
        plan_rendezvous(node, MAX_RENDEZVOUS_S, 1.2)


def test_smart_object_fields_are_named():
    with pytest.raises(ConfigError, match=r"objects\[0\]: object 'x': tx_power_dbm"):
        from_dict(SmartObject, {"mac": 1, "name": "x", "position": [1, 1, 1], "tx_power_dbm": 5}, "objects[0]")


# -- every TOML entry point: the typed error for I/O and encoding --------------------------------------------
def test_load_toml_turns_io_and_encoding_failures_into_typed_errors(tmp_path):
    with pytest.raises(PathError, match="is a folder"):
        load_toml(tmp_path)
    with pytest.raises(PathError, match="no such file"):
        load_toml(tmp_path / "nope.toml")
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'scenario = "caf\xe9"\n')
    with pytest.raises(ConfigError, match=r"latin1.toml: not UTF-8 text \(byte 15"):
        load_toml(bad)
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match="deep.toml: invalid TOML"):
        load_toml(deep)


@pytest.mark.parametrize("entry", ["run_config", "scenario", "sweep", "calibration"])
def test_every_toml_entry_point_gives_the_typed_error(tmp_path, entry):
    from wsrn.errors import WsrnError

    bad = tmp_path / "x.toml"
    bad.write_bytes(b"\xff\xfe = 1\n")
    if entry == "run_config":
        load = load_run_config
    elif entry == "scenario":
        from wsrn.world import load_scenario as load
    elif entry == "sweep":
        from wsrn.sweep import load_sweep as load
    else:
        from wsrn.vision import load_calibration as load
    for path in (bad, tmp_path):
        with pytest.raises(WsrnError) as exc:
            load(path)
        assert str(path) in str(exc.value)
