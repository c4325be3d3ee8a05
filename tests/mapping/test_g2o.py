"""The factor graph as g2o: what GTSAM's readG2o reads back, and wsrn's range edges."""

from __future__ import annotations

import numpy as np
import pytest

from wsrn.mapping import g2o_text, make_mapper, write_g2o
from wsrn.mapping._g2o import RANGE_SE2_XY_TAG, RANGE_XY_XY_TAG
from wsrn.mapping._graph import build_keyframes
from wsrn.mapping._synthetic import synthetic_problem


@pytest.fixture(scope="module")
def problem():
    obs, truth = synthetic_problem(4, 6, seed=3, range_sigma_ln=0.05, odometry_noise=0.02)
    return obs, truth, make_mapper("graph").locate(obs)


def _lines(text: str, tag: str) -> list[list[str]]:
    return [line.split()[1:] for line in text.splitlines() if line.split()[0] == tag]


def test_gtsam_reads_the_pose_graph_at_the_estimates(problem, tmp_path):
    import gtsam

    obs, _, res = problem
    path = tmp_path / "map.g2o"
    write_g2o(path, obs, res)
    chain = build_keyframes(obs)
    k = len(chain)
    graph, values = gtsam.readG2o(str(path), False)
    assert graph.size() == k - 1  # the odometry; the range edges are wsrn's tags, skipped
    assert values.size() == k + 4
    np.testing.assert_allclose(res.robot_path[:, :2], [[values.atPose2(i).x(), values.atPose2(i).y()]
                                                      for i in range(k)], atol=1e-6)
    sym = gtsam.symbol_shorthand.L
    np.testing.assert_allclose(res.positions, [values.atPoint2(sym(k + j)) for j in range(4)], atol=1e-6)
    for i in range(k - 1):
        f = graph.at(i)
        np.testing.assert_allclose(f.measured().matrix(), gtsam.Pose2(*chain.between[i]).matrix(), atol=1e-7)
        # the noise model is the odometry's covariance (as the mapper's BetweenFactorPose2)
        r = f.noiseModel().R()
        np.testing.assert_allclose(np.linalg.inv(r.T @ r), chain.between_cov[i], rtol=1e-5, atol=1e-12)


def test_range_edges_carry_every_range_and_its_information(problem):
    obs, _, res = problem
    text = g2o_text(obs, res)
    k = len(build_keyframes(obs))
    robot = np.array(_lines(text, RANGE_SE2_XY_TAG), float)
    assert len(robot) == len(obs.ranges)
    np.testing.assert_array_equal(robot[:, 1], k + obs.ranges.object_index)
    np.testing.assert_allclose(robot[:, 2], obs.ranges.range_m, rtol=1e-8)
    np.testing.assert_allclose(robot[:, 3], 1 / obs.ranges.sigma_m ** 2, rtol=1e-8)
    assert robot[:, 0].min() >= 0 and robot[:, 0].max() < k
    pairs = np.array(_lines(text, RANGE_XY_XY_TAG), float)
    assert len(pairs) == len(obs.object_ranges) > 0
    np.testing.assert_allclose(pairs[:, 2], obs.object_ranges.range_m, rtol=1e-8)
    # no comment line (GTSAM stops at one); FIX last
    lines = text.splitlines()
    assert not any(line.startswith("#") for line in lines) and lines[-1] == "FIX 0"


def test_a_mapper_without_a_path_estimate_gets_dead_reckoned_keyframes(problem):
    obs, _, _ = problem
    res = make_mapper("mds").locate(obs)
    chain = build_keyframes(obs)
    poses = np.array(_lines(g2o_text(obs, res), "VERTEX_SE2"), float)
    np.testing.assert_allclose(poses[:, 1:], chain.poses, atol=1e-8)
    # an object the mapper could not place is left out, with its edges
    res.positions[1] = np.nan
    text = g2o_text(obs, res)
    k = len(chain)
    assert [int(v[0]) for v in _lines(text, "VERTEX_XY")] == [k, k + 2, k + 3]
    assert all(int(v[1]) != k + 1 for v in _lines(text, RANGE_SE2_XY_TAG))
    assert all(k + 1 not in (int(v[0]), int(v[1])) for v in _lines(text, RANGE_XY_XY_TAG))
