"""Link-layer security and attacks in whole runs (``[security]``, ``[attack]``; docs/RELIABILITY.md).

With security off nothing changes, byte for byte; with it on every frame of radio.pcap is a
secured MPDU, the hostile frames are all rejected (``accepted`` 0) and the mission completes;
with it off the same attacks take effect.
"""

from __future__ import annotations

import json

import pytest

from wsrn.errors import ConfigError
from wsrn.mission import MissionParams, RunConfig, load_run_config, run_mission_to_dir
from wsrn.mission._config import AttackParams, SecurityParams
from wsrn.protocol import decode_on_air
from wsrn.radio import mpdus
from wsrn.radio._security import parse_secured, unsecure_mpdu

KEY_HEX = "000102030405060708090a0b0c0d0e0f"
ATTACK = AttackParams(spoof_hello=3, replay=3)


def _run(tmp, name, **kw):
    cfg = RunConfig(scenario="indoor", mission=MissionParams(until="map"), **kw)
    _, summary = run_mission_to_dir(cfg, 1, tmp / name, report=False)
    return tmp / name, summary


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("attacks")
    return {
        "plain": _run(tmp, "plain"),
        "disabled": _run(tmp, "disabled", security=SecurityParams(KEY_HEX, enabled=False)),
        "secured": _run(tmp, "secured", security=SecurityParams(KEY_HEX)),
        "attacked": _run(tmp, "attacked", attack=ATTACK),
        "secured-attacked": _run(tmp, "secured-attacked", security=SecurityParams(KEY_HEX), attack=ATTACK),
    }


def test_security_off_is_byte_identical(runs):
    (a, sa), (b, sb) = runs["plain"], runs["disabled"]
    assert "security" not in sa and "security" not in sb
    for f in ("summary.json", "radio.pcap", "rssi.csv"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_security_on_secures_every_frame_and_the_run_is_the_same_mission(runs):
    out, s = runs["secured"]
    plain = runs["plain"][1]
    assert s["complete"] and s["security"]["enabled"] and s["security"]["level_name"] == "ENC-MIC-32"
    assert s["security"]["frames_rejected_by_reason"] == {}  # nothing honest refused
    assert s["samples"] == plain["samples"] and s["losses"]["reports_received"] == plain["losses"]["reports_received"]
    key = bytes.fromhex(KEY_HEX)
    robot_mac = 0x00124B0000000000
    frames = list(mpdus(out / "radio.pcap"))
    assert len(frames) == s["losses"]["frames_on_air"] == s["security"]["frames_secured"]
    for _, mpdu, _tap in frames:
        lay, aux = parse_secured(mpdu)
        src = lay.src if lay.src_mode == 3 else robot_mac
        decode_on_air(unsecure_mpdu(mpdu, key, src))  # a wsrn frame once unsecured with the key
    # the cost: the same frames, 10 bytes longer each
    assert sum(len(m) for _, m, _ in frames) == sum(len(m) for _, m, _ in mpdus(runs["plain"][0] / "radio.pcap")) \
        + 10 * len(frames) + 6 * s["losses"]["reports_received"]


def test_attacks_take_effect_without_security(runs):
    s = runs["attacked"][1]["security"]
    assert s["enabled"] is False
    assert s["injected"] == 6 and s["accepted"] == 6
    assert s["effects"]["spoofed_objects_in_table"] == 3 and s["effects"]["replayed_hellos_taken"] == 3
    deleted = {d["id"] for d in runs["attacked"][1]["discovery"]["deleted"]}
    assert {f"02005ead0000000{k}" for k in (1, 2, 3)} <= deleted  # SYNCed, harvested, never reported


def test_attacks_are_rejected_with_security_and_the_mission_completes(runs):
    summary = runs["secured-attacked"][1]
    s = summary["security"]
    assert (s["injected"], s["accepted"], s["rejected"]) == (6, 0, 6)
    assert s["by_attack"]["spoof_hello"]["rejected_by_reason"] == {"mic": 3}
    assert s["by_attack"]["replay"]["rejected_by_reason"] == {"replay": 3}
    assert s["effects"] == {"spoofed_objects_in_table": 0, "forged_clouds_taken": 0, "replayed_hellos_taken": 0}
    assert summary["complete"] and summary["discovery"]["deleted"] == []
    assert summary["samples"] == runs["plain"][1]["samples"]
    assert all(o["map_error_m"] is not None for o in summary["objects"])


def test_the_security_and_attack_tables_are_checked_naming_the_field(tmp_path):
    bad = {
        'key_hex = "00"': "security.key_hex: must be 32 hexadecimal digits",
        'key_hex = "000102030405060708090a0b0c0d0e0f"\nmic_bytes = 6': "security.mic_bytes: must be 4, 8 or 16",
        'key_hex = "000102030405060708090a0b0c0d0e0f"\nkey_index = 0': "security.key_index: must be in 1..255",
        "mic_bytes = 8": "security.key_hex: missing required field",
    }
    for body, msg in bad.items():
        p = tmp_path / "run.toml"
        p.write_text(f"[security]\n{body}\n")
        with pytest.raises(ConfigError, match=msg.replace(".", r"\.")):
            load_run_config(p)
    p.write_text("[attack]\nreplay = -1\n")
    with pytest.raises(ConfigError, match=r"attack\.replay: must be in 0\.\.10000"):
        load_run_config(p)
    p.write_text('[security]\nkey_hex = "000102030405060708090a0b0c0d0e0f"\nmic_bytes = 16\nencrypt = false\n'
                 "[attack]\nspoof_hello = 2\n")
    cfg = load_run_config(p)
    assert cfg.security.level == 3 and cfg.attack.spoof_hello == 2
    assert json.loads(json.dumps(cfg.security.key_hex)) == KEY_HEX
