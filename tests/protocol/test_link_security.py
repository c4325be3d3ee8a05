"""wsrn's protocol over a secured link (IEEE 802.15.4 AES-CCM*), and the attacks against it.

Every frame on air secured and within 127 bytes, the descriptor transfer bit exact with the
smaller fragments, the harvest complete; a forged cloud, a spoofed HELLO and a replayed HELLO
taken without security and rejected with it.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import simpy

from wsrn.mission import RunConfig
from wsrn.mission._config import AttackParams, SecurityParams
from wsrn.mission._security import SPOOF_MAC_BASE, install_link_security
from wsrn.protocol import decode_on_air
from wsrn.protocol._mote import SmartObjectMote
from wsrn.protocol._params import DiscoveryParams, HarvestParams, ProtocolParams
from wsrn.protocol._robot import RobotNode
from wsrn.protocol._transfer import MAX_FRAGMENT_BYTES, DescriptorData, DescriptorHeader, secured_fragment_bytes
from wsrn.radio import MAX_MPDU_BYTES, encode_frame
from wsrn.radio._channel import ChannelModel
from wsrn.radio._medium import Medium
from wsrn.radio._security import LinkSecurity, parse_secured, unsecure_mpdu
from wsrn.world import Environment, RadioParams, Robot, Scenario, SmartObject

KEY_HEX = "c0c1c2c3c4c5c6c7c8c9cacbcccdcecf"
MAC = 0x00124B0001020304
CLOUD_BYTES = 3000


class Recorder:
    def __init__(self):
        self.frames: list[tuple[float, bytes]] = []

    def write(self, ts, mpdu, **_):
        self.frames.append((ts, mpdu))


def world(security: SecurityParams | None, attack: AttackParams | None = None, *, n=1, active=True, seed=3,
          protocol: ProtocolParams | None = None):
    """``n`` motes around a robot (the first 1.5 m away, holding a random cloud), secured as asked."""
    objs = tuple(SmartObject(mac=MAC + i, name=f"obj{i}", position=(5 + 1.5 * math.cos(i), 5 + 1.5 * math.sin(i), 0.8),
                             clock_offset_s=0.3 + 0.1 * i) for i in range(n))
    sc = Scenario(name="sec", environment=Environment("room", (10.0, 10.0, 3.0)), objects=objs,
                  robot=Robot(start=(5.0, 5.0, 0.0), stations=((5.0, 5.0),)),
                  radio=RadioParams(shadowing_sigma_db=2.0, temporal_sigma_db=0.5))
    env = simpy.Environment()
    ss = np.random.SeedSequence(seed)
    s_med, s_cloud, s_motes, s_robot = ss.spawn(4)
    rec = Recorder()
    medium = Medium(env, ChannelModel(sc, seed=seed), np.random.default_rng(s_med), temporal_sigma_db=0.5, pcap=rec)
    params = protocol or ProtocolParams()
    cloud = np.random.default_rng(s_cloud).bytes(CLOUD_BYTES)
    motes = [SmartObjectMote(env, medium, o, params, np.random.default_rng(s), cloud=cloud if i == 0 else None)
             for i, (o, s) in enumerate(zip(objs, s_motes.spawn(n)))]
    robot = RobotNode(env, medium, np.array([5.0, 5.0, 0.3]), params, np.random.default_rng(s_robot))
    if active:
        motes[0].tmp_addr = 1
        motes[0]._activate()
    cfg = RunConfig(scenario="sec", protocol=params, security=security, attack=attack)
    w = SimpleNamespace(env=env, medium=medium, motes=motes, robot=robot)
    guard = install_link_security(w, sc, cfg, ss)
    return SimpleNamespace(env=env, rec=rec, motes=motes, robot=robot, cloud=cloud, guard=guard, scenario=sc)


def fetch(w, within_s=20.0):
    out = {}

    def run():
        out["res"] = yield from w.robot.fetch_cloud(MAC, deadline_s=w.env.now + within_s)

    w.env.process(run())
    w.env.run(until=within_s + 1.0)
    return out["res"]


@pytest.mark.parametrize("mic, encrypt", [(4, True), (8, True), (16, True), (8, False)])
def test_a_secured_transfer_is_bit_exact_with_smaller_fragments(mic, encrypt):
    w = world(SecurityParams(KEY_HEX, mic_bytes=mic, encrypt=encrypt))
    res = fetch(w)
    assert res.ok and res.data == w.cloud
    size = MAX_FRAGMENT_BYTES - 6 - mic  # the aux header (control, counter, key index) and the MIC
    assert secured_fragment_bytes(105, 6 + mic) == size
    assert res.fragments == math.ceil(CLOUD_BYTES / size)
    key = bytes.fromhex(KEY_HEX)
    for _, mpdu in w.rec.frames:
        assert len(mpdu) <= MAX_MPDU_BYTES
        _, aux = parse_secured(mpdu)  # every frame on air is secured
        assert aux.mic_bytes == mic and aux.key_index == 1
    assert (w.cloud[100:120] in b"".join(b for _, b in w.rec.frames)) is (not encrypt)
    # the data frames come from the MAC: the robot checks them with the mote's nonce
    data = [unsecure_mpdu(b, key, MAC) for _, b in w.rec.frames if len(b) > 60]
    assert all(isinstance(decode_on_air(b)[1], DescriptorHeader | DescriptorData) for b in data)
    assert max(len(b) for _, b in w.rec.frames) == MAX_MPDU_BYTES  # full frames, as without security


def test_counters_increase_per_sender_and_nothing_honest_is_rejected():
    w = world(SecurityParams(KEY_HEX))
    fetch(w)
    key = bytes.fromhex(KEY_HEX)
    by_src: dict[int, list[int]] = {}
    for _, mpdu in w.rec.frames:
        lay, aux = parse_secured(mpdu)
        by_src.setdefault(lay.src, []).append(aux.frame_counter)
        assert unsecure_mpdu(mpdu, key, lay.src if lay.src_mode == 3 else w.scenario.robot.mac)
    for counters in by_src.values():
        assert counters == list(range(len(counters)))  # 0, 1, 2, ...: one per frame sent
    assert all(not n.rejected() for n in w.guard.nodes if isinstance(n, LinkSecurity))


def test_a_secured_harvest_reports_from_the_mac_with_longer_slots():
    proto = ProtocolParams(discovery=DiscoveryParams(tc_s=1.0, duty_cycle=0.02), harvest=HarvestParams(
        n_channels=2, slot_s="airtime"))
    plain, secured = world(None, n=4, active=False, protocol=proto), world(SecurityParams(KEY_HEX), n=4, active=False,
                                                                           protocol=proto)
    for w in (plain, secured):
        w.robot.rendezvous.plan(3.0)
        w.env.process(w.robot.harvest(0))
        w.env.run(until=8.0)
    assert len(secured.robot.table) == len(plain.robot.table) == 4
    rec_p, rec_s = plain.robot.harvests[0], secured.robot.harvests[0]
    assert rec_s.reports_received == rec_p.reports_received == rec_s.reports_expected
    # the last report: + 6 bytes of extended source, + 10 of ENC-MIC-32
    assert rec_s.slot_s == pytest.approx(rec_p.slot_s + 16 * 32e-6)
    # capacity of one round with security: 93 reporters (the last report's 94 entries from a MAC
    # and the ENC-MIC-32 overhead make 127 bytes), against 107 in the clear
    from wsrn.errors import RadioError
    from wsrn.protocol._messages import RssiGet, RssiReport, get_frame, report_frame

    sec = secured.robot.radio.security
    last = RssiReport(tmp_addr=93, round=1, next_channel=11, rssi_dbm=(None,) * 94)
    assert len(sec.outgoing(encode_frame(report_frame(1, last, MAC)))) == 127
    assert len(sec.outgoing(encode_frame(get_frame(1, RssiGet(1, 11, 1, tuple(range(1, 94))))))) == 123
    with pytest.raises(RadioError, match="128 bytes"):
        sec.outgoing(encode_frame(report_frame(1, RssiReport(94, 1, 11, (None,) * 95), MAC)))


# -- attacks at the protocol level ------------------------------------------------------------------


def test_a_forged_cloud_is_taken_without_security_and_rejected_with_it():
    off = world(None, AttackParams(forged_cloud=1), active=False)
    res = fetch(off)
    assert res.ok and res.data in off.guard.book.forged_clouds and res.data != off.cloud
    assert off.guard.book.forged_taken == 1
    s = off.guard.summary(off.robot)
    assert s["accepted"] == s["injected"] > 0 and s["effects"]["forged_clouds_taken"] == 1

    on = world(SecurityParams(KEY_HEX), AttackParams(forged_cloud=1), active=False)
    res = fetch(on)
    assert res.ok and res.data == on.cloud  # the object's own cloud, in its next ON phase
    s = on.guard.summary(on.robot)
    assert s["injected"] == s["rejected"] > 0 and s["accepted"] == 0
    assert s["rejected_by_reason"] == {"mic": s["injected"]} and s["effects"]["forged_clouds_taken"] == 0


def test_spoofed_and_replayed_hellos_are_taken_without_security_and_rejected_with_it():
    attack = AttackParams(spoof_hello=2, replay=2, start_s=0.5, interval_s=1.0)
    off = world(None, attack, n=3, active=False)
    off.env.run(until=8.0)
    s = off.guard.summary(off.robot)
    assert s["by_attack"]["spoof_hello"]["accepted"] == 2 and s["by_attack"]["replay"]["accepted"] == 2
    assert {SPOOF_MAC_BASE + 1, SPOOF_MAC_BASE + 2} <= set(off.robot.table)  # invented objects in its table
    assert s["effects"] == {"spoofed_objects_in_table": 2, "forged_clouds_taken": 0, "replayed_hellos_taken": 2}

    on = world(SecurityParams(KEY_HEX), attack, n=3, active=False)
    on.env.run(until=8.0)
    s = on.guard.summary(on.robot)
    assert (s["injected"], s["accepted"], s["rejected"]) == (4, 0, 4)
    assert s["by_attack"]["spoof_hello"]["rejected_by_reason"] == {"mic": 2}
    assert s["by_attack"]["replay"]["rejected_by_reason"] == {"replay": 2}
    assert not set(on.robot.table) & {SPOOF_MAC_BASE + 1, SPOOF_MAC_BASE + 2}
    assert set(on.robot.table) == {MAC, MAC + 1, MAC + 2}  # the real objects are all there


def test_docs_secured_example():
    """The secured HELLO of docs/protocol.md §8 is what the code produces."""
    from pathlib import Path

    from wsrn.protocol._messages import Hello, hello_frame
    from wsrn.radio._security import SecurityLevel

    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text("utf-8")
    clear = encode_frame(hello_frame(0x01, MAC, Hello("box", "carton", (300, 200, 150), info=b"\x01", seq=7)))
    node = LinkSecurity(bytes(range(16)), MAC, SecurityLevel.ENC_MIC_32, frame_counter=5)
    dump = node.outgoing(clear).hex(" ")
    assert f"\n{dump}\n" in doc, dump
