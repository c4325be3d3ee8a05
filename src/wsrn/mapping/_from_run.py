"""From a run folder (``rssi.csv``, ``odometry.csv``, ``summary.json``) to :class:`Observations`.

RSSI samples are grouped per (station, object) for robot-object links and per unordered object
pair for object-object links, averaged in dB over every channel and direction available (the
paper's ``P̄rx``), and turned into ranges with a calibrated :class:`PathLossModel` (eq. 2).
Each range gets the std ``d̂ * sigma_ln``, ``sigma_ln = sigma_dB ln(10) / (10 eta)``, the
log-normal spread of eq. (2) for the calibration's residual ``sigma_dB``.
"""

from __future__ import annotations

import csv
import json
import math
import typing
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wsrn._atomic import INCOMPLETE
from wsrn.errors import DataFileError
from wsrn.mapping._observations import GroundTruth, ObjectRanges, Observations, Odometry, RobotRanges
from wsrn.mapping._ranging import PathLossModel, fit_path_loss

__all__ = ["RunData", "load_run", "run_data_from_radio_run", "calibrate", "observations_from_run", "ROBOT"]

ROBOT = "robot"
#: Ranges are clamped to this at the short end (eq. 2 explodes for very strong readings).
MIN_RANGE_M = 0.2


@dataclass
class RunData:
    """The columns of a run folder."""

    path: Path
    time_s: np.ndarray
    station: np.ndarray
    tx: np.ndarray
    rx: np.ndarray
    channel: np.ndarray
    rssi_dbm: np.ndarray
    odometry: np.ndarray  # (T, 3) time, delta_dist, delta_heading
    summary: dict
    truth_path: np.ndarray | None  # (K, 4) time, x, y, heading
    odometry_noise: dict[str, float] | None = None  # the robot's declared odometry noise model

    @property
    def object_ids(self) -> tuple[str, ...]:
        return tuple(o["id"] for o in self.summary["objects"])

    def object_truth_xy(self) -> np.ndarray:
        return np.array([o["true_xy"] for o in self.summary["objects"]], float)

    def object_truth_xyz(self) -> np.ndarray:
        return np.array([[*o["true_xy"], o.get("true_z", 0.0)] for o in self.summary["objects"]], float)

    def station_xyz(self) -> np.ndarray:
        h = self.summary["robot"]["antenna_height_m"]
        return np.array([[*s["true_xy"], h] for s in self.summary["stations"]], float)

    def ground_truth(self) -> GroundTruth:
        tp = self.truth_path
        return GroundTruth(self.object_truth_xy(), None if tp is None else tp[:, 0], None if tp is None else tp[:, 1:3])


def _read_csv(path: Path, columns: tuple[str, ...], kinds: tuple[type, ...]) -> list[list]:
    if not path.is_file():
        raise DataFileError(f"{path}: no such file")
    rows = []
    lineno = 1
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None or tuple(h.strip() for h in header) != columns:
                raise DataFileError(f"{path}, line 1: expected the header {','.join(columns)}, got {header}")
            for lineno, row in enumerate(reader, start=2):
                if not row:
                    continue
                if len(row) != len(columns):
                    raise DataFileError(f"{path}, line {lineno}: expected {len(columns)} fields, got {len(row)}")
                out = []
                for col, (name, kind, val) in enumerate(zip(columns, kinds, row), start=1):
                    try:
                        v = kind(val)
                    except ValueError:
                        raise DataFileError(
                            f"{path}, line {lineno}, column {col} ({name}): {val!r} is not a valid {kind.__name__}"
                        ) from None
                    if kind is float and not math.isfinite(v):
                        raise DataFileError(f"{path}, line {lineno}, column {col} ({name}): {val!r} is not finite")
                    if kind is int and not -2**31 <= v < 2**31:  # held in int64 arrays afterwards
                        raise DataFileError(f"{path}, line {lineno}, column {col} ({name}): {val!r} is out of "
                                            "range (a 32-bit integer)")
                    out.append(v)
                rows.append(out)
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{path}, after line {lineno}: not UTF-8 text ({exc.reason})") from None
    except csv.Error as exc:
        raise DataFileError(f"{path}, line {lineno + 1}: {exc}") from None
    except OSError as exc:
        raise DataFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    return rows


