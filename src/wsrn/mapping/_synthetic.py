"""Synthetic mapping problems with exact ground truth (tests, cost benchmarks).

A robot drives a lawn-mower path through a square area, stopping at ``m`` stations; at each
station it ranges every object within ``max_range_m`` (log-normal range noise of std
``range_sigma_ln``), and objects range each other. Odometry increments are exact or noisy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from wsrn.mapping._observations import GroundTruth, ObjectRanges, Observations, Odometry, RobotRanges

__all__ = ["synthetic_problem"]


def synthetic_problem(
    n_objects: int,
    n_stations: int,
    *,
    seed: int = 0,
    area_m: float | None = None,
    range_sigma_ln: float = 0.0,
    odometry_noise: float = 0.0,
    max_range_m: float = np.inf,
    internode: bool = True,
    steps_per_leg: int = 5,
    full_cover: bool = False,
) -> tuple[Observations, GroundTruth]:
    """A mapping problem of ``n_objects`` objects and ``n_stations`` stations.

    Parameters
    ----------
    n_objects, n_stations : int
    seed : int
    area_m : float, optional
        Side of the square area (default grows with the number of objects).
    range_sigma_ln : float
        Std of ``ln(range / true distance)``; 0 gives exact ranges.
    odometry_noise : float
        Relative std of the distance increments (and 0.01 rad/m of heading noise times it
        over 0.05); 0 gives exact odometry.
    max_range_m : float
        Objects farther than this from a station are not ranged from it.
    internode : bool
        Also produce object-object ranges (pairs within ``max_range_m``).
    steps_per_leg : int
        Odometry increments between consecutive stations.
    full_cover : bool
        Run the path's rows over the whole span of the objects (5-95 % of the side) instead
        of 15-85 % (rows) and 10-90 % (along them), so that with a short ``max_range_m`` every
        object is still seen from a few stations (the large sparse problems of
        ``bench.mapping_cost``).
    """
    rng = np.random.default_rng(seed)
    side = area_m or max(10.0, 3.0 * np.sqrt(n_objects))
    objects = rng.uniform(0.05 * side, 0.95 * side, (n_objects, 2))
    # Lawn-mower path: rows across the area, stations evenly along it.
    rows = max(2, int(np.ceil(np.sqrt(n_stations / 4))))
    lo_y, lo_x = (0.05, 0.05) if full_cover else (0.15, 0.1)
    ys = np.linspace(lo_y * side, (1 - lo_y) * side, rows)
    pts = []
    for k, y in enumerate(ys):
        xs = (lo_x * side, (1 - lo_x) * side) if k % 2 == 0 else ((1 - lo_x) * side, lo_x * side)
        pts += [(xs[0], y), (xs[1], y)]
    pts = np.array(pts)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s_st = np.linspace(0, seg.sum(), n_stations)
    cum = np.concatenate([[0], np.cumsum(seg)])
    stations = np.column_stack([np.interp(s_st, cum, pts[:, 0]), np.interp(s_st, cum, pts[:, 1])])
    # Odometry: turn in place towards the next station, then drive (exact increments).
    pose = np.array([stations[0, 0], stations[0, 1], 0.0])
    start = pose.copy()
    times, dd, dh = [], [], []
    station_t = [0.0]
    t = 0.0
    for k in range(1, n_stations):
        delta = stations[k] - pose[:2]
        turn = float(np.angle(np.exp(1j * (np.arctan2(delta[1], delta[0]) - pose[2]))))
        dist = float(np.linalg.norm(delta))
        t += 1.0
        times.append(t)
        dd.append(0.0)
        dh.append(turn)
        pose[2] += turn
        for _ in range(steps_per_leg):
            t += 1.0
            times.append(t)
            dd.append(dist / steps_per_leg)
            dh.append(0.0)
        pose[:2] = stations[k]
        station_t.append(t)
    dd, dh = np.array(dd), np.array(dh)
    if odometry_noise > 0:
        dd = dd * (1 + rng.normal(0, odometry_noise, dd.size))
        dh = dh + rng.normal(0, 0.2 * odometry_noise, dh.size) * np.sqrt(np.abs(dd) + 0.01)
    odo = Odometry(np.array(times), dd, dh, sigma_dist_frac=max(odometry_noise, 1e-4),
                   sigma_heading_rad_per_m=max(0.2 * odometry_noise, 1e-4), sigma_heading_rad_per_step=1e-4)
    # Ranges.
    # With a finite range only the pairs within it are ever formed (a k-d tree), so that large
    # sparse problems (10,000 x 10,000) cost O(pairs), not O(n m) or O(n^2).
    finite = np.isfinite(max_range_m)
    tree = cKDTree(objects) if finite else None
    reach = max_range_m * (1 + 1e-9) + 1e-9  # candidates; the exact test below decides
    oi_l, d_l, st_l = [], [], []
    for k in range(n_stations):
        if finite:
            cand = np.sort(np.asarray(tree.query_ball_point(stations[k], reach), dtype=np.int64))
        else:
            cand = np.arange(n_objects)
        d = np.linalg.norm(objects[cand] - stations[k], axis=1)
        keep = d <= max_range_m
        oi_l.append(cand[keep])
        d_l.append(d[keep])
        st_l.append(np.full(int(keep.sum()), k))
    oi = np.concatenate(oi_l).astype(int)
    st = np.concatenate(st_l).astype(int)
    dr = np.concatenate(d_l)
    # Drawn in station then object order, one per range, as a scalar loop would.
    rr = dr * np.exp(rng.normal(0, range_sigma_ln, dr.size)) if range_sigma_ln > 0 else dr
    sg = np.maximum(1e-3, rr * range_sigma_ln)  # as a mapper knows it: from the measured range
    t_r = np.asarray(station_t, float)[st]
    ranges = RobotRanges(t_r, oi, rr, sg, None, st)
    obj_r = ObjectRanges.empty()
    if internode and n_objects > 1:
        if finite:
            pr = tree.query_pairs(reach, output_type="ndarray").astype(np.int64)
            pr = pr[np.lexsort((pr[:, 1], pr[:, 0]))] if len(pr) else np.zeros((0, 2), np.int64)
            ii, jj = pr[:, 0], pr[:, 1]
        else:
            ii, jj = np.triu_indices(n_objects, 1)
        d = np.linalg.norm(objects[ii] - objects[jj], axis=1)
        keep = d <= max_range_m
        ii, jj, d = ii[keep], jj[keep], d[keep]
        noisy = d * np.exp(rng.normal(0, range_sigma_ln, d.size)) if range_sigma_ln > 0 else d
        obj_r = ObjectRanges(ii, jj, noisy, np.maximum(1e-3, noisy * range_sigma_ln))
    obs = Observations(
        object_ids=tuple(f"o{i}" for i in range(n_objects)),
        odometry=odo,
        ranges=ranges,
        initial_pose=start,
        object_ranges=obj_r,
        station_times_s=np.array(station_t),
    )
    return obs, GroundTruth(objects, np.array([0.0, *times]), None)
