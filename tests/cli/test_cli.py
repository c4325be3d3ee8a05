"""CLI smoke tests: every command, its outputs, and its error messages."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wsrn.cli import main
from wsrn.radio import LINKTYPE_IEEE802_15_4_TAP, decode_frame, mpdus, read_pcap

FAST = """
scenario = "indoor"
[protocol.discovery]
tc_s = 0.5
duty_cycle = 0.02
[protocol.harvest]
n_channels = 2
[mission]
explore = "path"
until = "map"
"""


def test_help_is_instant_and_lists_commands():
    out = subprocess.run([sys.executable, "-m", "wsrn.cli", "--help"], capture_output=True, text=True, check=True)
    assert "scenarios" in out.stdout and "run" in out.stdout
    # Heavy libraries are not imported for --help.
    code = "import sys, wsrn.cli; wsrn.cli.build_parser(); print('simpy' in sys.modules, 'numpy' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["False", "False"]


def test_scenarios_lists_builtins(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == ["indoor", "outdoor", "warehouse"]
    assert main(["scenarios", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {s["name"] for s in data["scenarios"]} == {"indoor", "outdoor", "warehouse"}


def test_scenarios_save_then_run_from_the_file(tmp_path, capsys):
    assert main(["scenarios", "--save", "outdoor", "--out", str(tmp_path / "outdoor.toml")]) == 0
    capsys.readouterr()
    cfg = tmp_path / "c.toml"
    cfg.write_text(FAST.replace('"indoor"', f'"{tmp_path / "outdoor.toml"}"'))
    assert main(["run", "--config", str(cfg), "--out", str(tmp_path / "r"), "--json", "--seed", "3"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["scenario"] == "outdoor"


@pytest.fixture(scope="module")
def indoor_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("run")
    cfg = base / "fast.toml"
    cfg.write_text(FAST)
    outs = []
    for name in ("a", "b"):
        out = base / name
        assert main(["run", "--config", str(cfg), "--seed", "4", "--out", str(out), "--json"]) == 0
        outs.append(out)
    return outs


def test_run_writes_every_output_with_ground_truth(indoor_run):
    out = indoor_run[0]
    for f in ("rssi.csv", "odometry.csv", "truth_path.csv", "summary.json", "radio.pcap", "scenario.toml",
              "config.toml"):
        assert (out / f).is_file(), f
    with (out / "rssi.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["time_s", "station", "tx", "rx", "channel", "rssi_dbm"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples"] == len(rows)
    ids = {o["id"] for o in summary["objects"]}
    assert {r["tx"] for r in rows} | {r["rx"] for r in rows} <= ids | {"robot"}
    assert len(summary["objects"]) == 5 and len(summary["stations"]) == 10
    for o in summary["objects"]:
        assert set(o) >= {"id", "name", "true_xy", "discovered_at_s"}
        assert o["discovered_at_s"] is not None
    assert {s["index"] for s in summary["stations"]} == set(range(10))
    assert {int(r["channel"]) for r in rows} == {26, 11}


def test_run_odometry_integrates_to_the_true_path(indoor_run):
    import numpy as np

    odo = np.loadtxt(indoor_run[0] / "odometry.csv", delimiter=",", skiprows=1)
    truth = np.loadtxt(indoor_run[0] / "truth_path.csv", delimiter=",", skiprows=1)
    assert len(truth) == len(odo) + 1
    # Noisy but unbiased: the dead-reckoned end point is within a few % of the path length.
    from wsrn.mapping import integrate_odometry

    dr = integrate_odometry(truth[0, 1:], odo[:, 1], odo[:, 2])
    length = np.sum(np.abs(odo[:, 1]))
    from wsrn.world import builtin_scenario

    assert length == pytest.approx(builtin_scenario("indoor").path_length_m(), rel=0.1)
    assert np.linalg.norm(dr[-1, :2] - truth[-1, 1:3]) < 0.15 * length
    assert np.linalg.norm(dr[-1, :2] - truth[-1, 1:3]) > 0.0  # the odometry is noisy


def test_pcap_of_a_run_reads_back_with_correct_fcs(indoor_run):
    linktype, _ = read_pcap(indoor_run[0] / "radio.pcap")
    assert linktype == LINKTYPE_IEEE802_15_4_TAP
    recs = mpdus(indoor_run[0] / "radio.pcap")
    summary = json.loads((indoor_run[0] / "summary.json").read_text())
    assert len(recs) == summary["losses"]["frames_on_air"]
    times = [t for t, _, _ in recs]
    assert times == sorted(times)
    channels = set()
    for _, mpdu, tap in recs:
        decode_frame(mpdu)  # raises DecodeError on a bad FCS
        assert tap.fcs_type == 1 and tap.page == 0 and 11 <= tap.channel <= 26
        channels.add(tap.channel)
        assert tap.rss_dbm is None or -120.0 < tap.rss_dbm < 10.0
    assert len(channels) > 1  # the multichannel harvest shows
    assert sum(tap.rss_dbm is not None for _, _, tap in recs) > len(recs) // 3  # heard at the robot


def test_same_seed_gives_byte_identical_outputs(indoor_run):
    a, b = indoor_run
    for f in ("rssi.csv", "odometry.csv", "truth_path.csv", "summary.json", "radio.pcap", "config.toml"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_bad_config_key_is_one_clear_line(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[protocol.harvest]\nn_chanels = 3\n")
    assert main(["run", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "protocol.harvest.n_chanels: unknown field" in err
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_bad_value_and_unknown_scenario(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[protocol.discovery]\nduty_cycle = 2.0\n")
    assert main(["run", "--config", str(cfg)]) == 2
    assert "duty_cycle" in capsys.readouterr().err
    assert main(["run", "--scenario", "attic"]) == 2
    assert "unknown scenario 'attic'" in capsys.readouterr().err


def test_negative_seed_is_an_argument_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--seed", "-3"])
    assert exc.value.code == 2
    assert "non-negative" in capsys.readouterr().err


@pytest.mark.skipif(__import__("shutil").which("tshark") is None,
                    reason="tshark not installed: the pure-Python reader test above covers the pcap")
def test_tshark_reads_a_run_pcap_with_every_fcs_correct(indoor_run):
    import re

    out = subprocess.run(["tshark", "-n", "-r", str(indoor_run[0] / "radio.pcap"), "-V"],
                         capture_output=True, text=True, check=True, timeout=120).stdout
    summary = json.loads((indoor_run[0] / "summary.json").read_text())
    statuses = re.findall(r"FCS: 0x[0-9a-fA-F]{4} \((Correct|Incorrect)", out)
    assert len(statuses) == summary["losses"]["frames_on_air"]
    assert set(statuses) == {"Correct"}
    # with wsrn's Lua dissector every frame is one of its messages, on the harvest's channels
    lua = Path(__file__).resolve().parents[2] / "tools" / "wireshark" / "wsrn.lua"
    rows = subprocess.run(["tshark", "-n", "-X", f"lua_script:{lua}", "-r", str(indoor_run[0] / "radio.pcap"),
                           "-T", "fields", "-e", "wsrn.type", "-e", "wpan-tap.ch_num"],
                          capture_output=True, text=True, check=True, timeout=120).stdout.splitlines()
    kinds = [r.split("\t") for r in rows]
    assert len(kinds) == len(statuses) and all(k in {"1", "2", "3", "4"} for k, _ in kinds)
    channels = {int(c) for _, c in kinds}
    assert len(channels) > 1 and channels <= set(range(11, 27))  # the harvest's channel hops show


def test_ranging_fit_then_map_a_run(indoor_run, tmp_path, capsys):
    model = tmp_path / "ranging.json"
    assert main(["ranging", "fit", str(indoor_run[1]), "--out", str(model)]) == 0
    capsys.readouterr()
    data = json.loads(model.read_text())["ranging_model"]
    assert 1.0 < data["eta"] < 3.0 and len(data["offsets_db"]) == 5
    assert main(["map", "--algorithm", "mds", "--run", str(indoor_run[0]), "--ranging", str(model),
                 "--json", "--out", str(tmp_path / "m"), "--plot"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["algorithm"] == "mds" and len(out["objects"]) == 5
    for o in out["objects"]:
        assert set(o) >= {"id", "x", "y", "cov", "error_m"}
        assert np.asarray(o["cov"]).shape == (2, 2)
    assert out["mean_error_m"] < 6.0  # RSSI mapping of a 10 m x 4 m room: metres, not tens of metres
    assert (tmp_path / "m" / "map.png").stat().st_size > 10_000
    assert (tmp_path / "m" / "map.svg").is_file()
    # same inputs, same bytes: the wall clock goes to timing.json, not map.json; no dates in the plots
    assert main(["map", "--algorithm", "mds", "--run", str(indoor_run[0]), "--ranging", str(model),
                 "--out", str(tmp_path / "m2"), "--plot"]) == 0
    for f in ("map.json", "map.svg", "map.png"):
        assert (tmp_path / "m" / f).read_bytes() == (tmp_path / "m2" / f).read_bytes(), f
    assert "seconds" not in out and json.loads((tmp_path / "m" / "timing.json").read_text())["mapper_s"] >= 0
    # the human output names each object as its HELLO profile did (the run's summary.json), beside its id
    text = capsys.readouterr().out
    summary = json.loads((indoor_run[0] / "summary.json").read_text())
    for o in summary["objects"]:
        (line,) = [ln for ln in text.splitlines() if o["id"] in ln]
        assert line.strip().startswith(o["name"] + " "), line


def test_map_errors_are_one_line(tmp_path, capsys):
    assert main(["map", "--run", str(tmp_path / "missing")]) == 1
    assert capsys.readouterr().err.strip() == f"wsrn: error: {tmp_path / 'missing'}: no such run folder"
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    (tmp_path / "r").mkdir()
    assert main(["map", "--run", str(tmp_path / "r"), "--ranging", str(bad)]) == 1


def test_map_plaza_reports_raw_and_aligned_errors(capsys):
    from tests.conftest import shared_dataset

    plaza = shared_dataset("plaza1")
    assert main(["map", "--algorithm", "mds", "--plaza", str(plaza), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["objects"]) == 4
    assert 0 < out["mean_error_aligned_m"] <= out["mean_error_m"] < 10


def test_map_takes_mapper_hyperparameters_from_config(indoor_run, tmp_path, capsys):
    cfg = tmp_path / "m.toml"
    cfg.write_text('[mapper.mds]\nweighting = "inverse-variance"\n')
    model = tmp_path / "r.json"
    assert main(["ranging", "fit", str(indoor_run[1]), "--out", str(model)]) == 0
    assert main(["map", "-a", "mds", "--run", str(indoor_run[0]), "--ranging", str(model), "--config", str(cfg),
                 "--json"]) == 0
    capsys.readouterr()
    cfg.write_text("[mapper.mds]\nweigting = 1\n")
    assert main(["map", "-a", "mds", "--run", str(indoor_run[0]), "--ranging", str(model), "--config",
                 str(cfg)]) == 2
    assert "mapper.mds.weigting: unknown parameter" in capsys.readouterr().err


def _texture(path):
    import cv2

    rng = np.random.default_rng(0)
    img = (rng.random((160, 200)) * 255).astype(np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 2.0)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    cv2.imwrite(str(path), img)
    return path


def test_features_cloud_build_and_info(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    img = _texture(tmp_path / "v.png")
    assert main(["features", str(img), "--out", str(tmp_path / "f.npz"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    data = np.load(tmp_path / "f.npz")
    assert data["keypoints"].shape == (info["features"], 5) and data["descriptors"].dtype == np.uint8
    assert main(["cloud", "build", "--name", "tex", "--out", str(tmp_path / "t.cloud"), str(img), "--json"]) == 0
    built = json.loads(capsys.readouterr().out)
    assert built["count"] > 0 and built["bytes"] == (tmp_path / "t.cloud").stat().st_size
    assert main(["cloud", "info", str(tmp_path / "t.cloud"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["checksum"] == built["checksum"]
    raw = bytearray((tmp_path / "t.cloud").read_bytes())
    raw[60] ^= 0xFF
    (tmp_path / "bad.cloud").write_bytes(bytes(raw))
    assert main(["cloud", "info", str(tmp_path / "bad.cloud")]) == 1
    assert "checksum" in capsys.readouterr().err
    (tmp_path / "junk.png").write_bytes(b"not a png")
    assert main(["features", str(tmp_path / "junk.png")]) == 1
    assert "not an image" in capsys.readouterr().err


def test_stereo_distance_on_a_middlebury_scene(tmp_path, capsys):
    import cv2

    from tests.conftest import shared_dataset

    scene = shared_dataset("middlebury") / "Piano"
    left = cv2.imread(str(scene / "im0.png"))
    h, w = left.shape[:2]
    cv2.imwrite(str(tmp_path / "obj.png"), left[h // 2 - 120: h // 2 + 120, w // 2 - 120: w // 2 + 120])
    assert main(["cloud", "build", "--name", "piano", "--out", str(tmp_path / "p.cloud"),
                 str(tmp_path / "obj.png")]) == 0
    capsys.readouterr()
    assert main(["stereo-distance", "--left", str(scene / "im0.png"), "--right", str(scene / "im1.png"),
                 "--calib", str(scene / "calib.txt"), "--cloud", str(tmp_path / "p.cloud"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["recognised"] and set(out["features"]) == {"both", "left_only", "right_only", "background"}
    assert 1.5 < out["distance_m"] < 3.5  # the piano is ~2.5 m from the rig
    bad = tmp_path / "calib.txt"
    bad.write_text("cam0=[1 0 1; 0 1 1; 0 0 1]\n")
    assert main(["stereo-distance", "--left", str(scene / "im0.png"), "--right", str(scene / "im1.png"),
                 "--calib", str(bad), "--cloud", str(tmp_path / "p.cloud")]) == 1
    assert "calib.txt" in capsys.readouterr().err


def _coil_clouds(tmp_path, capsys) -> tuple:
    """COIL objects 13 and 39, their clouds built by `wsrn cloud build` with its defaults."""
    from tests.conftest import shared_dataset

    coil = shared_dataset("coil")
    clouds = []
    for obj in (13, 39):
        views = [str(coil / f"obj{obj}__{a}.png") for a in range(0, 360, 30)]
        out = tmp_path / f"o{obj}.cloud"
        assert main(["cloud", "build", "--name", f"obj{obj}", "--out", str(out), *views]) == 0
        clouds += ["--cloud", str(out)]
    capsys.readouterr()
    return coil, clouds


def test_recognize_json_has_one_result_per_image_in_order(tmp_path, capsys):
    coil, clouds = _coil_clouds(tmp_path, capsys)
    imgs = [str(coil / "obj39__15.png"), str(coil / "obj13__45.png")]
    assert main(["recognize", *clouds, *imgs, "--min-inliers", "3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["results"]
    assert [r["image"] for r in res] == imgs
    assert [r["best"] for r in res] == ["obj39", "obj13"]
    for r in res:
        for d in r["detections"]:
            assert set(d) >= {"object", "score", "inliers", "bbox"} and len(d["bbox"]) == 4


def test_recognize_defaults_come_from_the_clouds_and_the_region_options_work(tmp_path, capsys):
    coil, clouds = _coil_clouds(tmp_path, capsys)
    img = str(coil / "obj39__15.png")
    assert main(["recognize", *clouds, img, "--json"]) == 0  # min inliers, method, contrast: the clouds'
    assert json.loads(capsys.readouterr().out)["results"][0]["best"] == "obj39"
    assert main(["recognize", *clouds, img, "--roi", "0,0,128,128", "--upsample", "1.5",
                 "--contrast-threshold", "0.02", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["results"][0]
    assert res["best"] == "obj39" and all(0 <= v <= 128 for v in res["detections"][0]["bbox"])  # frame pixels
    # an absent object (COIL 45): nothing named; JSON and text say which object came closest, how close
    absent = str(coil / "obj45__0.png")
    assert main(["recognize", *clouds, absent, "--json", "--quiet"]) == 0
    res = json.loads(capsys.readouterr().out)["results"][0]
    assert res["best"] is None and set(res["evidence"]) == {"obj13", "obj39"}
    cand = res["candidate"]
    assert cand["object"] in ("obj13", "obj39") and cand["log_odds"] < cand["threshold"] == 2.5
    assert main(["recognize", *clouds, absent, "--quiet"]) == 0
    assert (f"nothing recognised; closest {cand['object']}, log-odds {cand['log_odds']:.2f} (2.50 needed)"
            in capsys.readouterr().out)
    assert main(["recognize", *clouds, "--sequence", img, "--roi", "0,0,64,64"]) == 2  # a usage error
    assert "not with --sequence" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["recognize", *clouds, img, "--upsample", "-2"])


def test_render_then_cloud_then_stereo_distance(tmp_path, capsys):
    """The simulated rig's pair, read back by the stereo tools, gives the rendered depth."""
    import cv2

    from tests.camera.test_render import _appearance
    from wsrn.vision._stereo import load_calibration, read_pfm

    coil = tmp_path / "coil"
    coil.mkdir()
    app = _appearance(n_views=4)
    views = []
    for view, angle in zip(app.views, app.angles_deg):
        views.append(coil / f"obj1__{int(angle)}.png")
        cv2.imwrite(str(views[-1]), view)
    out = tmp_path / "frame"
    # indoor object 1 (1.2, 0.4, base 0.7): look at it from 1.5 m along +x
    assert main(["render", "--coil", str(coil), "--objects", "1", "--object-height", "0.3", "--pose", "2.6,0.4,3.14159",
                 "--size", "480x360", "--f-px", "450", "--seed", "2", "--out", str(out), "--json"]) == 0
    truth = json.loads(capsys.readouterr().out)
    assert {"left.png", "right.png", "truth.json", "calib.toml", "disparity_left.pfm"} <= set(truth["files"])
    (obj,) = [o for o in truth["objects"] if o["label"] == 0]
    disp = read_pfm(out / "disparity_left.pfm")
    calib = load_calibration(out / "calib.toml")
    assert disp.shape == (360, 480) and calib.is_rectified()
    x0, y0, x1, y1 = obj["bbox_left"]
    assert np.median(disp[y0:y1, x0:x1]) == pytest.approx(450 * 0.12 / obj["surface_depth_m"], rel=0.01)
    # the label PNG's pixels of this object carry truth.json's label_png, and lie in its box
    import cv2

    labels = cv2.imread(str(out / "labels_left.png"), cv2.IMREAD_UNCHANGED)
    assert labels.dtype == np.uint16 and json.loads((out / "truth.json").read_text())["objects"][0]["label_png"] == 1
    ys, xs = np.nonzero(labels == obj["label_png"])
    assert len(xs) > 100 and obj["label_png"] == obj["label"] + 1
    assert (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) == (x0, y0, x1, y1)
    cloud = tmp_path / "obj1.cloud"
    assert main(["cloud", "build", "--name", "obj1", "--size", "0.2,0.2,0.3", "--per-view", "60",
                 "--out", str(cloud), *map(str, views)]) == 0
    capsys.readouterr()
    assert main(["stereo-distance", "--left", str(out / "left.png"), "--right", str(out / "right.png"),
                 "--calib", str(out / "calib.toml"), "--cloud", str(cloud), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    # the features lie on the object's front surface, 0.1 m (half its width) before its axis
    assert obj["depth_m"] - obj["surface_depth_m"] == pytest.approx(0.1, abs=0.01)
    assert res["recognised"] and res["distance_m"] == pytest.approx(obj["surface_depth_m"], rel=0.03)
    # the axis' depth: the surface's plus a quarter of the stated width and depth (0.1 m here)
    assert res["axis_distance_m"] == pytest.approx(res["distance_m"] + 0.1)
    assert res["axis_distance_m"] == pytest.approx(obj["depth_m"], rel=0.03)


def test_render_rejects_bad_arguments(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "coil").mkdir()
    with pytest.raises(SystemExit):
        main(["render", "--coil", "coil", "--pose", "1,2"])
    assert "X,Y,HEADING" in capsys.readouterr().err
    assert main(["render", "--coil", "coil", "--pose", "1,2,0"]) == 1
    assert "no views" in capsys.readouterr().err


def test_render_without_coil_dresses_the_scenario_in_its_built_in_looks(tmp_path, capsys):
    from wsrn.world import builtin_scenario

    out = tmp_path / "f"
    assert main(["render", "--pose", "3.2,1.2,0.2", "--size", "240x180", "--f-px", "240", "--out", str(out),
                 "--quiet"]) == 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["looks"] == "built-in" and truth["coil_ids"] is None
    names = {o.name for o in builtin_scenario("indoor").objects}
    seen = [o for o in truth["objects"] if o["bbox_left"] is not None]
    assert seen and {o["name"] for o in truth["objects"]} <= names  # the scenario's own objects, by name


def test_table1_same_seeds_same_bytes_and_the_wall_clock_apart(tmp_path, capsys):
    outs = []
    for name in ("a", "b"):
        args = ["experiment", "table1", "--seeds", "1", "--scenarios", "indoor", "--mappers", "mds",
                "--workers", "1", "--out", str(tmp_path / name)]
        assert main(args) == 0
        outs.append(tmp_path / name)
    printed = capsys.readouterr().out
    assert "nan" not in printed and "1 seeds" not in printed and "(mean over 1 seed (one seed: no confidence" in printed
    files = sorted(p.name for p in outs[0].iterdir())
    assert {"table1.json", "table1.md", "timing.json"} <= set(files) and any(f.endswith(".svg") for f in files)
    for f in files:
        if f != "timing.json":
            assert (outs[0] / f).read_bytes() == (outs[1] / f).read_bytes(), f
    svg = (outs[0] / "errors_indoor_single.svg").read_text()  # says where, which seed, the headline, by name
    assert "indoor, single channel, seed 1: per-object error, one seed; best mds" in svg and ">mug<" in svg
    data = json.loads((outs[0] / "table1.json").read_text())
    assert not any(k.endswith(":seconds") for rec in data["per_seed"] for k in rec)
    timing = json.loads((outs[0] / "timing.json").read_text())["per_seed"]
    assert [(t["mode"], sorted(t["mapper_s"])) for t in timing] == [("single", ["mds"]), ("multi", ["mds"])]


def test_unwritable_out_and_ctrl_c_are_one_line(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert main(["run", "--scenario", "indoor", "--until", "discover", "--out", str(blocker / "run")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("wsrn: error:") and "a-file" in err and len(err.splitlines()) == 1

    import wsrn.cli as cli

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_scenarios", interrupted)
    assert main(["scenarios"]) == 130
    assert capsys.readouterr().err.strip() == "wsrn: interrupted"
