"""`wsrn map` on real-style range logs: the range error model and the initial pose in the JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.mapping.test_plaza import _tour_dir
from wsrn.cli import main


def _map(capsys, *argv: str) -> dict:
    assert main(["map", *argv, "--json", "--quiet"]) == 0
    return json.loads(capsys.readouterr().out)


def test_plaza_heading_flip_reported_and_range_model_in_json(tmp_path, capsys):
    d, beacons = _tour_dir(tmp_path / "log", np.pi)
    out = _map(capsys, "--plaza", str(d))
    assert out["initial_pose"]["heading_check"]["flipped"] is True
    assert out["initial_pose"]["initial_pose"][2] == pytest.approx(0.7)
    assert out["range_error_model"]["selected"] in ("none", "offset", "scale", "offset+scale",
                                                   "offset-per-object", "offset-per-object+scale")
    assert [c["model"] for c in out["range_error_model"]["candidates"]][0] == "none"
    assert out["mean_error_m"] < 0.1
    given = _map(capsys, "--plaza", str(d), "--initial-pose", "0,0,3.8416", "--range-error", "none")
    assert given["initial_pose"]["source"] == "given"
    assert given["range_error_model"]["selected"] == "none" and given["mean_error_m"] > 10


def test_other_mappers_get_the_graphs_calibration(tmp_path, capsys):
    d, _ = _tour_dir(tmp_path / "log", 0.0)
    rng = np.random.default_rng(2)
    lines = (d / "ranges.csv").read_text().splitlines()
    rows = [ln.split(",") for ln in lines[1:]]
    (d / "ranges.csv").write_text(lines[0] + "\n" + "".join(
        f"{t},{s},{b},{1.06 * float(r) + rng.normal(0, 0.1):.4f}\n" for t, s, b, r in rows))
    out = _map(capsys, "--plaza", str(d), "-a", "ekf")
    rem = out["range_error_model"]
    assert rem["selected"] == "scale" and rem["applied_to"] == "ekf" and rem["estimated_by"] == "graph"
    assert rem["scale_value"] == pytest.approx(0.06, abs=0.005)
    plain = _map(capsys, "--plaza", str(d), "-a", "ekf", "--range-error", "none")
    assert out["mean_error_m"] < plain["mean_error_m"]


def test_initial_pose_needs_three_numbers():
    with pytest.raises(SystemExit):
        main(["map", "--odometry", "x.csv", "--ranges", "y.csv", "--initial-pose", "1,2"])
