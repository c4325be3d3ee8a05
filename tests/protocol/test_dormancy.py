"""Dormancy (issue 10 §3): motes far from the robot skip their ON phases, accounted analytically."""

from __future__ import annotations

import numpy as np
import pytest

from wsrn.mission import RunConfig, simulate_radio
from wsrn.protocol._mote import Dormancy
from wsrn.protocol._params import DiscoveryParams, HarvestParams, ProtocolParams
from wsrn.world import Environment, RadioParams, Robot, Scenario, SmartObject


def _corridor(n: int = 24, length: float = 90.0) -> Scenario:
    rng = np.random.default_rng(7)
    objs = tuple(
        SmartObject(mac=0x00124B0000000200 + i + 1, name=f"c{i}",
                    position=(5.0 + (length - 10.0) * i / (n - 1), 1.0 + 4.0 * (i % 2), 0.8),
                    clock_offset_s=float(rng.uniform(0, 1)), clock_drift_ppm=float(rng.uniform(-40, 40)),
                    tx_power_dbm=-20.0)
        for i in range(n))
    stations = tuple((x, 3.0) for x in np.arange(5.0, length - 4.0, 10.0))
    return Scenario(name="corridor", environment=Environment("room", (length, 6.0, 3.0)), objects=objs,
                    robot=Robot(start=(2.0, 3.0, 0.0), stations=stations, tx_power_dbm=-20.0),
                    radio=RadioParams(path_loss_exponent=3.0, shadowing_sigma_db=3.0, temporal_sigma_db=1.0,
                                      reflection_order=1))


def _config() -> RunConfig:
    return RunConfig(scenario="corridor", protocol=ProtocolParams(discovery=DiscoveryParams(),
                                                                   harvest=HarvestParams(n_channels=2)))


def _auto_wake(sc: Scenario) -> float:
    """The wake radius ``dormancy="auto"`` gives a large scenario of these radio parameters."""
    from wsrn.mission._radio_run import WAKE_SHADOWING_SIGMAS, WAKE_TEMPORAL_SIGMAS
    from wsrn.radio._medium import link_range_m

    r = sc.radio
    margin = WAKE_SHADOWING_SIGMAS * r.shadowing_sigma_db + WAKE_TEMPORAL_SIGMAS * r.temporal_sigma_db
    return link_range_m(r, -20.0, margin)


@pytest.fixture(scope="module")
def runs():
    sc, cfg = _corridor(), _config()
    wake = _auto_wake(sc)
    assert 30.0 < wake < 60.0  # shorter than the 90 m corridor: the far motes sleep
    return sc, simulate_radio(sc, cfg, 3, dormancy=None), simulate_radio(sc, cfg, 3, dormancy=wake)


def test_sleep_bound():
    class _R:
        position = np.array([0.0, 0.0, 0.4])

    dz = Dormancy(_R(), wake_radius_m=20.0, max_speed_m_s=2.0, slack_m=1.0)  # type: ignore[arg-type]
    assert dz.sleep_s(np.array([10.0, 0.0, 1.0])) == 0.0
    assert dz.sleep_s(np.array([0.0, 41.0, 1.0])) == pytest.approx(10.0)


def test_far_motes_sleep_and_the_robot_sees_the_same_world(runs):
    sc, full, dozing = runs
    assert sum(m.dormant_cycles for m in dozing.motes) > 0.2 * sum(m.hellos_sent for m in full.motes)
    assert all(m.dormant_cycles == 0 for m in full.motes)
    for run in (full, dozing):
        assert all(t is not None for t in run.discovered_at_s().values())
        assert all(t is not None for t in run.first_synced_s().values())
    # fewer frames on air; the same objects harvested at each station, as often, with as many SYNCs
    assert dozing.medium.frames_on_air < 0.8 * full.medium.frames_on_air
    assert len(full.harvests) == len(dozing.harvests)
    for hf, hd in zip(full.harvests, dozing.harvests):
        assert len(set(hf.members) ^ set(hd.members)) <= 3
    for count in (lambda r: sum(h.reports_received for h in r.harvests), lambda r: len(r.samples),
                  lambda r: sum(len(m.synced_at) for m in r.motes)):
        assert abs(count(full) - count(dozing)) <= 0.1 * count(full)


def test_dormant_motes_are_accounted_as_if_they_had_cycled(runs):
    sc, full, dozing = runs
    nominal = _config().protocol.discovery.duty_cycle
    q = {}
    for name, run in (("full", full), ("dozing", dozing)):
        q[name] = np.array([m.quiet_duty_cycle() for m in run.motes])
        assert np.all((q[name] > nominal) & (q[name] < 2.0 * nominal))
    assert np.mean(q["dozing"]) == pytest.approx(np.mean(q["full"]), rel=0.1)
    assert np.median(q["dozing"]) == pytest.approx(np.median(q["full"]), rel=0.03)
    for mf, md in zip(full.motes, dozing.motes):
        ef, ed = mf.radio.energy, md.radio.energy
        assert ed.total_s == pytest.approx(ef.total_s, rel=1e-6)
        assert ed.on_s == pytest.approx(ef.on_s, rel=0.25)
    assert sum(m.radio.energy.on_s for m in dozing.motes) == pytest.approx(
        sum(m.radio.energy.on_s for m in full.motes), rel=0.1)


def test_a_mote_is_never_dormant_while_the_robot_could_be_within_the_wake_radius():
    sc, cfg = _corridor(), _config()
    log: list[tuple[float, int, bool]] = []
    from wsrn.radio._medium import Medium

    orig = Medium.set_dormant

    def spy(self, radio, dormant):
        log.append((self.env.now, radio.index, dormant))
        orig(self, radio, dormant)

    Medium.set_dormant = spy  # type: ignore[method-assign]
    try:
        run = simulate_radio(sc, cfg, 5, dormancy=20.0)  # a short radius: many naps
    finally:
        Medium.set_dormant = orig  # type: ignore[method-assign]
    path = np.array(run.robot.true_path)  # time, x, y, heading
    pos = {m.radio.index: np.array(m.obj.position[:2]) for m in run.motes}
    start: dict[int, float] = {}
    checked = 0
    for t, i, dormant in log:
        if dormant:
            start[i] = t
            continue
        t0 = start.pop(i)
        inside = path[(path[:, 0] >= t0) & (path[:, 0] <= t)]
        d = np.hypot(inside[:, 1] - pos[i][0], inside[:, 2] - pos[i][1])
        assert np.all(d > 20.0)
        checked += 1
    assert checked > 20
