"""The online range map (iSAM2 with delayed grid initialisation) and its information gain."""

import numpy as np
import pytest

from wsrn.mapping import MappingError, OnlineMapParams, OnlineRangeMap, PathLossModel, make_mapper
from wsrn.mapping._graph import build_keyframes
from wsrn.mapping._online import compose_odometry, replay_run
from wsrn.mapping._synthetic import synthetic_problem

SEED = 7
#: sigma_ln = 1.0 dB * ln 10 / 20 = 0.115 per channel-averaged range
MODEL = PathLossModel(p0_dbm=-45.0, eta=2.0, sigma_db=1.0)
BOUNDS = ((0.0, 0.0), (10.0, 10.0))
OBJECT = np.array([5.0, 5.0])


class _Robot:
    """Drives (exact odometry: turn in place, then straight) and harvests noisy RSSI."""

    def __init__(self, omap: OnlineRangeMap, start, objects: dict[str, np.ndarray], seed: int = SEED):
        self.map, self.pose, self.objects = omap, np.array(start, float), objects
        self.rng = np.random.default_rng(seed)

    def go(self, xy, rounds: int = 4) -> int:
        delta = np.asarray(xy, float) - self.pose[:2]
        turn = float(np.angle(np.exp(1j * (np.arctan2(delta[1], delta[0]) - self.pose[2])))) if delta.any() else 0.0
        dist = float(np.hypot(*delta))
        self.pose = np.array([xy[0], xy[1], self.pose[2] + turn])
        k = self.map.add_station(np.array([[0.0, turn], [dist, 0.0]]))
        for oid, p in self.objects.items():
            d = float(np.hypot(*(p - self.pose[:2])))
            rssi = MODEL.rssi(d) + self.rng.normal(0.0, MODEL.sigma_db) + self.rng.normal(0.0, 0.2, rounds)
            self.map.add_ranges(k, oid, rssi, np.arange(11, 11 + rounds))
        return k


def _new_map(start=(1.0, 1.0, 0.0), **kw) -> OnlineRangeMap:
    return OnlineRangeMap(MODEL, ["a"], bounds=BOUNDS, start_pose=start, params=OnlineMapParams(**kw))


def _largest_std(cov: np.ndarray) -> float:
    return float(np.sqrt(np.linalg.eigvalsh(cov)[-1]))


def test_compose_odometry_matches_the_batch_keyframes():
    obs, _ = synthetic_problem(3, 6, seed=2, odometry_noise=0.03)
    chain = build_keyframes(obs, keyframe_m=1e9, keyframe_rad=1e9)
    st = obs.station_times_s
    od = obs.odometry
    for k in range(1, len(st)):
        sel = np.flatnonzero((od.time_s > st[k - 1]) & (od.time_s <= st[k]))
        inc = np.column_stack([od.delta_dist_m[sel], od.delta_heading_rad[sel]])
        between, cov = compose_odometry(inc, od.increment_covariance(sel))
        np.testing.assert_allclose(between, chain.between[k - 1], atol=1e-9)
        np.testing.assert_allclose(cov, chain.between_cov[k - 1], rtol=1e-6, atol=1e-12)


def test_one_station_leaves_a_ring_and_spread_stations_place_the_object():
    omap = _new_map()
    robot = _Robot(omap, (1.0, 1.0, 0.0), {"a": OBJECT})
    robot.go((1.0, 1.0))
    omap.update()
    est = omap.estimate()
    assert not est.placed[0]
    assert _largest_std(est.covs[0]) > 2.0  # a ring around the station
    stds = [_largest_std(est.covs[0])]
    for xy in ((9.0, 1.0), (9.0, 9.0), (1.0, 9.0)):
        robot.go(xy)
        omap.update()
        est = omap.estimate()
        stds.append(_largest_std(est.covs[0]))
    assert est.placed[0]
    assert np.linalg.norm(est.means[0] - OBJECT) < 0.5
    assert all(b < a for a, b in zip(stds, stds[1:]))  # every station shrinks the posterior
    assert est.station_poses.shape == (4, 3)
    np.testing.assert_allclose(est.pose[:2], [1.0, 9.0], atol=0.2)  # odometry, nudged by the ranges


