"""The robot's body: drive_straight as before the move, the path follower, odometry, limits."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import simpy

from wsrn.mission._body import GOAL_TOLERANCE_M, MOTION_STEP_S, RobotBody, follow_steps
from wsrn.world import Robot

ROBOT = Robot(start=(0.3, 1.4, 0.0), stations=((1.0, 1.4),), antenna_height_m=0.4)
QUIET = replace(ROBOT, odometry_sigma_dist_frac=0.0, odometry_sigma_heading_rad_per_m=0.0,
                odometry_sigma_heading_rad_per_step=0.0)
SEED = 7
TARGETS = [(1.0, 1.4), (1.0, 1.4), (3.0, 2.6), (0.5, 0.5), (0.5, 3.5), (4.0, 3.5 + 1e-12), (4.0, 0.2)]


def _run(body: RobotBody, gen) -> None:
    body.env.process(gen)
    body.env.run()


def _old_drive(targets, robot: Robot, rng: np.random.Generator):
    """The robot node's ``_drive_to``/``_step`` before the body moved out of it, verbatim maths."""
    env = simpy.Environment()
    pose = np.array(robot.start, dtype=float)
    odometry, true_path, moves = [], [(env.now, *pose)], []

    def step(dd, dh):
        nonlocal pose
        x, y, th = pose
        mid = th + 0.5 * dh
        pose = np.array([x + dd * math.cos(mid), y + dd * math.sin(mid), th + dh])
        moves.append(np.array([pose[0], pose[1], robot.antenna_height_m]))
        sd = robot.odometry_sigma_dist_frac * abs(dd)
        sh = math.sqrt(robot.odometry_sigma_heading_rad_per_m**2 * abs(dd)
                       + robot.odometry_sigma_heading_rad_per_step**2)
        meas_d = dd + (float(rng.normal(0.0, sd)) if sd > 0 else 0.0)
        meas_h = dh + (float(rng.normal(0.0, sh)) if sh > 0 else 0.0)
        odometry.append((env.now, meas_d, meas_h))
        true_path.append((env.now, *pose))

    def drive():
        for t in targets:
            target = np.asarray(t, float)
            delta = target - pose[:2]
            dist = float(np.hypot(*delta))
            turn = 0.0 if dist < 1e-9 else float(np.angle(np.exp(1j * (np.arctan2(delta[1], delta[0]) - pose[2]))))
            if turn:
                steps = max(1, math.ceil(abs(turn) / robot.turn_rate_rad_s / MOTION_STEP_S))
                for _ in range(steps):
                    yield env.timeout(abs(turn) / robot.turn_rate_rad_s / steps)
                    step(0.0, turn / steps)
            if dist > 0:
                steps = max(1, math.ceil(dist / robot.speed_m_s / MOTION_STEP_S))
                for _ in range(steps):
                    yield env.timeout(dist / robot.speed_m_s / steps)
                    step(dist / steps, 0.0)

    env.process(drive())
    env.run()
    return odometry, true_path, moves


def test_drive_straight_reproduces_the_old_implementation():
    odo, path, moves = _old_drive(TARGETS, ROBOT, np.random.default_rng(SEED))
    env = simpy.Environment()
    got: list[np.ndarray] = []
    body = RobotBody(env, ROBOT, np.random.default_rng(SEED), on_move=got.append)
    leg_times = []

    def drive():
        for t in TARGETS:
            leg_times.append((env.now, body.leg_time(t)))
            yield from body.drive_straight(t)

    _run(body, drive())
    assert body.odometry == odo  # bit for bit: same noise draws in the same order
    assert body.true_path == path
    assert len(got) == len(moves) and all(np.array_equal(a, b) for a, b in zip(got, moves))
    ends = [t for t, _ in leg_times[1:]] + [env.now]
    for (t0, dur), t1 in zip(leg_times, ends):
        assert t1 - t0 == pytest.approx(dur, abs=1e-9)
    assert body.velocity == (0.0, 0.0)


def _dead_reckon(start, odometry) -> np.ndarray:
    pose = np.array(start, float)
    out = [pose.copy()]
    for _, dd, dh in odometry:
        mid = pose[2] + 0.5 * dh
        pose = pose + np.array([dd * math.cos(mid), dd * math.sin(mid), dh])
        out.append(pose.copy())
    return np.array(out)


PATHS = [
    np.array([[0.3, 1.4], [2.0, 1.4], [2.0, 3.0], [5.0, 3.2]]),  # right-angle bends
    np.array([[1.0, 1.0], [1.5, 1.2], [1.7, 1.0], [1.0, 0.4]]),  # sharp turns, short legs
    np.array([[-1.0, 1.4]]),  # goal behind the robot
    np.array([[0.3, 1.4], [0.3, 1.4], [3.0, 1.4]]),  # repeated waypoint
]


@pytest.mark.parametrize("path", PATHS, ids=["bends", "sharp", "behind", "repeated"])
def test_follow_reaches_the_goal_within_the_limits(path):
    env = simpy.Environment()
    body = RobotBody(env, QUIET, np.random.default_rng(SEED))
    expected = body.follow_time(path)
    _run(body, body.follow(path))
    assert float(np.hypot(*(body.pose[:2] - path[-1]))) <= GOAL_TOLERANCE_M
    assert env.now == pytest.approx(expected, abs=1e-9)
    tp = np.array(body.true_path)
    dt = np.diff(tp[:, 0])
    dist = np.hypot(*np.diff(tp[:, 1:3], axis=0).T)
    dh = np.abs(np.diff(tp[:, 3]))
    assert np.all(dt > 0) and np.all(dt <= MOTION_STEP_S + 1e-12)
    assert np.all(dist <= QUIET.speed_m_s * dt + 1e-12)
    assert np.all(dh <= QUIET.turn_rate_rad_s * dt + 1e-12)
    # zero noise: the dead-reckoned odometry is the true path
    np.testing.assert_allclose(_dead_reckon(QUIET.start, body.odometry), tp[:, 1:], atol=1e-9, rtol=0)


