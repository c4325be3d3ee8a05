"""Real logs: the Plaza1 loader, generic CSV logs, their error reporting, and rigid alignment."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import shared_dataset
from wsrn.errors import DataFileError
from wsrn.mapping import MappingError
from wsrn.mapping._graph import FactorGraphMapper
from wsrn.mapping._plaza import align_rigid_2d, load_csv_logs, load_plaza

ODOMETRY = "time_s,delta_dist_m,delta_heading_rad\n1.0,0.5,0.0\n2.0,0.5,0.1\n3.0,0.5,0.0\n"
RANGES = "time_s,sender_id,beacon_id,range_m\n1.0,2,7,5.0\n1.5,2,3,4.0\n2.5,2,7,5.5\n"
BEACONS = "beacon_id,x_m,y_m\n3,1.0,4.0\n7,5.0,0.0\n"
GROUND_TRUTH = "time_s,x_m,y_m,heading_rad\n0.0,0.0,0.0,0.0\n1.0,0.5,0.0,0.0\n2.0,1.0,0.0,0.1\n3.0,1.5,0.05,0.1\n"


def _plaza_dir(tmp_path: Path, **files: str) -> Path:
    content = {"odometry": ODOMETRY, "ranges": RANGES, "beacons": BEACONS, "ground_truth_poses": GROUND_TRUTH}
    content.update(files)
    for name, text in content.items():
        (tmp_path / f"{name}.csv").write_text(text)
    return tmp_path


# --------------------------------------------------------------------------- small files


def test_load_plaza_small_folder(tmp_path):
    obs, truth = load_plaza(_plaza_dir(tmp_path), range_sigma_m=0.7)
    assert obs.object_ids == ("3", "7")
    np.testing.assert_array_equal(obs.ranges.object_index, [1, 0, 1])
    np.testing.assert_array_equal(obs.ranges.sigma_m, 0.7)
    np.testing.assert_array_equal(obs.ranges.station, -1)
    np.testing.assert_array_equal(obs.initial_pose, [0.0, 0.0, 0.0])
    assert obs.t0_s == 0.0 and len(obs.odometry) == 3
    np.testing.assert_array_equal(truth.object_xy, [[1.0, 4.0], [5.0, 0.0]])
    assert truth.path_xy.shape == (4, 2)


def test_ranges_are_sorted_by_time_unless_strict(tmp_path):
    ranges = "time_s,sender_id,beacon_id,range_m\n2.0,2,7,5.0\n1.5,2,3,4.0\n2.5,2,7,5.5\n"
    d = _plaza_dir(tmp_path, ranges=ranges)
    obs, _ = load_plaza(d)
    np.testing.assert_array_equal(obs.ranges.time_s, [1.5, 2.0, 2.5])
    np.testing.assert_array_equal(obs.ranges.range_m, [4.0, 5.0, 5.5])
    with pytest.raises(DataFileError, match=r"ranges\.csv: line 3, column 1 \(time_s\): time goes backwards"):
        load_plaza(d, sort_ranges=False)


def test_load_csv_logs(tmp_path):
    (tmp_path / "odo.csv").write_text(ODOMETRY)
    (tmp_path / "rng.csv").write_text(RANGES)
    obs = load_csv_logs(tmp_path / "odo.csv", tmp_path / "rng.csv", initial_pose=(1.0, 2.0, 0.5))
    assert obs.object_ids == ("3", "7")
    assert obs.t0_s == 0.0  # first time minus the first step interval
    np.testing.assert_array_equal(obs.initial_pose, [1.0, 2.0, 0.5])
    obs = load_csv_logs(tmp_path / "odo.csv", tmp_path / "rng.csv", t0_s=0.5)
    assert obs.t0_s == 0.5
    with pytest.raises(DataFileError, match=r"odo\.csv: line 2, column 1 \(time_s\).*before t0_s"):
        load_csv_logs(tmp_path / "odo.csv", tmp_path / "rng.csv", t0_s=1.5)


BAD_FILES = [
    # (file, content, line, column, what)
    ("odometry", "1.0,0.5,0.0\n2.0,0.5,0.1\n", 1, 1, "header missing"),
    ("odometry", "time_s,dist,delta_heading_rad\n1.0,0.5,0.0\n", 1, 2, "header field 'dist'"),
    ("odometry", "time_s,delta_dist_m\n1.0,0.5\n", 1, 3, "header field '<nothing>'"),
    ("odometry", "time_s,delta_dist_m,delta_heading_rad\n1.0,0.5,0.0\n2.0,abc,0.1\n", 3, 2, "not a number: 'abc'"),
    ("odometry", "time_s,delta_dist_m,delta_heading_rad\n1.0,0.5,0.0\n2.0,nan,0.1\n", 3, 2, "not a finite number"),
    ("odometry", "time_s,delta_dist_m,delta_heading_rad\n1.0,0.5,0.0\n2.0,0.5\n", 3, 3, "expected 3 columns"),
    ("odometry", "time_s,delta_dist_m,delta_heading_rad\n1.0,0.5,0.0,9\n", 2, 4, "got 4"),
    ("odometry", "time_s,delta_dist_m,delta_heading_rad\n1.0,0.5,0.0\n3.0,0.5,0.0\n2.0,0.5,0.0\n", 4, 1,
     "time goes backwards"),
    ("odometry", "time_s,delta_dist_m,delta_heading_rad\n", 2, 1, "no data rows"),
    ("odometry", "", 1, 1, "empty file"),
    ("ranges", "time_s,sender_id,beacon_id,range_m\n1.0,2,7,5.0\n1.5,2,9,4.0\n", 3, 3, "unknown beacon 9"),
    ("ranges", "time_s,sender_id,beacon_id,range_m\n1.0,2,7,5.0\n1.5,2,3.5,4.0\n", 3, 3, "not an integer"),
    ("ranges", "time_s,sender_id,beacon_id,range_m\n1.0,2,7,-5.0\n", 2, 4, "must be >= 0"),
    ("beacons", "beacon_id,x_m,y_m\n3,1.0,4.0\n3,5.0,0.0\n", 3, 1, "duplicate beacon 3"),
    ("beacons", "beacon_id,x_m,y_m\n3,1.0,four\n7,5.0,0.0\n", 2, 3, "not a number"),
    ("ground_truth_poses", "time_s,x_m,y_m,heading_rad\n0.0,0,0,0\n2.0,0,0,0\n1.0,0,0,0\n", 4, 1,
     "time goes backwards"),
    ("ground_truth_poses", "time_s,x_m,y_m,heading_rad\n1.5,0,0,0\n", 2, 1, "before the first ground-truth pose"),
]


@pytest.mark.parametrize(("name", "content", "line", "column", "what"), BAD_FILES)
def test_bad_files_name_file_line_and_column(tmp_path, name, content, line, column, what):
    d = _plaza_dir(tmp_path, **{name: content})
    with pytest.raises(DataFileError) as exc:
        load_plaza(d)
    msg = str(exc.value)
    expect_file = "odometry.csv" if "before the first ground-truth" in what else f"{name}.csv"
    assert re.search(rf"{re.escape(expect_file)}: line {line}, column {column}\b", msg), msg
    assert what in msg, msg


@pytest.mark.parametrize(("which", "content", "line", "column"), [
    ("odo", "time_s,delta_dist_m,delta_heading_rad\n1.0,0.5,x\n", 2, 3),
    ("rng", "time_s,sender_id,beacon_id\n1.0,2,7\n", 1, 4),
])
def test_csv_logs_bad_files(tmp_path, which, content, line, column):
    (tmp_path / "odo.csv").write_text(ODOMETRY)
    (tmp_path / "rng.csv").write_text(RANGES)
    (tmp_path / f"{which}.csv").write_text(content)
    with pytest.raises(DataFileError, match=rf"{which}\.csv: line {line}, column {column}"):
        load_csv_logs(tmp_path / "odo.csv", tmp_path / "rng.csv")


def test_missing_file_or_folder(tmp_path):
    with pytest.raises(DataFileError, match="not a directory"):
        load_plaza(tmp_path / "nowhere")
    d = _plaza_dir(tmp_path)
    (d / "beacons.csv").unlink()
    with pytest.raises(DataFileError, match=r"beacons\.csv: cannot read"):
        load_plaza(d)


# --------------------------------------------------------------------------- alignment


@settings(max_examples=100, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-100, 100), st.floats(-100, 100), st.integers(3, 30),
       st.integers(0, 2**32 - 1))
def test_align_rigid_2d_recovers_rotation_and_translation(theta, tx, ty, n, seed):
    pts = np.random.default_rng(seed).uniform(-50, 50, (n, 2))
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    truth = pts @ rot.T + [tx, ty]
    r, t, aligned = align_rigid_2d(pts, truth)
    np.testing.assert_allclose(r, rot, atol=1e-9)
    np.testing.assert_allclose(t, [tx, ty], atol=1e-7)
    np.testing.assert_allclose(aligned, truth, atol=1e-7)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_align_rigid_2d_never_reflects():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    mirrored = pts * [-1.0, 1.0]
    r, _, _ = align_rigid_2d(pts, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_align_rigid_2d_rejects_bad_shapes():
    with pytest.raises(MappingError, match="equal shape"):
        align_rigid_2d(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(MappingError, match="finite"):
        align_rigid_2d(np.full((3, 2), np.nan), np.zeros((3, 2)))


# --------------------------------------------------------------------------- the real data


@pytest.fixture(scope="module")
def plaza():
    return load_plaza(shared_dataset("plaza1"))


def test_plaza_loader_matches_the_readme(plaza):
    obs, truth = plaza
    assert len(obs.odometry) == 9657
    assert len(obs.ranges) == 3529
    assert obs.n_objects == 4 and obs.object_ids == ("0", "1", "5", "6")
    np.testing.assert_array_equal(np.bincount(obs.ranges.object_index), [902, 893, 848, 886])
    assert truth.path_xy.shape == (9658, 2) and truth.object_xy.shape == (4, 2)
    np.testing.assert_array_equal(obs.initial_pose[:2], [0.0, 0.0])
    assert np.all(np.diff(obs.ranges.time_s) >= 0)
    assert obs.odometry.delta_dist_m.sum() == pytest.approx(1861.3, abs=0.1)


def test_shipped_plaza_ranges_are_out_of_order():
    d = shared_dataset("plaza1")
    with pytest.raises(DataFileError, match=r"ranges\.csv: line 1990, column 1"):
        load_plaza(d, sort_ranges=False)


def _aligned_error(res, truth) -> tuple[float, float]:
    _, _, al = align_rigid_2d(res.positions, truth.object_xy)
    return float(res.errors(truth).mean()), float(np.linalg.norm(al - truth.object_xy, axis=1).mean())


def test_plaza_graph_with_range_bias_and_scale(plaza):
    # The Plaza1 UWB error is mostly multiplicative (about +6.9 % of the distance): a constant
    # offset alone cannot absorb it, a shared scale plus offset can.
    obs, truth = plaza
    res = FactorGraphMapper(bias="shared", scale="shared").locate(obs)
    raw, aligned = _aligned_error(res, truth)
    assert aligned <= 0.2, (raw, aligned)
    assert raw < 1.5
    assert 0.05 < res.info["scale"] < 0.08
    assert np.all(np.linalg.eigvalsh(res.covariances) > 0)


def test_plaza_isam2_smoke_on_a_subset(plaza, tmp_path):
    # the first 25 % of the run, with the scale calibrated beforehand
    obs, truth = plaza
    d = shared_dataset("plaza1")
    for name in ("beacons.csv", "ground_truth_poses.csv"):
        shutil.copy(d / name, tmp_path / name)
    t_cut = obs.t0_s + 0.25 * (obs.odometry.time_s[-1] - obs.t0_s)
    for name in ("odometry.csv", "ranges.csv"):
        lines = (d / name).read_text().splitlines()
        keep = [lines[0]] + [ln for ln in lines[1:] if float(ln.split(",")[0]) <= t_cut]
        (tmp_path / name).write_text("\n".join(keep) + "\n")
    sub, truth = load_plaza(tmp_path)
    assert len(sub.ranges) < 0.4 * len(obs.ranges)
    res = FactorGraphMapper(solver="isam2", bias="shared", range_scale=0.065).locate(sub)
    raw, aligned = _aligned_error(res, truth)
    assert aligned < 0.5, (raw, aligned)


def test_plaza_defaults_choose_the_range_scale_from_the_data(plaza):
    # bias="auto", scale="auto": the criterion picks the shared scale (the offset it would add is
    # worth 0.2 in log-likelihood, less than its BIC penalty); figures of docs/BENCHMARKS.md
    obs, truth = plaza
    res = FactorGraphMapper(covariances=False).locate(obs)
    sel = res.info["range_error_model"]
    assert sel["selected"] == "scale", [(c["model"], round(c["bic"], 1)) for c in sel["candidates"]]
    assert 0.06 < sel["scale_value"] < 0.07
    assert 0.45 < sel["sigma_m"] < 0.6
    raw, aligned = _aligned_error(res, truth)
    assert raw <= 1.0 and aligned <= 0.21, (raw, aligned)
    assert load_plaza(shared_dataset("plaza1"), report=(rep := {}))[0] is not None
    assert rep["heading_check"]["flipped"] is False and abs(rep["heading_check"]["heading_offset_rad"]) < 0.05


# --------------------------------------------------------------------------- the initial heading


def _tour_dir(tmp_path: Path, heading_offset: float) -> tuple[Path, np.ndarray]:
    """A synthetic Plaza-style log (an L-shaped 60 m drive, 3 beacons), its ground-truth heading
    column offset by ``heading_offset`` from the direction of motion."""
    from wsrn.mapping import integrate_odometry

    n = 300
    d = np.full(n, 0.2)
    h = np.where((np.arange(n) > 140) & (np.arange(n) < 160), np.pi / 2 / 20, 0.0)
    pose0 = np.array([0.0, 0.0, 0.7])
    poses = integrate_odometry(pose0, d, h)
    t = 0.5 * np.arange(n + 1)
    beacons = np.array([[10.0, 25.0], [30.0, 5.0], [-5.0, 15.0]])
    rows_r = []
    for k in range(2, n + 1, 3):
        for b, xy in enumerate(beacons):
            rows_r.append(f"{t[k]},2,{b},{np.linalg.norm(poses[k, :2] - xy):.4f}")
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "odometry.csv").write_text(
        "time_s,delta_dist_m,delta_heading_rad\n" + "".join(f"{t[k + 1]},{d[k]},{h[k]}\n" for k in range(n)))
    (tmp_path / "ranges.csv").write_text("time_s,sender_id,beacon_id,range_m\n" + "\n".join(rows_r) + "\n")
    (tmp_path / "beacons.csv").write_text("beacon_id,x_m,y_m\n" + "".join(
        f"{b},{x},{y}\n" for b, (x, y) in enumerate(beacons)))
    (tmp_path / "ground_truth_poses.csv").write_text("time_s,x_m,y_m,heading_rad\n" + "".join(
        f"{t[k]},{poses[k, 0]},{poses[k, 1]},{poses[k, 2] + heading_offset}\n" for k in range(n + 1)))
    return tmp_path, beacons


def test_heading_opposite_to_motion_is_detected_and_fixed(tmp_path):
    d, beacons = _tour_dir(tmp_path, np.pi)
    rep: dict = {}
    obs, truth = load_plaza(d, report=rep)
    assert rep["heading_check"]["flipped"] is True
    assert abs(abs(rep["heading_check"]["heading_offset_rad"]) - np.pi) < 1e-6
    assert "heading + pi" in rep["source"]
    assert obs.initial_pose[2] == pytest.approx(0.7)
    good = FactorGraphMapper(bias="none", scale="none", covariances=False).locate(obs)
    assert good.errors(truth).max() < 0.05
    # as the log says it: the map comes out turned by pi about the start
    raw, _ = load_plaza(d, fix_heading=False)
    assert raw.initial_pose[2] == pytest.approx(0.7 + np.pi)
    bad = FactorGraphMapper(bias="none", scale="none", covariances=False).locate(raw)
    assert bad.errors(truth).min() > 10.0
    # the user's own initial pose wins
    mine, _ = load_plaza(d, initial_pose=(0.0, 0.0, 0.7), report=(rep2 := {}))
    np.testing.assert_array_equal(mine.initial_pose, [0.0, 0.0, 0.7])
    assert rep2["source"] == "given"


def test_heading_that_agrees_with_motion_is_kept(tmp_path):
    rep: dict = {}
    obs, _ = load_plaza(_tour_dir(tmp_path, 0.0)[0], report=rep)
    assert rep["heading_check"]["flipped"] is False
    assert abs(rep["heading_check"]["heading_offset_rad"]) < 1e-6
    assert obs.initial_pose[2] == pytest.approx(0.7) and rep["source"] == "ground truth"
