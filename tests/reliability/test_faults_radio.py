"""Crystal drift, flat batteries and Wi-Fi interference in whole missions (``[faults]``).

docs/RELIABILITY.md, "Faults". With drift and a guard sized from it every object is harvested
at every station; with a guard too small, motes wake after the first RSSI_GET, miss their slot
and recover (an overheard report, or the soft state's rediscovery), and summary.json counts it.
Motes whose battery runs flat stop, and nothing is heard from them after. Under Wi-Fi bursts on
some channels, the harvest's channel avoidance stops using them and gets more samples.
"""

from __future__ import annotations

import pytest

from wsrn.errors import ConfigError
from wsrn.mission import MissionParams, RunConfig, load_run_config, run_mission
from wsrn.mission._config import FaultParams
from wsrn.protocol._params import HarvestParams, ProtocolParams
from wsrn.radio._interference import wifi_overlap

#: The 802.15.4 channels under Wi-Fi 1, 6 and 11.
WIFI_1_6_11 = wifi_overlap(1) + wifi_overlap(6) + wifi_overlap(11)


def _mission(faults=None, seed=1, avoid=None):
    cfg = RunConfig(scenario="indoor", mission=MissionParams(until="map"), faults=faults,
                    protocol=ProtocolParams(harvest=HarvestParams(avoid_loss_above=avoid)))
    return run_mission(cfg, seed).summary()


@pytest.fixture(scope="module")
def plain():
    return _mission()


def test_with_drift_and_a_sized_guard_every_object_is_harvested_at_every_station(plain):
    s = _mission(FaultParams(drift_ppm=1000.0))
    d = s["faults"]["drift"]
    assert all(abs(v) <= 1000.0 for v in d["mote_drift_ppm"].values())
    assert max(abs(v) for v in d["mote_drift_ppm"].values()) > 500.0  # the draw is a real test
    assert d["guard_s"]["min"] > 0.005 and d["guard_s"]["max"] > 0.02  # sized: 2 * drift * time since SYNC
    assert d["slots_missed"] == 0 and d["late"] == []
    assert 0 < d["slot_drift_max_s"] < d["slot_spare_min_s"]  # in-round drift: within the slot's spare time
    assert s["complete"] and s["samples"] == plain["samples"]
    for h in s["harvest"]:
        assert len(h["members"]) == 5 and h["reports_received"] == h["reports_expected"] == 20
    assert s["faults"]["cost"]["objects_mapped"] == 5


def test_with_a_guard_too_small_slots_are_missed_recovered_and_counted(plain):
    s = _mission(FaultParams(drift_ppm=1000.0, size_guard=False))
    d = s["faults"]["drift"]
    assert d["guard_s"] == 0.005  # the configured guard, whatever the drift
    assert d["slots_missed"] == len(d["late"]) > 0
    for r in d["late"]:  # woke after the first RSSI_GET had begun: its drift made it late
        assert r["activated_s"] > r["first_get_s"] and r["late_by_s"] > 0
        assert d["mote_drift_ppm"][r["name"]] > 0  # a slow crystal: its rendezvous comes late
    # every late mote recovered: in the same harvest (an overheard report) or through the soft state
    assert d["not_recovered"] == 0
    assert d["recovered_in_same_harvest"] > 0 and d["recovered_by_rediscovery"] > 0
    assert d["recovered_in_same_harvest"] + d["recovered_by_rediscovery"] == d["slots_missed"]
    assert d["resyncs_on_report"] > 0
    cost = s["faults"]["cost"]
    assert cost["drift_slots_missed"] == d["slots_missed"] and cost["drift_not_recovered"] == 0
    assert s["losses"]["reports_received"] < s["losses"]["reports_expected"]
    assert s["samples"] < plain["samples"]
    assert s["complete"] and s["faults"]["cost"]["objects_mapped"] == 5
    for r in d["late"]:
        if r["recovered"] == "rediscovered":
            assert r["resynchronised_at_s"] > r["first_get_s"]


def test_drift_and_a_robot_reset_together_still_rediscover_and_harvest_everything():
    s = _mission(FaultParams(drift_ppm=1000.0, robot_reset_at_s=16.2))
    r = s["faults"]["robot_reset"]
    assert s["complete"] and r["rediscovered"] == 5 and s["faults"]["drift"]["slots_missed"] == 0
    after = [h for h in s["harvest"] if h["start_s"] > r["rediscovered_by_s"]]
    assert after and all(h["reports_received"] == h["reports_expected"] == 20 for h in after)


def test_drift_leaves_the_other_faults_draws_alone():
    a = _mission(FaultParams(die_fraction=0.4))["faults"]["died"]
    b = _mission(FaultParams(die_fraction=0.4, drift_ppm=40.0))["faults"]["died"]
    assert [(r["name"], r["planned_s"]) for r in a] == [(r["name"], r["planned_s"]) for r in b]


