"""The factor-graph mapper (GTSAM): keyframes, initialisation, batch and iSAM2, bias and scale."""

from __future__ import annotations

import dataclasses
from functools import partial

import gtsam
import numpy as np
import pytest
from gtsam import symbol_shorthand
from hypothesis import given, settings
from hypothesis import strategies as st

from wsrn.mapping import (
    MAPPERS,
    GroundTruth,
    MappingError,
    ObjectRanges,
    Observations,
    Odometry,
    RobotRanges,
    integrate_odometry,
    make_mapper,
)
from wsrn.mapping._graph import (
    FIRST_POSE_NOISE,
    FactorGraphMapper,
    _Problem,
    build_keyframes,
    coarse_range_search,
    error_biased_range,
    pose2_adjoint,
)

X, L, B = symbol_shorthand.X, symbol_shorthand.L, symbol_shorthand.B

OBJECTS_XY = np.array([[3.0, 4.0], [-5.0, 2.0], [10.0, -3.0], [0.5, 12.0], [-2.0, -5.0]])
LOOP_RADIUS_M = 8.0
STEP_M = 0.2
STEP_S = 0.2
RANGE_SIGMA_M = 0.3


def loop_observations(
    bias_m: float = 0.0,
    scale: float = 0.0,
    every: int = 2,
    mid_step: bool = False,
    objects: np.ndarray = OBJECTS_XY,
    object_ranges: bool = False,
    robot_ranges_to: np.ndarray | None = None,
) -> tuple[Observations, GroundTruth]:
    """Noise-free odometry and ranges on one circular lap (radius 8 m) around the objects.

    Ranges are taken every ``every`` increments, at the end of the increment or (``mid_step``)
    at 40 % of it; ``r = (1 + scale) d + bias_m``.
    """
    n = int(round(2 * np.pi * LOOP_RADIUS_M / STEP_M))
    d = np.full(n, STEP_M)
    h = np.full(n, STEP_M / LOOP_RADIUS_M)
    t = STEP_S * np.arange(1, n + 1)
    pose0 = np.array([0.0, -LOOP_RADIUS_M, 0.0])
    poses = integrate_odometry(pose0, d, h)
    k = np.arange(every, n + 1, every) - 1  # increment index
    if mid_step:
        f = 0.4
        at = np.array([integrate_odometry(poses[i], [f * d[i]], [f * h[i]])[1] for i in k])
        times = t[k] - (1 - f) * STEP_S
    else:
        at, times = poses[k + 1], t[k]
    to = np.arange(len(objects)) if robot_ranges_to is None else robot_ranges_to
    ti, oi, rr = [], [], []
    for j in to:
        dist = np.linalg.norm(at[:, :2] - objects[j], axis=1)
        ti.append(times)
        oi.append(np.full(len(times), j))
        rr.append((1 + scale) * dist + bias_m)
    ti, oi, rr = map(np.concatenate, (ti, oi, rr))
    order = np.argsort(ti, kind="stable")
    ranges = RobotRanges(ti[order], oi[order], rr[order], np.full(len(ti), RANGE_SIGMA_M))
    orng = ObjectRanges.empty()
    if object_ranges:
        ii, jj = np.triu_indices(len(objects), 1)
        orng = ObjectRanges(ii, jj, np.linalg.norm(objects[ii] - objects[jj], axis=1), np.full(len(ii), 0.1))
    obs = Observations(tuple(f"o{j}" for j in range(len(objects))), Odometry(t, d, h), ranges, pose0, 0.0,
                       object_ranges=orng)
    return obs, GroundTruth(objects, np.concatenate([[0.0], t]), poses[:, :2])


# --------------------------------------------------------------------------- keyframes


