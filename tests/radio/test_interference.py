"""Wi-Fi-like bursts on 802.15.4 channels (wsrn.radio._interference) and the medium's hook."""

from __future__ import annotations

import numpy as np
import pytest
import simpy

from wsrn.radio import airtime_s
from wsrn.radio._channel import ChannelModel
from wsrn.radio._interference import WifiInterference, wifi_overlap
from wsrn.radio._medium import Medium, Radio
from wsrn.world import Environment, RadioParams, Robot, Scenario

FRAME = bytes(range(30))


def _wifi(channels=(20,), duty=0.5, burst_s=0.002, power_dbm=-50.0, seed=3):
    return WifiInterference(channels, duty, burst_s, power_dbm, np.random.SeedSequence(seed))


def test_wifi_channels_cover_four_802154_channels_each():
    assert wifi_overlap(1) == (11, 12, 13, 14)
    assert wifi_overlap(6) == (16, 17, 18, 19)
    assert wifi_overlap(11) == (21, 22, 23, 24)
    assert wifi_overlap(13) == (23, 24, 25, 26)
    free = set(range(11, 27)) - set(wifi_overlap(1) + wifi_overlap(6) + wifi_overlap(11))
    assert free == {15, 20, 25, 26}
    with pytest.raises(ValueError, match="wifi_channel"):
        wifi_overlap(14)


def test_bursts_occupy_the_duty_asked_with_the_mean_length_asked():
    w = _wifi(duty=0.3, burst_s=0.004)
    assert w.busy_share(20, 200.0) == pytest.approx(0.3, abs=0.02)
    b = w._bursts[20]
    lengths = np.array(b.ends) - np.array(b.starts)
    assert lengths.mean() == pytest.approx(0.004, rel=0.05)
    assert w.power_mw(11, 1.0) == 0.0  # a channel not listed is clean


def test_the_same_seed_gives_the_same_bursts_whatever_is_asked_first():
    a, b = _wifi(), _wifi()
    ts = np.linspace(0.0, 5.0, 2001)
    busy_a = [a.power_mw(20, t) > 0 for t in ts]
    b.busy_share(20, 10.0)  # b draws further ahead before it is asked
    busy_b = [b.power_mw(20, t) > 0 for t in ts]
    assert busy_a == busy_b and 0 < sum(busy_a) < len(ts)
    assert a.power_mw(20, 1.0) in (0.0, pytest.approx(1e-5))


def _medium():
    sc = Scenario("m", Environment("room", (50.0, 50.0, 3.0)), (), Robot(start=(1, 1, 0), stations=((1.0, 1.0),)),
                  radio=RadioParams(reflection_order=0, shadowing_sigma_db=0.0, temporal_sigma_db=0.0,
                                    path_loss_exponent=4.0))
    env = simpy.Environment()
    return env, Medium(env, ChannelModel(sc, seed=1), np.random.default_rng(0))


def test_a_burst_makes_cca_busy_and_corrupts_the_frames_it_overlaps():
    env, med = _medium()
    w = _wifi(duty=0.5)
    med.interference = w
    log = []
    a = Radio(med, "a", np.array([10.0, 10, 1]))
    b = Radio(med, "b", np.array([14.0, 10, 1]), on_frame=lambda m, r, t0, t1: log.append(t0))
    for r in (a, b):
        r.set_channel(20)
        r.turn_on()
    w._bursts[20].until(2.0)
    bursts = list(zip(w._bursts[20].starts, w._bursts[20].ends))
    inside = next(s for s, e in bursts if e - s > 3 * airtime_s(len(FRAME)) and s > 0.01)
    gap = next(e for (s, e), (s2, _) in zip(bursts, bursts[1:]) if s2 - e > 3 * airtime_s(len(FRAME)) and e > 0.01)
    seen = {}

    def go():
        yield env.timeout(inside + 1e-5 - env.now)
        seen["cca_in_burst"] = a.channel_clear()
        yield from a.transmit(FRAME)  # inside a burst: -50 dBm over a -64 dBm frame
        yield env.timeout(gap + 1e-5 - env.now)
        seen["cca_in_gap"] = a.channel_clear()
        yield from a.transmit(FRAME)  # in a gap: clean

    env.process(go())
    env.run(until=2.0)
    assert seen == {"cca_in_burst": False, "cca_in_gap": True}
    assert log == [pytest.approx(gap + 1e-5)]
    assert w.frames_hit[20] == 1 and w.frames_lost[20] == 1
    assert med.phy_losses == 1 and med.collisions == 0  # no 802.15.4 frame collided


def test_old_bursts_are_forgotten_but_counted_in_the_busy_share():
    a, b = _wifi(duty=0.4), _wifi(duty=0.4)
    for t in np.arange(0.0, 60.0, 0.001):  # the medium's questions: the present, in time order
        a.power_mw(20, float(t))
    kept = len(a._bursts[20].starts)
    assert kept < 2000 and a._bursts[20].forgotten_until > 50.0  # not the ~12,000 bursts of 60 s
    assert a.busy_share(20, 60.0) == pytest.approx(b.busy_share(20, 60.0), abs=1e-12)
    with pytest.raises(ValueError, match="forgotten"):
        a.busy_share(20, 1.0)
