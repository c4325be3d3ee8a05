"""Link culling (issue 10 §3): only the links that matter are evaluated."""

from __future__ import annotations

import numpy as np

from wsrn.mission import simulate_radio
from wsrn.radio._cc2420 import CC2420_DETECTION_THRESHOLD_DBM
from wsrn.radio._channel import CHANNELS, ChannelModel
from wsrn.radio._medium import cull_range_m
from wsrn.world import Environment, RadioParams, Robot, Scenario, SmartObject

from ..protocol._world import config, ring_scenario


def _samples(run):
    return [(s.time_s, s.station, s.tx, s.rx, s.channel, s.rssi_dbm) for s in run.samples]


def test_culled_medium_with_everyone_in_range_gives_the_same_samples():
    sc = ring_scenario(6)
    full = simulate_radio(sc, config(n_channels=2), 5, cull=None)
    culled = simulate_radio(sc, config(n_channels=2), 5, cull=1000.0)
    assert len(full.samples) > 40
    assert _samples(culled) == _samples(full)
    assert culled.summary() == full.summary()


def _two_clusters() -> Scenario:
    """Five motes around the robot's station, five more 170 m down a corridor (out of range)."""
    objs = []
    for k, x0 in enumerate((5.0, 175.0)):
        for i in range(5):
            a = 2 * np.pi * i / 5
            objs.append(SmartObject(mac=0x00124B0000000100 + 10 * k + i + 1, name=f"o{k}{i}",
                                    position=(x0 + 2 * np.cos(a), 5 + 2 * np.sin(a), 0.8),
                                    clock_offset_s=0.17 * i + 0.05 * k, tx_power_dbm=-20.0))
    return Scenario(name="clusters", environment=Environment("room", (180.0, 10.0, 3.0)), objects=tuple(objs),
                    robot=Robot(start=(4.7, 5.0, 0.0), stations=((5.0, 5.0),), tx_power_dbm=-20.0),
                    radio=RadioParams(path_loss_exponent=3.0, shadowing_sigma_db=3.0, temporal_sigma_db=1.0,
                                      reflection_order=1))


def test_culled_links_could_never_carry_a_frame_and_the_harvest_is_the_same():
    sc = _two_clusters()
    r = cull_range_m(sc.radio, -20.0)
    assert 20.0 < r < 165.0  # the far cluster is beyond it
    # every culled link: even its loudest channel, with 4 sigma of temporal fading, is not detected
    ch = ChannelModel(sc, seed=1)
    near, far = sc.object_positions()[:5], sc.object_positions()[5:]
    for p in near:
        g = ch.path_gain_db(p, far, np.array(CHANNELS))
        assert np.max(g) - 20.0 + 4 * sc.radio.temporal_sigma_db < CC2420_DETECTION_THRESHOLD_DBM
    full = simulate_radio(sc, config(n_channels=2), 2, cull=None)
    culled = simulate_radio(sc, config(n_channels=2), 2, cull=r)
    # the far cluster is never heard either way; the near one is harvested by both
    for run in (full, culled):
        assert set(run.harvests[0].members) == {o.id for o in sc.objects[:5]}
        assert not any(o.id in {s.tx, s.rx} for s in run.samples for o in sc.objects[5:])
    # same samples up to the temporal-fading draws (drawn for the evaluated receivers only)
    a, b = _samples(full), _samples(culled)
    assert len(a) == len(b) and [x[:5] for x in a] == [x[:5] for x in b]
    assert np.mean(np.abs(np.array([x[5] for x in a]) - np.array([x[5] for x in b]))) < 2.0
    assert culled.medium.frames_on_air == full.medium.frames_on_air


def test_exact_culling_keeps_exactly_the_links_that_could_be_detected():
    """A sender's sparse row holds the candidates whose exact gain, with 4 sigma of temporal
    fading, reaches the detection threshold -- and no radio beyond the culling range could."""
    from wsrn.mission import RunConfig
    from wsrn.mission._radio_run import build_radio_world
    from wsrn.radio._medium import CULL_TEMPORAL_SIGMAS

    cfg = RunConfig(scenario="warehouse-300")
    sc = cfg.resolve_scenario()
    w = build_radio_world(sc, cfg, np.random.SeedSequence(3))
    med = w.medium
    assert med.cull_range_m is not None
    pos = med.positions()
    margin = CULL_TEMPORAL_SIGMAS * sc.radio.temporal_sigma_db
    kept_total = 0
    for m in w.motes[::37]:
        for ch in (26, 11):
            idx, g = med._static_row(m.radio, ch)
            full = med.channel_model.path_gain_db(m.radio.position, pos, np.array([ch]))[0]
            want = np.flatnonzero(m.radio.tx_power_dbm + full + margin >= CC2420_DETECTION_THRESHOLD_DBM)
            want = want[want != m.radio.index]
            assert np.array_equal(np.sort(idx), want)
            assert np.allclose(g, full[idx], rtol=0, atol=1e-9)
            kept_total += len(idx)
    # sparse: far fewer links than radios x radios
    assert 0 < kept_total < 0.8 * len(w.motes[::37]) * 2 * len(med.radios)


def test_moving_radio_row_is_the_reciprocal_gain():
    from wsrn.mission import RunConfig
    from wsrn.mission._radio_run import build_radio_world

    cfg = RunConfig(scenario="warehouse-100")
    sc = cfg.resolve_scenario()
    w = build_radio_world(sc, cfg, np.random.SeedSequence(4))
    med, robot = w.medium, w.robot.radio
    robot.move_to(np.array([9.0, 2.0, sc.robot.antenna_height_m]))
    robot.move_to(np.array([9.5, 2.0, sc.robot.antenna_height_m]))
    row = med._mobile_row(robot, 21)
    motes = np.array([m.radio.index for m in w.motes])
    assert not np.any(np.isnan(row[motes]))
    for m in w.motes[::9]:
        g = med.channel_model.path_gain_db(m.radio.position, robot.position[None, :], np.array([21]))[0, 0]
        assert abs(row[m.radio.index] - g) < 1e-9  # G(p, q) = G(q, p)
