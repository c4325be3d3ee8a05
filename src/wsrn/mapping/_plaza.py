"""Real range-only logs: the CMU Plaza1 data set and generic CSV logs, plus rigid alignment.

Plaza1 (Djugash, Hamner & Roth 2009) is a real outdoor run: wheel odometry, UWB
time-of-flight ranges from the robot to 4 fixed beacons, GPS-based ground truth. The folder
layout is the one of ``shared/data/plaza1`` (see its README):

=========================  ==============================================
``odometry.csv``           ``time_s, delta_dist_m, delta_heading_rad``
``ranges.csv``             ``time_s, sender_id, beacon_id, range_m``
``beacons.csv``            ``beacon_id, x_m, y_m``
``ground_truth_poses.csv`` ``time_s, x_m, y_m, heading_rad``
=========================  ==============================================

Every file has one header line and commas between fields. A malformed file raises
:class:`~wsrn.errors.DataFileError` whose message names the file, the (1-based) line and
column: a missing or wrong header, a non-numeric or non-finite field, a wrong number of
columns, times that go backwards, an unknown beacon, a negative range.

Notes
-----
The shipped Plaza1 ``ranges.csv`` is *not* sorted by time: in two places (lines 1990 and
2868) the log jumps back by about 64 s and 50 s, followed by readings that interleave with
earlier ones (two concatenated log chunks, all readings distinct). Range logs are therefore
sorted by time (stable) by default; ``sort_ranges=False`` makes a backwards time an error
instead. Odometry and ground-truth times must never go backwards.

References
----------
J. Djugash, B. Hamner, S. Roth, "Navigating with Ranging Radios: Five Data Sets with Ground
Truth", CMU Robotics Institute, 2009.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from wsrn.errors import DataFileError
from wsrn.mapping._observations import GroundTruth, MappingError, Observations, Odometry, RobotRanges

__all__ = [
    "ODOMETRY_COLUMNS",
    "RANGES_COLUMNS",
    "BEACONS_COLUMNS",
    "GROUND_TRUTH_COLUMNS",
    "load_plaza",
    "load_csv_logs",
    "align_rigid_2d",
    "heading_check",
]

ODOMETRY_COLUMNS = ("time_s", "delta_dist_m", "delta_heading_rad")
RANGES_COLUMNS = ("time_s", "sender_id", "beacon_id", "range_m")
BEACONS_COLUMNS = ("beacon_id", "x_m", "y_m")
GROUND_TRUTH_COLUMNS = ("time_s", "x_m", "y_m", "heading_rad")


def _read_table(
    path: Path, columns: tuple[str, ...], int_columns: tuple[str, ...] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Parse one CSV with a fixed header.

    Returns
    -------
    data : (R, C) float array
    lines : (R,) int array
        The 1-based line number of each data row (for later error messages).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{path}: cannot read the file ({exc})") from exc
    rows = list(csv.reader(text.splitlines()))
    header_line = next((i for i, r in enumerate(rows) if any(f.strip() for f in r)), None)
    if header_line is None:
        raise DataFileError(f"{path}: line 1, column 1: empty file (expected the header {','.join(columns)!r})")
    header = [f.strip() for f in rows[header_line]]
    if header != list(columns):
        if _all_numeric(header):
            raise DataFileError(
                f"{path}: line {header_line + 1}, column 1: header missing (expected {','.join(columns)!r}, "
                f"found a data row)"
            )
        for c in range(max(len(header), len(columns))):
            got = header[c] if c < len(header) else "<nothing>"
            want = columns[c] if c < len(columns) else "<nothing>"
            if got != want:
                raise DataFileError(
                    f"{path}: line {header_line + 1}, column {c + 1}: header field {got!r}, expected {want!r} "
                    f"(the header must be {','.join(columns)!r})"
                )
    data: list[list[float]] = []
    lines: list[int] = []
    ncol = len(columns)
    for i in range(header_line + 1, len(rows)):
        row = rows[i]
        if not any(f.strip() for f in row):
            continue  # blank line
        lineno = i + 1
        if len(row) != ncol:
            col = min(len(row), ncol) + 1
            raise DataFileError(
                f"{path}: line {lineno}, column {col}: expected {ncol} columns ({','.join(columns)}), got {len(row)}"
            )
        vals = []
        for c, field in enumerate(row):
            name = columns[c]
            try:
                v = float(field)
            except ValueError:
                raise DataFileError(
                    f"{path}: line {lineno}, column {c + 1} ({name}): not a number: {field.strip()!r}"
                ) from None
            if not math.isfinite(v):
                raise DataFileError(f"{path}: line {lineno}, column {c + 1} ({name}): not a finite number: {v}")
            if name in int_columns and v != int(v):
                raise DataFileError(
                    f"{path}: line {lineno}, column {c + 1} ({name}): not an integer: {field.strip()!r}"
                )
            vals.append(v)
        data.append(vals)
        lines.append(lineno)
    if not data:
        raise DataFileError(f"{path}: line {header_line + 2}, column 1: no data rows after the header")
    return np.asarray(data, float), np.asarray(lines, int)


def _all_numeric(fields: list[str]) -> bool:
    try:
        [float(f) for f in fields]
    except ValueError:
        return False
    return True


def _check_time_order(path: Path, t: np.ndarray, lines: np.ndarray, column: int = 1) -> None:
    """Raise if ``t`` ever decreases (equal consecutive times are allowed)."""
    bad = np.flatnonzero(np.diff(t) < 0)
    if len(bad):
        k = bad[0] + 1
        raise DataFileError(
            f"{path}: line {lines[k]}, column {column} (time_s): time goes backwards "
            f"({float(t[k])!r} after {float(t[k - 1])!r}); rows must be sorted by time"
        )


def _check_nonnegative(path: Path, v: np.ndarray, lines: np.ndarray, column: int, name: str) -> None:
    bad = np.flatnonzero(v < 0)
    if len(bad):
        k = bad[0]
        raise DataFileError(f"{path}: line {lines[k]}, column {column} ({name}): must be >= 0, got {float(v[k])!r}")


def _read_odometry(path: Path) -> tuple[np.ndarray, np.ndarray]:
    od, lines = _read_table(path, ODOMETRY_COLUMNS)
    _check_time_order(path, od[:, 0], lines)
    return od, lines


def _read_ranges(path: Path, sort: bool) -> tuple[np.ndarray, np.ndarray]:
    rg, lines = _read_table(path, RANGES_COLUMNS, int_columns=("sender_id", "beacon_id"))
    _check_nonnegative(path, rg[:, 3], lines, 4, "range_m")
    if sort:
        order = np.argsort(rg[:, 0], kind="stable")
        rg, lines = rg[order], lines[order]
    else:
        _check_time_order(path, rg[:, 0], lines)
    return rg, lines


def _odometry(od: np.ndarray, sigma_dist_frac: float, sigma_heading_rad_per_m: float,
              sigma_heading_rad_per_step: float) -> Odometry:
    return Odometry(
        od[:, 0], od[:, 1], od[:, 2],
        sigma_dist_frac=sigma_dist_frac,
        sigma_heading_rad_per_m=sigma_heading_rad_per_m,
        sigma_heading_rad_per_step=sigma_heading_rad_per_step,
    )


def _robot_ranges(rg: np.ndarray, lines: np.ndarray, path: Path, beacon_ids: list[int],
                  sigma_m: float) -> RobotRanges:
    if not (np.isfinite(sigma_m) and sigma_m > 0):
        raise MappingError(f"range sigma_m must be > 0, got {sigma_m!r}")
    index = {b: i for i, b in enumerate(beacon_ids)}
    ids = rg[:, 2].astype(int)
    obj = np.empty(len(ids), int)
    for k, b in enumerate(ids):
        try:
            obj[k] = index[b]
        except KeyError:
            raise DataFileError(
                f"{path}: line {lines[k]}, column 3 (beacon_id): unknown beacon {b} (known: {sorted(index)})"
            ) from None
    return RobotRanges(rg[:, 0], obj, rg[:, 3], np.full(len(rg), float(sigma_m)), station=np.full(len(rg), -1))


def heading_check(gt: np.ndarray, od: np.ndarray | None = None, min_step_m: float = 0.02) -> dict:
    """Does a log's ground-truth heading agree with its own direction of motion?

    Over every ground-truth step longer than ``min_step_m`` the direction of motion
    ``atan2(dy, dx)`` is compared with the heading column (midway through the step; a step the
    odometry drives backwards, ``delta_dist < 0``, compared with the heading plus pi). The
    offset is the circular mean of the differences weighted by the step lengths. Near pi
    (more than pi/2 in size) the log's heading follows the other convention (the robot's
    back, or a sensor mounted the other way round): ``flipped``.

    Parameters
    ----------
    gt : (K, 4) array
        ``time_s, x_m, y_m, heading_rad``.
    od : (M, 3) array, optional
        ``time_s, delta_dist_m, delta_heading_rad`` (the direction of travel per step).
    min_step_m : float

    Returns
    -------
    dict
        ``heading_offset_rad`` (motion minus heading, in (-pi, pi]; None without a long
        enough step), ``flipped``, ``n_steps``.
    """
    g = np.asarray(gt, float)
    dxy = np.diff(g[:, 1:3], axis=0)
    length = np.hypot(dxy[:, 0], dxy[:, 1])
    expect = g[:-1, 3] + 0.5 * np.angle(np.exp(1j * np.diff(g[:, 3])))  # the chord of a constant turn
    if od is not None and len(od):
        o = np.asarray(od, float)
        cum = np.concatenate([[0.0], np.cumsum(o[:, 1])])
        at = np.searchsorted(o[:, 0], g[:, 0], side="right")  # increments ended by each ground-truth time
        travelled = np.diff(cum[at])
        expect = np.where(travelled < 0, expect + np.pi, expect)
    m = length > min_step_m
    if not m.any():
        return {"heading_offset_rad": None, "flipped": False, "n_steps": 0}
    diff = np.arctan2(dxy[m, 1], dxy[m, 0]) - expect[m]
    z = np.sum(length[m] * np.exp(1j * diff))
    off = float(np.angle(z))
    return {"heading_offset_rad": off, "flipped": bool(abs(off) > np.pi / 2), "n_steps": int(m.sum())}


def load_plaza(
    directory: str | Path,
    *,
    initial_pose: tuple[float, float, float] | None = None,
    fix_heading: bool = True,
    report: dict | None = None,
    range_sigma_m: float = 1.0,
    sigma_dist_frac: float = 0.01,
    sigma_heading_rad_per_m: float = 0.005,
    sigma_heading_rad_per_step: float = 0.0005,
    sort_ranges: bool = True,
) -> tuple[Observations, GroundTruth]:
    """Load a Plaza1-style folder as mapper input plus its ground truth.

    Parameters
    ----------
    directory : path
        Folder with ``odometry.csv``, ``ranges.csv``, ``beacons.csv`` and
        ``ground_truth_poses.csv`` (layout of ``shared/data/plaza1``).
    range_sigma_m : float
        Std given to every range (the UWB ranges carry no per-reading uncertainty).
    sigma_dist_frac, sigma_heading_rad_per_m, sigma_heading_rad_per_step : float
        The odometry noise model (:class:`~wsrn.mapping.Odometry`). The defaults describe the
        Plaza1 wheel odometry, measured against its ground-truth *path* (never the beacons):
        over 20-50 m of travel the distance error has a std of 0.4-0.75 % and the direction
        of motion drifts by about 0.005 rad per sqrt(m); dead reckoning ends 4.4 m off after
        1.86 km. The generic :class:`~wsrn.mapping.Odometry` defaults (5 %, 0.02 rad/sqrt(m))
        are several times looser and let the optimiser bend the path to fit biased ranges.
    sort_ranges : bool
        Sort the range log by time (needed for the shipped Plaza1 file, see Notes of the
        module); ``False`` rejects a range log whose times go backwards.
    initial_pose : (3,) tuple, optional
        The robot's pose at the first ground-truth time, as the user knows it; by default the
        first ground-truth pose, its heading turned by pi when :func:`heading_check` finds
        the log's heading opposite to its direction of motion (``fix_heading``).
    report : dict, optional
        Filled with the initial pose used and the heading check (for the CLI's JSON).

    Returns
    -------
    obs : Observations
        Objects are the beacons, ids ``str(beacon_id)`` in ``beacons.csv`` order. The initial
        pose and ``t0_s`` are the first ground-truth pose and time, the only ground truth a
        mapper sees. All ranges are robot-object, ``station = -1`` (taken on the move).
    truth : GroundTruth
        Beacon positions (in ``obs.object_ids`` order) and the ground-truth path.

    Raises
    ------
    DataFileError
        A missing or malformed file; the message names the file, line and column.
    """
    d = Path(directory)
    if not d.is_dir():
        raise DataFileError(f"{d}: not a directory (expected a Plaza1-style folder)")
    od_path, rg_path, bc_path, gt_path = (
        d / "odometry.csv", d / "ranges.csv", d / "beacons.csv", d / "ground_truth_poses.csv",
    )
    od, od_lines = _read_odometry(od_path)
    rg, rg_lines = _read_ranges(rg_path, sort_ranges)
    bc, bc_lines = _read_table(bc_path, BEACONS_COLUMNS, int_columns=("beacon_id",))
    gt, gt_lines = _read_table(gt_path, GROUND_TRUTH_COLUMNS)
    _check_time_order(gt_path, gt[:, 0], gt_lines)

    beacon_ids = [int(b) for b in bc[:, 0]]
    seen: dict[int, int] = {}
    for k, b in enumerate(beacon_ids):
        if b in seen:
            raise DataFileError(f"{bc_path}: line {bc_lines[k]}, column 1 (beacon_id): duplicate beacon {b} "
                                f"(first on line {seen[b]})")
        seen[b] = int(bc_lines[k])
    if od[0, 0] < gt[0, 0]:
        raise DataFileError(
            f"{od_path}: line {od_lines[0]}, column 1 (time_s): the first increment ends at {float(od[0, 0])!r}, "
            f"before the first ground-truth pose ({float(gt[0, 0])!r} in {gt_path}), which gives the initial pose"
        )
    odo = _odometry(od, sigma_dist_frac, sigma_heading_rad_per_m, sigma_heading_rad_per_step)
    ranges = _robot_ranges(rg, rg_lines, rg_path, beacon_ids, range_sigma_m)
    check = heading_check(gt, od)
    if initial_pose is not None:
        pose0 = np.asarray(initial_pose, float)
        if pose0.shape != (3,) or not np.all(np.isfinite(pose0)):
            raise MappingError(f"initial_pose: expected 3 finite numbers (x, y, heading), got {initial_pose!r}")
        source = "given"
    else:
        pose0 = gt[0, 1:4].copy()
        source = "ground truth"
        if fix_heading and check["flipped"]:
            pose0[2] = float(np.angle(np.exp(1j * (pose0[2] + np.pi))))
            source = "ground truth, heading + pi (the log's heading is opposite to its motion)"
    if report is not None:
        report.update(initial_pose=[float(v) for v in pose0], source=source, heading_check=check)
    obs = Observations(
        object_ids=tuple(str(b) for b in beacon_ids),
        odometry=odo,
        ranges=ranges,
        initial_pose=pose0,
        t0_s=float(gt[0, 0]),
    )
    truth = GroundTruth(object_xy=bc[:, 1:3].copy(), path_time_s=gt[:, 0].copy(), path_xy=gt[:, 1:3].copy())
    return obs, truth


def load_csv_logs(
    odometry_csv: str | Path,
    ranges_csv: str | Path,
    *,
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    t0_s: float | None = None,
    range_sigma_m: float = 1.0,
    sigma_dist_frac: float = 0.05,
    sigma_heading_rad_per_m: float = 0.02,
    sigma_heading_rad_per_step: float = 0.002,
    sort_ranges: bool = True,
) -> Observations:
    """Load a generic real log: an odometry CSV and a range CSV.

    Parameters
    ----------
    odometry_csv : path
        Header ``time_s,delta_dist_m,delta_heading_rad``; one increment per row, ``time_s`` the
        end of the increment, non-decreasing.
    ranges_csv : path
        Header ``time_s,sender_id,beacon_id,range_m``. ``sender_id`` is the robot's radio (not
        used); objects are the distinct ``beacon_id`` values, in increasing order, as strings.
    initial_pose : (3,) tuple
        The robot's pose at ``t0_s``: it anchors the map frame.
    t0_s : float, optional
        Time of ``initial_pose``; by default the first odometry time minus the first step
        interval (the first time itself when there is only one row).
    range_sigma_m, sort_ranges
        As in :func:`load_plaza`.
    sigma_dist_frac, sigma_heading_rad_per_m, sigma_heading_rad_per_step : float
        The odometry noise model (defaults of :class:`~wsrn.mapping.Odometry`).

    Returns
    -------
    Observations

    Raises
    ------
    DataFileError
        A missing or malformed file; the message names the file, line and column.
    """
    od_path, rg_path = Path(odometry_csv), Path(ranges_csv)
    od, od_lines = _read_odometry(od_path)
    rg, rg_lines = _read_ranges(rg_path, sort_ranges)
    beacon_ids = sorted({int(b) for b in rg[:, 2]})
    if t0_s is None:
        t0_s = float(od[0, 0] - (od[1, 0] - od[0, 0])) if len(od) > 1 else float(od[0, 0])
    elif t0_s > od[0, 0]:
        raise DataFileError(
            f"{od_path}: line {od_lines[0]}, column 1 (time_s): the first increment ends at {float(od[0, 0])!r}, "
            f"before t0_s={t0_s!r}"
        )
    return Observations(
        object_ids=tuple(str(b) for b in beacon_ids),
        odometry=_odometry(od, sigma_dist_frac, sigma_heading_rad_per_m, sigma_heading_rad_per_step),
        ranges=_robot_ranges(rg, rg_lines, rg_path, beacon_ids, range_sigma_m),
        initial_pose=np.asarray(initial_pose, float),
        t0_s=float(t0_s),
    )


def align_rigid_2d(est: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best rigid 2-D alignment of ``est`` onto ``truth`` (rotation and translation, no scale).

    Minimises ``sum_i ||R est_i + t - truth_i||^2`` over rotations ``R`` (det +1) and
    translations ``t``: the Kabsch / Umeyama solution without scale, via the SVD of the
    cross-covariance of the centred point sets.

    Parameters
    ----------
    est, truth : (n, 2) arrays
        Corresponding points; ``n >= 1`` (with one point ``R`` is the identity).

    Returns
    -------
    R : (2, 2) array
    t : (2,) array
    aligned : (n, 2) array
        ``est @ R.T + t``.

    References
    ----------
    S. Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", IEEE TPAMI 13(4), 1991.
    """
    a = np.asarray(est, float)
    b = np.asarray(truth, float)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape != b.shape or len(a) == 0:
        raise MappingError(f"align_rigid_2d: expected two (n, 2) arrays of equal shape, got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise MappingError("align_rigid_2d: points must be finite (drop NaN rows first)")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    s = np.diag([1.0, np.sign(np.linalg.det(vt.T @ u.T)) or 1.0])
    r = vt.T @ s @ u.T
    t = cb - r @ ca
    return r, t, a @ r.T + t