def test_two_stations_leave_mirror_modes_unplaced_until_a_third_breaks_them():
    omap = _new_map((1.0, 5.0, 0.0), init_min_stations=2)
    robot = _Robot(omap, (1.0, 5.0, 0.0), {"a": np.array([5.0, 7.0])})
    for xy in ((1.0, 5.0), (9.0, 5.0)):  # a straight path: mirror images across y = 5
        robot.go(xy)
    omap.update()
    assert not omap.estimate().placed[0]
    robot.go((5.0, 1.0))
    omap.update()
    est = omap.estimate()
    assert est.placed[0]
    assert np.linalg.norm(est.means[0] - [5.0, 7.0]) < 0.5


def test_objects_discovered_later_and_object_ranges():
    omap = _new_map()
    robot = _Robot(omap, (1.0, 1.0, 0.0), {"a": OBJECT})
    for xy in ((1.0, 1.0), (9.0, 1.0)):
        robot.go(xy)
        omap.update()
    omap.add_object("b")  # its HELLO heard only now
    b = np.array([7.0, 8.0])
    robot.objects["b"] = b
    for xy in ((9.0, 9.0), (1.0, 9.0), (4.0, 6.0)):
        robot.go(xy)
        d = float(np.hypot(*(OBJECT - b)))
        omap.add_object_ranges("a", "b", MODEL.rssi(d) + np.zeros(4), np.arange(11, 15))
        omap.update()
    est = omap.estimate()
    assert est.ids == ("a", "b") and est.placed.all()
    assert np.linalg.norm(est.means - np.vstack([OBJECT, b]), axis=1).max() < 0.6
    with pytest.raises(MappingError, match="already"):
        omap.add_object("b")
    with pytest.raises(MappingError, match="unknown object"):
        omap.add_ranges(0, "zz", [-60.0], [11])
    with pytest.raises(MappingError, match="station"):
        omap.add_ranges(99, "a", [-60.0], [11])
    with pytest.raises(MappingError, match="itself"):
        omap.add_object_ranges("a", "a", [-60.0], [11])


@pytest.mark.parametrize("placed", [False, True])
def test_a_camera_fix_shrinks_the_covariance_and_pulls_to_the_truth(placed):
    omap = _new_map()
    robot = _Robot(omap, (1.0, 1.0, 0.0), {"a": OBJECT})
    stations = ((1.0, 1.0), (9.0, 1.0), (9.0, 9.0)) if placed else ((1.0, 1.0),)
    for xy in stations:
        k = robot.go(xy)
        omap.update()
    before = omap.estimate()
    assert bool(before.placed[0]) is placed
    rel = OBJECT - robot.pose[:2]
    omap.add_camera_fix(k, "a", float(np.hypot(*rel)), float(np.arctan2(rel[1], rel[0]) - robot.pose[2]), 0.05, 0.02)
    omap.update()
    after = omap.estimate()
    assert after.placed[0]
    assert np.linalg.norm(after.means[0] - OBJECT) < min(0.15, np.linalg.norm(before.means[0] - OBJECT) + 1e-9)
    assert np.linalg.det(after.covs[0]) < 0.5 * np.linalg.det(before.covs[0])
    with pytest.raises(MappingError, match="camera"):
        omap.add_camera_fix(k, "a", -1.0, 0.0, 0.05, 0.02)


def test_expected_gain_prefers_near_candidates_and_is_zero_out_of_range():
    omap = _new_map(max_range_m=6.0)
    robot = _Robot(omap, (1.0, 1.0, 0.0), {"a": OBJECT})
    for xy in ((1.0, 1.0), (9.0, 1.0), (9.0, 9.0)):
        robot.go(xy)
        omap.update()
    cand = np.array([[5.5, 5.0], [7.0, 5.0], [9.0, 5.0], [30.0, 30.0]])
    g = omap.expected_gain(cand, n_samples=4)
    assert g.shape == (4,)
    assert g[0] > g[1] > g[2] > 0.0
    assert g[3] == 0.0
    # deterministic between updates
    np.testing.assert_array_equal(g, omap.expected_gain(cand, n_samples=4))
    # pose uncertainty at the candidate lowers the gain, most for the near one
    g_blur = omap.expected_gain(cand, n_samples=4, pose_sigma=1.0)
    assert np.all(g_blur[:3] < g[:3]) and g_blur[0] / g[0] < g_blur[2] / g[2]