def test_follow_at_a_lower_speed_and_its_validation():
    path = np.array([[3.0, 1.4]])
    env = simpy.Environment()
    body = RobotBody(env, QUIET, np.random.default_rng(SEED))
    _run(body, body.follow(path, speed_m_s=0.1))
    assert env.now == pytest.approx((3.0 - 0.3) / 0.1, rel=1e-9)
    with pytest.raises(ValueError, match="speed_m_s"):
        list(follow_steps(body.pose, path, QUIET, speed_m_s=2 * QUIET.speed_m_s))


def test_turn_to_and_drive_arc_respect_the_limits_and_dead_reckon():
    env = simpy.Environment()
    body = RobotBody(env, QUIET, np.random.default_rng(SEED))
    seen: list[tuple[float, float]] = []

    def watch():
        while True:
            yield env.timeout(0.05)
            seen.append(body.velocity)

    def moves():
        yield from body.turn_to(math.radians(170.0))
        yield from body.turn_to(math.radians(-170.0))  # the shorter way: +20 degrees
        yield from body.drive_arc(10.0, 10.0, 1.0)  # clipped to 0.3 m/s, 0.8 rad/s
        yield from body.drive_arc(-0.2, 0.0, 0.55)

    env.process(watch())
    env.process(moves())
    env.run(until=20.0)
    assert env.now == 20.0 and body.velocity == (0.0, 0.0)
    t_turn = math.radians(170.0) / QUIET.turn_rate_rad_s + math.radians(20.0) / QUIET.turn_rate_rad_s
    assert body.true_path[-1][0] == pytest.approx(t_turn + 1.55, abs=1e-9)
    vs = np.array(seen)
    assert np.all(np.abs(vs[:, 0]) <= QUIET.speed_m_s + 1e-12)
    assert np.all(np.abs(vs[:, 1]) <= QUIET.turn_rate_rad_s + 1e-12)
    assert np.any(vs[:, 0] > 0.29) and np.any(vs[:, 0] < -0.19) and np.all(vs[-10:] == 0.0)
    tp = np.array(body.true_path)
    np.testing.assert_allclose(_dead_reckon(QUIET.start, body.odometry), tp[:, 1:], atol=1e-9, rtol=0)
    # heading: +170 deg, then +20 deg (not -340), then +0.8 rad on the arc
    assert tp[-1, 3] == pytest.approx(math.radians(190.0) + 0.8, abs=1e-9)
    with pytest.raises(ValueError, match="duration"):
        next(body.drive_arc(0.1, 0.0, -1.0))


def test_noisy_odometry_is_drawn_from_the_given_generator():
    path = PATHS[0]
    a = RobotBody(simpy.Environment(), ROBOT, np.random.default_rng(SEED))
    b = RobotBody(simpy.Environment(), ROBOT, np.random.default_rng(SEED))
    c = RobotBody(simpy.Environment(), ROBOT, np.random.default_rng(SEED + 1))
    for body in (a, b, c):
        _run(body, body.follow(path))
    assert a.odometry == b.odometry and a.true_path == c.true_path  # the noise never moves the body
    assert a.odometry != c.odometry


def test_follower_stays_on_the_free_floor_of_the_indoor_scenario():
    from wsrn.mission._planner import OccupancyGrid, plan_path
    from wsrn.world import builtin_scenario

    sc = builtin_scenario("indoor")
    grid = OccupancyGrid.from_scenario(sc)
    cands = grid.free_points(0.5)
    picks = cands[np.random.default_rng(SEED).choice(len(cands), 8, replace=False)]
    goals = [np.array(s, float) for s in sc.robot.stations if grid.is_free(np.array(s, float))] + list(picks)
    env = simpy.Environment()
    body = RobotBody(env, sc.robot, np.random.default_rng(SEED))
    errors = []

    def tour():
        for goal in goals:
            yield from body.follow(plan_path(grid, body.pose[:2], goal))
            errors.append(float(np.hypot(*(body.pose[:2] - goal))))

    _run(body, tour())
    assert len(errors) == len(goals) and max(errors) <= GOAL_TOLERANCE_M
    tp = np.array(body.true_path)[:, 1:3]
    f = np.linspace(0.0, 1.0, 11)[:, None, None]
    dense = (tp[:-1][None] + f * np.diff(tp, axis=0)[None]).reshape(-1, 2)  # between the steps too
    assert np.all(grid.is_free(dense))
    lx, ly = sc.environment.size_m[:2]
    clear = np.minimum.reduce([dense[:, 0], dense[:, 1], lx - dense[:, 0], ly - dense[:, 1]])
    for ob in sc.obstacles:
        dx = np.maximum(0.0, np.maximum(ob.lo[0] - dense[:, 0], dense[:, 0] - ob.hi[0]))
        dy = np.maximum(0.0, np.maximum(ob.lo[1] - dense[:, 1], dense[:, 1] - ob.hi[1]))
        clear = np.minimum(clear, np.hypot(dx, dy))
    assert clear.min() >= sc.robot.radius_m  # the robot's disc touches no obstacle and no wall
