"""The robot's body: a differential-drive base, its true pose, wheel odometry and true path.

The body executes its motion commands exactly in the world (:attr:`RobotBody.true_path`) while
its wheel odometry measures every increment with noise (:attr:`RobotBody.odometry`). Motion is
integrated in steps of at most :data:`MOTION_STEP_S` with the mid-step model

``x += dd cos(theta + dh / 2)``, ``y += dd sin(theta + dh / 2)``, ``theta += dh``

and each measured increment is ``dd (1 + N(0, s_d))``, ``dh + N(0, sqrt(s_m^2 |dd| + s_s^2))``
(the :class:`~wsrn.world.Robot`'s ``odometry_sigma_*``). After every step ``on_move`` receives
the antenna position, so the robot's radio moves with the body.

Commands: :meth:`RobotBody.drive_straight` (turn in place, then straight, as the paper's robot
drove between stations), :meth:`RobotBody.follow` (a planned path of waypoints,
:func:`follow_steps`), :meth:`RobotBody.turn_to` and :meth:`RobotBody.drive_arc` (for steering on
the camera). :func:`visit_stations` is the radio-only mission's loop: drive to each station in
turn and harvest there.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
import simpy

from wsrn._limits import MAX_RENDEZVOUS_S
from wsrn.errors import ProtocolError
from wsrn.world import Robot

if TYPE_CHECKING:
    from wsrn.protocol._robot import HarvestRecord, RobotNode

__all__ = [
    "RobotBody",
    "visit_stations",
    "plan_rendezvous",
    "follow_steps",
    "MOTION_STEP_S",
    "GOAL_TOLERANCE_M",
    "LOOKAHEAD_M",
    "TURN_IN_PLACE_RAD",
]

#: Motion updates of the body (and of the robot's antenna position) while it moves.
MOTION_STEP_S = 0.1
#: :meth:`RobotBody.follow` stops this close to the last waypoint.
GOAL_TOLERANCE_M = 0.02
#: Pure-pursuit lookahead along the current path segment.
LOOKAHEAD_M = 0.3
#: Above this heading error to the lookahead point the follower turns in place.
TURN_IN_PLACE_RAD = 0.5
#: An intermediate waypoint is passed when the robot is this close to it (or beyond it).
WAYPOINT_SWITCH_M = 0.05
#: The follower gives up after this many times the straight-line time (a guard, never reached).
_MAX_STEPS_FACTOR = 20


def _wrap(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return float(np.angle(np.exp(1j * a)))


def _integrate(pose: np.ndarray, dd: float, dh: float) -> np.ndarray:
    """One mid-step differential-drive increment: distance ``dd`` and heading change ``dh``."""
    x, y, th = pose
    mid = th + 0.5 * dh
    return np.array([x + dd * math.cos(mid), y + dd * math.sin(mid), th + dh])


class RobotBody:
    """The robot's differential-drive base: true pose, wheel odometry, true path.

    Parameters
    ----------
    env : simpy.Environment
    robot : wsrn.world.Robot
        Start pose, speed and turn-rate limits, antenna height, odometry noise.
    odometry_rng : numpy.random.Generator
        Draws the odometry noise (two normals per step, when the sigmas are > 0).
    on_move : callable(xyz), optional
        Called after every motion step with the antenna position ``(x, y, antenna_height_m)``.

    Attributes
    ----------
    pose : (3,) array
        True ``(x, y, heading)``.
    odometry : list of (time_s, delta_dist_m, delta_heading_rad)
        Measured increments, one per motion step.
    true_path : list of (time_s, x, y, heading)
        The true pose at the start and after every motion step.
    velocity : (v_m_s, omega_rad_s)
        Of the motion step in progress; ``(0, 0)`` while the body stands.
    """

    def __init__(
        self,
        env: simpy.Environment,
        robot: Robot,
        odometry_rng: np.random.Generator,
        on_move: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        self.env = env
        self.robot = robot
        self.rng = odometry_rng
        self.on_move = on_move
        self.pose = np.array(robot.start, dtype=float)
        self.odometry: list[tuple[float, float, float]] = []
        self.true_path: list[tuple[float, float, float, float]] = [(env.now, *self.pose)]
        self.velocity: tuple[float, float] = (0.0, 0.0)

    # -- one step -----------------------------------------------------------------------------
    def _move(self, dt: float, dd: float, dh: float) -> Generator[simpy.Event, Any, None]:
        """Spend ``dt`` moving, then apply the increment (the pose changes at the step's end)."""
        self.velocity = (dd / dt, dh / dt) if dt > 0 else (0.0, 0.0)
        yield self.env.timeout(dt)
        self._step(dd, dh)

    def _step(self, dd: float, dh: float) -> None:
        """Apply one true motion increment (mid-step model) and log its noisy odometry."""
        rb, rng = self.robot, self.rng
        self.pose = _integrate(self.pose, dd, dh)
        if self.on_move is not None:
            self.on_move(np.array([self.pose[0], self.pose[1], rb.antenna_height_m]))
        sd = rb.odometry_sigma_dist_frac * abs(dd)
        sh = math.sqrt(rb.odometry_sigma_heading_rad_per_m**2 * abs(dd) + rb.odometry_sigma_heading_rad_per_step**2)
        meas_d = dd + (float(rng.normal(0.0, sd)) if sd > 0 else 0.0)
        meas_h = dh + (float(rng.normal(0.0, sh)) if sh > 0 else 0.0)
        self.odometry.append((self.env.now, meas_d, meas_h))
        self.true_path.append((self.env.now, *self.pose))

    # -- turn in place, then straight -----------------------------------------------------------
    def _leg(self, target: np.ndarray) -> tuple[float, float]:
        delta = target - self.pose[:2]
        dist = float(np.hypot(*delta))
        turn = 0.0 if dist < 1e-9 else _wrap(float(np.arctan2(delta[1], delta[0]) - self.pose[2]))
        return dist, turn

    def leg_time(self, target_xy: np.ndarray) -> float:
        """How long :meth:`drive_straight` takes to reach ``target_xy``: turn in place, then drive."""
        dist, turn = self._leg(np.asarray(target_xy, float))
        return abs(turn) / self.robot.turn_rate_rad_s + dist / self.robot.speed_m_s

    def _turn(self, turn: float) -> Generator[simpy.Event, Any, None]:
        rb = self.robot
        steps = max(1, math.ceil(abs(turn) / rb.turn_rate_rad_s / MOTION_STEP_S))
        for _ in range(steps):
            yield from self._move(abs(turn) / rb.turn_rate_rad_s / steps, 0.0, turn / steps)

    def drive_straight(self, target_xy: np.ndarray) -> Generator[simpy.Event, Any, None]:
        """Turn in place to face ``target_xy`` (shorter way), then drive straight to it.

        At the turn rate and the cruise speed, in equal steps of at most :data:`MOTION_STEP_S`.
        """
        rb = self.robot
        dist, turn = self._leg(np.asarray(target_xy, float))
        if turn:
            yield from self._turn(turn)
        if dist > 0:
            steps = max(1, math.ceil(dist / rb.speed_m_s / MOTION_STEP_S))
            for _ in range(steps):
                yield from self._move(dist / rb.speed_m_s / steps, dist / steps, 0.0)
        self.velocity = (0.0, 0.0)

    def turn_to(self, heading: float) -> Generator[simpy.Event, Any, None]:
        """Turn in place (the shorter way, at the turn rate) to the absolute ``heading`` (rad)."""
        turn = _wrap(float(heading) - float(self.pose[2]))
        if turn:
            yield from self._turn(turn)
        self.velocity = (0.0, 0.0)

    def drive_arc(self, v: float, omega: float, duration: float) -> Generator[simpy.Event, Any, None]:
        """Drive at speed ``v`` (m/s) and turn rate ``omega`` (rad/s) for ``duration`` s.

        ``v`` and ``omega`` are clipped to the robot's ``speed_m_s`` and ``turn_rate_rad_s``;
        the motion is split into equal steps of at most :data:`MOTION_STEP_S`.
        """
        if duration < 0 or not math.isfinite(duration):
            raise ValueError(f"duration must be finite and >= 0, got {duration}")
        rb = self.robot
        v = float(np.clip(v, -rb.speed_m_s, rb.speed_m_s))
        omega = float(np.clip(omega, -rb.turn_rate_rad_s, rb.turn_rate_rad_s))
        if duration > 0 and (v or omega):
            steps = max(1, math.ceil(duration / MOTION_STEP_S))
            dt = duration / steps
            for _ in range(steps):
                yield from self._move(dt, v * dt, omega * dt)
        self.velocity = (0.0, 0.0)

    # -- path following -----------------------------------------------------------------------
    def follow(self, path: np.ndarray, speed_m_s: float | None = None) -> Generator[simpy.Event, Any, None]:
        """Follow the waypoints ``path`` ((k, 2) array) to within :data:`GOAL_TOLERANCE_M` of the last.

        The control law is :func:`follow_steps`; ``speed_m_s`` (default: the robot's) is the
        cruise speed, at most the robot's.
        """
        for dt, dd, dh in follow_steps(self.pose, path, self.robot, speed_m_s):
            yield from self._move(dt, dd, dh)
        self.velocity = (0.0, 0.0)

    def follow_time(self, path: np.ndarray, speed_m_s: float | None = None) -> float:
        """How long :meth:`follow` takes from the current pose (exact: the true motion is noise-free)."""
        return float(sum(dt for dt, _, _ in follow_steps(self.pose, path, self.robot, speed_m_s)))


def follow_steps(
    pose: np.ndarray, path: np.ndarray, robot: Robot, speed_m_s: float | None = None
) -> Iterator[tuple[float, float, float]]:
    """The path follower's motion steps ``(dt, dd, dh)`` from ``pose`` along ``path``.

    A pure-pursuit controller on the current segment: the lookahead point lies
    :data:`LOOKAHEAD_M` ahead of the robot's projection on the segment, never beyond the
    segment's end waypoint, so the robot cuts no corner of the path (the planner's path
    hugs the inflated obstacles on the inside of its bends). Where the heading error to the
    lookahead point exceeds :data:`TURN_IN_PLACE_RAD` the robot turns in place; otherwise it
    drives the arc through the lookahead point, curvature ``kappa = 2 sin(alpha) / L``
    (Coulter 1992), at the cruise speed reduced so that ``|v kappa|`` stays within the turn
    rate and the last step ends on the goal. An intermediate waypoint is passed within
    :data:`WAYPOINT_SWITCH_M` of it or once the robot's projection reaches it; the follower
    stops after the step meant to end on the last waypoint, or without turning on the spot
    once within :data:`GOAL_TOLERANCE_M` of it.

    Parameters
    ----------
    pose : (3,) array
        Start ``(x, y, heading)``; not modified.
    path : (k, 2) array
        Waypoints; the first may be the start itself.
    robot : wsrn.world.Robot
        Speed and turn-rate limits.
    speed_m_s : float, optional
        Cruise speed, at most ``robot.speed_m_s`` (default).

    Yields
    ------
    (dt, dd, dh) : float
        Step duration (at most :data:`MOTION_STEP_S`), distance and heading change, integrated
        with the mid-step model.

    References
    ----------
    R. C. Coulter, "Implementation of the Pure Pursuit Path Tracking Algorithm", CMU-RI-TR-92-01, 1992.
    """
    pts = np.asarray(path, float).reshape(-1, 2)
    if len(pts) == 0:
        return
    v_max = robot.speed_m_s if speed_m_s is None else float(speed_m_s)
    if not 0 < v_max <= robot.speed_m_s + 1e-12:
        raise ValueError(f"speed_m_s must be in (0, {robot.speed_m_s}], got {speed_m_s}")
    w_max = robot.turn_rate_rad_s
    pose = np.array(pose, float)
    goal = pts[-1]
    seg_len = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    total = float(np.hypot(*(goal - pose[:2]))) + float(seg_len.sum())
    turns = (len(pts) + 1) * math.ceil(math.pi / w_max / MOTION_STEP_S)
    max_steps = _MAX_STEPS_FACTOR * (math.ceil(total / v_max / MOTION_STEP_S) + turns)
    seg = 0  # current segment: pts[seg] -> pts[seg + 1]
    landed = False  # the last step was meant to end on the goal
    for _ in range(max_steps):
        xy = pose[:2]
        to_goal = float(np.hypot(*(goal - xy)))
        if to_goal <= GOAL_TOLERANCE_M and (landed or to_goal <= 1e-9):
            return
        # pass waypoints already reached
        while seg < len(pts) - 1:
            a, b = pts[seg], pts[seg + 1]
            length = seg_len[seg]
            s = float(np.dot(xy - a, b - a) / length) if length > 0 else 0.0
            if seg + 1 < len(pts) - 1 and (s >= length or float(np.hypot(*(b - xy))) <= WAYPOINT_SWITCH_M):
                seg += 1
                continue
            break
        if seg < len(pts) - 1 and seg_len[seg] > 0:
            a, b = pts[seg], pts[seg + 1]
            u = (b - a) / seg_len[seg]
            s = float(np.clip(np.dot(xy - a, u), 0.0, seg_len[seg]))
            carrot = a + u * min(seg_len[seg], s + LOOKAHEAD_M)
        else:
            carrot = goal
        d = carrot - xy
        dist_c = float(np.hypot(*d))
        if dist_c < 1e-12:  # on the carrot (the end of a zero-length segment): aim at the goal
            d, dist_c = goal - xy, to_goal
        alpha = _wrap(math.atan2(d[1], d[0]) - float(pose[2]))
        if abs(alpha) > TURN_IN_PLACE_RAD:
            if to_goal <= GOAL_TOLERANCE_M:
                return  # close enough: no turning on the spot for the last centimetres
            dt = min(MOTION_STEP_S, abs(alpha) / w_max)
            dd, dh = 0.0, math.copysign(w_max * dt, alpha)
        else:
            kappa = 2.0 * math.sin(alpha) / dist_c
            v = v_max if kappa == 0 else min(v_max, w_max / abs(kappa))
            dt = MOTION_STEP_S
            if v * dt >= to_goal:  # the last step ends on the goal
                dt, landed = to_goal / v, True
            dd, dh = v * dt, v * kappa * dt
        pose = _integrate(pose, dd, dh)
        yield dt, dd, dh
    raise RuntimeError("path follower did not converge")  # pragma: no cover - a bug if reached


def plan_rendezvous(node: RobotNode, drive_s: float, wait_s: float) -> None:
    """Plan the next rendezvous ``drive_s + wait_s`` from now, within what a SYNC can carry.

    A SYNC's rendezvous is a 32-bit count of microseconds (4294 s); a longer drive is refused
    with an error naming the user's fields rather than failing as the frame is built.
    """
    ahead = float(drive_s) + float(wait_s)
    if not ahead <= MAX_RENDEZVOUS_S - 1.0:
        raise ProtocolError(
            f"the next station is {drive_s:.0f} s of driving away; with protocol.discovery.rendezvous_wait_cycles "
            f"* tc_s = {wait_s:g} s the rendezvous lies {ahead:.0f} s ahead, beyond the {MAX_RENDEZVOUS_S:.0f} s a "
            "SYNC can carry: add stations between (robot.stations), or raise robot.speed_m_s")
    node.rendezvous.plan(node.env.now + drive_s + wait_s)  # summed as before: the same bytes


def visit_stations(
    node: RobotNode,
    body: RobotBody,
    stations: np.ndarray,
    on_station: Callable[[int, HarvestRecord], None] | None = None,
) -> Generator[simpy.Event, Any, None]:
    """Drive through ``stations`` ((m, 2) array), discovering and harvesting at each.

    The body turns in place to face the next station, then drives straight to it
    (:meth:`RobotBody.drive_straight`); the node answers HELLOs on the way with the next
    station's rendezvous, planned as the drive's duration plus ``rendezvous_wait_cycles * Tc``
    of listening, and harvests on arrival (:meth:`~wsrn.protocol.RobotNode.harvest`).
    """
    d = node.params.discovery
    wait = d.rendezvous_wait_cycles * d.tc_s
    env = node.env
    # Rendezvous for the first station: after the drive there plus one listening window.
    plan_rendezvous(node, body.leg_time(stations[0]), wait)
    for k, st in enumerate(stations):
        yield from body.drive_straight(np.asarray(st, float))
        node.station = k
        node.station_times.append(env.now)
        rec = yield from node.harvest(k)
        if k + 1 < len(stations):
            plan_rendezvous(node, body.leg_time(stations[k + 1]), wait)
        else:
            node.rendezvous.target_s = None
        if on_station is not None:
            on_station(k, rec)
