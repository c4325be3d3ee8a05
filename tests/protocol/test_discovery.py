"""Every discovery rule of SPEC §2 (Quiet/Active, HELLO/SYNC, Temporary Address, RV, soft state)."""

from __future__ import annotations

import numpy as np
import pytest
import simpy

from wsrn.mission import simulate_radio
from wsrn.protocol import Hello, Sync
from wsrn.protocol._mote import MoteState
from wsrn.protocol._params import DiscoveryParams, ProtocolParams
from wsrn.protocol._robot import RendezvousTime, RobotNode, TemporaryAddresses
from wsrn.radio import airtime_s
from wsrn.radio._channel import ChannelModel
from wsrn.radio._medium import Medium

from ._world import config, message_of, ring_scenario


class Recorder:
    """Stands in for the pcap writer: keeps every frame on air with its start time."""

    def __init__(self):
        self.frames: list[tuple[float, bytes]] = []

    def write(self, ts, mpdu):
        self.frames.append((ts, mpdu))

    def messages(self, kind):
        out = []
        for t, b in self.frames:
            m = message_of(b)
            if isinstance(m, kind):
                out.append((t, b, m))
        return out


def deaf_robot(sender, receiver, mpdu, t):
    return receiver == "robot"


def test_quiet_on_off_cycle_period_phase_and_duty_cycle():
    sc = ring_scenario(1, offsets=[0.3], drift=False)
    rec = Recorder()
    run = simulate_radio(sc, config(tc_s=1.0, duty=0.02), 5, pcap=rec, fault=deaf_robot, until_s=6.0)
    hellos = [t for t, _, _ in rec.messages(Hello)]
    assert len(hellos) == 6
    # First ON phase at the clock offset; CSMA adds at most 7 backoff periods + CCA.
    jitter = 7 * 320e-6 + 128e-6 + 192e-6 + 1e-9
    assert 0.3 <= hellos[0] <= 0.3 + jitter
    for k, t in enumerate(hellos):
        assert 0.3 + k <= t <= 0.3 + k + jitter
    mote = run.motes[0]
    assert mote.state is MoteState.QUIET and mote.tmp_addr is None
    # Idle channel: ON phase = HELLO + Tlisten = d * Tc (plus the CSMA delay).
    assert mote.quiet_duty_cycle() == pytest.approx(0.02, rel=0.15)


def test_clock_drift_stretches_the_cycle():
    sc = ring_scenario(1, offsets=[0.0], drift=False)
    from dataclasses import replace

    fast = replace(sc, objects=(replace(sc.objects[0], clock_drift_ppm=1000.0),))
    rec = Recorder()
    simulate_radio(fast, config(), 5, pcap=rec, fault=deaf_robot, until_s=10.5)
    hellos = np.array([t for t, _, _ in rec.messages(Hello)])
    # 10 cycles of 1.001 s: the tenth HELLO lands ~10 ms later than with a perfect crystal.
    assert hellos[10] - hellos[0] == pytest.approx(10.01, abs=0.003)


def test_traffic_during_on_phase_extends_it():
    alone = ring_scenario(1, offsets=[0.2], drift=False)
    crowd = ring_scenario(2, offsets=[0.2, 0.203], drift=False)
    a = simulate_radio(alone, config(), 9, fault=deaf_robot, until_s=20.0).motes[0]
    b = simulate_radio(crowd, config(), 9, fault=deaf_robot, until_s=20.0).motes[0]
    # The other mote's HELLO 3 ms later restarts Tlisten: the ON phase lasts ~3 ms longer.
    assert b.quiet_duty_cycle() > a.quiet_duty_cycle() + 0.002


def test_csma_defers_simultaneous_hellos():
    sc = ring_scenario(2, offsets=[0.5, 0.5], drift=False)
    rec = Recorder()
    simulate_radio(sc, config(), 11, pcap=rec, fault=deaf_robot, until_s=40.0)
    hellos = rec.messages(Hello)
    by_cycle: dict[int, list[tuple[float, float]]] = {}
    for t, b, _ in hellos:
        by_cycle.setdefault(int(t), []).append((t, t + airtime_s(len(b))))
    clean = 0
    for pair in by_cycle.values():
        assert len(pair) == 2  # nobody gives up: the second finds the channel busy and backs off
        (s1, e1), (s2, e2) = sorted(pair)
        clean += s2 >= e1
    # Both start the same instant: only equal random backoffs collide (1 in 8 on the first try).
    assert clean / len(by_cycle) >= 0.7


def test_sync_sets_temporary_address_and_everyone_activates_at_the_rendezvous():
    sc = ring_scenario(8)
    rec = Recorder()
    run = simulate_radio(sc, config(tc_s=1.0), 2, pcap=rec, trace=True)
    rv_target = run.harvests[0].rendezvous_s
    syncs = rec.messages(Sync)
    assert len(syncs) >= 8
    # RV is recomputed for each SYNC: RV + end of the frame = the same instant T*.
    for t, b, m in syncs[:8]:
        assert t + airtime_s(len(b)) + m.rendezvous_us * 1e-6 == pytest.approx(rv_target, abs=2e-6)
    addrs = sorted(m.tmp_addr for m in run.motes)
    assert addrs == list(range(1, 9))  # the lowest free addresses
    acts = np.array([mt.activated_at[0] for mt in run.motes])
    # Activation instants coincide up to the motes' drift over the RV (40 ppm of ~1 s).
    assert np.ptp(acts) < 1e-4
    assert abs(acts.mean() - rv_target) < 1e-4
    # After the SYNC a mote stops cycling: no more HELLOs from it before it becomes Active.
    for mt in run.motes:
        later = [t for t, b, _ in rec.messages(Hello)
                 if mt.synced_at[0] < t < mt.activated_at[0] and _src_hex(b) == mt.obj.id]
        assert later == []


