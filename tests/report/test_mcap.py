"""mission.mcap: read back with mcap's reader; Foxglove schema names, JSON, monotonic times, images."""

from __future__ import annotations

import base64
import json
from collections import Counter, defaultdict

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from tests.report._mission import TARGET_ID, scripted_mission
from wsrn.mission import MissionLog
from wsrn.report import write_mcap
from wsrn.world import resolve_scenario

EXPECTED_SCHEMAS = {
    "/robot/pose_true": "foxglove.PoseInFrame",
    "/robot/pose_est": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/robot/odometry": "wsrn.Odometry",
    "/map/estimates": "foxglove.SceneUpdate",
    "/map/estimates_data": "wsrn.ObjectEstimates",
    "/map/stations": "foxglove.SceneUpdate",
    "/world/scene": "foxglove.SceneUpdate",
    "/radio/events": "wsrn.RadioEvent",
    "/mission/stations": "wsrn.Station",
    "/mission/phases": "wsrn.Phase",
    "/vision/detections": "wsrn.Detection",
    "/camera/left": "foxglove.CompressedImage",
    "/camera/right": "foxglove.CompressedImage",
    "/vision/matches/left": "foxglove.CompressedImage",
    "/vision/matches/right": "foxglove.CompressedImage",
    "/vision/matches/left/keypoints": "foxglove.ImageAnnotations",
    "/vision/matches/right/keypoints": "foxglove.ImageAnnotations",
    "/log": "foxglove.Log",
}


@pytest.fixture(scope="module")
def scenario():
    return resolve_scenario("indoor")


@pytest.fixture(scope="module")
def mcap_file(tmp_path_factory, scenario):
    log = scripted_mission(scenario)
    path = tmp_path_factory.mktemp("mcap") / "mission.mcap"
    assert write_mcap(log, path, scenario) == path
    return log, path


def _read(path):
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = [(ch.topic, sc.name, sc.encoding, ch.message_encoding, m.log_time, m.publish_time, m.data)
                    for sc, ch, m in reader.iter_messages(log_time_order=False)]  # fmt: skip
    return summary, metadata, messages


def test_channels_and_schemas(mcap_file) -> None:
    _, path = mcap_file
    summary, metadata, messages = _read(path)
    topics = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert topics == EXPECTED_SCHEMAS
    for sc in summary.schemas.values():
        assert sc.encoding == "jsonschema"
        schema = json.loads(sc.data)
        assert schema["title"] == sc.name and schema["type"] == "object"
    assert all(ch.message_encoding == "json" for ch in summary.channels.values())
    assert metadata["wsrn.mission"]["scenario"] == "indoor"
    assert metadata["wsrn.mission"]["frame_id"] == "map"


def test_message_counts(mcap_file) -> None:
    log, path = mcap_file
    summary, _, messages = _read(path)
    counts = Counter(t for t, *_ in messages)
    assert counts["/robot/pose_true"] == len(log.poses) == 16
    assert counts["/robot/pose_est"] == 16
    assert counts["/tf"] == 16
    assert counts["/robot/odometry"] == 12
    assert counts["/map/estimates"] == counts["/map/estimates_data"] == 3
    assert counts["/radio/events"] == len(log.radio_events) == 14
    assert counts["/mission/stations"] == counts["/map/stations"] == 3
    assert counts["/mission/phases"] == 6
    assert counts["/vision/detections"] == 2
    assert counts["/camera/left"] == counts["/camera/right"] == 1
    assert counts["/vision/matches/left"] == counts["/vision/matches/right/keypoints"] == 1
    assert counts["/world/scene"] == 1
    assert counts["/log"] == 14 + 3 + 6 + 2
    assert summary.statistics.message_count == len(messages)


def test_json_and_monotonic_times(mcap_file) -> None:
    _, path = mcap_file
    _, _, messages = _read(path)
    last = defaultdict(lambda: -1)
    seen_order = []
    for topic, _name, _enc, _menc, log_time, publish_time, data in messages:
        msg = json.loads(data)  # strict JSON: no NaN
        assert log_time >= last[topic], topic
        last[topic] = log_time
        assert publish_time == log_time
        if "timestamp" in msg:
            assert msg["timestamp"]["sec"] * 10**9 + msg["timestamp"]["nsec"] == log_time
        seen_order.append(log_time)
    assert seen_order == sorted(seen_order)  # written in time order overall