def test_flat_batteries_stop_the_motes_and_the_summary_says_so(plain):
    s = _mission(FaultParams(battery_mAh=0.05, battery_spread=0.5))
    b = s["faults"]["battery"]
    assert b["flat"] == 5 and len(b["motes"]) == 5
    caps = [r["capacity_mah"] for r in b["motes"]]
    assert all(0.025 <= c <= 0.075 for c in caps) and len(set(caps)) == 5
    for r in b["motes"]:
        assert r["flat_at_s"] is not None
        assert r["capacity_mah"] - 1e-6 <= r["charge_at_flat_mah"] <= r["capacity_mah"] + 1e-4  # to 1 uAh (+ a frame)
        assert r["last_sample_s"] is None or r["last_sample_s"] < r["flat_at_s"]  # silent once flat
    # the motes do about the same work: the bigger the battery, the later it runs flat
    by_cap = sorted(b["motes"], key=lambda r: r["capacity_mah"])
    assert by_cap[0]["flat_at_s"] < by_cap[-1]["flat_at_s"]
    assert s["samples"] < plain["samples"] and s["complete"]
    assert b["flat_not_mapped"] == sorted(r["name"] for r in b["motes"] if not r["mapped"])
    assert s["faults"]["cost"]["flat"] == 5 and s["faults"]["cost"]["flat_not_mapped"] == b["flat_not_mapped"]
    # a battery big enough for the mission changes nothing but the summary
    big = _mission(FaultParams(battery_mAh=2500.0))
    assert big["faults"]["battery"]["flat"] == 0 and big["samples"] == plain["samples"]


def test_wifi_bursts_corrupt_frames_on_their_channels_only():
    s = _mission(FaultParams(wifi_channels=WIFI_1_6_11, wifi_duty=0.6))
    w = s["faults"]["wifi"]
    assert all(abs(v - 0.6) < 0.05 for v in w["busy_share"].values())
    assert sum(w["frames_lost"].values()) == s["faults"]["cost"]["wifi_frames_lost"] > 0
    assert all(w["frames_lost"][str(c)] <= w["frames_hit"][str(c)] for c in WIFI_1_6_11)
    got = {int(c): n for c, n in w["reports_received_by_channel"].items()}
    # the discovery channel 26 is clean: every report of its rounds arrives; the jammed ones lose many
    assert got[26] == 50 and all(got[c] < 40 for c in (11, 16, 21))
    assert "channel_avoidance" not in s  # off unless asked


def test_the_harvest_stops_using_jammed_channels_and_gets_more_samples():
    faults = FaultParams(wifi_channels=WIFI_1_6_11, wifi_duty=0.6)
    without = _mission(faults)
    s = _mission(faults, avoid=0.3)
    a = s["channel_avoidance"]
    avoided = {r["channel"] for r in a["avoided"]}
    assert avoided == {11, 16, 21}  # the station's three channels under Wi-Fi; 26 never
    for c in avoided:
        assert a["loss_by_channel"][str(c)] > 0.3 and a["reports_expected_by_channel"][str(c)] >= 10
    last = max(r["at_s"] for r in a["avoided"])
    after = [h for h in s["harvest"] if h["start_s"] > last]
    assert after and all(not set(h["channels"]) & set(WIFI_1_6_11) for h in after)
    assert all(len(set(h["channels"])) == 4 for h in s["harvest"])  # k channels kept
    assert s["samples"] > without["samples"] + 150
    assert s["faults"]["wifi"]["samples_on_wifi_channels"] < without["faults"]["wifi"]["samples_on_wifi_channels"]
    assert s["complete"] and s["faults"]["cost"]["objects_mapped"] == 5


def test_the_new_fields_are_validated_naming_the_users_field(tmp_path):
    cases = (("drift_ppm = -1", "faults.drift_ppm"), ("drift_ppm = 2000", "faults.drift_ppm"),
             ("battery_mAh = 0", "faults.battery_mAh"), ("battery_spread = 1.0", "faults.battery_spread"),
             ("wifi_channels = [11, 27]", "faults.wifi_channels: 27 is not"),
             ("wifi_channels = [11, 11]", "faults.wifi_channels"),
             ("wifi_channels = [11]\nwifi_duty = 1.0", "faults.wifi_duty"),
             ("wifi_burst_s = 0", "faults.wifi_burst_s"), ("wifi_power_dbm = 10", "faults.wifi_power_dbm"),
             ("size_guard = 1", "faults.size_guard"))
    p = tmp_path / "run.toml"
    for bad, field in cases:
        p.write_text(f'scenario = "indoor"\n[faults]\n{bad}\n')
        with pytest.raises(ConfigError, match=field):
            load_run_config(p)
    for bad in ("avoid_loss_above = 1.0", "avoid_loss_above = 0", "avoid_min_reports = 0"):
        p.write_text(f'scenario = "indoor"\n[protocol.harvest]\n{bad}\n')
        with pytest.raises(ConfigError, match="protocol.harvest." + bad.split()[0]):
            load_run_config(p)
    p.write_text('scenario = "indoor"\n[faults]\ndrift_ppm = 100\nbattery_mAh = 0.2\nwifi_channels = [11, 16]\n'
                 '[protocol.harvest]\navoid_loss_above = 0.3\n')
    cfg = load_run_config(p)
    assert cfg.faults == FaultParams(drift_ppm=100.0, battery_mAh=0.2, wifi_channels=(11, 16))
    assert cfg.protocol.harvest.avoid_loss_above == 0.3


def test_wsrn_run_reads_the_faults_table(tmp_path):
    """``[faults]`` through the command line (it was refused as an unknown table)."""
    import json

    from wsrn.cli import main

    cfg = tmp_path / "run.toml"
    cfg.write_text('scenario = "indoor"\n[mission]\nuntil = "map"\n[faults]\ndrift_ppm = 1000.0\nsize_guard = false\n'
                   'battery_mAh = 0.1\nwifi_channels = [11, 16]\n[protocol.harvest]\navoid_loss_above = 0.3\n')
    assert main(["run", "--config", str(cfg), "--out", str(tmp_path / "r"), "--seed", "1", "--quiet"]) == 0
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert {"drift", "battery", "wifi"} <= set(s["faults"]) and "channel_avoidance" in s
    b = s["faults"]["battery"]
    assert b["flat"] == sum(r["flat_at_s"] is not None for r in b["motes"]) > 0 and s["complete"]
