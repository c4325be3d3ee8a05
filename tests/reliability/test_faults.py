"""Faults in whole missions (``[faults]``; docs/RELIABILITY.md, "Faults").

Without the table nothing changes, byte for byte; motes that die are forgotten by the robot's
soft state and the mission goes on; rebooted motes are re-synchronised through their HELLOs and
harvested again; a reset of the robot's mote loses its table, and it rediscovers every object.
"""

from __future__ import annotations

import pytest

from wsrn.errors import ConfigError
from wsrn.mission import MissionParams, RunConfig, load_run_config, run_mission, run_mission_to_dir
from wsrn.mission._config import FaultParams


def _mission(faults=None, seed=1):
    cfg = RunConfig(scenario="indoor", mission=MissionParams(until="map"), faults=faults)
    return run_mission(cfg, seed).summary()


@pytest.fixture(scope="module")
def plain():
    return _mission()


def test_faults_off_is_byte_identical(tmp_path):
    base = RunConfig(scenario="indoor", mission=MissionParams(until="map"))
    off = RunConfig(scenario="indoor", mission=MissionParams(until="map"), faults=FaultParams())
    _, sa = run_mission_to_dir(base, 1, tmp_path / "a", report=False)
    _, sb = run_mission_to_dir(off, 1, tmp_path / "b", report=False)
    assert "faults" not in sa and "faults" not in sb  # an empty [faults] asks for nothing
    for f in ("summary.json", "radio.pcap", "rssi.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_the_table_is_validated(tmp_path):
    cases = (("die_fraction = 1.5", "faults.die_fraction"), ("reboot_fraction = -0.1", "faults.reboot_fraction"),
             ("robot_reset_at_s = -1", "faults.robot_reset_at_s"), ("window_s = [50.0, 10.0]", "faults.window_s"),
             ("die_fraction = 0.6\nreboot_fraction = 0.6", "faults.reboot_fraction"),
             ("dye_fraction = 0.2", "dye_fraction"))
    for bad, field in cases:
        p = tmp_path / "run.toml"
        p.write_text(f'scenario = "indoor"\n[faults]\n{bad}\n')
        with pytest.raises(ConfigError, match=field):
            load_run_config(p)
    p.write_text('scenario = "indoor"\n[faults]\ndie_fraction = 0.2\nrobot_reset_at_s = 30\n')
    cfg = load_run_config(p)
    assert cfg.faults == FaultParams(die_fraction=0.2, robot_reset_at_s=30.0)


def test_dead_motes_are_forgotten_and_the_mission_goes_on(plain):
    s = _mission(FaultParams(die_fraction=0.4))
    f = s["faults"]
    assert s["complete"] and len(f["died"]) == 2  # 0.4 of 5 motes
    assert {d["name"] for d in f["died"]} == {"plush", "mug"}  # chosen by the seed
    for d in f["died"]:
        assert d["at_s"] is not None and 5.0 <= d["at_s"] <= 100.0
        assert d["forgotten_why"] == "silent" and d["forgotten_at_s"] > d["at_s"]  # the soft state forgot it
        assert d["last_sample_s"] is None or d["last_sample_s"] < d["at_s"]  # nothing heard from it after
        # never again in a harvest after it was forgotten
        for h in s["harvest"]:
            if h["start_s"] > d["forgotten_at_s"]:
                assert d["id"] not in h["members"]
    assert f["cost"]["objects"] == 5 and f["cost"]["objects_mapped"] == 5 - len(f["cost"]["died_not_mapped"])
    assert s["samples"] < plain["samples"]
    live = {o["id"] for o in s["objects"]} - {d["id"] for d in f["died"]}
    assert all(any(i in h["members"] for h in s["harvest"][-2:]) for i in live)


def test_a_mote_that_dies_before_it_is_heard_is_not_mapped_and_the_summary_says_so():
    s = _mission(FaultParams(die_fraction=0.2, window_s=(0.0, 0.0)))
    (d,) = s["faults"]["died"]
    assert d["at_s"] == 0.0 and d["mapped"] is False and s["faults"]["cost"]["died_not_mapped"] == [d["name"]]
    assert s["faults"]["cost"]["objects_mapped"] == 4 and s["complete"]


def test_rebooted_motes_are_resynchronised_and_harvested_at_a_later_station():
    s = _mission(FaultParams(reboot_fraction=0.4))
    f = s["faults"]
    assert s["complete"] and len(f["rebooted"]) == 2 and not f["died"]
    for r in f["rebooted"]:
        assert r["restarted_at_s"] > r["at_s"]
        assert r["resynchronised_at_s"] is not None and r["resynchronised_at_s"] >= r["restarted_at_s"]
        assert r["harvested_after"] and r["mapped"]
        later = [h for h in s["harvest"] if h["start_s"] > r["resynchronised_at_s"]]
        assert later and any(r["id"] in h["members"] and h["reports_received"] for h in later)
    assert f["cost"]["rebooted_not_resynchronised"] == [] and f["cost"]["objects_mapped"] == 5


@pytest.mark.parametrize("at_s, how", [(40.0, "harvests_skipped"), (16.2, "harvests_cut")])
def test_a_robot_reset_loses_the_table_and_the_robot_rediscovers_every_object(at_s, how):
    s = _mission(FaultParams(robot_reset_at_s=at_s))
    r = s["faults"]["robot_reset"]
    assert s["complete"] and r["at_s"] == at_s and r["table_lost"] == 5
    assert r[how] == 1 and r["rediscovered"] == 5 and r["rediscovered_by_s"] > at_s
    assert sum(d["why"] == "reset" for d in s["discovery"]["deleted"]) == 5
    after = [h for h in s["harvest"] if h["start_s"] > r["rediscovered_by_s"]]
    assert after and all(len(h["members"]) == 5 and h["reports_received"] == h["reports_expected"] for h in after)
    assert s["faults"]["cost"]["objects_mapped"] == 5


def test_the_radio_only_simulation_refuses_what_only_the_mission_models():
    from wsrn.errors import ConfigError
    from wsrn.mission import simulate_radio

    cfg = RunConfig(scenario="indoor", faults=FaultParams(die_fraction=0.2))
    with pytest.raises(ConfigError, match=r"\[faults\].*mission"):
        simulate_radio(cfg.resolve_scenario(), cfg, 1, until_s=1.0)
    off = RunConfig(scenario="indoor", faults=FaultParams())  # the table without a fault: runs
    assert simulate_radio(off.resolve_scenario(), off, 1, until_s=1.0).sim_time_s == pytest.approx(1.0)
