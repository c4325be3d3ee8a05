"""The mission: the robot as a whole, discovering, mapping and approaching smart objects.

:class:`Mission` builds the simulated world (channel, medium, one mote per smart object with
its descriptor cloud in flash, the robot's mote, its body, its stereo camera) and runs the
paper's system as one SimPy process, one generator per phase:

1. **discover** (§2): the robot listens at its start for a full ON-OFF cycle, answering every
   HELLO with a SYNC whose Rendezvous Time points at its first harvest; it keeps answering
   HELLOs for the whole mission (objects out of range are picked up later).
2. **map** (§3): harvest at a station (multichannel RSSI rounds), feed the online map
   (:class:`~wsrn.mapping.OnlineRangeMap`, iSAM2), choose the next station, drive there on a
   collision-free path of the floor plan, repeat until the station budget is spent.
   ``explore="information"`` chooses the free-floor candidate with the largest expected drop
   of the map's log-det uncertainty per metre driven (:meth:`Mission.choose_station`);
   ``explore="path"`` takes the scenario's stations in order, driving as the paper's robot
   did (turn in place, straight line).
3. **approach** (§4), for each target in turn (nearest first, or ``target``): drive to a
   viewpoint at ``view_distance_m`` from the mapped estimate, fetch the object's descriptor
   cloud over the radio (DESCRIPTOR_REQUEST/DATA), look for it (turning to scan where it is not
   in view), recognise it in consecutive stereo frames rendered from the robot's true pose
   (with motion blur while it moves, and the scene's light), turn the stereo distance and
   bearing into a position in the map frame and add it to the map as a measurement (the
   paper's camera fix), then approach it to the interaction distance, steering on the
   detection. Every phase is bounded in simulated time; a target that cannot be reached ends
   with its outcome and reason and the mission goes on.

Motion model: the body executes its commands exactly in the world (the true path) while its
wheel odometry measures them with noise (as in the radio-only runs); what the robot knows of
its pose is the online map's estimate composed with the odometry since. Paths are followed in
the floor plan's frame, as a robot that localises on its floor plan (walls, obstacles) would
drive them: a station is reached where it was planned, and the radio map and the camera fixes
are placed from the *estimated* pose. The approach is commanded relative to the visual fix,
in the robot's own frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import simpy

from wsrn.errors import ScenarioError, WsrnError
from wsrn.mission._body import plan_rendezvous
from wsrn.mission._config import RunConfig
from wsrn.mission._planner import path_length
from wsrn.mission._result import MissionResult, ObjectOutcome, PhaseSpan, StationVisit

__all__ = ["Mission", "MissionError", "run_mission"]


#: The visual phase searches for an object whose radio posterior's largest std is at most this.
MAX_SEARCH_STD_M = 3.0
#: Period of the pose records in the mission log (simulated seconds).
POSE_LOG_S = 0.5
#: A candidate station keeps this much room (beyond the robot's radius) from a mapped object.
OBJECT_CLEARANCE_M = 0.15


class MissionError(WsrnError):
    """The mission cannot be run as configured (e.g. a --target no object carries)."""


@dataclass
class _Fix:
    """A visual fix of the target, in the robot's frame and in the map frame."""

    t: float
    xy_map: np.ndarray  # object centre in the map frame (estimated robot pose composed with the fix)
    surface_robot: np.ndarray  # the object's visible surface point in the robot frame (x fwd, y left)
    range_m: float
    bearing_rad: float
    sigma_range_m: float
    sigma_bearing_rad: float
    fix: Any = None  # the VisualFix
    images: tuple[np.ndarray, np.ndarray] | None = None


def _compose(pose: np.ndarray, dd: np.ndarray, dh: np.ndarray) -> np.ndarray:
    """Dead-reckon from ``pose`` through odometry increments (mid-step model)."""
    x, y, th = (float(v) for v in pose)
    for d, h in zip(dd, dh):
        mid = th + 0.5 * h
        x += d * math.cos(mid)
        y += d * math.sin(mid)
        th += h
    return np.array([x, y, th])


