"""`wsrn recognize` and `wsrn stereo-distance` agree on one frame: one recognizer, one decision, one box.

Issue 12: on one rendered frame `stereo-distance --spatial` said "not recognised", without
`--spatial` "recognised, 7.0 m" (truth 4.47 m), and `recognize` on the left image said nothing.
stereo-distance never ran the recognizer (its "recognised" was four epipolar pairs of
ratio-matched features agreeing on a depth, anywhere in the frame) and extracted the frames with
its own defaults. Now both build the same Recognizer (the clouds' defaults) and stereo-distance
measures inside the detection's box. Checked here on frames `wsrn render` makes, against their
truth.json.
"""

from __future__ import annotations

import json

import cv2
import pytest

from wsrn.cli import main

MUG, BOOK = 1, 2  # fake COIL ids of the indoor scenario's built-in looks
#: The rendered frames: (pose, light, speed, turn); the first has the mug 1.36 m ahead, in full light.
FRAMES = {
    "near": ("7.871,0.827,0.3", "1", "0", "0"),
    "dim, moving": ("6.863,1.045,0.1", "0.05", "0.3", "0.2"),
}


@pytest.fixture(scope="module")
def clouds(tmp_path_factory):
    """The looks as COIL-style photo folders (obj<N>__<A>.png), and their clouds by `wsrn cloud build`."""
    from wsrn.camera import appearances_for
    from wsrn.world import resolve_scenario

    d = tmp_path_factory.mktemp("looks")
    coil = d / "coil"
    coil.mkdir()
    looks = {a.name: a for a in appearances_for(resolve_scenario("indoor"))}
    args = []
    for obj, name, angles in ((MUG, "mug", (40, 60, 80, 100)), (BOOK, "book", (80, 100, 120, 140))):
        app = looks[name]
        for view, angle in zip(app.views, app.angles_deg):
            cv2.imwrite(str(coil / f"obj{obj}__{int(angle)}.png"), view)
        out = d / f"{name}.cloud"
        assert main(["cloud", "build", "--name", name, "--size", "0.3,0.3,0.2", "--selection", "clutter", "--quiet",
                     "--out", str(out), *(str(coil / f"obj{obj}__{a}.png") for a in angles)]) == 0
        args += ["--cloud", str(out)]
    return coil, args


def _render(tmp_path, coil, frame: str, capsys) -> dict:
    pose, light, speed, turn = FRAMES[frame]
    out = tmp_path / "frame"
    # the indoor objects in order (blue box, ball, plush, book, mug): the mug wears its own look
    assert main(["render", "--coil", str(coil), "--objects", f"{BOOK},{BOOK},{BOOK},{BOOK},{MUG}",
                 "--object-height", "0.2", "--pose", pose, "--light", light, "--speed", speed, "--turn", turn,
                 "--size", "480x360", "--f-px", "470", "--textures", "synthetic", "--seed", "1", "--quiet",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    return json.loads((out / "truth.json").read_text())


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_recognize_and_stereo_distance_give_one_decision_and_box(tmp_path, clouds, frame, capsys):
    coil, cloud_args = clouds
    truth = _render(tmp_path, coil, frame, capsys)
    mug = next(o for o in truth["objects"] if o["label"] == 4)
    f = tmp_path / "frame"
    assert main(["recognize", *cloud_args, str(f / "left.png"), "--json", "--quiet"]) == 0
    (rec,) = json.loads(capsys.readouterr().out)["results"]
    assert main(["stereo-distance", "--left", str(f / "left.png"), "--right", str(f / "right.png"),
                 "--calib", str(f / "calib.toml"), *cloud_args, "--object", "mug", "--json", "--quiet"]) == 0
    st = json.loads(capsys.readouterr().out)
    seen = {d["object"]: d for d in rec["detections"]}
    assert st["object"] == "mug" and st["recognised"] == ("mug" in seen)
    if st["recognised"]:
        assert st["detection"] == seen["mug"]  # the same detection: inliers, score and box
        x0, y0, x1, y1 = st["detection"]["bbox"]
        tx0, ty0, tx1, ty1 = mug["bbox_left"]
        assert x0 < tx1 and tx0 < x1 and y0 < ty1 and ty0 < y1  # on the mug
        if st["distance_m"] is not None:  # else fewer than 4 stereo pairs agreed on a depth: none is given
            # the features lie on the mug's front surface: its depth, within a few %
            assert st["distance_m"] == pytest.approx(mug["surface_depth_m"], rel=0.03)
            assert st["range_m"] >= st["distance_m"] and st["sigma_range_m"] > 0
    else:
        assert st["detection"] is None and st["distance_m"] is None
    # without --object the best detection is measured: recognize's best
    assert main(["stereo-distance", "--left", str(f / "left.png"), "--right", str(f / "right.png"),
                 "--calib", str(f / "calib.toml"), *cloud_args, "--json", "--quiet"]) == 0
    best = json.loads(capsys.readouterr().out)
    assert best["object"] == rec["best"]
    assert best["detection"] == (seen[rec["best"]] if rec["best"] else None)
    if frame == "near":  # the mug in full view, 1.36 m ahead: found, and measured
        assert rec["best"] == "mug" and st["distance_m"] is not None
        # the human output shows the same box
        assert main(["recognize", *cloud_args, str(f / "left.png"), "--quiet"]) == 0
        said = capsys.readouterr().out
        assert main(["stereo-distance", "--left", str(f / "left.png"), "--right", str(f / "right.png"),
                     "--calib", str(f / "calib.toml"), *cloud_args, "--quiet"]) == 0
        measured = capsys.readouterr().out
        box = said.split("inliers, ")[1].split(" px")[0]
        assert measured.startswith(f"mug: recognised ({seen['mug']['inliers']} inliers, {box} px) at ")
        assert f"{st['distance_m']:.2f} m" in measured


def test_stereo_distance_refuses_an_unknown_object(tmp_path, clouds, capsys):
    coil, cloud_args = clouds
    _render(tmp_path, coil, "near", capsys)
    f = tmp_path / "frame"
    assert main(["stereo-distance", "--left", str(f / "left.png"), "--right", str(f / "right.png"),
                 "--calib", str(f / "calib.toml"), *cloud_args, "--object", "teapot"]) == 2
    assert "teapot" in capsys.readouterr().err
