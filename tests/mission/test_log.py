"""MissionLog: what it keeps, how it checks its arguments, images round-trip as JPEG."""

from __future__ import annotations

import numpy as np
import pytest

from tests.report._mission import TARGET_ID, scripted_mission, stereo_pair
from wsrn.mission import MissionLog, MissionLogError
from wsrn.mission._log import JPEG_QUALITY, EstimatesRecord, MatchesRecord
from wsrn.world import resolve_scenario


@pytest.fixture(scope="module")
def scenario():
    return resolve_scenario("indoor")


def test_empty_log() -> None:
    log = MissionLog()
    assert log.is_empty()
    assert log.end_time() == 0.0
    assert log.last_estimates() is None
    assert log.true_path().shape == (0, 4)
    assert log.estimated_path().shape == (0, 4)
    assert "poses=0" in repr(log)


def test_scripted_mission_counts(scenario) -> None:
    log = scripted_mission(scenario)
    assert not log.is_empty()
    assert len(log.poses) == 16 and len(log.odometry_steps) == 12
    assert len(log.estimate_sets) == 3 and len(log.stations) == 3
    assert [p.name for p in log.phases] == ["discover", "map", "transfer", "search", "recognise", "approach"]
    assert {e.kind for e in log.radio_events} == {"HELLO", "SYNC", "HARVEST", "TRANSFER"}
    assert len(log.frames) == 2 and len(log.stereo_matches) == 1
    assert log.end_time() == max(p.t_end for p in log.phases)
    tp = log.true_path()
    assert tp.shape == (16, 4) and np.all(np.diff(tp[:, 0]) >= 0)


def test_radio_fields_are_plain(scenario) -> None:
    log = scripted_mission(scenario)
    harvest = next(e for e in log.radio_events if e.kind == "HARVEST")
    assert type(harvest.fields["rounds"]) is int
    assert isinstance(harvest.fields["members"], list)
    hello = next(e for e in log.radio_events if e.kind == "HELLO")
    assert type(hello.fields["rssi_dbm"]) is float
    log.radio(1.0, "X", arr=np.arange(3), blob=b"\x01\x02", pair=(1, 2), s={3, 1})
    f = log.radio_events[-1].fields
    assert f == {"arr": [0, 1, 2], "blob": "0102", "pair": [1, 2], "s": [1, 3]}


def test_estimates_copy_and_placed() -> None:
    log = MissionLog()
    means = np.array([[1.0, 2.0], [np.nan, np.nan]])
    covs = np.stack([np.eye(2), np.full((2, 2), np.nan)])
    log.estimates(3.0, ["a", "b"], ["A", "B"], means, covs)
    means[0, 0] = 99.0
    rec = log.last_estimates()
    assert isinstance(rec, EstimatesRecord)
    assert rec.means[0, 0] == 1.0
    assert rec.placed().tolist() == [True, False]
    with pytest.raises(ValueError):
        rec.means[0, 0] = 5.0
    log.estimates(3.0, [], [], np.zeros((0, 2)), np.zeros((0, 2, 2)))
    assert log.last_estimates().ids == ()  # the last among equal times


def test_last_estimates_by_time() -> None:
    log = MissionLog()
    log.estimates(5.0, ["a"], ["A"], [[1.0, 1.0]], [np.eye(2)])
    log.estimates(2.0, ["a"], ["A"], [[2.0, 2.0]], [np.eye(2)])
    assert log.last_estimates().t == 5.0


def test_frame_jpeg_round_trip() -> None:
    log = MissionLog()
    left, _ = stereo_pair()
    log.frame(1.0, "left", left)
    fr = log.frames[0]
    assert fr.jpeg[:2] == b"\xff\xd8" and len(fr.jpeg) < left.nbytes
    assert (fr.width, fr.height) == (left.shape[1], left.shape[0])
    back = fr.image()
    assert back.shape == left.shape and back.dtype == np.uint8
    # lossy but close at quality JPEG_QUALITY: the flat box region is nearly exact
    assert JPEG_QUALITY == 85
    assert np.abs(back[50:80, 60:100].astype(int) - left[50:80, 60:100]).mean() < 4


def test_grey_frame_becomes_bgr() -> None:
    log = MissionLog()
    grey = np.tile(np.arange(0, 256, 4, dtype=np.uint8), (32, 1))
    log.frame(0.0, "left", grey)
    back = log.frames[0].image()
    assert back.shape == (32, 64, 3)
    assert np.abs(back[..., 0].astype(int) - grey).max() < 12