@pytest.mark.parametrize("criterion", ["trace", "std"])
def test_other_gain_criteria_also_prefer_near_candidates(criterion):
    omap = _new_map()
    robot = _Robot(omap, (1.0, 1.0, 0.0), {"a": OBJECT})
    for xy in ((1.0, 1.0), (9.0, 1.0), (9.0, 9.0)):
        robot.go(xy)
        omap.update()
    g = omap.expected_gain(np.array([[5.5, 5.0], [9.0, 5.0]]), n_samples=4, criterion=criterion)
    assert g[0] > g[1] > 0.0
    tr = np.trace(omap.estimate().covs[0])
    assert g[0] < (tr if criterion == "trace" else np.sqrt(tr))  # cannot remove more than there is
    with pytest.raises(MappingError, match="criterion"):
        omap.expected_gain(np.zeros((1, 2)), 4, criterion="entropy")


def test_a_height_offset_takes_the_gain_out_of_the_near_field():
    gains = []
    for h in (0.0, 0.8):
        omap = _new_map(height_offset_m=h)
        robot = _Robot(omap, (1.0, 1.0, 0.0), {"a": OBJECT})
        for xy in ((1.0, 1.0), (9.0, 1.0), (9.0, 9.0)):
            robot.go(xy)
            omap.update()
        gains.append(omap.expected_gain(np.array([[5.1, 5.0], [8.0, 5.0]]), n_samples=4))
    assert gains[1][0] / gains[1][1] < gains[0][0] / gains[0][1]


def test_correlated_shadowing_discounts_candidates_next_to_earlier_stations():
    gains = []
    for corr in (0.0, 2.0):
        omap = _new_map(shadowing_corr_m=corr, shadowing_fraction=0.8)
        robot = _Robot(omap, (1.0, 1.0, 0.0), {"a": OBJECT})
        for xy in ((1.0, 1.0), (9.0, 1.0), (9.0, 9.0)):
            robot.go(xy)
            omap.update()
        gains.append(omap.expected_gain(np.array([[9.0, 9.0], [1.0, 9.0]]), n_samples=4))
    np.testing.assert_allclose(gains[1][1], gains[0][1], rtol=0.02)  # far from every station: unchanged
    assert gains[1][0] < 0.5 * gains[0][0]  # on an earlier station: mostly a repeat


def test_expected_gain_is_larger_across_the_wide_axis_of_the_posterior():
    omap = _new_map((5.0, 1.0, 0.0), init_min_stations=2, init_max_std_m=5.0)
    robot = _Robot(omap, (5.0, 1.0, 0.0), {"a": OBJECT})
    for xy in ((5.0, 1.0), (5.0, 9.0)):  # both ranges along y: narrow in y, wide in x
        robot.go(xy)
        omap.update()
    cov = omap.estimate().covs[0]
    assert cov[0, 0] > 2.0 * cov[1, 1]
    g = omap.expected_gain(np.array([[2.0, 5.0], [5.0, 2.0]]), n_samples=4)
    assert g[0] > g[1]  # ranging along x informs the wide axis


def test_best_station_divides_by_the_cost_and_skips_unreachable():
    omap = _new_map()
    robot = _Robot(omap, (1.0, 1.0, 0.0), {"a": OBJECT})
    for xy in ((1.0, 1.0), (9.0, 1.0)):
        robot.go(xy)
        omap.update()
    cand = np.array([[5.0, 4.0], [5.0, 6.0], [9.0, 9.0]])
    lengths = np.array([np.inf, 6.0, 8.0])
    best, score = omap.best_station(cand, lengths, n_samples=4, cost_per_station_m=2.0)
    assert best == 1 and score[0] == -np.inf
    gain = omap.expected_gain(cand[1:], 4, omap.predicted_pose_sigma(lengths[1:]))
    np.testing.assert_allclose(score[1:], gain / (lengths[1:] + 2.0))
    with pytest.raises(MappingError, match="path lengths"):
        omap.best_station(cand, lengths[:2], 4, 2.0)


@pytest.mark.parametrize(
    "field, value",
    [("cell_m", 0.0), ("init_min_stations", 0), ("max_range_m", -1.0), ("huber_k", float("nan")),
     ("optimizer", "newton"), ("gain_samples", 1.5), ("sigma_per_average", 1), ("gain_criterion", "aopt"),
     ("height_offset_m", -0.1), ("cov_refresh_every", 0), ("shadowing_fraction", 1.0)],
)
def test_params_are_validated(field, value):
    with pytest.raises(MappingError, match=field):
        OnlineMapParams(**{field: value})