def _src_hex(mpdu: bytes) -> str:
    from wsrn.radio import decode_frame

    f = decode_frame(mpdu)
    return f"{f.src:016x}" if f.src is not None else ""


def test_lost_sync_leaves_the_object_quiet_and_cycling():
    sc = ring_scenario(3, stations=((5.0, 5.0), (5.5, 5.0)))
    victim = sc.objects[0].id
    lost = {"n": 0}

    def lose_first_two_syncs(sender, receiver, mpdu, t):
        if receiver == victim and isinstance(message_of(mpdu), Sync) and lost["n"] < 2:
            lost["n"] += 1
            return True
        return False

    rec = Recorder()
    run = simulate_radio(sc, config(), 4, pcap=rec, fault=lose_first_two_syncs, trace=True)
    assert lost["n"] == 2
    mote = run.motes[0]
    hellos = [t for t, b, _ in rec.messages(Hello) if _src_hex(b) == victim]
    # It kept sending HELLOs once per cycle after its first SYNC was lost ...
    assert len([t for t in hellos if t < mote.synced_at[0]]) >= 3
    # ... and was synchronised by a later SYNC, for a later rendezvous.
    assert mote.synced_at and mote.synced_at[0] > run.motes[1].synced_at[0]
    # No ACKs: the robot believes its SYNC arrived, lists the object, hears nothing from it
    # in two rounds and deletes it; the object joins the next station's harvest.
    h0, h1 = run.harvests
    assert victim in h0.members and victim in h0.deleted
    assert victim in h1.members and victim not in h1.deleted


def test_temporary_address_pool_lowest_free_and_release():
    pool = TemporaryAddresses()
    assert [pool.allocate() for _ in range(3)] == [1, 2, 3]
    pool.release(2)
    assert pool.allocate() == 2
    for _ in range(251):
        pool.allocate()
    # past the one-byte addresses: 255 is reserved, the wide ones follow
    assert pool.allocate() == 256
    pool.release(7)
    assert pool.allocate() == 7  # a released (recycled) address first, lowest first
    from wsrn.errors import ProtocolError

    for _ in range(pool.LAST - 256):
        pool.allocate()
    assert max(pool.in_use()) == 0xFFFD and 255 not in pool.in_use()
    with pytest.raises(ProtocolError, match="65532 Temporary Addresses"):
        pool.allocate()


def test_rendezvous_interval_is_target_minus_frame_end():
    rv = RendezvousTime()
    rv.plan(10.0)
    assert rv.interval_us(7.5) == 2_500_000
    assert rv.interval_us(10.5) == 0


def test_soft_state_entry_expires_when_not_refreshed():
    env = simpy.Environment()
    sc = ring_scenario(1)
    medium = Medium(env, ChannelModel(sc, seed=1), np.random.default_rng(0))
    params = ProtocolParams(discovery=DiscoveryParams(table_expiry_s=4.0))
    robot = RobotNode(env, medium, np.array([5.0, 5.0, 0.4]), params, np.random.default_rng(1))
    robot._on_hello(0x1234, Hello(name="x", profile="y", size_mm=(1, 2, 3)))
    assert robot.table[0x1234].tmp_addr == 1
    env.run(until=3.0)
    robot._on_hello(0x1234, Hello(name="x", profile="y", size_mm=(1, 2, 3)))  # refreshed at t=3
    env.run(until=6.5)
    assert 0x1234 in robot.table
    env.run(until=9.0)
    assert 0x1234 not in robot.table
    assert robot.deleted[-1][1:] == ("0000000000001234", "expired")
    assert robot.addresses.in_use() == set()


def test_robot_answers_hellos_while_driving():
    sc = ring_scenario(4, stations=((2.0, 5.0), (8.0, 5.0)))
    rec = Recorder()
    run = simulate_radio(sc, config(), 6, pcap=rec)
    h0, h1 = run.harvests
    drive_end = h1.rendezvous_s - 1.2 * 1.0
    during = [t for t, _, _ in rec.messages(Sync) if h0.end_s < t < drive_end]
    # The motes time out to Quiet after the first harvest and are re-synchronised on the way.
    assert during, "no SYNC sent while the robot was driving"
    assert sorted(h1.members) == sorted(o.id for o in sc.objects)


def test_invalid_discovery_parameters_are_rejected_with_a_reason():
    with pytest.raises(ValueError, match="Tlisten"):
        DiscoveryParams(tc_s=0.1, duty_cycle=0.01)
    with pytest.raises(ValueError, match="duty_cycle"):
        DiscoveryParams(duty_cycle=1.5)