def _fail(path: Path, key: str, msg: str) -> typing.NoReturn:
    raise DataFileError(f"{path}: {key}: {msg}")


def _finite(v: object) -> bool:
    """A JSON number within the float range (an integer of 400 digits is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _numbers(path: Path, key: str, value: object, n: int) -> None:
    if not isinstance(value, list) or len(value) != n or not all(_finite(v) for v in value):
        _fail(path, key, f"expected {n} finite numbers, got {value!r}")


def _number(path: Path, key: str, value: object, optional: bool = False) -> None:
    if optional and value is None:
        return
    if not _finite(value):
        _fail(path, key, f"expected a finite number, got {value!r}")


def _check_summary(path: Path, summary: object) -> dict:
    """The parts of summary.json the mappers read, checked: DataFileError naming the file and the key."""
    if not isinstance(summary, dict):
        raise DataFileError(f"{path}: not a wsrn run summary (a JSON object), got {type(summary).__name__}")
    for key, kind in (("objects", list), ("stations", list), ("robot", dict)):
        if key not in summary:
            _fail(path, key, "missing; not a wsrn run summary")
        if not isinstance(summary[key], kind):
            _fail(path, key, f"expected a {'list' if kind is list else 'table'}, got {type(summary[key]).__name__}")
    if "seed" in summary and (isinstance(summary["seed"], bool) or not isinstance(summary["seed"], int)):
        _fail(path, "seed", f"expected an integer, got {summary['seed']!r}")
    ids = set()
    for i, o in enumerate(summary["objects"]):
        k = f"objects[{i}]"
        if not isinstance(o, dict):
            _fail(path, k, f"expected a table, got {type(o).__name__}")
        if not isinstance(o.get("id"), str) or not o["id"]:
            _fail(path, f"{k}.id", f"expected the object's id (a string), got {o.get('id')!r}")
        if o["id"] in ids:
            _fail(path, f"{k}.id", f"{o['id']!r} appears twice")
        ids.add(o["id"])
        _numbers(path, f"{k}.true_xy", o.get("true_xy"), 2)
        if "true_z" in o:
            _number(path, f"{k}.true_z", o["true_z"])
    for i, st in enumerate(summary["stations"]):
        k = f"stations[{i}]"
        if not isinstance(st, dict):
            _fail(path, k, f"expected a table, got {type(st).__name__}")
        _numbers(path, f"{k}.true_xy", st.get("true_xy"), 2)
        if "arrived_s" in st:
            _number(path, f"{k}.arrived_s", st["arrived_s"], optional=True)
    rb = summary["robot"]
    _number(path, "robot.antenna_height_m", rb.get("antenna_height_m"))
    _numbers(path, "robot.start", rb.get("start"), 3)
    return summary


def load_run(run_dir: str | Path) -> RunData:
    """Read a run folder written by ``wsrn run``; errors name file, line and column."""
    d = Path(run_dir)
    if not d.is_dir():
        raise DataFileError(f"{d}: not a run folder")
    if (d / INCOMPLETE).exists():
        raise DataFileError(f"{d}: an incomplete run folder ({INCOMPLETE}: its run was interrupted before it was "
                            "committed); run it again")
    rows = _read_csv(d / "rssi.csv", ("time_s", "station", "tx", "rx", "channel", "rssi_dbm"),
                     (float, int, str, str, int, int))
    odo = _read_csv(d / "odometry.csv", ("time_s", "delta_dist_m", "delta_heading_rad"), (float, float, float))
    sp = d / "summary.json"
    try:
        summary = _check_summary(sp, json.loads(sp.read_bytes().decode("utf-8")))
    except FileNotFoundError:
        raise DataFileError(f"{sp}: no such file") from None
    except OSError as exc:
        raise DataFileError(f"{sp}: cannot be read ({exc.strerror or exc})") from None
    except (ValueError, RecursionError) as exc:  # not UTF-8, not JSON, an integer of more than 4300 digits
        raise DataFileError(f"{sp}: not a wsrn run summary ({str(exc).split(';')[0]})") from None
    tp_file = d / "truth_path.csv"
    truth = (np.array(_read_csv(tp_file, ("time_s", "x_m", "y_m", "heading_rad"), (float,) * 4), float)
             if tp_file.is_file() else None)
    cols = list(zip(*rows)) if rows else [[]] * 6
    noise = None
    if (d / "scenario.toml").is_file():
        from wsrn.config import load_toml
        from wsrn.errors import WsrnError

        try:
            robot = load_toml(d / "scenario.toml").get("robot", {})
        except WsrnError as exc:
            raise DataFileError(str(exc)) from None
        if not isinstance(robot, dict):
            _fail(d / "scenario.toml", "robot", f"expected a table, got {type(robot).__name__}")
        for key in ("odometry_sigma_dist_frac", "odometry_sigma_heading_rad_per_m",
                    "odometry_sigma_heading_rad_per_step"):
            if key in robot:
                _number(d / "scenario.toml", f"robot.{key}", robot[key])
        noise = _noise_from_robot_table(robot)
    return RunData(
        d,
        np.array(cols[0], float),
        np.array(cols[1], int),
        np.array(cols[2], dtype=object),
        np.array(cols[3], dtype=object),
        np.array(cols[4], int),
        np.array(cols[5], float),
        np.array(odo, float).reshape(-1, 3),
        summary,
        truth,
        noise,
    )


def run_data_from_radio_run(run) -> RunData:
    """The same :class:`RunData` straight from a :class:`wsrn.mission.RadioRun` (no files)."""
    sm = run.samples
    from wsrn.config import to_dict

    return RunData(
        Path("."),
        np.array([s.time_s for s in sm], float),
        np.array([s.station for s in sm], int),
        np.array([s.tx for s in sm], dtype=object),
        np.array([s.rx for s in sm], dtype=object),
        np.array([s.channel for s in sm], int),
        np.array([s.rssi_dbm for s in sm], float),
        np.array(run.robot.odometry, float).reshape(-1, 3),
        run.summary(),
        np.array(run.robot.true_path, float).reshape(-1, 4),
        _noise_from_robot_table(to_dict(run.scenario.robot)),
    )


def _noise_from_robot_table(robot: dict) -> dict[str, float]:
    out = {}
    for src, dst in (("odometry_sigma_dist_frac", "sigma_dist_frac"),
                     ("odometry_sigma_heading_rad_per_m", "sigma_heading_rad_per_m"),
                     ("odometry_sigma_heading_rad_per_step", "sigma_heading_rad_per_step")):
        if src in robot:
            out[dst] = float(robot[src])
    return out


def _select(run: RunData, channels: Iterable[int] | None) -> np.ndarray:
    if channels is None:
        return np.ones(len(run.time_s), bool)
    return np.isin(run.channel, list(channels))


def _robot_pairs(run: RunData, mask: np.ndarray) -> dict[tuple[int, str], list[int]]:
    """Sample indices of each (station, object) robot-object link (both directions)."""
    groups: dict[tuple[int, str], list[int]] = {}
    for k in np.flatnonzero(mask):
        tx, rx = run.tx[k], run.rx[k]
        if (tx == ROBOT) == (rx == ROBOT):
            continue
        obj = rx if tx == ROBOT else tx
        groups.setdefault((int(run.station[k]), str(obj)), []).append(int(k))
    return groups


def calibrate(runs: Iterable[RunData], channels: Iterable[int] | None = None,
              curvature: bool = False, floor: bool = False) -> PathLossModel:
    """Fit eq. (1) with a per-object offset on runs whose ground truth is known.

    The fitted quantity is the same one the mappers use: ``P̄rx`` per (station, object),
    averaged over the selected channels and both directions, against the true 3-D distance
    (station antenna to mote). ``curvature``, ``floor`` (eq. 1', the reverberant floor and a
    distance-dependent std): see :func:`~wsrn.mapping.fit_path_loss`.
    """
    d, p, keys = [], [], []
    for run in runs:
        obj_xyz = dict(zip(run.object_ids, run.object_truth_xyz()))
        st_xyz = run.station_xyz()
        for (st, obj), idx in _robot_pairs(run, _select(run, channels)).items():
            if obj not in obj_xyz or not 0 <= st < len(st_xyz):
                continue
            d.append(float(np.linalg.norm(st_xyz[st] - obj_xyz[obj])))
            p.append(float(np.mean(run.rssi_dbm[idx])))
            keys.append(obj)
    return fit_path_loss(np.array(d), np.array(p), groups=np.array(keys) if keys else None, curvature=curvature,
                         floor=floor)


def observations_from_run(
    run: RunData, model: PathLossModel, channels: Iterable[int] | None = None, internode: bool = True,
    rssi_model: PathLossModel | None = None,
) -> Observations:
    """Ranges (eq. 2) and odometry of a run, ready for any mapper.

    Parameters
    ----------
    run : RunData
    model : PathLossModel
        Calibrated on other data (:func:`calibrate`); its per-object offsets are removed.
    channels : iterable of int, optional
        Use only the samples of these channels (e.g. one channel for the single-channel case).
    internode : bool
        Also build object-object ranges (for MDS Internode and the factor graph).
    rssi_model : PathLossModel, optional
        A dB-domain model (eq. 1') passed on in ``Observations.rssi_model`` (the ranges stay
        ``model``'s).
    """
    if rssi_model is not None and not rssi_model.has_floor:
        raise ValueError("observations_from_run: rssi_model must be a dB-domain model (floor_dbm set)")
    mask = _select(run, channels)
    ids = run.object_ids
    index = {oid: i for i, oid in enumerate(ids)}
    sigma_ln = model.log_range_sigma()
    t, oi, rng, sig, pw, st = [], [], [], [], [], []
    for (station, obj), idx in sorted(_robot_pairs(run, mask).items()):
        if obj not in index:
            continue
        pbar = float(np.mean(run.rssi_dbm[idx]))
        r = max(MIN_RANGE_M, float(model.distance(pbar, key=obj)))
        t.append(float(np.mean(run.time_s[idx])))
        oi.append(index[obj])
        rng.append(r)
        sig.append(max(0.05, r * (sigma_ln if not model.curvature_db else float(model.log_range_sigma(d_m=r)))))
        pw.append(pbar)
        st.append(station)
    order = np.argsort(t, kind="stable")
    ranges = RobotRanges(np.array(t)[order], np.array(oi, int)[order], np.array(rng)[order], np.array(sig)[order],
                         np.array(pw)[order], np.array(st, int)[order])
    obj_ranges = ObjectRanges.empty()
    if internode:
        pairs: dict[tuple[int, int], list[int]] = {}
        for k in np.flatnonzero(mask):
            a, b = run.tx[k], run.rx[k]
            if a == ROBOT or b == ROBOT or a not in index or b not in index:
                continue
            i, j = sorted((index[a], index[b]))
            pairs.setdefault((i, j), []).append(int(k))
        if pairs:
            keys = sorted(pairs)
            pb = np.array([np.mean(run.rssi_dbm[pairs[k]]) for k in keys])
            # Object-object links carry both motes' offsets: remove their mean.
            corr = np.array([0.5 * (model.offset(ids[i]) + model.offset(ids[j])) for i, j in keys])
            r = np.maximum(MIN_RANGE_M, model.distance(pb - corr))
            obj_ranges = ObjectRanges(np.array([k[0] for k in keys]), np.array([k[1] for k in keys]), r,
                                      np.maximum(0.05, r * sigma_ln), pb)
    odo = run.odometry
    rb = run.summary["robot"]
    robot_cfg = run.odometry_noise or {}
    start = np.array(rb["start"], float)
    stations_t = np.array([s["arrived_s"] for s in run.summary["stations"] if s.get("arrived_s") is not None], float)
    return Observations(
        object_ids=ids,
        odometry=Odometry(odo[:, 0], odo[:, 1], odo[:, 2], **robot_cfg),
        ranges=ranges,
        initial_pose=start,
        t0_s=0.0,
        object_ranges=obj_ranges,
        station_times_s=stations_t,
        rssi_model=rssi_model,
    )
