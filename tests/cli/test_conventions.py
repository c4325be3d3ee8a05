"""One convention over every command: options, --out, --force, --config, exit status, progress."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import wsrn.cli as cli
from wsrn.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]

#: Every command (its argv prefix), the options it must have and those it must not.
COMMANDS = {
    "scenarios": ["scenarios"],
    "run": ["run"],
    "ranging fit": ["ranging", "fit"],
    "map": ["map"],
    "features": ["features"],
    "cloud build": ["cloud", "build"],
    "cloud info": ["cloud", "info"],
    "recognize": ["recognize"],
    "stereo-distance": ["stereo-distance"],
    "render": ["render"],
    "experiment table1": ["experiment", "table1"],
}
SEED = {"run", "map", "render", "experiment table1"}
CONFIG = {"run", "map", "render"}
OUT_FOLDER = {"run", "map", "render", "experiment table1"}
OUT_FILE = {"scenarios", "ranging fit", "features", "cloud build"}


def _subparser(prefix: list[str]) -> object:
    p = build_parser()
    for word in prefix:
        action = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
        p = action.choices[word]
    return p


def _options(prefix: list[str]) -> dict[str, str]:
    p = _subparser(prefix)
    return {s: (a.help or "") for a in p._actions for s in a.option_strings}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_command_has_only_the_options_it_uses(name):
    opts = _options(COMMANDS[name])
    assert ("--seed" in opts) == (name in SEED), name
    assert ("--config" in opts) == (name in CONFIG), name
    assert ("--out" in opts) == (name in OUT_FOLDER | OUT_FILE), name
    assert ("--force" in opts) == ("--out" in opts), name
    assert "--quiet" in opts and "--json" in opts, name
    if name in OUT_FOLDER:
        assert opts["--out"].startswith("output folder:"), opts["--out"]
    if name in OUT_FILE:
        assert opts["--out"].startswith("output file:"), opts["--out"]
    if "--config" in opts:
        assert "this command reads" in opts["--config"]


def _refused_before_work(monkeypatch, target: str, attr: str) -> None:
    import importlib

    def no_work(*a, **k):
        raise AssertionError("the work started before the path was checked")

    monkeypatch.setattr(importlib.import_module(target), attr, no_work)


@pytest.mark.parametrize("argv, target, attr", [
    (["run", "--until", "discover", "--out", "OUT"], "wsrn.mission", "run_mission_to_dir"),
    (["render", "--coil", "coil", "--pose", "1,1,0", "--out", "OUT"], "wsrn.camera", "render_stereo"),
    (["experiment", "table1", "--seeds", "1", "--out", "OUT"], "wsrn.experiments._table1", "run_table1"),
])
def test_an_existing_output_folder_is_refused_before_any_work(tmp_path, monkeypatch, capsys, argv, target, attr):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "coil").mkdir()
    (tmp_path / "OUT").mkdir()
    (tmp_path / "OUT" / "mine.txt").write_text("a result")
    _refused_before_work(monkeypatch, target, attr)
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err == "wsrn: error: OUT: exists and is not empty; pass --force to replace it\n"
    assert (tmp_path / "OUT" / "mine.txt").read_text() == "a result"
    # a file where the folder goes: one line too, before any work
    (tmp_path / "FILE").write_text("x")
    assert main([a if a != "OUT" else "FILE" for a in argv]) == 1
    assert capsys.readouterr().err == "wsrn: error: FILE: is a file; --out names a folder for this command's files\n"


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("conv")
    assert main(["run", "--until", "map", "--explore", "path", "--stations", "4", "--quiet", "--out",
                 str(base / "run")]) == 0
    return base / "run"


def test_an_existing_output_file_is_refused_unless_force(tmp_path, monkeypatch, capsys, small_run):
    monkeypatch.chdir(tmp_path)
    Path("indoor.toml").write_text("mine")
    assert main(["scenarios", "--save", "indoor"]) == 1
    assert capsys.readouterr().err == "wsrn: error: indoor.toml: exists; pass --force to replace it\n"
    assert Path("indoor.toml").read_text() == "mine"
    assert main(["scenarios", "--save", "indoor", "--force"]) == 0
    assert Path("indoor.toml").read_text().startswith("name = \"indoor\"")
    Path("ranging.json").write_text("mine")
    _refused_before_work(monkeypatch, "wsrn.mapping._from_run", "calibrate")
    assert main(["ranging", "fit", str(small_run)]) == 1
    assert "ranging.json: exists; pass --force" in capsys.readouterr().err
    # a folder where the file goes
    Path("models").mkdir()
    assert main(["ranging", "fit", str(small_run), "--out", "models"]) == 1
    assert capsys.readouterr().err == "wsrn: error: models: is a folder; --out names the file to write\n"
    assert main(["ranging", "fit", str(small_run), "--out", "new/"]) == 1
    assert "names a folder; --out names the file" in capsys.readouterr().err


def test_nothing_is_written_into_an_input_folder(tmp_path, monkeypatch, capsys, small_run):
    before = sorted(p.name for p in small_run.iterdir())
    assert main(["ranging", "fit", str(small_run), "--out", str(small_run / "ranging.json")]) == 1
    assert "is in an input" in capsys.readouterr().err
    for out in (small_run / "m", small_run):
        assert main(["map", "-a", "mds", "--run", str(small_run), "--out", str(out), "--force"]) == 1
        assert "input" in capsys.readouterr().err
    assert sorted(p.name for p in small_run.iterdir()) == before


def test_features_default_output_is_the_current_folder_not_the_images(tmp_path, monkeypatch, capsys):
    from tests.cli.test_cli import _texture

    data = tmp_path / "dataset"
    data.mkdir()
    img = _texture(data / "view.png")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["features", str(img), "--quiet"]) == 0
    assert (work / "view.sift.npz").is_file() and sorted(p.name for p in data.iterdir()) == ["view.png"]
    assert main(["features", str(img)]) == 1  # the second time: it exists
    assert "view.sift.npz: exists; pass --force" in capsys.readouterr().err
    assert main(["features", str(img), "--out", str(img)]) == 1  # never over the input
    assert "is an input" in capsys.readouterr().err


def test_missing_inputs_are_one_line_in_one_wording(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cases = [
        (["map", "--run", "nope"], "nope: no such run folder"),
        (["ranging", "fit", "nope"], "nope: no such run folder"),
        (["features", "nope.png"], "nope.png: no such image"),
        (["cloud", "info", "nope.cloud"], "nope.cloud: no such cloud file"),
        (["cloud", "build", "--name", "n", "nope.png"], "nope.png: no such image"),
        (["recognize", "--cloud", "nope.cloud", "x.png"], "nope.cloud: no such cloud file"),
        (["stereo-distance", "--left", "l.png", "--right", "r.png", "--calib", "c", "--cloud", "c"],
         "l.png: no such image"),
        (["render", "--coil", "nope", "--pose", "0,0,0"], "nope: no such folder"),
        (["run", "--config", "nope.toml"], "nope.toml: no such file"),
        (["run", "--scenario", "nope.toml"], "nope.toml: no such scenario file"),
    ]
    for argv, msg in cases:
        assert main(argv) == 1, argv
        assert capsys.readouterr().err == f"wsrn: error: {msg}\n", argv


def test_one_config_schema_for_every_command(tmp_path, capsys, small_run, monkeypatch):
    monkeypatch.setenv("WSRN_CACHE_DIR", str(tmp_path / "cache"))
    bad = tmp_path / "bad.toml"
    for text, rc, msg in [
        ("[mapr]\nx = 1\n", 2, "bad.toml: unknown table [mapr]"),
        ("[mission\n", 2, "bad.toml: invalid TOML"),
        ("[mission]\nstatons = 3\n", 2, "bad.toml: mission.statons: unknown field"),
        ("[mapper.mds]\nweigting = 1\n", 2, "bad.toml: mapper.mds.weigting: unknown parameter"),
        ("[mapper.mdx]\n", 2, "bad.toml: unknown table [mapper.mdx]"),
    ]:
        bad.write_text(text)
        for argv in (["run", "--until", "discover", "--out", str(tmp_path / "never")],
                     ["map", "-a", "mds", "--run", str(small_run)],
                     ["render", "--coil", str(tmp_path), "--pose", "0,0,0", "--out", str(tmp_path / "never")]):
            # every table is checked, whichever command reads it
            assert main([*argv, "--config", str(bad)]) == rc, (text, argv)
            err = capsys.readouterr().err
            assert err.startswith("wsrn: error: ") and msg in err and len(err.splitlines()) == 1, (text, argv, err)
    assert not (tmp_path / "never").exists()
    # a run's config is a valid config for map: it sets nothing map reads, and map says so
    assert main(["map", "-a", "mds", "--run", str(small_run), "--config", str(ROOT / "examples" / "mission.toml"),
                 "--json"]) == 0
    err = capsys.readouterr().err
    assert "sets nothing `map` reads ([mapper])" in err
    # a run folder's config.toml is a valid --config: what was run, run again
    assert cli.read_config(small_run / "config.toml", "run")["mission"]["stations"] == 4


def test_render_reads_the_camera_table_under_its_own_options(tmp_path):
    args = build_parser().parse_args(["render", "--coil", "c", "--pose", "0,0,0", "--f-px", "700"])
    s = cli._render_settings(args, {"camera": {"width": 320, "height": 240, "f_px": 400.0, "light": 0.3},
                                    "scenario": "outdoor"})
    assert (s["width"], s["height"], s["f_px"], s["light"], s["scenario"]) == (320, 240, 700, 0.3, "outdoor")
    assert (s["baseline_m"], s["textures"]) == (0.12, "auto")  # neither given: render's defaults
    s = cli._render_settings(build_parser().parse_args(["render", "--pose", "0,0,0"]),
                             {"camera": {"coil_dir": "photos"}})
    assert s["coil"] == Path("photos") and (s["width"], s["height"]) == (1032, 778)


def test_exit_status_policy(tmp_path, capsys, monkeypatch):
    with pytest.raises(SystemExit) as exc:  # usage: argparse
        main(["run", "--explore", "sideways"])
    assert exc.value.code == 2
    capsys.readouterr()
    assert main(["scenarios", "--out", "x.toml"]) == 2  # usage: options that do not go together
    r = subprocess.run([sys.executable, "-m", "wsrn.cli", "--help"], capture_output=True, text=True)
    assert "0 ok, 1 error, 2 usage, 130 interrupted" in " ".join(r.stdout.split())
    readme = (ROOT / "README.md").read_text()
    assert re.search(r"`0`.*ok.*`1`.*error.*`2`.*usage.*`130`.*interrupted", readme.replace("\n", " "))


def test_map_seed_only_for_the_randomised_mappers(small_run, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("WSRN_CACHE_DIR", str(tmp_path / "cache"))
    assert main(["map", "-a", "mds", "--run", str(small_run), "--seed", "3"]) == 2
    assert capsys.readouterr().err == "wsrn: error: --seed: the mds mapper is deterministic (ekf and pf take a seed)\n"
    outs = []
    for seed in ("3", "3", "4"):
        assert main(["map", "-a", "pf", "--run", str(small_run), "--seed", seed, "--json", "--quiet"]) == 0
        outs.append(json.loads(capsys.readouterr().out)["objects"])
    assert outs[0] == outs[1] and outs[0] != outs[2]


def test_implicit_calibration_is_announced_and_cached(small_run, tmp_path, capsys, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("WSRN_CACHE_DIR", str(cache))
    assert main(["map", "-a", "mds", "--run", str(small_run), "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "no --ranging: calibrating on a separate simulated run" in err and "seed 100001" in err
    (entry,) = cache.glob("calibration-*.json")
    assert str(entry) in err and "p0_dbm" in json.loads(entry.read_text())

    import wsrn.mission

    _refused_before_work(monkeypatch, "wsrn.mission", "run_radio_to_dir")  # the second time: no simulation
    assert wsrn.mission.run_radio_to_dir.__name__ == "no_work"
    assert main(["map", "-a", "mds", "--run", str(small_run), "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err
    assert "from the cache" in err and str(entry) in err
    assert (tmp_path / "a" / "map.json").read_bytes() == (tmp_path / "b" / "map.json").read_bytes()
    # --quiet: nothing on stderr
    assert main(["map", "-a", "mds", "--run", str(small_run), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_progress_goes_to_stderr_and_quiet_silences_it(tmp_path, capsys):
    assert main(["run", "--until", "map", "--stations", "2", "--explore", "path", "--out", str(tmp_path / "a"),
                 "--json"]) == 0
    cap = capsys.readouterr()
    json.loads(cap.out)  # stdout stays machine-readable
    assert "calibrating the robot's ranging model" in cap.err and "station 2/2" in cap.err
    assert main(["run", "--until", "map", "--stations", "2", "--explore", "path", "--out", str(tmp_path / "b"),
                 "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and "2 stations" in cap.out


def test_force_replaces_a_run_folder_whole(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--until", "discover", "--quiet", "--out", str(out)]) == 0
    (out / "stale.txt").write_text("from before")
    assert main(["run", "--until", "discover", "--quiet", "--out", str(out)]) == 1
    assert main(["run", "--until", "discover", "--quiet", "--out", str(out), "--force"]) == 0
    assert not (out / "stale.txt").exists() and (out / "summary.json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left
    capsys.readouterr()


def test_makefile_demo_replaces_its_own_run_folder():
    make = (ROOT / "Makefile").read_text()
    (demo,) = [line for line in make.splitlines() if "wsrn run" in line]
    assert "--force" in demo and "--seed 1" in demo


def test_map_g2o_writes_the_graph_gtsam_reads(small_run, tmp_path, capsys, monkeypatch):
    import gtsam

    monkeypatch.setenv("WSRN_CACHE_DIR", str(tmp_path / "cache"))
    assert main(["map", "-a", "graph", "--run", str(small_run), "--g2o", "--out", str(tmp_path / "m"), "--json",
                 "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    graph, values = gtsam.readG2o(str(tmp_path / "m" / "map.g2o"), False)
    placed = [o for o in out["objects"] if o["x"] is not None]
    assert graph.size() > 0 and values.size() == graph.size() + 1 + len(placed)
    k = graph.size() + 1
    xy = [values.atPoint2(gtsam.symbol_shorthand.L(k + j)) for j in range(len(placed))]
    np.testing.assert_allclose(xy, [[o["x"], o["y"]] for o in placed], atol=1e-4)


def test_human_output_has_no_python_reprs(tmp_path, capsys, monkeypatch):
    import cv2

    from tests.cli.test_cli import _texture

    monkeypatch.chdir(tmp_path)
    img = _texture(tmp_path / "tex.png")
    assert main(["cloud", "build", "--name", "tex", "--quiet", str(img)]) == 0
    assert main(["cloud", "info", "tex.cloud"]) == 0
    info = capsys.readouterr().out
    assert "None" not in info and not re.search(r"\d\.\d{7,}", info) and "size: 0.1 x 0.1 x 0.1 m" in info
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((120, 160, 3), 128, np.uint8))
    assert main(["recognize", "--cloud", "tex.cloud", str(blank), str(img), "--quiet"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"{blank}: nothing recognised"
    box = r"box \(\d+, \d+\)-\(\d+, \d+\) px"
    assert re.fullmatch(rf"{re.escape(str(img))}: recognised tex \(tex: \d+ inliers, {box}\)", lines[1]), lines[1]


def test_map_plot_title_names_and_floor_plan_come_from_the_run(small_run, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("WSRN_CACHE_DIR", str(tmp_path / "cache"))
    assert main(["map", "-a", "mds", "--run", str(small_run), "--plot", "--out", str(tmp_path / "m"), "--json",
                 "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    svg = (tmp_path / "m" / "map.svg").read_text()
    assert f"indoor, seed 1: mds, mean error {out['mean_error_m']:.2f} m" in svg
    names = [o["name"] for o in json.loads((small_run / "summary.json").read_text())["objects"]]
    assert all(f">{n}<" in svg for n in names) and ">walls<" in svg and "ellipse (86 %)" in svg