def test_poses_and_estimates(mcap_file, scenario) -> None:
    log, path = mcap_file
    _, _, messages = _read(path)
    by = defaultdict(list)
    for topic, *_, log_time, _pt, data in messages:
        by[topic].append((log_time, json.loads(data)))
    t0, p0 = by["/robot/pose_true"][0]
    assert t0 == round(log.poses[0].t * 1e9)
    assert p0["frame_id"] == "map"
    x, y, h = log.poses[0].true_xyh
    pos, q = p0["pose"]["position"], p0["pose"]["orientation"]
    assert (pos["x"], pos["y"], pos["z"]) == pytest.approx((x, y, 0.0))
    assert 2 * np.arctan2(q["z"], q["w"]) == pytest.approx(h)
    # the first snapshot places 3 of 5 objects: numbers null, no entity for the others
    _, first = by["/map/estimates_data"][0]
    assert [o["placed"] for o in first["objects"]] == [True, True, True, False, False]
    assert first["objects"][4]["x"] is None
    _, scene = by["/map/estimates"][0]
    assert len(scene["entities"]) == 3 and scene["deletions"][0]["type"] == 1
    ent = scene["entities"][0]
    assert ent["frame_id"] == "map" and ent["id"].startswith("estimate/")
    assert ent["lines"][0]["type"] == 1 and len(ent["lines"][0]["points"]) > 10
    _, world = by["/world/scene"][0]
    ids = {e["id"] for e in world["entities"]}
    assert "world/room" in ids
    assert {f"world/obstacle/{i}" for i in range(len(scenario.obstacles))} <= ids
    assert {f"world/object/{o.id}" for o in scenario.objects} <= ids
    _, radio = by["/radio/events"][-1]
    assert radio["kind"] == "TRANSFER" and radio["fields"]["object"] == TARGET_ID
    _, det = by["/vision/detections"][-1]
    assert det["recognised"] and det["fix_x"] == pytest.approx(5.3)


def test_images_decode(mcap_file) -> None:
    log, path = mcap_file
    _, _, messages = _read(path)
    images = {
        t: json.loads(d)
        for t, *_, d in messages
        if t.startswith(("/camera/", "/vision/matches/")) and "keypoints" not in t
    }
    for topic, msg in images.items():
        assert msg["format"] == "jpeg"
        img = cv2.imdecode(np.frombuffer(base64.b64decode(msg["data"]), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape == (120, 160, 3), topic
    ann = next(json.loads(d) for t, *_, d in messages if t == "/vision/matches/left/keypoints")
    n = sum(len(p["points"]) for p in ann["points"])
    assert n == len(log.stereo_matches[0].kp_left)
    green = [p for p in ann["points"] if p["fill_color"]["g"] > 0.5 and p["fill_color"]["r"] < 0.5]
    assert len(green[0]["points"]) == 3  # "both": green, as in Fig. 9


def test_deterministic_and_atomic(tmp_path, scenario) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_mcap(scripted_mission(scenario), a, scenario)
    write_mcap(scripted_mission(scenario), b, scenario)
    assert a.read_bytes() == b.read_bytes()
    write_mcap(scripted_mission(scenario), a, scenario)  # replaces in place
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap", "b.mcap"]  # no temp file left


def test_empty_log_without_scenario(tmp_path) -> None:
    path = write_mcap(MissionLog(), tmp_path / "empty.mcap")
    summary, metadata, messages = _read(path)
    assert messages == [] and summary.statistics.message_count == 0
    assert "scenario" not in metadata["wsrn.mission"]


def test_unsorted_records_are_written_in_time_order(tmp_path) -> None:
    log = MissionLog()
    for t in (3.0, 1.0, 2.0):
        log.pose(t, (t, 0.0, 0.0))
    log.phase("map", 5.0, 6.0)
    log.phase("discover", 0.0, 5.0)
    _, _, messages = _read(write_mcap(log, tmp_path / "m.mcap"))
    xs = [json.loads(d)["pose"]["position"]["x"] for t, *_, d in messages if t == "/robot/pose_true"]
    assert xs == [1.0, 2.0, 3.0]
    assert "/robot/pose_est" not in {t for t, *_ in messages}
    assert [json.loads(d)["name"] for t, *_, d in messages if t == "/mission/phases"] == ["discover", "map"]


_JSON_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def _conforms(value, schema: dict, path: str) -> list[str]:
    """Mini JSON-schema check: declared types, enum constants, no undeclared keys (enough here)."""
    errors = []
    if "oneOf" in schema:
        if value not in [o["const"] for o in schema["oneOf"]]:
            errors.append(f"{path}: {value!r} not one of the enum constants")
        return errors
    types = schema.get("type")
    types = [types] if isinstance(types, str) else (types or [])
    ok = not types
    for t in types:
        if t == "number":
            ok |= isinstance(value, int | float) and not isinstance(value, bool)
        elif t == "integer":
            ok |= isinstance(value, int) and not isinstance(value, bool)
        else:
            ok |= isinstance(value, _JSON_TYPES[t])
    if not ok:
        return [f"{path}: {type(value).__name__} is not {types}"]
    if isinstance(value, dict) and "properties" in schema:
        for k, v in value.items():
            if k not in schema["properties"]:
                errors.append(f"{path}.{k}: not declared in the schema")
            else:
                errors += _conforms(v, schema["properties"][k], f"{path}.{k}")
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            errors += _conforms(v, schema["items"], f"{path}[{i}]")
    return errors


def test_messages_conform_to_their_schemas(mcap_file) -> None:
    _, path = mcap_file
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        errors = []
        for sc, ch, m in reader.iter_messages():
            errors += _conforms(json.loads(m.data), json.loads(sc.data), ch.topic)
    assert errors == []
