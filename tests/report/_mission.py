"""A scripted little mission on the indoor scenario, for the log and report tests."""

from __future__ import annotations

import numpy as np

from wsrn.mission import MissionLog

#: Target of the scripted mission: the indoor scenario's "plush".
TARGET_ID = "00124b0000000103"


def stereo_pair(seed: int = 0, shape: tuple[int, int] = (120, 160)) -> tuple[np.ndarray, np.ndarray]:
    """A textured BGR pair with a bright box, the right image shifted by a disparity of 8 px."""
    rng = np.random.default_rng(seed)
    h, w = shape
    left = rng.integers(30, 120, size=(h, w, 3), dtype=np.uint8)
    left[40:90, 50:110] = (40, 140, 230)
    right = np.roll(left, -8, axis=1)
    return left, right


def scripted_mission(scenario) -> MissionLog:
    """Discovery, mapping at three stations, descriptor transfer, search, recognition, approach."""
    log = MissionLog()
    objs = scenario.objects
    ids = [o.id for o in objs]
    names = [o.name for o in objs]
    truth = np.array([o.position[:2] for o in objs])
    rng = np.random.default_rng(7)
    log.phase("discover", 0.0, 4.0, outcome="done")
    for k, o in enumerate(objs):
        log.radio(0.5 + 0.6 * k, "HELLO", object=o.id, name=o.name, rssi_dbm=np.float64(-60.0 - k))
        log.radio(0.55 + 0.6 * k, "SYNC", object=o.id, tmp_addr=k + 1, rv_s=3.0 - 0.6 * k)
    x, y, h = scenario.robot.start
    t = 4.0
    log.pose(t, (x, y, h), (x, y, h))
    stations = scenario.robot.stations[:3]
    for s, (sx, sy) in enumerate(stations):
        log.station(t, s, (sx, sy), "fixed" if s == 0 else "info_gain", None if s == 0 else 0.5 / s)
        for _ in range(4):
            t += 1.0
            step = np.array([sx - x, sy - y]) / 4
            x, y = x + step[0], y + step[1]
            log.odometry(t, float(np.hypot(*step)), 0.0)
            log.pose(t, (x, y, 0.0), (x + 0.02 * s, y - 0.01 * s, 0.01 * s))
        log.radio(t + 0.2, "HARVEST", station=s, members=ids, rounds=np.int64(4), samples=4 * len(ids) ** 2)
        means = truth + rng.normal(0, 0.6 / (s + 1), truth.shape)
        covs = np.stack([np.diag([0.5 / (s + 1), 0.3 / (s + 1)])] * len(ids))
        if s == 0:
            means[3:] = np.nan
            covs[3:] = np.nan
        log.estimates(t + 0.5, ids, names, means, covs)
        t += 1.0
    log.phase("map", 4.0, t, outcome="done")
    log.radio(t + 0.5, "TRANSFER", object=TARGET_ID, ok=True, bytes=70_000, duration=3.2, requests=3)
    log.phase("transfer", t, t + 4.0, target=TARGET_ID, outcome="ok")
    t += 4.0
    left, right = stereo_pair()
    log.frame(t + 0.5, "left", left)
    log.frame(t + 0.5, "right", right)
    log.detection(t + 0.5, TARGET_ID, False, 0.1, 2, None, None, None, None)
    log.detection(t + 1.5, TARGET_ID, True, 0.8, 26, (50, 40, 110, 90), 1.34, 0.12, (5.3, 0.6))
    kp_l = np.array([[60, 50], [70, 60], [80, 70], [100, 80], [10, 10], [150, 100]], float)
    kp_r = np.array([[52, 50], [62, 60], [72, 70], [20, 30], [140, 20]], float)
    log.matches(
        t + 1.5,
        TARGET_ID,
        left,
        right,
        kp_l,
        ["both", "both", "both", "left", "background", "background"],
        kp_r,
        ["both", "both", "both", "right", "background"],
    )
    log.phase("search", t, t + 1.0, target=TARGET_ID, outcome="done")
    log.phase("recognise", t + 1.0, t + 1.5, target=TARGET_ID, outcome="recognised")
    for k in range(3):
        x, y = x + 0.3, y - 0.2
        log.pose(t + 2.0 + k, (x, y, -0.6), (x + 0.05, y - 0.03, -0.58))
    log.phase("approach", t + 1.5, t + 5.0, target=TARGET_ID, outcome="approached")
    return log


def scripted_summary(scenario) -> dict:
    """A summary as the controller writes it, with a headline and one missing-key object."""
    objects = []
    for k, o in enumerate(scenario.objects):
        row = {"id": o.id, "name": o.name, "true_xy": list(o.position[:2]), "outcome": "not-attempted",
               "map_error_m": 0.4 + 0.1 * k, "phase_s": {"map": 15.0}}  # fmt: skip
        if o.id == TARGET_ID:
            row.update(outcome="approached", fused_error_m=0.21, approach_error_m=0.08, fused_xy=[5.3, 0.55],
                       stop_pose=[5.0, 1.1, -1.2],
                       phase_s={"map": 15.0, "transfer": 4.0, "search": 1.0, "approach": 3.5})  # fmt: skip
        if k == 4:
            row = {"id": o.id, "outcome": "transfer-failed", "reason": "lost in transfer", "fused_xy": None}
        objects.append(row)
    head = {"objects_approached": 1, "mean_map_error_m": 0.55, "mean_fused_error_m": 0.21,
            "mean_approach_error_m": 0.08, "mission_time_s": 33.0}  # fmt: skip
    mission = {"explore": "info_gain", "until": "approach"}
    return {
        "scenario": scenario.name,
        "seed": 1,
        "complete": True,
        "mission": mission,
        "headline": head,
        "objects": objects,
    }
