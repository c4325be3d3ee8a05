"""Phase 3 of the mission (SPEC §4): fetch the descriptors, find the target, fix it, approach it.

:class:`VisualPhase` is driven by :class:`~wsrn.mission.Mission`; it owns the simulated stereo
camera (the renderer of :mod:`wsrn.camera`, frames from the robot's **true** pose) and the
robot's vision (:func:`wsrn.vision.object_fix` against the cloud that arrived over the radio).

For one target:

1. **travel**: a viewpoint ``view_distance_m`` from the mapped estimate, free on the floor plan
   and in line of sight of the estimate, the nearest by path; drive there.
2. **transfer**: DESCRIPTOR_REQUEST / DATA with the object's mote (once per object).
3. **search**: face the estimate and grab frames; where the target is not recognised, scan
   (turn by about half the field of view each way), then try the next viewpoint. A detection
   is accepted when ``confirm_frames`` frames of one look (at most two more) agree on its
   position; its bearing
   must fall inside the radio estimate's window (so that two identical objects close together
   are told apart by the radio map).
4. **fix**: the stereo distance (eq. 8) and bearing give the object's position in the map frame;
   it is added to the online map as a range-bearing measurement from a new keyframe.
5. **approach**: legs towards the interaction point at ``approach_speed_m_s``, a frame grabbed
   on the move (motion blur) after each leg re-aims the goal; the last
   ``FINAL_FIX_SURFACE_M - interaction_distance_m`` are
   driven on odometry (the object leaves the field of view when close), ending facing it;
   every leg is clamped to the free floor plan.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from typing import Any

import numpy as np
import simpy

from wsrn.errors import WsrnError
from wsrn.mission._body import _wrap

__all__ = ["VisualPhase", "FRAME_PROCESSING_S", "FINAL_FIX_SURFACE_M"]

#: Simulated time to extract and match one stereo frame on the robot (the paper: ~1 s on a P4).
FRAME_PROCESSING_S = 0.5
#: Distance from the surface at which the last visual fix is taken; the rest is driven blind.
FINAL_FIX_SURFACE_M = 1.5
#: Heading offsets of the scan where the target is not in view (radians, relative to the estimate).
SCAN_OFFSETS_RAD = (0.0, 0.45, -0.45, 0.9, -0.9)
#: Where the scan found nothing at the first viewpoint: look all around (the rest of the circle).
ALL_AROUND_OFFSETS_RAD = (1.35, 1.8, 2.25, 2.7, 3.14, -2.7, -2.25, -1.8, -1.35)
#: Viewpoints tried per target.
MAX_VIEWPOINTS = 3
#: The search covers the radio posterior with its std floored at this (m): a map about a metre off.
SEARCH_FLOOR_M = 0.7
#: Viewpoint rings around the estimate, as fractions of ``view_distance_m``.
SEARCH_RINGS_M = (1.0, 0.7)
#: A viewpoint sees where the target may be between these distances (m): recognition needs
#: pixels (the mission rig recognises at 1.4-2 m with 9-16 inliers), and closer than the near
#: one the object leaves the vertical field of view.
SEARCH_NEAR_M, SEARCH_RANGE_M = 1.2, 2.2
#: What a viewpoint's scan costs, in metres of driving (the greedy choice's denominator).
SEARCH_VIEW_COST_M = 3.0
#: Two frames agree on a detection when their map positions are this close (m).
CONFIRM_TOLERANCE_M = 0.3
#: A fix this close to a wall (or beyond it) is a detection on the wall's texture, not the object.
WALL_MARGIN_M = 0.08
#: The radio gate: chi-square (2 dof, 99.9 %) of the fix against the radio posterior, whose
#: covariance is floored by GATE_FLOOR_M (a radio map is about a metre off, SPEC §3).
GATE_CHI2 = 13.8
GATE_FLOOR_M = 0.5
#: A detection with fewer inliers is only a lead: the robot steps closer and looks again. One
#: printed glyph shared by two looks matches across clouds (4-6 inliers on the wrong object were
#: seen); the true object at 1.4-2 m gives 9-16 (`bench.mission`).
STRONG_INLIERS = 8
#: How far the robot steps towards a target it recognised but could not measure (m).
STEP_CLOSER_M = 0.8
#: The free-floor check of an approach leg starts this far ahead of the estimated pose (m).
FREE_CHECK_SKIP_M = 0.15
#: The approach ends `blocked` when the floor plan leaves the robot this far short of the interaction point (m).
BLOCKED_SHORTFALL_M = 0.05
#: Longest approach leg between two re-aiming frames (m).
APPROACH_LEG_M = 0.5


def _rot(th: float) -> np.ndarray:
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s], [s, c]])


class VisualPhase:
    """The visual phase of one mission (see the module docstring)."""

    def __init__(self, mission: Any) -> None:
        from wsrn.camera import Lighting, Scene, StereoRig

        self.m = mission
        cam = mission.config.camera
        self.rig = StereoRig(width=cam.width, height=cam.height, f_px=cam.f_px, baseline_m=cam.baseline_m,
                             height_m=cam.height_m, forward_m=cam.forward_m)
        self.calib = self.rig.calibration()
        self.lighting = Lighting(level=cam.light)
        self.scene = Scene.from_scenario(mission.scenario, mission._appearances, seed=mission.seed,
                                         textures=cam.textures)
        self.clouds: dict[str, Any] = {}
        self.frame_rng = np.random.default_rng(mission._camera_seq)
        self.half_fov = math.atan2(0.5 * self.rig.width, self.rig.f_px)
        self.frames_taken = 0
        self._partial: float | None = None  # bearing of the last detection without a distance
        self._partial_step = STEP_CLOSER_M  # how far to step towards it

    # ------------------------------------------------------------------ helpers
    @property
    def env(self) -> simpy.Environment:
        return self.m.w.env

    @property
    def body(self) -> Any:
        return self.m.w.body

    def _entry(self, oid: str) -> Any:
        for e in self.m.w.robot.table.values():
            if e.id == oid:
                return e
        return None

    def _size(self, oid: str) -> tuple[float, float, float]:
        e = self._entry(oid)
        if e is not None and any(e.size_mm):
            return tuple(v / 1000.0 for v in e.size_mm)  # type: ignore[return-value]
        for o in self.m.scenario.objects:
            if o.id == oid:
                return o.size_m
        return (0.2, 0.2, 0.2)

    def _estimate(self, oid: str) -> tuple[np.ndarray, np.ndarray]:
        """The map's estimate of the target, brought inside the floor plan (objects stand in the area)."""
        est = self.m._online.estimate()
        i = list(est.ids).index(oid)
        size = np.asarray(self.m.scenario.environment.size_m[:2], float)
        return np.clip(np.asarray(est.means[i], float), 0.0, size), np.asarray(est.covs[i], float)

    def grab(self, motion_v: float = 0.0, motion_w: float = 0.0) -> Any:
        """Render the stereo pair at the body's true pose (motion blur from the given velocity)."""
        from wsrn.camera import Motion, render_stereo

        self.frames_taken += 1
        frame = render_stereo(self.scene, self.rig, np.array(self.body.pose, float), self.lighting,
                              Motion(v_m_s=motion_v, omega_rad_s=motion_w), rng=self.frame_rng)
        self._grabbed = (frame, float(motion_v), float(motion_w))  # the motion the body knows, for _fix
        return frame

    def _ego_motion(self, oid: str, frame: Any) -> Any:
        """The body's motion while ``frame`` was exposed (None: still, or not grabbed here), with
        the radio map's range to the target for the translation part of the predicted blur."""
        grabbed = getattr(self, "_grabbed", None)
        if grabbed is None or grabbed[0] is not frame or (grabbed[1] == 0.0 and grabbed[2] == 0.0):
            return None
        from wsrn.vision._blur import EgoMotion

        pose = self.m.estimated_pose()
        rng_m = float(np.linalg.norm(self._estimate(oid)[0] - np.asarray(pose[:2], float)))
        return EgoMotion(grabbed[1], grabbed[2], float(frame.exposure_s), f_px=self.rig.f_px,
                         principal_point=(self.rig.cx, self.rig.cy), forward_m=self.rig.forward_m,
                         depth_m=max(0.3, rng_m - self.rig.forward_m))

    def _fix(self, oid: str, frame: Any, window: tuple[float, float] | None) -> Any:
        """Recognise the target in a frame and turn the fix into the map frame (None: not seen)."""
        from wsrn.vision import object_fix

        cloud = self.clouds[oid]
        left, right = frame.left, frame.right
        if window is not None:
            left, right = self._mask(left, right, window)
        motion = self._ego_motion(oid, frame)
        prior = self._prior(oid) if self.m.config.vision.prior else None
        fix = None
        if prior is not None:  # where the radio map puts it, upsampled for its expected size
            fix = object_fix(left, right, self.calib, self.recognizer(oid), cloud.name, motion=motion,
                             roi=prior.roi, expected_size_px=prior.expected_size_px)
        if fix is None or not fix.recognised:  # the whole frame, as it is
            fix = object_fix(left, right, self.calib, self.recognizer(oid), cloud.name, motion=motion)
        if self.m.log is not None:
            self.m.log.frame(float(self.env.now), "left", frame.left)
            self.m.log.frame(float(self.env.now), "right", frame.right)
        unmeasured = fix.distance_m is None or not math.isfinite(fix.distance_m)
        weak = fix.recognised and int(fix.inliers) < STRONG_INLIERS
        if fix.recognised and fix.bbox_left is not None and (unmeasured or weak):
            u = 0.5 * (fix.bbox_left[0] + fix.bbox_left[2])
            self._partial = math.atan2(self.rig.cx - u, self.rig.f_px)  # seen, not measured: its bearing
            self._partial_step = self._closer_step(oid, fix.bbox_left)
        if not fix.recognised or unmeasured or weak:
            if self.m.log is not None:
                self.m.log.detection(float(self.env.now), oid, False, float(fix.score or 0.0), int(fix.inliers or 0),
                                     None, None, None, None)
            return None
        from wsrn.mission._controller import _Fix
        from wsrn.vision import axis_offset_m

        cam = self.m.config.camera
        z, b = float(fix.distance_m), float(fix.bearing_rad)
        surface = np.array([cam.forward_m + z, 0.5 * cam.baseline_m + z * math.tan(b)])
        u = surface / np.linalg.norm(surface)
        centre = surface + axis_offset_m(self._size(oid)) * u
        pose = self.m.estimated_pose()
        xy = pose[:2] + _rot(float(pose[2])) @ centre
        r = float(np.linalg.norm(centre))
        why = self._implausible(oid, xy)
        if why:
            if self.m.log is not None:
                self.m.log.detection(float(self.env.now), oid, False, float(fix.score), int(fix.inliers), None, z, b,
                                     (float(xy[0]), float(xy[1])))
            return None
        out = _Fix(float(self.env.now), xy, surface, r, float(math.atan2(centre[1], centre[0])),
                   float(max(0.02, fix.sigma_range_m)), float(max(0.005, fix.sigma_bearing_rad)), fix,
                   (frame.left, frame.right))
        if self.m.log is not None:
            self.m.log.detection(float(self.env.now), oid, True, float(fix.score), int(fix.inliers),
                                 tuple(float(v) for v in fix.bbox_left) if fix.bbox_left is not None else None,
                                 z, b, (float(xy[0]), float(xy[1])))
        return out

    def _prior(self, oid: str) -> Any:
        """Where the radio estimate puts the target in the left frame, and its expected size
        (:func:`wsrn.vision.predicted_region`; None: not in view). The estimate's covariance
        is floored as the radio gate floors it (a radio map is about a metre off) and grown by
        the robot's own pose uncertainty; every row (the map has no heights)."""
        from wsrn.vision import predicted_region

        mean, cov = self._estimate(oid)
        pose = self.m.estimated_pose()
        r = _rot(float(pose[2]))
        cam = np.asarray(pose[:2], float) + r @ np.array([self.rig.forward_m, 0.5 * self.rig.baseline_m])
        c = r.T @ cov @ r + (2.0 * self.pose_sigma() ** 2 + GATE_FLOOR_M**2) * np.eye(2)
        return predicted_region(r.T @ (mean - cam), c, self._size(oid), f_px=self.rig.f_px,
                                principal_point=(self.rig.cx, self.rig.cy),
                                image_size=(self.rig.width, self.rig.height))

    def _closer_step(self, oid: str, bbox: Any) -> float:
        """How far to step towards a detection without a distance: STEP_CLOSER_M, less where the
        object would leave the vertical field of view (a high object seen near the frame's top
        edge; its range from the box's width and the object's size in the HELLO profile)."""
        rig = self.rig
        w, d, _h = self._size(oid)
        width_px = max(1.0, float(bbox[2] - bbox[0]))
        r = rig.f_px * 0.5 * (w + d) / width_px  # the range the box's width implies
        half_v = math.atan2(0.5 * rig.height, rig.f_px)
        margin = 0.9 * math.tan(half_v)
        tan_top, tan_bot = (rig.cy - float(bbox[1])) / rig.f_px, (float(bbox[3]) - rig.cy) / rig.f_px
        edge = max(tan_top, tan_bot, 1e-6)  # the box's edge nearest the frame's top or bottom
        step = r * (1.0 - edge / margin)  # tan grows as 1/range: keep it inside the margin
        return float(min(STEP_CLOSER_M, max(0.0, step)))

    def _mask(self, left: np.ndarray, right: np.ndarray, window: tuple[float, float]
              ) -> tuple[np.ndarray, np.ndarray]:
        """Black out the columns outside a bearing window (the right image's shifted by disparity)."""
        rig = self.rig
        lo, hi = (max(-self.half_fov, min(self.half_fov, b)) for b in window)
        u0 = int(max(0, math.floor(rig.cx - rig.f_px * math.tan(hi))))
        u1 = int(min(rig.width, math.ceil(rig.cx - rig.f_px * math.tan(lo)) + 1))
        dmax = int(math.ceil(rig.f_px * rig.baseline_m / 0.3))
        left, right = left.copy(), right.copy()
        left[:, :u0] = 0
        left[:, u1:] = 0
        right[:, : max(0, u0 - dmax)] = 0
        right[:, u1:] = 0
        return left, right

    def _window(self, oid: str) -> tuple[float, float] | None:
        """The radio estimate's bearing window, where an object of the same look stands nearby."""
        name = self.m.outcomes[oid].name
        if sum(o.name == name for o in self.m.scenario.objects) < 2:
            return None
        return self._bearing_window(oid)

    def _implausible(self, oid: str, xy: np.ndarray) -> str:
        """Why a detection cannot be the target (empty: it can): off the floor plan or off the radio map.

        The robot knows its floor plan, so an object cannot stand in a wall or outside the room;
        and the radio map's posterior gates the fix (Mahalanobis distance, plus the robot's own
        pose uncertainty), which also tells apart two objects of the same look.
        """
        env = self.m.scenario.environment
        pose_sigma = self.pose_sigma()
        # the fix is placed from the robot's estimated pose: allow its uncertainty (3 sigma)
        margin = (WALL_MARGIN_M if env.kind == "room" else -1.0) - 3.0 * pose_sigma
        if not (margin <= xy[0] <= env.size_m[0] - margin and margin <= xy[1] <= env.size_m[1] - margin):
            return "outside the floor plan"
        mean, cov = self._estimate(oid)
        gate = cov + (2.0 * pose_sigma**2 + GATE_FLOOR_M**2) * np.eye(2)
        dev = xy - mean
        d2 = float(dev @ np.linalg.solve(gate, dev))
        if d2 > GATE_CHI2:
            return "too far from the radio map's estimate"
        # an object of the same look nearby: the fix belongs to whichever estimate explains it best
        # (once one of them has its own camera fix, its estimate is sharp and keeps its detections)
        name = self.m.outcomes[oid].name
        est = self.m._online.estimate()
        for other in self.m.scenario.objects:
            if other.id == oid or other.name != name or other.id not in est.ids:
                continue
            j = list(est.ids).index(other.id)
            g = np.asarray(est.covs[j]) + (2.0 * pose_sigma**2 + GATE_FLOOR_M**2) * np.eye(2)
            size = np.asarray(self.m.scenario.environment.size_m[:2], float)
            dv = xy - np.clip(np.asarray(est.means[j], float), 0.0, size)  # inside the floor plan, as its own
            if float(dv @ np.linalg.solve(g, dv)) + float(np.log(np.linalg.det(g))) < d2 + float(
                    np.log(np.linalg.det(gate))):
                return "closer to another object of the same look"
        return ""

    def pose_sigma(self) -> float:
        """Position std of the robot's estimated pose: the last keyframe's, grown by the odometry since."""
        odo = self.m.w.body.odometry[self.m._kf_odo_index:]
        driven = float(sum(abs(d) for _, d, _ in odo))
        return float(self.m._online.predicted_pose_sigma(np.array([driven]))[0])

    def recognizer(self, oid: str) -> Any:
        from wsrn.vision import Recognizer

        if not hasattr(self, "_recognizers"):
            self._recognizers: dict[str, Any] = {}
        r = self._recognizers.get(oid)
        if r is None:
            v = self.m.config.vision
            r = Recognizer([self.clouds[oid]], min_inliers=v.min_inliers, method=v.method,
                           feature_params={"contrast_threshold": v.contrast_threshold}, colour=v.colour)
            self._recognizers[oid] = r
        return r

    def _bearing_window(self, oid: str) -> tuple[float, float]:
        """Bearings (relative to the current heading) where the radio map says the target is."""
        mean, cov = self._estimate(oid)
        pose = self.m.estimated_pose()
        rel = _rot(-float(pose[2])) @ (mean - pose[:2])
        dist = max(0.3, float(np.linalg.norm(rel)))
        sigma = math.sqrt(max(1e-6, float(np.max(np.linalg.eigvalsh(cov)))))
        half = min(self.half_fov, math.atan2(2.0 * sigma + 0.3, dist))
        c = math.atan2(rel[1], rel[0])
        return (c - half, c + half)

    def _face(self, xy: np.ndarray, offset: float = 0.0) -> Generator[simpy.Event, Any, None]:
        pose = self.m.estimated_pose()
        heading = math.atan2(xy[1] - pose[1], xy[0] - pose[0]) + offset
        yield from self.body.turn_to(float(self.body.pose[2]) + _wrap(heading - float(pose[2])))

    # ------------------------------------------------------------------ phases
    def _viewpoints(self, target_xy: np.ndarray, cov: np.ndarray | None = None
                    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """Up to MAX_VIEWPOINTS viewpoints that together see most of where the target may be.

        Where it may be: a fixed grid of points over the radio posterior (its covariance floored
        at SEARCH_FLOOR_M: a radio map is about a metre off), weighted by the Gaussian, inside
        the area. A viewpoint on a ring around the estimate (radii SEARCH_RINGS_M x
        ``view_distance_m``, 24 bearings; free and reachable) sees the points between
        SEARCH_NEAR_M and SEARCH_RANGE_M in line of sight (any bearing: the scan turns), and is
        blind to the weight closer than SEARCH_NEAR_M. Chosen greedily: the largest newly seen
        weight less the blind weight, per (metre driven + SEARCH_VIEW_COST_M), the
        first from where the robot is, each next from the last. Returns ``(xy, path)`` pairs:
        the path planned from the robot's position for the first, None for the others (planned
        from wherever the robot stands when it goes there). Empty where no reachable viewpoint sees the estimate itself.
        """
        from wsrn.mission._planner import distance_map, plan_path

        grid = self.m.grid
        here = self.m.estimated_pose()[:2]
        target_xy = np.asarray(target_xy, float)
        c = np.eye(2) * SEARCH_FLOOR_M**2 if cov is None else np.asarray(cov, float)
        vals, vecs = np.linalg.eigh(0.5 * (c + c.T))
        std = np.sqrt(np.maximum(vals, SEARCH_FLOOR_M**2))
        g = np.linspace(-2.5, 2.5, 11)
        u = np.array([(a, b) for a in g for b in g if a * a + b * b <= 2.5**2])
        pts = target_xy + (u * std) @ vecs.T
        size = np.asarray(self.m.scenario.environment.size_m[:2], float)
        inside = np.all((pts >= 0.0) & (pts <= size), axis=1)
        pts, w = pts[inside], np.exp(-0.5 * np.sum(u[inside] ** 2, axis=1))
        d0 = self.m.params.view_distance_m
        cands = [target_xy + r * d0 * np.array([math.cos(a), math.sin(a)])
                 for r in SEARCH_RINGS_M for a in np.linspace(0, 2 * math.pi, 24, endpoint=False)]
        cands = [q for q in cands if grid.is_free(q)]
        if not cands or not len(pts):
            return []
        cands_a = np.array(cands)
        from_here = grid.sample(distance_map(grid, here), cands_a)  # path lengths from the robot
        reach = np.isfinite(from_here)
        if not any(r and grid.line_of_sight(q, target_xy, ignore_goal=True) for q, r in zip(cands_a, reach)):
            return []  # no reachable viewpoint sees the estimate: unreachable (behind a wall)
        seen = np.zeros((len(cands), len(pts)), bool)
        blind = np.zeros(len(cands))  # where it may be, too close to be seen from there
        for i, q in enumerate(cands_a):
            d = np.linalg.norm(pts - q, axis=1)
            blind[i] = float(w[d < SEARCH_NEAR_M].sum())
            for j in np.flatnonzero((d >= SEARCH_NEAR_M) & (d <= SEARCH_RANGE_M)):
                seen[i, j] = grid.line_of_sight(q, pts[j], ignore_goal=True)
        covered = np.zeros(len(pts), bool)
        out: list[tuple[np.ndarray, np.ndarray | None]] = []
        start = here
        for _ in range(MAX_VIEWPOINTS):
            lengths = from_here if not out else grid.sample(distance_map(grid, start), cands_a)
            gain = (seen & ~covered).astype(float) @ w - blind
            score = np.where(np.isfinite(lengths), gain / (np.nan_to_num(lengths, posinf=0.0) + SEARCH_VIEW_COST_M),
                             -1.0)
            k = int(np.argmax(score))
            if score[k] <= 0.0:
                break
            goal = cands_a[k]
            out.append((goal, plan_path(grid, here, goal) if not out else None))
            covered |= seen[k]
            start = goal
        return out

    def approach(self, oid: str) -> Generator[simpy.Event, Any, None]:
        out = self.m.outcomes[oid]
        frames0 = self.frames_taken
        try:
            yield from self._approach(oid)
        finally:
            out.frames = self.frames_taken - frames0

    def _approach(self, oid: str) -> Generator[simpy.Event, Any, None]:
        m, out, p = self.m, self.m.outcomes[oid], self.m.params
        mean, _ = self._estimate(oid)
        t0 = self.env.now
        m.progress(f"{out.name}: to a viewpoint")
        views = self._viewpoints(mean, self._estimate(oid)[1])
        if not views:
            out.outcome, out.reason = "unreachable", "no free viewpoint in line of sight of the estimate"
            m._phase("travel", t0, oid, out.outcome)
            return
        goal, path = views[0]
        yield from self.body.follow(path)
        m._log_pose()
        m._phase("travel", t0, oid)
        # descriptors over the radio
        if oid not in self.clouds:
            t0 = self.env.now
            m.progress(f"{out.name}: descriptor transfer")
            e = self._entry(oid)
            mac = e.mac if e is not None else int(oid, 16)
            res = yield from m.w.robot.fetch_cloud(mac, deadline_s=self.env.now + p.transfer_timeout_s)
            out.transfer = {"ok": res.ok, "reason": res.reason, "seconds": res.end_s - res.start_s,
                            "bytes": res.bytes, "requests": res.requests_sent}
            if m.log is not None:
                m.log.radio(float(self.env.now), "TRANSFER", object=oid, ok=res.ok, reason=res.reason,
                            bytes=res.bytes, seconds=res.end_s - res.start_s, requests=res.requests_sent)
            if not res.ok:
                out.outcome, out.reason = "transfer-failed", f"descriptor transfer: {res.reason}"
                m._phase("transfer", t0, oid, out.outcome)
                return
            from wsrn.vision import DescriptorCloud

            try:
                self.clouds[oid] = DescriptorCloud.from_bytes(res.data)
                self.recognizer(oid)
            except WsrnError as exc:  # a cloud whose CRC held but whose content is not a usable cloud
                self.clouds.pop(oid, None)
                out.outcome, out.reason = "transfer-failed", f"not a descriptor cloud: {exc}"
                m._phase("transfer", t0, oid, out.outcome)
                return
            m._phase("transfer", t0, oid)
        # search
        t0 = self.env.now
        m.progress(f"{out.name}: search")
        deadline = t0 + p.search_timeout_s
        fix = None
        for k, (goal, path) in enumerate(views):
            if k > 0:
                if self.env.now > deadline:
                    break
                from wsrn.mission._planner import plan_path

                try:
                    path = plan_path(m.grid, m.estimated_pose()[:2], goal)
                except Exception:
                    continue
                yield from self.body.follow(path)
            fix = yield from self._search_here(oid, deadline)
            if fix is None and k == 0:
                fix = yield from self._search_here(oid, deadline, offsets=ALL_AROUND_OFFSETS_RAD)
            if fix is not None:
                break
        if fix is None:
            out.outcome, out.reason = "not-found", "not recognised in the camera within the search bound"
            m._phase("search", t0, oid, out.outcome)
            return
        m._phase("search", t0, oid)
        self._add_fix(oid, fix)
        # approach
        t0 = self.env.now
        m.progress(f"{out.name}: approach")
        why = yield from self._close_in(oid, fix, t0 + p.approach_timeout_s)
        if why.startswith("blocked"):
            self._score(oid)  # how far from the interaction point it could stop
            out.outcome, out.reason = "blocked", why[len("blocked: "):]
            m._phase("approach", t0, oid, out.outcome)
            return
        if why:
            out.outcome, out.reason = "lost", why
            m._phase("approach", t0, oid, out.outcome)
            return
        self._score(oid)
        out.outcome, out.reason = "approached", ""
        m._phase("approach", t0, oid, out.outcome)

    def _search_here(self, oid: str, deadline: float, offsets: tuple[float, ...] = SCAN_OFFSETS_RAD
                     ) -> Generator[simpy.Event, Any, Any]:
        """Face the estimate and scan; the confirmed fix, or None.

        Where the target is recognised but not measured (too few stereo pairs: small and far),
        the robot steps closer along the detection's bearing and looks again.
        """
        mean, _ = self._estimate(oid)
        for off in offsets:
            if self.env.now > deadline:
                return None
            yield from self._face(mean, off)
            self._partial = None
            fix = yield from self._look(oid, deadline)
            if fix is not None:
                return fix
            if self._partial is not None and self.env.now <= deadline:
                turned = self._partial
                yield from self.body.turn_to(float(self.body.pose[2]) + turned)
                yield from self._step_forward(self._partial_step)
                fix = yield from self._look(oid, deadline)
                if fix is not None:
                    return fix
        return None

    def _look(self, oid: str, deadline: float) -> Generator[simpy.Event, Any, Any]:
        """Frames from where the robot stands: a fix once ``confirm_frames`` of them agree, or None.

        At most ``confirm_frames + 2`` frames, and none after ``deadline``.
        """
        need = self.m.config.vision.confirm_frames
        got: list[Any] = []
        misses = 0
        for _ in range(need + 2):
            if misses > 1 or self.env.now > deadline:
                break
            frame = self.grab()
            yield self.env.timeout(FRAME_PROCESSING_S)
            f = self._fix(oid, frame, self._window(oid))
            if f is None:
                misses += 1
                if not got and self._partial is None:
                    return None  # nothing of it in view: look elsewhere
                continue
            got = [g for g in got if np.linalg.norm(f.xy_map - g.xy_map) <= CONFIRM_TOLERANCE_M] + [f]
            if len(got) >= need:
                return self._merge(got)
        return None

    def _approach_speed(self) -> float:
        return min(self.m.params.approach_speed_m_s, self.m.scenario.robot.speed_m_s)

    def _free_length(self, heading_rel: float, length: float) -> float:
        """How far the robot may drive along ``heading_rel`` (robot frame), up to ``length``, on free floor.

        Checked from where the body stands on the floor plan (paths are followed in the floor
        plan's frame, as a robot that localises on its walls would; see the controller's motion
        model), not from the radio map's drifting pose estimate.
        """
        pose = np.asarray(self.body.pose, float)
        d = np.array([math.cos(pose[2] + heading_rel), math.sin(pose[2] + heading_rel)])
        # the robot may stand in the conservative inflation margin: check from a little ahead of it
        start = pose[:2] + min(FREE_CHECK_SKIP_M, 0.5 * length) * d
        grid = self.m.grid
        if grid.line_of_sight(start, pose[:2] + length * d):
            return length
        lo, hi = 0.0, length  # the free part of the segment, to a centimetre
        while hi - lo > 0.01:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if grid.line_of_sight(start, pose[:2] + mid * d) else (lo, mid)
        return lo

    def _step_forward(self, distance: float) -> Generator[simpy.Event, Any, None]:
        """Drive straight ahead up to ``distance`` where the floor plan is free (from the body's pose)."""
        if distance < 0.05:
            return
        pose = np.asarray(self.body.pose, float)
        ahead = np.array([math.cos(pose[2]), math.sin(pose[2])])
        for step in (distance, 0.6 * distance, 0.3 * distance):
            if self.m.grid.line_of_sight(pose[:2], pose[:2] + step * ahead):
                v = self._approach_speed()
                yield from self.body.drive_arc(v, 0.0, step / v)
                return

    @staticmethod
    def _merge(fixes: list[Any]) -> Any:
        """Several agreeing fixes of one standing pose: their mean, sigmas shrunk by sqrt(n)."""
        from dataclasses import replace

        n = len(fixes)
        last = fixes[-1]
        return replace(last, xy_map=np.mean([f.xy_map for f in fixes], axis=0),
                       surface_robot=np.mean([f.surface_robot for f in fixes], axis=0),
                       range_m=float(np.mean([f.range_m for f in fixes])),
                       bearing_rad=float(np.mean([f.bearing_rad for f in fixes])),
                       sigma_range_m=last.sigma_range_m / math.sqrt(n),
                       sigma_bearing_rad=last.sigma_bearing_rad / math.sqrt(n))

    def _add_fix(self, oid: str, fix: Any) -> None:
        """The camera fix into the online map, from a keyframe at the current pose."""
        m = self.m
        kf = m._keyframe()
        m._online.add_camera_fix(kf, oid, fix.range_m, fix.bearing_rad, fix.sigma_range_m, fix.sigma_bearing_rad)
        m.update_map()
        m._log_estimates()
        mean, _ = self._estimate(oid)
        truth = next(np.array(o.position[:2], float) for o in m.scenario.objects if o.id == oid)
        out = m.outcomes[oid]
        out.fused_xy = (float(mean[0]), float(mean[1]))
        out.fused_error_m = float(np.linalg.norm(mean - truth))
        if m.log is not None and fix.fix is not None and fix.images is not None:
            f = fix.fix
            m.log.matches(float(self.env.now), oid, fix.images[0], fix.images[1], f.kp_left, f.class_left,
                          f.kp_right, f.class_right)

    def _side_ok(self, s_w: np.ndarray, u: np.ndarray) -> bool:
        """Whether the interaction point of an approach along ``u`` (world) to the surface ``s_w`` is free.

        The point ``interaction_distance_m`` before the surface must be on free floor, and the
        segment from it to the surface free up to the furniture the object stands on.
        """
        grid = self.m.grid
        p = s_w - self.m.params.interaction_distance_m * u
        return bool(grid.is_free(p)) and grid.line_of_sight(p, s_w, ignore_goal=True)

    def _free_side(self, oid: str, surface: np.ndarray, deadline: float) -> Generator[simpy.Event, Any, np.ndarray]:
        """Where the interaction point along the current bearing is not free floor (an object on
        furniture, seen across a corner), go round to the nearest side from which it is.

        The sides are tried by increasing turn about the measured surface (15 ° steps, up to 90 °
        each way); the robot drives to ``FINAL_FIX_SURFACE_M`` before the surface on that side,
        faces it and takes a new fix there (the surface seen from the new side). Returns the
        surface in the robot frame (unchanged where the current side is free or none is).
        """
        pose = np.asarray(self.body.pose, float)
        r = _rot(float(pose[2]))
        s_w = pose[:2] + r @ np.asarray(surface, float)
        u = (s_w - pose[:2]) / max(float(np.linalg.norm(s_w - pose[:2])), 1e-9)
        if self._side_ok(s_w, u):
            return surface
        from wsrn.mission._planner import PlanningError, plan_path

        grid = self.m.grid
        for deg in (15, -15, 30, -30, 45, -45, 60, -60, 75, -75, 90, -90):
            ud = _rot(math.radians(deg)) @ u
            if not self._side_ok(s_w, ud):
                continue
            for back in (FINAL_FIX_SURFACE_M, 1.2, 0.9):
                q = s_w - back * ud
                if not (grid.is_free(q) and grid.line_of_sight(q, s_w - self.m.params.interaction_distance_m * ud)):
                    continue
                try:
                    path = plan_path(grid, pose[:2], q)
                except PlanningError:
                    continue
                yield from self.body.follow(path)
                here = np.asarray(self.body.pose, float)
                heading = math.atan2(s_w[1] - here[1], s_w[0] - here[0])
                yield from self.body.turn_to(float(here[2]) + _wrap(heading - float(here[2])))
                here = np.asarray(self.body.pose, float)
                predicted = _rot(-float(here[2])) @ (s_w - here[:2])
                for _ in range(2):
                    if self.env.now > deadline:
                        break
                    frame = self.grab()
                    yield self.env.timeout(FRAME_PROCESSING_S)
                    f = self._fix(oid, frame, self._window(oid))
                    if f is not None:
                        return f.surface_robot
                return predicted
        return surface

    def _close_in(self, oid: str, fix: Any, deadline: float) -> Generator[simpy.Event, Any, str]:
        """Legs towards the interaction point, re-aiming on frames grabbed on the move ("" or why not)."""
        d_int = self.m.params.interaction_distance_m
        v = self._approach_speed()
        surface = fix.surface_robot  # in the robot frame at the time of the fix
        while True:
            if self.env.now > deadline:
                return "the approach ran out of time"
            dist_surface = float(np.linalg.norm(surface))
            u = surface / dist_surface
            if dist_surface <= FINAL_FIX_SURFACE_M + 0.05:
                break
            # a leg towards the object, the frame grabbed at its end while still moving
            heading = math.atan2(u[1], u[0])
            step = self._free_length(heading, min(APPROACH_LEG_M, dist_surface - FINAL_FIX_SURFACE_M))
            if step <= 0.0:
                break  # the floor plan allows no further leg: the final one from here
            yield from self.body.turn_to(float(self.body.pose[2]) + heading)
            yield from self.body.drive_arc(v, 0.0, step / v)
            frame = self.grab(motion_v=v)
            yield self.env.timeout(FRAME_PROCESSING_S)
            f = self._fix(oid, frame, self._window(oid))
            if f is None:
                # keep the last aim, expressed in the new robot frame
                surface = _rot(-heading) @ surface - np.array([step, 0.0])
                continue
            surface = f.surface_robot
        # the final leg: to d_int in front of the surface, facing it (from another side where
        # the interaction point on this one is not free floor)
        surface = yield from self._free_side(oid, surface, deadline)
        u = surface / float(np.linalg.norm(surface))
        goal = surface - d_int * u
        heading = math.atan2(goal[1], goal[0])
        need = float(np.linalg.norm(goal))
        length = self._free_length(heading, need) if need > FREE_CHECK_SKIP_M else need
        yield from self.body.turn_to(float(self.body.pose[2]) + heading)
        yield from self.body.drive_arc(v, 0.0, length / v)
        face = _wrap(math.atan2(u[1], u[0]) - heading)
        yield from self.body.turn_to(float(self.body.pose[2]) + face)
        if need - length > BLOCKED_SHORTFALL_M:
            return (f"blocked: the interaction point lies {need - length:.2f} m beyond the free floor "
                    "(furniture the object stands on); stopped where the floor plan ends")
        return ""

    def _score(self, oid: str) -> None:
        """Approach error: the stop point against the true interaction point (see ObjectOutcome)."""
        from wsrn.camera._render import _sprite_frame

        m = self.m
        obj = next(o for o in self.scene.objects if m.scenario.objects[o.label].id == oid)
        x, y, th = (float(v) for v in self.body.pose)
        _n2, view = _sprite_frame(obj, np.array([x, y]))
        front = obj.front_offset(view)
        c = np.array(obj.position[:2], float)
        h = np.array([math.cos(th), math.sin(th)])
        point = c - (front + m.params.interaction_distance_m) * h
        out = m.outcomes[oid]
        out.approach_error_m = float(np.linalg.norm(np.array([x, y]) - point))
        out.stop_pose = (x, y, _wrap(th))