def test_matches_keeps_latest_per_target() -> None:
    log = MissionLog()
    left, right = stereo_pair()
    log.matches(1.0, "a", left, right, [[1, 2]], ["both"], [[3, 4]], ["both"])
    log.matches(2.0, "b", left, right, np.zeros((0, 2)), [], np.zeros((0, 2)), [])
    log.matches(3.0, "a", left, right, [[1, 2], [5, 6]], ["left", "background"], [[3, 4]], ["right"])
    assert [m.target_id for m in log.stereo_matches] == ["a", "b"]
    rec = log.stereo_matches[0]
    assert isinstance(rec, MatchesRecord) and rec.t == 3.0
    assert rec.counts() == {
        "left": {"both": 0, "left": 1, "background": 1},
        "right": {"both": 0, "right": 1, "background": 0},
    }
    assert rec.left_image().shape == left.shape


def test_scripted_matches_counts(scenario) -> None:
    rec = scripted_mission(scenario).stereo_matches[0]
    assert rec.target_id == TARGET_ID
    assert rec.counts()["left"] == {"both": 3, "left": 1, "background": 2}


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda log: log.pose(-1.0, (0, 0, 0)), "t must be finite and >= 0"),
        (lambda log: log.pose(float("nan"), (0, 0, 0)), "t must be finite"),
        (lambda log: log.pose("soon", (0, 0, 0)), "t must be a number"),
        (lambda log: log.pose(0.0, (0, 0)), "true_xyh must have 3 values"),
        (lambda log: log.pose(0.0, (0, 0, 0), (0, np.inf, 0)), "est_xyh must be finite"),
        (lambda log: log.odometry(0.0, np.nan, 0.0), "delta_dist_m must be finite"),
        (lambda log: log.estimates(0.0, ["a"], ["A", "B"], [[0, 0]], [np.eye(2)]), "1 ids but 2 names"),
        (lambda log: log.estimates(0.0, ["a"], ["A"], [0, 0], [np.eye(2)]), r"means must have shape \(1, 2\)"),
        (lambda log: log.estimates(0.0, ["a"], ["A"], [[0, 0]], np.eye(2)), r"covs must have shape \(1, 2, 2\)"),
        (lambda log: log.radio(0.0, ""), "kind must be a non-empty string"),
        (lambda log: log.station(0.0, -1, (0, 0), "fixed"), "index must be a non-negative integer"),
        (lambda log: log.station(0.0, True, (0, 0), "fixed"), "index must be a non-negative integer"),
        (lambda log: log.phase("map", 5.0, 4.0), "t_end 4.0 is before t_start 5.0"),
        (lambda log: log.phase("", 0.0, 1.0), "name must be a non-empty string"),
        (lambda log: log.frame(0.0, "left", np.zeros((4, 4, 4), np.uint8)), r"\(H, W, 3\) uint8"),
        (lambda log: log.frame(0.0, "left", np.zeros((0, 4), np.uint8)), r"\(H, W, 3\) uint8"),
        (lambda log: log.frame(0.0, "left", np.zeros((4, 4, 3), float)), r"\(H, W, 3\) uint8"),
        (lambda log: log.detection(0.0, "a", True, 1.0, 3, fix_xy=(1.0,)), "fix_xy must have 2 values"),
    ],
)
def test_bad_arguments(call, match) -> None:
    log = MissionLog()
    with pytest.raises(MissionLogError, match=match):
        call(log)
    assert log.is_empty()


def test_bad_keypoints() -> None:
    log = MissionLog()
    left, right = stereo_pair()
    with pytest.raises(MissionLogError, match="class_left has 1 labels for 2 keypoints"):
        log.matches(0.0, "a", left, right, [[0, 0], [1, 1]], ["both"], [], [])
    with pytest.raises(MissionLogError, match=r"class_right: unknown classes \['left'\]"):
        log.matches(0.0, "a", left, right, [], [], [[0, 0]], ["left"])
    with pytest.raises(MissionLogError, match=r"kp_left must have shape \(n, 2\)"):
        log.matches(0.0, "a", left, right, [[0, 0, 0]], ["both"], [], [])
    assert not log.stereo_matches


def test_deterministic(scenario) -> None:
    a, b = scripted_mission(scenario), scripted_mission(scenario)
    assert [f.jpeg for f in a.frames] == [f.jpeg for f in b.frames]
    assert a.radio_events == b.radio_events and a.poses == b.poses and a.phases == b.phases
