"""Weighted MDS (eq. 3), MDS Internode (eq. 4) and their majorisation (eq. 5-7)."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wsrn.mapping import MAPPERS, MappingError, ObjectRanges, Observations, Odometry, RobotRanges, make_mapper
from wsrn.mapping._mds import (
    MdsInternode,
    WeightedMds,
    mds_covariance,
    mds_initial_guess,
    mds_iterate,
    mds_stress,
    virtual_beacons,
    weight_costa,
    weight_inverse_variance,
    weight_paper,
)

CM = 0.01


def _dist(a, b):
    return np.linalg.norm(np.asarray(a)[:, None, :] - np.asarray(b)[None, :, :], axis=2)


def _scene(seed, n=8, m=12):
    rng = np.random.default_rng(seed)
    return rng.uniform(0, 10, (n, 2)), rng.uniform(0, 10, (m, 2))


def _monotone(history, rel=1e-9):
    h = np.asarray(history)
    return bool(np.all(np.diff(h) <= rel * max(1.0, h[0])))


# ------------------------------------------------------------------------------------------
# Core functions
# ------------------------------------------------------------------------------------------


def test_stress_matches_eq3_and_eq4_written_out():
    x, b = _scene(0, n=4, m=5)
    rng = np.random.default_rng(1)
    th = x + rng.normal(0, 0.5, x.shape)
    d_ob = _dist(x, b) + rng.normal(0, 0.1, (4, 5))
    w_ob = rng.uniform(0.1, 1, (4, 5))
    w_ob[0, 1] = 0.0
    d_ob[0, 1] = np.nan  # missing pair: NaN allowed where w = 0
    d_oo = _dist(x, x)
    w_oo = rng.uniform(0.1, 1, (4, 4))
    w_oo = w_oo + w_oo.T
    s3 = sum(
        2 * w_ob[i, j] * (d_ob[i, j] - np.linalg.norm(th[i] - b[j])) ** 2
        for i in range(4)
        for j in range(5)
        if w_ob[i, j] > 0
    )
    s_oo = sum(
        w_oo[i, j] * (d_oo[i, j] - np.linalg.norm(th[i] - th[j])) ** 2 for i in range(4) for j in range(i + 1, 4)
    )
    assert mds_stress(th, b, d_ob, w_ob) == pytest.approx(s3, rel=1e-12)
    assert mds_stress(th, b, d_ob, w_ob, d_oo, w_oo) == pytest.approx(s3 + s_oo, rel=1e-12)
    prior = x.copy()
    r = np.array([0.0, 1.0, 2.0, 0.5])
    s_pr = float(np.sum(r * np.sum((th - prior) ** 2, axis=1)))
    assert mds_stress(th, b, d_ob, w_ob, d_oo, w_oo, prior, r) == pytest.approx(s3 + s_oo + s_pr, rel=1e-12)


def test_asymmetric_object_ranges_enter_as_half_of_each_direction():
    x, b = _scene(2, n=3, m=4)
    th = x + 0.3
    d_ob, w_ob = _dist(x, b), np.ones((3, 4))
    d_oo = _dist(x, x) + np.array([[0, 0.2, -0.1], [0.3, 0, 0.0], [0.1, 0.4, 0]])
    w_oo = np.array([[0, 1.0, 2.0], [0.5, 0, 1.0], [0.0, 3.0, 0]])
    dd = _dist(th, th)
    s_oo = 0.5 * sum(w_oo[i, j] * (d_oo[i, j] - dd[i, j]) ** 2 for i in range(3) for j in range(3) if i != j)
    assert mds_stress(th, b, d_ob, w_ob, d_oo, w_oo) == pytest.approx(mds_stress(th, b, d_ob, w_ob) + s_oo)
    _, hist = mds_iterate(th, b, d_ob, w_ob, d_oo, w_oo)
    assert _monotone(hist)


def test_eq5_7_minimise_the_shared_pair_reading_of_eq4_not_the_double_count():
    rng = np.random.default_rng(0)
    x, b = rng.uniform(0, 10, (5, 2)), rng.uniform(0, 10, (6, 2))
    d, w = _dist(x, b) * np.exp(rng.normal(0, 0.3, (5, 6))), np.ones((5, 6))
    d_oo = _dist(x, x) * np.exp(rng.normal(0, 0.3, (5, 5)))
    d_oo, w_oo = (d_oo + d_oo.T) / 2, np.ones((5, 5))
    # the literal double sum of eq. (4) counts each pair twice: w_oo -> 2 w_oo here
    best_literal, _ = mds_iterate(x, b, d, w, d_oo, 2 * w_oo, eps=0.0, max_iter=3000)
    after, _ = mds_iterate(best_literal, b, d, w, d_oo, w_oo, eps=0.0, max_iter=1)  # alpha = 1
    assert mds_stress(after, b, d, w, d_oo, 2 * w_oo) > mds_stress(best_literal, b, d, w, d_oo, 2 * w_oo)
    assert mds_stress(after, b, d, w, d_oo, w_oo) <= mds_stress(best_literal, b, d, w, d_oo, w_oo)


@pytest.mark.parametrize("init", ["paper", "multilateration"])
def test_eq3_noise_free_recovers_positions(init):
    x, b = _scene(3)
    d = _dist(x, b)
    w = weight_costa(d, d.max(axis=1, keepdims=True))
    th0, fallback = mds_initial_guess(b, d, w, method=init)
    assert fallback == 0
    th, hist = mds_iterate(th0, b, d, w)
    assert np.max(np.linalg.norm(th - x, axis=1)) < CM
    assert _monotone(hist)
    assert hist[-1] < 1e-6


@pytest.mark.parametrize("sweep", ["gauss-seidel", "jacobi"])
def test_eq4_noise_free_with_an_object_seen_by_two_beacons(sweep):
    x, b = _scene(4, n=6, m=10)
    d_ob = _dist(x, b)
    w_ob = np.ones_like(d_ob)
    w_ob[0, 2:] = 0.0  # object 0: only beacons 0 and 1, a mirror ambiguity eq. (3) cannot undo
    d_ob[0, 2:] = np.nan
    d_oo, w_oo = _dist(x, x), np.ones((6, 6))
    th0, _ = mds_initial_guess(b, d_ob, w_ob, d_oo=d_oo, w_oo=w_oo)
    # start object 0 on the wrong side of the line through its two beacons
    u = (b[1] - b[0]) / np.linalg.norm(b[1] - b[0])
    p = x[0] - b[0]
    th0[0] = b[0] + 2 * (p @ u) * u - p
    th, hist = mds_iterate(th0, b, d_ob, w_ob, d_oo, w_oo, sweep=sweep)
    assert np.max(np.linalg.norm(th - x, axis=1)) < CM
    assert _monotone(hist)


def test_eq4_places_an_object_ranged_only_by_other_objects():
    x, b = _scene(5, n=5, m=8)
    d_ob, w_ob = _dist(x, b), np.ones((5, 8))
    w_ob[4] = 0.0
    d_ob[4] = np.nan
    d_oo, w_oo = _dist(x, x), np.ones((5, 5))
    th0, _ = mds_initial_guess(b, d_ob, w_ob, d_oo=d_oo, w_oo=w_oo)
    assert np.all(np.isfinite(th0))
    th, hist = mds_iterate(th0, b, d_ob, w_ob, d_oo, w_oo, eps=1e-9)
    assert np.linalg.norm(th[4] - x[4]) < CM
    assert _monotone(hist)


def test_gauss_seidel_and_jacobi_reach_the_same_minimum_on_noisy_data():
    x, b = _scene(6, n=7, m=10)
    rng = np.random.default_rng(6)
    d_ob = _dist(x, b) * np.exp(rng.normal(0, 0.1, (7, 10)))
    d_oo = _dist(x, x) * np.exp(rng.normal(0, 0.1, (7, 7)))
    w_ob, w_oo = np.ones((7, 10)), np.ones((7, 7))
    th0, _ = mds_initial_guess(b, d_ob, w_ob, method="multilateration")
    a, ha = mds_iterate(th0, b, d_ob, w_ob, d_oo, w_oo, eps=1e-12, max_iter=5000, sweep="gauss-seidel")
    c, hc = mds_iterate(th0, b, d_ob, w_ob, d_oo, w_oo, eps=1e-12, max_iter=5000, sweep="jacobi")
    assert _monotone(ha) and _monotone(hc)
    assert np.max(np.abs(a - c)) < 1e-4
    assert ha[-1] == pytest.approx(hc[-1], rel=1e-6)


@st.composite
def _problems(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(1, 6))
    m = draw(st.integers(1, 8))
    x = rng.uniform(0, 10, (n, 2))
    b = rng.uniform(0, 10, (m, 2))
    noise = draw(st.sampled_from([0.0, 0.05, 0.5]))
    d_ob = _dist(x, b) * np.exp(rng.normal(0, noise, (n, m)))
    w_ob = rng.uniform(0, 2, (n, m)) * (rng.random((n, m)) < 0.7)
    d_ob[w_ob == 0] = np.nan
    internode = draw(st.booleans())
    d_oo = w_oo = None
    if internode:
        d_oo = _dist(x, x) * np.exp(rng.normal(0, noise, (n, n)))  # asymmetric when noisy
        w_oo = rng.uniform(0, 2, (n, n)) * (rng.random((n, n)) < 0.6)
    prior = r = None
    if draw(st.booleans()):
        prior = rng.uniform(0, 10, (n, 2))
        r = rng.uniform(0, 1, n)
    th0 = rng.uniform(-2, 12, (n, 2))
    if m and draw(st.booleans()):
        th0[0] = b[0]  # start on a beacon: d_ij(Theta) = 0
    if internode and n > 1 and draw(st.booleans()):
        th0[1] = th0[0]  # two objects at the same place
    return th0, b, d_ob, w_ob, d_oo, w_oo, prior, r


@settings(max_examples=200, deadline=None)
@given(_problems(), st.sampled_from(["gauss-seidel", "jacobi"]))
def test_stress_never_increases(problem, sweep):
    th0, b, d_ob, w_ob, d_oo, w_oo, prior, r = problem
    th, hist = mds_iterate(th0, b, d_ob, w_ob, d_oo, w_oo, prior, r, eps=0.0, max_iter=40, sweep=sweep)
    assert np.all(np.isfinite(th))
    assert _monotone(hist)
    assert hist[-1] == pytest.approx(mds_stress(th, b, d_ob, w_ob, d_oo, w_oo, prior, r), rel=1e-9, abs=1e-12)


def test_prior_term_pulls_toward_theta_bar():
    x, b = _scene(7, n=3, m=6)
    d = _dist(x, b) + 1.0  # biased ranges
    w = np.ones_like(d)
    bar = x.copy()
    free, _ = mds_iterate(x, b, d, w)
    tied, hist = mds_iterate(x, b, d, w, prior=bar, r=1e4)
    assert np.max(np.linalg.norm(tied - x, axis=1)) < 0.01 < np.max(np.linalg.norm(free - x, axis=1))
    assert _monotone(hist)


def test_covariance_matches_monte_carlo():
    rng = np.random.default_rng(8)
    x = np.array([[4.0, 5.0]])
    b = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [5.0, 0.0], [0.0, 5.0]])
    sig = np.full((1, 6), 0.2)
    w = weight_inverse_variance(sig)
    est, covs = [], []
    for _ in range(300):
        d = _dist(x, b) + rng.normal(0, 0.2, (1, 6))
        th, _ = mds_iterate(x, b, d, w, eps=1e-12)
        est.append(th[0])
        covs.append(mds_covariance(th, b, d, w, var_ob=sig**2)[0])
    emp = np.cov(np.array(est).T)
    pred = np.mean(covs, axis=0)
    assert np.all(np.linalg.eigvalsh(pred) > 0)
    ratio = np.trace(pred) / np.trace(emp)
    assert 0.7 < ratio < 1.5


def test_covariance_is_spd_and_flags_unconstrained_directions():
    b = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 0.0]])
    x = np.array([[3.0, 4.0], [6.0, 2.0]])
    d = _dist(x, b)
    w = np.ones_like(d)
    w[1, 1:] = 0.0  # object 1 ranged by one beacon only
    cov = mds_covariance(x, b, d, w, var_ob=np.full_like(d, 0.01))
    for c in cov:
        assert np.allclose(c, c.T) and np.all(np.linalg.eigvalsh(c) > 0)
    assert np.sqrt(np.linalg.eigvalsh(cov[0]).max()) < 1.0
    assert np.sqrt(np.linalg.eigvalsh(cov[1]).max()) > 100.0  # anywhere on a circle
    cov4 = mds_covariance(x, b, d, w, _dist(x, x), np.ones((2, 2)), var_ob=np.full_like(d, 0.01))
    assert np.all(np.linalg.eigvalsh(cov4) > 0)
    lone = mds_covariance(x, b, d, np.vstack([w[0], np.zeros(3)]))
    assert np.all(np.isnan(lone[1])) and np.all(np.isfinite(lone[0]))


def test_weights():
    assert weight_paper(-95.0, -95.0) == pytest.approx(np.exp(-1))
    assert weight_paper(-40.0) > weight_paper(-80.0)  # weak signal, small weight
    assert weight_costa([0.0, 2.0], 2.0) == pytest.approx([1.0, np.exp(-1)])
    assert weight_costa(0.0, 0.0) == 1.0
    assert weight_inverse_variance(0.5) == pytest.approx(4.0)
    with pytest.raises(MappingError, match="pth_dbm"):
        weight_paper(-50.0, 0.0)
    with pytest.raises(MappingError, match="sigma"):
        weight_inverse_variance(0.0)


def test_core_rejects_bad_input():
    x, b = _scene(9, n=2, m=3)
    d, w = _dist(x, b), np.ones((2, 3))
    with pytest.raises(MappingError, match="w_ob: expected shape"):
        mds_iterate(x, b, d, w[:, :2])
    with pytest.raises(MappingError, match="theta: positions must be finite"):
        mds_iterate(np.full((2, 2), np.nan), b, d, w)
    bad = d.copy()
    bad[0, 0] = np.nan
    with pytest.raises(MappingError, match="d_ob"):
        mds_stress(x, b, bad, w)
    with pytest.raises(MappingError, match="give both"):
        mds_iterate(x, b, d, w, d_oo=_dist(x, x))
    with pytest.raises(MappingError, match="sweep"):
        mds_iterate(x, b, d, w, sweep="red-black")


# ------------------------------------------------------------------------------------------
# Mappers on Observations
# ------------------------------------------------------------------------------------------

STEP_M = 0.5
DT_S = 1.0


def _observations(waypoints, objects, station_every=4, moving=False, rssi=True, internode=False, empty=()):
    """Exact odometry along ``waypoints`` (turn in place, then 0.5 m steps), exact ranges.

    At every ``station_every``-th step the robot pauses two increments and harvests 2
    readings per object (stations); with ``moving`` it ranges at every step instead (station
    -1). Objects listed in ``empty`` get no robot range.
    """
    wp = np.asarray(waypoints, float)
    dd, dh = [], []
    heading, pos = 0.0, wp[0].copy()
    station_at = []  # (increment index, position) of readings
    for a, b in zip(wp[:-1], wp[1:]):
        v = b - a
        hd = float(np.arctan2(v[1], v[0]))
        dd.append(0.0)
        dh.append(float(np.angle(np.exp(1j * (hd - heading)))))
        heading = hd
        k = int(round(np.linalg.norm(v) / STEP_M))
        for s in range(k):
            dd.append(np.linalg.norm(v) / k)
            dh.append(0.0)
            pos = a + v * (s + 1) / k
            if moving:
                station_at.append((len(dd) - 1, pos.copy(), -1))
            elif s % station_every == 0:
                sid = len({st for *_, st in station_at})
                for _ in range(2):
                    dd.append(0.0)
                    dh.append(0.0)
                    station_at.append((len(dd) - 1, pos.copy(), sid))
    t = DT_S * (np.arange(len(dd)) + 1)
    odo = Odometry(t, np.array(dd), np.array(dh))
    objs = np.asarray(objects, float)
    rows = []
    for k, p, sid in station_at:
        for i, o in enumerate(objs):
            if i in empty:
                continue
            r = float(np.linalg.norm(o - p))
            rows.append((t[k], i, r, -45.0 - 20 * np.log10(max(r, 0.1)) if rssi else np.nan, sid))
    tt, oi, rr, pp, ss = (np.array(c) for c in zip(*rows))
    ranges = RobotRanges(tt, oi.astype(int), rr, np.full(len(rr), 0.1), pp, ss.astype(int))
    oor = ObjectRanges.empty()
    if internode:
        n = len(objs)
        ii, jj = np.triu_indices(n, 1)
        dist = np.linalg.norm(objs[ii] - objs[jj], axis=1)
        oor = ObjectRanges(ii, jj, dist, np.full(len(ii), 0.1), -45.0 - 20 * np.log10(dist))
    return Observations(
        tuple(f"obj{i}" for i in range(len(objs))), odo, ranges, np.array([*wp[0], 0.0]), object_ranges=oor
    )


LOOP = [(0, 0), (10, 0), (10, 10), (0, 10), (0, 1)]
OBJECTS = [(2.0, 3.0), (7.5, 2.0), (5.0, 5.0), (8.0, 8.5), (1.5, 8.0), (4.0, 9.0)]


def test_registration():
    assert MAPPERS["mds"] is WeightedMds
    assert MAPPERS["mds-internode"] is MdsInternode


@pytest.mark.parametrize("weighting", ["paper", "costa", "inverse-variance"])
@pytest.mark.parametrize("name", ["mds", "mds-internode"])
def test_mapper_recovers_exact_layout(name, weighting):
    obs = _observations(LOOP, OBJECTS, internode=True)
    res = make_mapper(name, weighting=weighting).locate(obs)
    err = np.linalg.norm(res.positions - np.array(OBJECTS), axis=1)
    assert err.max() < CM, err
    assert res.info["iterations"] >= 1
    first, last = res.info["stress"]
    assert last <= first
    assert res.info["unplaced"] == [] and res.info["underdetermined"] == []
    assert np.all(np.linalg.eigvalsh(res.covariances) > 0)
    assert res.robot_path.shape[1] == 3
    assert res.to_json()["objects"][0]["id"] == "obj0"


def test_virtual_beacons_aggregate_per_station():
    obs = _observations(LOOP, OBJECTS)
    vb = virtual_beacons(obs)
    assert np.all(vb.station == np.arange(vb.n_beacons))
    assert np.all(vb.count == 2)
    truth = np.linalg.norm(np.array(OBJECTS)[:, None] - vb.positions[None], axis=2)
    assert np.allclose(vb.range_m, truth)
    assert np.allclose(vb.var_m2, 0.1**2 / 2)


def test_straight_path_recovers_up_to_the_mirror_image():
    objects = np.array([(2.0, 7.0), (5.0, 3.0), (8.0, 6.0)])
    obs = _observations([(0, 5), (10, 5)], objects)
    res = make_mapper("mds").locate(obs)
    mirror = objects * [1, -1] + [0, 10]
    err = np.minimum(np.linalg.norm(res.positions - objects, axis=1), np.linalg.norm(res.positions - mirror, axis=1))
    assert err.max() < CM


def test_ranges_on_the_move_are_binned_into_virtual_beacons():
    obs = _observations(LOOP, OBJECTS, moving=True, rssi=False)
    assert np.all(obs.ranges.station == -1)
    exact = make_mapper("mds", weighting="paper", bin_s=DT_S).locate(obs)  # one reading time per bin
    assert np.linalg.norm(exact.positions - np.array(OBJECTS), axis=1).max() < CM
    assert exact.info["weight_fallback"] > 0  # no RSSI: Costa's weight instead
    coarse = make_mapper("mds", bin_s=5.0).locate(obs)
    assert coarse.info["n_beacons"] < exact.info["n_beacons"]
    assert np.linalg.norm(coarse.positions - np.array(OBJECTS), axis=1).max() < 0.5


def test_multilateration_and_given_init():
    obs = _observations(LOOP, OBJECTS)
    res = make_mapper("mds", init="multilateration").locate(obs)
    assert np.linalg.norm(res.positions - np.array(OBJECTS), axis=1).max() < CM
    assert res.info["init_fallback"] == 0
    guess = np.array(OBJECTS) + 0.5
    guess[1] = np.nan  # falls back to the paper's guess
    res = make_mapper("mds", init=guess).locate(obs)
    assert res.info["init"] == "given"
    assert np.linalg.norm(res.positions - np.array(OBJECTS), axis=1).max() < CM
    pinned = make_mapper("mds", init=np.array(OBJECTS) + 0.5, prior_weight=1e6).locate(obs)
    assert np.linalg.norm(pinned.positions - (np.array(OBJECTS) + 0.5), axis=1).max() < CM


def test_noisy_run_is_json_friendly_and_covariances_are_spd():
    obs = _observations(LOOP, OBJECTS, internode=True)
    rng = np.random.default_rng(11)
    r = obs.ranges
    noisy = RobotRanges(
        r.time_s,
        r.object_index,
        r.range_m * np.exp(rng.normal(0, 0.2, len(r))),
        r.range_m * 0.2 + 0.05,
        r.rssi_dbm + rng.normal(0, 3, len(r)),
        r.station,
    )
    obs = Observations(obs.object_ids, obs.odometry, noisy, obs.initial_pose, object_ranges=obs.object_ranges)
    for name in ("mds", "mds-internode"):
        res = make_mapper(name).locate(obs)
        assert np.linalg.norm(res.positions - np.array(OBJECTS), axis=1).mean() < 1.0
        assert np.all(np.linalg.eigvalsh(res.covariances) > 0)
        json.dumps(res.to_json())


def test_single_station_leaves_objects_underdetermined_not_crashing():
    obs = _observations([(0, 0), (0.5, 0)], OBJECTS[:2], station_every=100)
    res = make_mapper("mds").locate(obs)
    assert res.info["n_beacons"] == 1
    assert res.info["underdetermined"] == ["obj0", "obj1"]
    assert np.all(np.isfinite(res.positions))
    assert np.all(np.sqrt(np.linalg.eigvalsh(res.covariances)[:, -1]) > 100.0)


def test_object_without_ranges_is_nan_and_reported():
    obs = _observations(LOOP, OBJECTS, empty=(2,))
    res = make_mapper("mds").locate(obs)
    assert np.all(np.isnan(res.positions[2])) and np.all(np.isnan(res.covariances[2]))
    assert res.info["unplaced"] == ["obj2"]
    others = np.delete(np.arange(len(OBJECTS)), 2)
    assert np.linalg.norm(res.positions[others] - np.array(OBJECTS)[others], axis=1).max() < CM
    assert res.to_json()["objects"][2]["x"] is None


def test_internode_maps_an_object_with_only_object_ranges():
    obs = _observations(LOOP, OBJECTS, empty=(2,), internode=True)
    res = make_mapper("mds-internode").locate(obs)
    assert res.info["unplaced"] == []
    assert np.linalg.norm(res.positions - np.array(OBJECTS), axis=1).max() < CM


def test_mis_specified_input():
    obs = _observations(LOOP, OBJECTS)
    with pytest.raises(MappingError, match="no object-object ranges"):
        make_mapper("mds-internode").locate(obs)
    with pytest.raises(MappingError, match="weighting"):
        make_mapper("mds", weighting="uniform")
    with pytest.raises(MappingError, match="init"):
        make_mapper("mds", init="random")
    with pytest.raises(MappingError, match=r"init array has shape \(2, 2\)"):
        make_mapper("mds", init=np.zeros((2, 2))).locate(obs)
    with pytest.raises(MappingError, match="bin_s"):
        make_mapper("mds", bin_s=0.0)
    with pytest.raises(MappingError, match="sweep"):
        make_mapper("mds-internode", sweep="sideways")
    with pytest.raises(MappingError, match="expected Observations"):
        make_mapper("mds").locate("not observations")


def test_default_weighting_is_inverse_variance_and_the_papers_stays_an_option():
    from wsrn.mapping import PAPER_PARAMS

    assert make_mapper("mds").weighting == "inverse-variance"
    assert make_mapper("mds-internode").weighting == "inverse-variance"
    assert make_mapper("mds", **PAPER_PARAMS["mds"]).weighting == "paper"


# ------------------------------------------------------------------------------------------
# Sparse storage: only measured pairs
# ------------------------------------------------------------------------------------------


def test_sparse_factorisations_match_the_dense_ones(monkeypatch):
    """Above DENSE_MAX objects the Jacobi V and the joint covariance use sparse LU: same numbers."""
    import wsrn.mapping._mds as mds
    from wsrn.mapping._synthetic import synthetic_problem

    obs, _ = synthetic_problem(40, 60, seed=3, range_sigma_ln=0.1, odometry_noise=0.02, max_range_m=8.0)
    dense = make_mapper("mds-internode", sweep="jacobi").locate(obs)
    monkeypatch.setattr(mds, "DENSE_MAX", 0)
    sparse = make_mapper("mds-internode", sweep="jacobi").locate(obs)
    assert dense.info["iterations"] == sparse.info["iterations"]
    np.testing.assert_allclose(sparse.positions, dense.positions, atol=1e-8, equal_nan=True)
    np.testing.assert_allclose(sparse.covariances, dense.covariances, rtol=1e-6, atol=1e-12, equal_nan=True)


def test_mapping_memory_grows_with_the_pairs_not_with_n_times_m():
    """3,000 objects x 3,000 stations, a few ranges each: a dense (n, m) float array alone is 72 MB."""
    import tracemalloc

    from wsrn.mapping._synthetic import synthetic_problem

    obs, truth = synthetic_problem(3000, 3000, seed=2, range_sigma_ln=0.05, odometry_noise=0.0, max_range_m=4.5)
    assert len(obs.ranges) < 20 * 3000
    for name, kw in (("mds", {}), ("mds-internode", {"sweep": "jacobi"})):
        tracemalloc.start()
        res = make_mapper(name, max_iter=30, **kw).locate(obs)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak < 40e6, (name, peak)
        err = res.errors(truth)
        assert np.nanmedian(np.abs(err)) < 0.5, name