class Mission:
    """One autonomous mission on a scenario (see the module docstring).

    Parameters
    ----------
    config : RunConfig
        Scenario, protocol, loss, mission, camera and vision parameters.
    seed : int
        Everything random derives from it: the same seed gives the same mission, bit for bit.
    pcap : PcapWriter, optional
        Receives every frame on air.
    log : MissionLog, optional
        Receives poses, estimates, radio events, frames and detections (for the MCAP and the
        report).
    ranging : PathLossModel, optional
        The robot's ranging model (eq. 1); default: calibrated on separate runs of the same
        scenario (:func:`calibration_model`).
    progress : callable(str), optional
        Told what the mission is doing (one short line per step).
    clouds : dict, optional
        What each mote stores, by object id (bytes; ``b""`` or a missing id: no cloud); default
        each object's :func:`~wsrn.camera.object_cloud` from its look.
    fault : callable(sender, receiver, mpdu, t_start) -> bool, optional
        Fault injection passed to the :class:`~wsrn.radio.Medium` (True drops the frame).
    """

    def __init__(self, config: RunConfig, seed: int, *, pcap: Any = None, log: Any = None, ranging: Any = None,
                 progress: Callable[[str], None] | None = None, clouds: dict[str, bytes] | None = None,
                 fault: Callable[[str, str, bytes, float], bool] | None = None) -> None:
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.config = config
        self.seed = int(seed)
        self.scenario = config.resolve_scenario()
        if not self.scenario.objects:
            raise ScenarioError(f"scenario {self.scenario.name!r}: objects: a mission needs at least one smart object, "
                                "got none")
        self.params = config.mission
        self.pcap = pcap
        self.log = log
        self._cloud_override = clouds
        self._fault = fault
        self.progress = progress or (lambda msg: None)
        sc = self.scenario
        budget = self.params.stations or len(sc.robot.stations)
        self.station_budget = int(budget)
        if self.params.target and self.params.target not in {o.name for o in sc.objects}:
            raise MissionError(f"--target {self.params.target!r}: no object of that name in scenario {sc.name!r} "
                               f"(objects: {', '.join(sorted({o.name for o in sc.objects}))})")
        if ranging is None:
            from wsrn.mission._calibration import calibration_model

            ranging = calibration_model(config, exclude_seed=self.seed)
        self.model = ranging
        self.phases: list[PhaseSpan] = []
        self.visits: list[StationVisit] = []
        self.outcomes: dict[str, ObjectOutcome] = {o.id: ObjectOutcome(o.id, o.name) for o in sc.objects}
        self._online: Any = None
        self._kf_odo_index = 0  # odometry entries consumed by the online map's keyframes
        self._map_version = 0
        self._explored: list[tuple[float, float]] = []  # where the robot listened while discovering
        self._dr_version = -1
        self._dr_pose = np.array(self.scenario.robot.start, float)
        self._dr_index = 0

    # ------------------------------------------------------------------ world
    def _build(self) -> Any:
        from wsrn.mission._radio_run import build_radio_world

        ss = np.random.SeedSequence(self.seed)
        clouds = self._clouds() if self.params.until == "approach" else {}
        world = build_radio_world(self.scenario, self.config, ss, pcap=self.pcap, fault=self._fault, clouds=clouds)
        (self._camera_seq,) = ss.spawn(1)  # after the radio world's six: the camera's noise
        from wsrn.mission._security import install_link_security

        # [security] and [attack] (None without them: nothing installed, nothing drawn)
        self.guard = install_link_security(world, self.scenario, self.config, ss)
        from wsrn.mission._faults import install_faults

        # [faults] (None without it: nothing installed, nothing drawn)
        self.faults = install_faults(world, self.config, ss)
        return world

    def _clouds(self) -> dict[str, bytes]:
        """Each object's descriptor cloud, as the bytes its mote stores."""
        from wsrn.camera import appearances_for, object_cloud

        apps = appearances_for(self.scenario, self.config.camera.coil_dir or None)
        self._appearances = apps
        if self._cloud_override is not None:
            return dict(self._cloud_override)
        out = {}
        for obj, app in zip(self.scenario.objects, apps):
            self.progress(f"cloud of {obj.name}")
            out[obj.id] = object_cloud(app, name=obj.name, f_px=self.config.camera.f_px).to_bytes()
        return out

    # ------------------------------------------------------------------ bookkeeping
    def _phase(self, name: str, start: float, target: str | None = None, outcome: str | None = None) -> None:
        end = float(self.w.env.now)
        self.phases.append(PhaseSpan(name, float(start), end, target, outcome))
        if target is not None and target in self.outcomes:
            ph = self.outcomes[target].phase_s
            ph[name] = ph.get(name, 0.0) + end - float(start)
        if self.log is not None:
            self.log.phase(name, float(start), end, target=target, outcome=outcome)

    def _log_pose(self) -> None:
        if self.log is not None:
            self.log.pose(float(self.w.env.now), np.array(self.w.body.pose, float), self.estimated_pose())

    def estimated_pose(self) -> np.ndarray:
        """What the robot knows of its pose: the last keyframe's estimate plus odometry since.

        Dead-reckoned incrementally; the base is re-read from the map after each update.
        """
        odo = self.w.body.odometry
        if self._dr_version != self._map_version:
            if self._online is None or self._online.n_stations == 0:
                base, start = np.array(self.scenario.robot.start, float), 0
            else:
                base, start = np.asarray(self._online.estimate().pose, float), self._kf_odo_index
            self._dr_pose, self._dr_index, self._dr_version = base, start, self._map_version
        if len(odo) > self._dr_index:
            arr = np.asarray(odo[self._dr_index:], float)
            self._dr_pose = _compose(self._dr_pose, arr[:, 1], arr[:, 2])
            self._dr_index = len(odo)
        return self._dr_pose.copy()

    def update_map(self) -> None:
        """One online-map update (iSAM2) with everything added since the last."""
        self._online.update()
        self._map_version += 1

    def _pose_logger(self) -> Generator[simpy.Event, Any, None]:
        """The robot's true and estimated pose into the mission log, every POSE_LOG_S."""
        while True:
            self._log_pose()
            yield self.w.env.timeout(POSE_LOG_S)

    # ------------------------------------------------------------------ map
    def _new_online_map(self) -> Any:
        from wsrn.mapping import OnlineRangeMap

        sc = self.scenario
        size = sc.environment.size_m
        rb = sc.robot
        params = replace(self.config.online, sigma_dist_frac=rb.odometry_sigma_dist_frac,
                         sigma_heading_rad_per_m=rb.odometry_sigma_heading_rad_per_m,
                         sigma_heading_rad_per_step=rb.odometry_sigma_heading_rad_per_step)
        return OnlineRangeMap(self.model, (), bounds=((0.0, 0.0), (float(size[0]), float(size[1]))),
                              start_pose=tuple(float(v) for v in sc.robot.start), params=params)

    def _odometry_since_keyframe(self) -> np.ndarray:
        odo = self.w.body.odometry[self._kf_odo_index:]
        self._kf_odo_index = len(self.w.body.odometry)
        return np.asarray(odo, float).reshape(-1, 3)[:, 1:3]

    def _keyframe(self) -> int:
        """A new keyframe of the online map at the robot's current pose."""
        return int(self._online.add_station(self._odometry_since_keyframe()))

    def _feed_map(self, station: int, rec: Any) -> None:
        """Give the online map this station's RSSI (robot-object and object-object)."""
        robot = self.w.robot
        kf = self._keyframe()
        for e in robot.table.values():
            self._ensure_object(e.id)
        by_obj: dict[str, list[tuple[int, int]]] = {}
        pairs: dict[tuple[str, str], list[tuple[int, int]]] = {}
        for s in self.w.samples:
            if s.station != station:
                continue
            if s.tx == "robot" or s.rx == "robot":
                obj = s.rx if s.tx == "robot" else s.tx
                by_obj.setdefault(obj, []).append((s.rssi_dbm, s.channel))
            else:
                pairs.setdefault(tuple(sorted((s.tx, s.rx))), []).append((s.rssi_dbm, s.channel))
        for obj, vals in sorted(by_obj.items()):
            self._ensure_object(obj)
            arr = np.array(vals, float)
            self._online.add_ranges(kf, obj, arr[:, 0], arr[:, 1].astype(int))
        for (a, b), vals in sorted(pairs.items()):
            self._ensure_object(a)
            self._ensure_object(b)
            arr = np.array(vals, float)
            self._online.add_object_ranges(a, b, arr[:, 0], arr[:, 1].astype(int))
        self.update_map()
        self._log_estimates()

    def _ensure_object(self, oid: str) -> None:
        if oid not in self._known:
            self._known.add(oid)
            self._online.add_object(oid)

    def _log_estimates(self) -> None:
        if self.log is None:
            return
        est = self._online.estimate()
        names = [self._name_of(i) for i in est.ids]
        self.log.estimates(float(self.w.env.now), list(est.ids), names, np.asarray(est.means), np.asarray(est.covs))

    def _name_of(self, oid: str) -> str:
        out = self.outcomes.get(oid)
        return out.name if out is not None else oid

    # ------------------------------------------------------------------ stations
    def _candidates(self) -> np.ndarray:
        if not hasattr(self, "_cands"):
            self._cands = np.asarray(self.grid.free_points(self.params.candidate_spacing_m), float).reshape(-1, 2)
        return self._cands

    def choose_station(self) -> tuple[np.ndarray, float | None, np.ndarray]:
        """The next station: the candidate of largest expected gain per metre driven.

        Returns ``(xy, gain, path)``. The gain is the expected drop of ``sum_i log det(Sigma_i)``
        over the objects the map knows (:meth:`OnlineRangeMap.expected_gain`); the cost is the
        planned path's length plus ``station_cost_m``. Where no known object can gain (nothing
        discovered yet), the robot explores: the reachable candidate farthest from every
        station so far (new radio coverage).
        """
        from wsrn.mission._planner import distance_map, plan_path

        here = self.estimated_pose()[:2]
        cands = self._candidates()
        visited = np.array([v.planned_xy for v in self.visits] + self._explored, float).reshape(-1, 2)
        keep = np.ones(len(cands), bool)
        if len(visited):
            dmin = np.min(np.linalg.norm(cands[:, None, :] - visited[None, :, :], axis=2), axis=1)
            keep &= dmin >= self.params.min_station_separation_m
        est = self._online.estimate()
        placed = np.asarray(est.means)[np.asarray(est.placed, bool)] if len(est.ids) else np.zeros((0, 2))
        if len(placed):
            clear = self.scenario.robot.radius_m + OBJECT_CLEARANCE_M
            keep &= np.min(np.linalg.norm(cands[:, None, :] - placed[None], axis=2), axis=1) >= clear
        dist = distance_map(self.grid, here)
        lengths = self.grid.sample(dist, cands)
        keep &= np.isfinite(lengths)
        if not keep.any():
            raise MissionError("no reachable candidate station left on the floor plan")
        idx = np.flatnonzero(keep)
        h = self.config.protocol.harvest
        n = len(h.channel_sequence(self.config.protocol.discovery.channel))
        gain = np.zeros(len(idx))
        if self._known:
            sigma = self._online.predicted_pose_sigma(lengths[idx])
            gain = np.asarray(self._online.expected_gain(cands[idx], n_samples=n, pose_sigma=sigma), float)
        if np.all(gain <= 1e-9):
            far = np.min(np.linalg.norm(cands[idx][:, None, :] - np.vstack([visited, here])[None], axis=2), axis=1)
            k = int(np.argmax(far))
            best_gain = None
        else:
            score = gain / (lengths[idx] + self.params.station_cost_m)
            k = int(np.argmax(score))
            best_gain = float(gain[k])
        goal = cands[idx[k]]
        path = plan_path(self.grid, here, goal)
        return goal, best_gain, path

    # ------------------------------------------------------------------ phases
    def _mission(self) -> Generator[simpy.Event, Any, None]:
        yield from self._discover()
        if self.params.until == "discover":
            return
        yield from self._map()
        if self.params.until == "map":
            return
        yield from self._approach_all()

    def _wait_s(self) -> float:
        d = self.config.protocol.discovery
        return d.rendezvous_wait_cycles * d.tc_s

    def _discover(self) -> Generator[simpy.Event, Any, None]:
        """Phase 1: listen (at the start, or on the way to the first station of the path)."""
        w, t0 = self.w, self.w.env.now
        self.progress("discover")
        if self.params.explore == "path":
            first = np.array(self.scenario.robot.stations[0], float)
            plan_rendezvous(w.robot, w.body.leg_time(first), self._wait_s())
            yield from w.body.drive_straight(first)
            self._first_station = (first, None, None)
        else:
            plan_rendezvous(w.robot, 0.0, self._wait_s())
            self._first_station = (np.array(w.body.pose[:2], float), None, None)
        # wait for the first rendezvous: every object in range has had an ON phase
        target = w.robot.rendezvous.target_s
        if target is not None and w.env.now < target:
            yield w.env.timeout(target - w.env.now)
        # nothing heard: explore until an object answers (bounded)
        deadline = t0 + self.params.discover_timeout_s
        while not w.robot.table and w.env.now < deadline and self.params.explore != "path":
            goal, _, path = self.choose_station()
            plan_rendezvous(w.robot, w.body.follow_time(path), self._wait_s())
            yield from w.body.follow(path)
            self._explored.append((float(goal[0]), float(goal[1])))
            self._first_station = (goal, None, path)
            target = w.robot.rendezvous.target_s
            if target is not None and w.env.now < target:
                yield w.env.timeout(target - w.env.now)
        self._phase("discover", t0)
        if self.log is not None:
            for e in w.robot.table.values():
                self.log.radio(float(e.first_heard_s), "HELLO", object=e.id, name=e.name, tmp_addr=e.tmp_addr)

    def _map(self) -> Generator[simpy.Event, Any, None]:
        """Phase 2: harvest, update the online map, choose the next station, drive; repeat."""
        w, t0 = self.w, self.w.env.now
        stations = np.array(self.scenario.robot.stations, float)
        goal, gain, path = self._first_station
        for k in range(self.station_budget):
            w.robot.station = k
            w.robot.station_times.append(float(w.env.now))
            self.visits.append(StationVisit(k, (float(w.body.pose[0]), float(w.body.pose[1])),
                                            (float(goal[0]), float(goal[1])), float(w.env.now), self.params.explore,
                                            gain, None if path is None else path_length(path)))
            if self.log is not None:
                self.log.station(float(w.env.now), k, np.array(w.body.pose[:2]), self.params.explore, gain)
            self.progress(f"station {k + 1}/{self.station_budget}")
            rec = yield from w.robot.harvest(k)
            if self.log is not None:
                self.log.radio(float(w.env.now), "HARVEST", station=k, members=list(rec.members), rounds=rec.rounds,
                               reports=rec.reports_received, expected=rec.reports_expected)
            self._feed_map(k, rec)
            self.visits[-1].map_error_m = self._online_error()
            self._log_pose()
            if k + 1 >= self.station_budget:
                w.robot.rendezvous.target_s = None
                break
            if self.params.explore == "path":
                if k + 1 >= len(stations):
                    w.robot.rendezvous.target_s = None
                    break
                goal, gain = stations[k + 1], None
                path = np.array([w.body.pose[:2], goal], float)  # a straight leg
                plan_rendezvous(w.robot, w.body.leg_time(goal), self._wait_s())
                yield from w.body.drive_straight(goal)
            else:
                try:
                    goal, gain, path = self.choose_station()
                except MissionError as exc:  # no candidate left: the map phase ends early
                    self.progress(f"map: {exc}")
                    w.robot.rendezvous.target_s = None
                    break
                plan_rendezvous(w.robot, w.body.follow_time(path), self._wait_s())
                yield from w.body.follow(path)
            target = w.robot.rendezvous.target_s
            if target is not None and w.env.now < target:
                yield w.env.timeout(target - w.env.now)
        self._phase("map", t0)
        self._map_outcomes()

    def _online_error(self) -> float | None:
        """Scoring only (the robot never sees it): the online map's mean error over the objects it knows."""
        est = self._online.estimate()
        truth = {o.id: np.array(o.position[:2], float) for o in self.scenario.objects}
        errs = [float(np.linalg.norm(np.asarray(m) - truth[i])) for i, m in zip(est.ids, est.means) if i in truth]
        return float(np.mean(errs)) if errs else None

    def _searchable(self, cov: np.ndarray) -> bool:
        """A posterior the camera can search: its largest std below MAX_SEARCH_STD_M."""
        return float(np.sqrt(np.max(np.linalg.eigvalsh(np.asarray(cov))))) <= MAX_SEARCH_STD_M

    def _map_outcomes(self) -> None:
        """The radio map's estimate and error of each object; the ones it cannot give get their outcome.

        An object not yet in iSAM2 (its grid posterior not compact enough) is still searched for
        around the posterior's mean when that posterior is narrow enough to search.
        """
        est = self._online.estimate()
        for o in self.scenario.objects:
            out = self.outcomes[o.id]
            if o.id not in self._known:
                out.outcome, out.reason = "not-discovered", "never heard by radio"
            elif o.id not in est.ids or not self._searchable(est.covs[list(est.ids).index(o.id)]):
                out.outcome, out.reason = "not-mapped", "the radio map could not place it"
        truth = {o.id: np.array(o.position[:2], float) for o in self.scenario.objects}
        for oid, m, c in zip(est.ids, est.means, est.covs):
            out = self.outcomes.get(oid)
            if out is None or out.outcome == "not-mapped":
                continue
            out.map_xy = (float(m[0]), float(m[1]))
            out.map_cov = tuple(tuple(float(v) for v in r) for r in np.asarray(c))  # type: ignore[assignment]
            out.map_error_m = float(np.linalg.norm(np.asarray(m) - truth[oid]))

    # ------------------------------------------------------------------ approach
    def _targets(self) -> list[str]:
        est = self._online.estimate()
        placed = {oid for oid, c in zip(est.ids, est.covs) if self._searchable(c)}
        ids = [o.id for o in self.scenario.objects
               if not self.params.target or o.name == self.params.target]
        for o in self.scenario.objects:
            out = self.outcomes[o.id]
            if o.id not in ids and out.outcome == "not-attempted":
                out.reason = f"not the --target {self.params.target!r}"
        return [i for i in ids if i in placed]

    def _approach_all(self) -> Generator[simpy.Event, Any, None]:
        from wsrn.mission._visual import VisualPhase

        self.visual = VisualPhase(self)
        todo = self._targets()
        while todo:
            # nearest (straight-line, from where the robot believes it is) first
            here = self.estimated_pose()[:2]
            est = self._online.estimate()
            pos = {i: np.asarray(m) for i, m in zip(est.ids, est.means)}
            todo.sort(key=lambda i: float(np.linalg.norm(pos[i] - here)))
            oid = todo.pop(0)
            yield from self.visual.approach(oid)

    # ------------------------------------------------------------------ run
    def run(self) -> MissionResult:
        """Run the whole mission (up to ``until``) and return its result."""
        from wsrn.mission._planner import OccupancyGrid
        from wsrn.mission._radio_run import RadioRun

        self.w = self._build()
        self.grid = OccupancyGrid.from_scenario(self.scenario, robot_radius_m=self.scenario.robot.radius_m)
        self._online = self._new_online_map()
        self._known: set[str] = set()
        w = self.w
        proc = w.env.process(self._mission())
        if self.log is not None:
            w.env.process(self._pose_logger())
        w.env.run(until=proc)  # the mission's end (the motes' cycles would run forever)
        if self.log is not None:
            self._log_pose()
            for t, dd, dh in w.body.odometry:
                self.log.odometry(float(t), float(dd), float(dh))
            for mote in w.motes:  # each SYNC the object received (its Temporary Address and rendezvous)
                for t in mote.synced_at:
                    self.log.radio(float(t), "SYNC", object=mote.obj.id, name=mote.obj.name)
        for m in w.motes:
            m.settle_dormancy()
            m.radio.close_account()
        w.robot.radio.close_account()
        # RadioRun reads the body's logs through the robot node's attributes
        w.robot.odometry = w.body.odometry
        w.robot.true_path = w.body.true_path
        radio = RadioRun(self.scenario, self.config, self.seed, w.samples, w.robot.harvests, float(w.env.now),
                         w.motes, w.robot, w.medium, w.events)
        security = self.guard.summary(w.robot) if self.guard is not None else None
        faults = self.faults.summary(self.outcomes, w.samples) if self.faults is not None else None
        return MissionResult(radio, self.params.explore, self.params.until, self.station_budget, self.visits,
                             self.phases, self.outcomes, self.model.to_dict(), security=security, faults=faults)


def run_mission(config: RunConfig, seed: int, **kwargs: Any) -> MissionResult:
    """Run a mission; see :class:`Mission` for the keyword arguments."""
    return Mission(config, seed, **kwargs).run()