def test_bounds_and_start_pose_are_validated():
    with pytest.raises(MappingError, match="bounds"):
        OnlineRangeMap(MODEL, bounds=((0, 0), (0, 5)), start_pose=(0, 0, 0))
    with pytest.raises(MappingError, match="start_pose"):
        OnlineRangeMap(MODEL, bounds=BOUNDS, start_pose=(0, 0))


def test_online_map_is_close_to_the_batch_graph_on_the_indoor_table1_runs():
    """Same runs, same calibration: within 10 % of the batch factor graph's mean error."""
    from wsrn.experiments._table1 import CALIBRATION_SEEDS, _simulate
    from wsrn.mapping._from_run import calibrate, observations_from_run

    model = calibrate([_simulate("indoor", "multi", s) for s in CALIBRATION_SEEDS])
    batch, online = [], []
    for seed in range(1, 7):
        run = _simulate("indoor", "multi", seed)
        truth = run.ground_truth()
        batch.append(np.mean(make_mapper("graph", covariances=False).locate(observations_from_run(run, model))
                             .errors(truth)))
        est = replay_run(run, model, ((0.0, 0.0), (10.0, 4.0))).estimate()
        online.append(np.mean(np.linalg.norm(est.means - truth.object_xy, axis=1)))
        assert np.all(np.isfinite(est.covs)) and est.station_poses.shape == (10, 3)
    assert np.mean(online) <= 1.1 * np.mean(batch)


ROOM = PathLossModel(-42.0, 2.4, 3.0, floor_dbm=-55.0, sigma_exponent=0.2)


def test_db_domain_map_places_an_object_from_rssi_near_and_far_and_prefers_near_stations():
    rng = np.random.default_rng(SEED)
    obj = np.array([6.0, 3.0])
    h = 0.4
    omap = OnlineRangeMap(ROOM, ["a"], bounds=BOUNDS, start_pose=(1.0, 1.0, 0.0),
                          params=OnlineMapParams(height_offset_m=h))
    pose = np.array([1.0, 1.0, 0.0])
    stds = []
    for xy in ((1.0, 1.0), (4.0, 1.5), (7.0, 1.5), (5.0, 4.0), (6.8, 3.6)):
        delta = np.asarray(xy) - pose[:2]
        turn = float(np.arctan2(delta[1], delta[0]) - pose[2]) if delta.any() else 0.0
        k = omap.add_station(np.array([[0.0, turn], [float(np.hypot(*delta)), 0.0]]))
        pose = np.array([xy[0], xy[1], pose[2] + turn])
        d = float(np.sqrt(np.sum((obj - pose[:2]) ** 2) + h * h))
        omap.add_ranges(k, "a", ROOM.rssi(d) + rng.normal(0.0, ROOM.sigma_at(d)) + np.zeros(4), np.arange(11, 15))
        omap.update()
        stds.append(_largest_std(omap.estimate().covs[0]))
    est = omap.estimate()
    # 3 dB of noise on a power that flattens with distance: the far side stays open (std > 1 m)
    # until the near station (1 m away), which shrinks it most
    assert np.linalg.norm(est.means[0] - obj) < 1.0
    assert stds[-1] < stds[-2] - 0.3 and all(b <= a + 1e-9 for a, b in zip(stds, stds[1:]))
    # the dB model's Fisher information: a station next to the object gains far more than one
    # across the room, where the link sits on the reverberant floor
    g = omap.expected_gain(np.array([obj + [0.6, 0.0], [1.0, 9.0]]), 4)
    assert g[0] > 5 * g[1]
    # the grid posterior for the gain: same support, never narrower than the Gaussian marginal hides
    grid = OnlineRangeMap(ROOM, ["a"], bounds=BOUNDS, start_pose=(1.0, 1.0, 0.0),
                          params=OnlineMapParams(height_offset_m=h, gain_posterior="grid"))
    with pytest.raises(MappingError, match="gain_posterior"):
        OnlineMapParams(gain_posterior="particles")
    assert grid.params.gain_posterior == "grid"