def _sequential_chain(obs: Observations, kf_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference: compose the increments one by one with gtsam (range times at increment ends)."""
    od = obs.odometry
    ends = np.concatenate([[obs.t0_s], od.time_s])
    cov = od.increment_covariance(np.arange(len(od)))
    rel, covs = [], []
    for ta, tb in zip(kf_times[:-1], kf_times[1:]):
        pose, sig = gtsam.Pose2(), np.zeros((3, 3))
        for k in range(np.searchsorted(ends, ta), np.searchsorted(ends, tb)):
            d, h = od.delta_dist_m[k], od.delta_heading_rad[k]
            inc = gtsam.Pose2(d * np.cos(h / 2), d * np.sin(h / 2), h)
            j = np.array([[np.cos(h / 2), -d / 2 * np.sin(h / 2)], [np.sin(h / 2), d / 2 * np.cos(h / 2)], [0, 1]])
            rot = np.array([[np.cos(h), np.sin(h), 0], [-np.sin(h), np.cos(h), 0], [0, 0, 1]])
            j = rot @ j
            a = inc.inverse().AdjointMap()
            sig = a @ sig @ a.T + j @ cov[k] @ j.T
            pose = pose.compose(inc)
        rel.append([pose.x(), pose.y(), pose.theta()])
        covs.append(sig)
    return np.array(rel), np.array(covs)


def test_keyframes_compose_odometry_and_propagate_covariance():
    obs, _ = loop_observations(every=3)
    chain = build_keyframes(obs, keyframe_m=0.7, keyframe_rad=0.3)
    rel, covs = _sequential_chain(obs, chain.time_s)
    np.testing.assert_allclose(chain.between, rel, atol=1e-12)
    floor = np.diag([1e-6, 1e-6, 1e-8])
    np.testing.assert_allclose(chain.between_cov, covs + floor, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(chain.poses, obs.poses_at(chain.time_s), atol=1e-9)


def test_keyframes_at_every_range_time_and_spacing():
    obs, _ = loop_observations(every=7, mid_step=True)
    chain = build_keyframes(obs, keyframe_m=1.0, keyframe_rad=10.0)
    np.testing.assert_array_equal(chain.time_s[chain.range_keyframe], obs.ranges.time_s)
    step = np.diff(chain.distance_m)
    assert step.max() <= 1.0 + STEP_M  # a pose at least every keyframe_m (to one increment)
    assert len(chain) < len(obs.odometry)  # decimated
    assert np.all(np.diff(chain.time_s) > 0)


def test_keyframes_split_increments_at_range_times():
    obs, _ = loop_observations(every=5, mid_step=True)
    chain = build_keyframes(obs, keyframe_m=100.0, keyframe_rad=100.0)
    # a range 40 % into an increment: the pose there lies on the increment's arc
    k = chain.range_keyframe[0]
    i = int(np.searchsorted(obs.odometry.time_s, chain.time_s[k]))
    t, poses = obs.dead_reckoning()
    expected = integrate_odometry(poses[i], [0.4 * STEP_M], [0.4 * STEP_M / LOOP_RADIUS_M])[1]
    np.testing.assert_allclose(chain.poses[k], expected, atol=1e-12)


def test_keyframes_clamp_ranges_outside_the_log():
    obs, _ = loop_observations()
    r = obs.ranges
    times = r.time_s.copy()
    times[0], times[-1] = -5.0, obs.odometry.time_s[-1] + 10
    obs2 = dataclasses.replace(obs, ranges=RobotRanges(np.sort(times), r.object_index, r.range_m, r.sigma_m))
    chain = build_keyframes(obs2)
    assert chain.range_keyframe[0] == 0 and chain.range_keyframe[-1] == len(chain) - 1


@settings(max_examples=50, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-np.pi, np.pi))
def test_pose2_adjoint_matches_gtsam(x, y, th):
    np.testing.assert_allclose(pose2_adjoint(np.array([x, y, th])), gtsam.Pose2(x, y, th).AdjointMap(), atol=1e-12)


# --------------------------------------------------------------------------- pieces


def test_coarse_search_finds_a_noise_free_position():
    obs, gt = loop_observations()
    chain = build_keyframes(obs)
    anchors = chain.poses[chain.range_keyframe, :2]
    r = obs.ranges
    for j in range(len(OBJECTS_XY)):
        m = r.object_index == j
        xy, b, _ = coarse_range_search(anchors[m], r.range_m[m], r.sigma_m[m])
        assert np.linalg.norm(xy - gt.object_xy[j]) < 0.05 and b == 0.0
        xy, b, _ = coarse_range_search(anchors[m], r.range_m[m] + 1.0, r.sigma_m[m], with_bias=True)
        assert np.linalg.norm(xy - gt.object_xy[j]) < 0.3 and b == pytest.approx(1.0, abs=0.3)


def test_coarse_search_rejects_empty_input():
    with pytest.raises(MappingError, match="non-empty"):
        coarse_range_search(np.zeros((0, 2)), np.zeros(0), np.zeros(0))


def test_custom_bias_factor_matches_the_native_one():
    noise = gtsam.noiseModel.Isotropic.Sigma(1, 0.5)
    keys = [X(3), L(1), B(1)]
    custom = gtsam.CustomFactor(noise, keys, partial(error_biased_range, 7.0))
    native = gtsam.RangeFactorWithTransformBias2D(*keys, 7.0, noise, gtsam.Pose2())
    rng = np.random.default_rng(1)
    for _ in range(5):
        v = gtsam.Values()
        v.insert(X(3), gtsam.Pose2(*rng.normal(size=2) * 3, rng.uniform(-np.pi, np.pi)))
        v.insert(L(1), rng.normal(size=2) * 5)
        v.insert(B(1), float(rng.normal()))
        np.testing.assert_allclose(custom.unwhitenedError(v), native.unwhitenedError(v), atol=1e-12)
        a_c, b_c = custom.linearize(v).jacobian()
        a_n, b_n = native.linearize(v).jacobian()
        np.testing.assert_allclose(a_c, a_n, atol=1e-10)
        np.testing.assert_allclose(b_c, b_n, atol=1e-12)


@pytest.mark.parametrize("robust", ["huber", "tukey", "none"])
@pytest.mark.parametrize("bias", ["none", "per-object"])
def test_scale_slope_is_the_derivative_of_the_cost(robust, bias):
    obs, gt = loop_observations(bias_m=0.4, scale=0.03)
    m = FactorGraphMapper(bias=bias, robust=robust)
    chain = build_keyframes(obs)
    n = obs.n_objects
    p = _Problem(obs, chain, np.ones(n, bool), gt.object_xy + 0.3)
    use_bias = bias != "none"
    b0 = {B(j): 0.2 for j in range(n)} if use_bias else {}
    v = gtsam.Values()
    for k in range(len(chain)):
        v.insert(X(k), gtsam.Pose2(*chain.poses[k]))
    for j in range(n):
        v.insert(L(j), gt.object_xy[j] + 0.1 * j)
    for key in b0:
        v.insert(key, 0.35)
    s, eps = 0.02, 1e-6
    slope, curv = m._scale_slope(p, v, use_bias, b0, s)
    hi = m._build_graph(p, use_bias, b0, s + eps).error(v)
    lo = m._build_graph(p, use_bias, b0, s - eps).error(v)
    # the graph holds r / (1 + s) with sigma / (1 + s): the cost in terms of r - (1 + s)(d + b')
    assert slope == pytest.approx((hi - lo) / (2 * eps), rel=1e-4, abs=1e-3)
    assert curv > 0


# --------------------------------------------------------------------------- the mapper


def test_registered_as_graph():
    assert MAPPERS["graph"] is FactorGraphMapper
    assert isinstance(make_mapper("graph", solver="isam2"), FactorGraphMapper)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"solver": "ekf"}, "graph.solver"),
        ({"bias": "yes"}, "graph.bias"),
        ({"robust": "cauchy"}, "graph.robust"),
        ({"init": "delayed"}, "needs solver='isam2'"),
        ({"solver": "isam2", "scale": "shared"}, "needs solver='batch'"),
        ({"keyframe_m": 0.0}, "graph.keyframe_m"),
        ({"robust_k": -1.0}, "graph.robust_k"),
        ({"scale_max": 1.5}, "graph.scale_max"),
        ({"range_scale": 0.5}, "graph.range_scale"),
        ({"isam2_batch": 0}, "isam2_batch"),
    ],
)
def test_rejects_bad_parameters(params, match):
    with pytest.raises(MappingError, match=match):
        FactorGraphMapper(**params)


@pytest.mark.parametrize("solver", ["batch", "isam2"])
@pytest.mark.parametrize("mid_step", [False, True])
def test_noise_free_loop_recovers_objects(solver, mid_step):
    obs, gt = loop_observations(mid_step=mid_step)
    res = FactorGraphMapper(solver=solver).locate(obs)
    assert res.errors(gt).max() < 0.01
    assert res.robot_path.shape == (res.info["n_keyframes"], 3)
    path_truth = obs.poses_at(res.robot_path_time_s)  # noise-free odometry: DR is the truth
    assert np.abs(res.robot_path - path_truth).max() < 0.01


@pytest.mark.parametrize("solver", ["batch", "isam2"])
@pytest.mark.parametrize("bias", ["per-object", "shared"])
def test_known_constant_bias_is_recovered(solver, bias):
    obs, gt = loop_observations(bias_m=1.5)
    res = FactorGraphMapper(solver=solver, bias=bias).locate(obs)
    assert res.errors(gt).max() < 0.01
    est = np.atleast_1d(res.info["bias_m"])
    np.testing.assert_allclose(est, 1.5, atol=0.01)
    assert np.all(np.asarray(np.atleast_1d(res.info["bias_sigma_m"]), float) > 0)


@pytest.mark.parametrize(
    "params",
    [
        {"bias": "per-object", "two_stage": False},
        {"bias": "per-object", "two_stage": False, "init_profile_bias": True},
        {"bias": "shared", "two_stage": False},
        {"solver": "isam2", "init": "delayed", "bias": "per-object"},
        {"solver": "isam2", "bias": "per-object", "isam2_batch": 1, "relinearize_skip": 1},
        {"bias": "per-object", "robust": "tukey"},
        {"bias": "per-object", "robust": "none"},
    ],
)
def test_bias_recovered_by_other_configurations(params):
    obs, gt = loop_observations(bias_m=1.5)
    res = FactorGraphMapper(**params).locate(obs)
    assert res.errors(gt).max() < 0.01
    np.testing.assert_allclose(np.atleast_1d(res.info["bias_m"]), 1.5, atol=0.01)


def test_delayed_isam2_without_bias():
    obs, gt = loop_observations(mid_step=True)
    res = FactorGraphMapper(solver="isam2", init="delayed", delay_m=5.0).locate(obs)
    assert res.errors(gt).max() < 0.01


def test_unmodelled_bias_hurts():
    obs, gt = loop_observations(bias_m=1.5)
    assert FactorGraphMapper(bias="none", scale="none").locate(obs).errors(gt).max() > 0.5


@pytest.mark.parametrize("bias", ["none", "shared"])
def test_range_scale_is_recovered(bias):
    obs, gt = loop_observations(bias_m=0.8 if bias != "none" else 0.0, scale=0.05)
    res = FactorGraphMapper(bias=bias, scale="shared").locate(obs)
    assert res.info["scale"] == pytest.approx(0.05, abs=1e-4)
    assert res.info["scale_sigma"] > 0
    assert res.errors(gt).max() < 0.01
    if bias == "shared":
        assert res.info["bias_m"] == pytest.approx(0.8, abs=0.01)


def test_known_range_scale_with_isam2():
    obs, gt = loop_observations(scale=0.05)
    res = FactorGraphMapper(solver="isam2", range_scale=0.05).locate(obs)
    assert res.errors(gt).max() < 0.01 and res.info["scale"] == 0.05


@pytest.mark.parametrize("solver", ["batch", "isam2"])
def test_object_known_only_through_object_ranges(solver):
    obs, gt = loop_observations(object_ranges=True, robot_ranges_to=np.array([0, 1, 2, 4]))
    res = FactorGraphMapper(solver=solver).locate(obs)
    assert res.errors(gt).max() < 0.01  # object 3 placed from the object-object ranges


def test_unplaceable_object_is_nan():
    obs, gt = loop_observations(robot_ranges_to=np.array([0, 1, 2, 4]))
    res = FactorGraphMapper().locate(obs)
    assert np.all(np.isnan(res.positions[3])) and np.all(np.isnan(res.covariances[3]))
    assert np.nanmax(res.errors(gt)) < 0.01


@pytest.mark.parametrize("solver", ["batch", "isam2"])
@pytest.mark.parametrize("bias", ["none", "per-object"])
def test_marginal_covariances_are_2x2_spd(solver, bias):
    obs, _ = loop_observations(bias_m=0.5)
    res = FactorGraphMapper(solver=solver, bias=bias).locate(obs)
    assert res.covariances.shape == (obs.n_objects, 2, 2)
    for c in res.covariances:
        np.testing.assert_allclose(c, c.T, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(c) > 0)


def test_noisy_loop_is_close_and_covariance_is_plausible():
    obs, gt = loop_observations()
    rng = np.random.default_rng(7)
    r = obs.ranges
    noisy = RobotRanges(r.time_s, r.object_index, r.range_m + rng.normal(0, RANGE_SIGMA_M, len(r)), r.sigma_m)
    res = FactorGraphMapper().locate(dataclasses.replace(obs, ranges=noisy))
    err = res.positions - gt.object_xy
    # Mahalanobis distance of each error under its marginal: chi2(2), 99.9 % < 13.8
    d2 = np.einsum("ni,nij,nj->n", err, np.linalg.inv(res.covariances), err)
    assert np.all(d2 < 13.8) and np.linalg.norm(err, axis=1).max() < 0.6


def test_info_is_json_friendly():
    import json

    obs, gt = loop_observations(bias_m=0.3)
    res = FactorGraphMapper(bias="per-object").locate(obs)
    json.dumps(res.to_json(gt), allow_nan=False)
    assert res.info["solver"] == "batch" and len(res.info["bias_m"]) == obs.n_objects


def test_first_pose_prior_is_tight():
    sig = np.sqrt(np.diag(FIRST_POSE_NOISE.covariance()))
    assert np.all(sig < 1e-3)


def test_custom_bias_factor_gives_the_native_answer():
    obs, _ = loop_observations(bias_m=1.0, every=6)
    native = FactorGraphMapper(bias="shared").locate(obs)
    custom = FactorGraphMapper(bias="shared", bias_factor="custom").locate(obs)
    np.testing.assert_allclose(custom.positions, native.positions, atol=1e-6)
    assert custom.info["bias_m"] == pytest.approx(native.info["bias_m"], abs=1e-6)


def test_graph_started_from_the_mds_map_places_every_object_as_well():
    """init="mds" (issue 10 §3): the objects start from the MDS map; the solve places them all,
    about as well as the per-object grid search does."""
    from wsrn.mapping import make_mapper
    from wsrn.mapping._synthetic import synthetic_problem

    obs, truth = synthetic_problem(60, 60, seed=2, range_sigma_ln=0.1, odometry_noise=0.02, max_range_m=4.0,
                                   internode=True, full_cover=True)
    errs = {}
    for init in ("global", "mds"):
        res = make_mapper("graph", bias="none", scale="none", init=init).locate(obs)
        e = np.abs(res.errors(truth))
        assert np.all(np.isfinite(e))
        errs[init] = float(np.mean(e))
    assert errs["mds"] < 1.5 * errs["global"] + 0.2
    with pytest.raises(MappingError, match="init"):
        make_mapper("graph", init="nowhere")
