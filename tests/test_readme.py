"""The README's "Using it" and vision commands run as written on a fresh checkout.

Each ``.venv/bin/wsrn …`` line of the block is run in a scratch copy of the layout a user has
(the checkout's ``examples/`` beside it, ``../shared/data`` where the datasets are), in order,
so that a command that needs a file an earlier one makes finds it. The only changes are the
"small inputs" below, each named: the lines that would run for minutes get a smaller budget.
"""

from __future__ import annotations

import glob
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import SHARED_DATA

ROOT = Path(__file__).resolve().parents[1]

#: Small inputs: (what the README says, what the test runs instead) — the rest runs as written.
SMALL = {
    "run --scenario outdoor --seed 7": "run --scenario outdoor --seed 7 --until discover",
    "experiment table1 --seeds 30": "experiment table1 --seeds 1 --scenarios indoor --mappers mds --workers 1",
}


def readme_commands(section: str, heading: str = "## ") -> list[str]:
    """The ``.venv/bin/wsrn`` command lines of the first sh block after ``## section`` (or ``heading + section``)."""
    text = (ROOT / "README.md").read_text()
    part = text.split(f"{heading}{section}", 1)[1]
    block = re.search(r"```sh\n(.*?)```", part, re.S).group(1)
    block = block.replace("\\\n", " ")
    out = []
    for line in block.splitlines():
        line = line.split("  #")[0].strip()
        if line.startswith(".venv/bin/wsrn "):
            out.append(line[len(".venv/bin/wsrn "):])
    return out


def test_the_using_it_block_runs_as_written(tmp_path):
    commands = readme_commands("Using it")
    assert len(commands) >= 8 and any("--config examples/" in c for c in commands)
    home = tmp_path / "wsrn"
    home.mkdir()
    env = {**os.environ, "WSRN_CACHE_DIR": str(tmp_path / "cache")}  # an implicit calibration's cache
    (home / "examples").symlink_to(ROOT / "examples")
    if SHARED_DATA.is_dir():
        (tmp_path / "shared").mkdir()
        (tmp_path / "shared" / "data").symlink_to(SHARED_DATA)
    # `make demo` comes first in the quick start: its run folder, radio phases only (small input)
    demo = subprocess.run([sys.executable, "-m", "wsrn.cli", "run", "--until", "map", "--out", "runs/indoor-1"],
                          cwd=home, env=env, capture_output=True, text=True, timeout=600)
    assert demo.returncode == 0, demo.stderr
    for cmd in commands:
        if "../shared/data" in cmd and not SHARED_DATA.is_dir():
            continue  # the real datasets are absent here: that line is the user's own data
        for said, small in SMALL.items():
            if cmd.startswith(said):
                cmd = small + cmd[len(said):]
        r = subprocess.run([sys.executable, "-m", "wsrn.cli", *shlex.split(cmd)], cwd=home,
                           env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, f"wsrn {cmd}\n{r.stderr[-2000:]}"
    for made in ("runs/path/summary.json", "runs/mug/summary.json", "runs/example/summary.json", "ranging.json",
                 "runs/map1/map.json", "runs/map1/map.png", "runs/map1/map.g2o", "scen/warehouse.toml"):
        assert (home / made).is_file(), made


@pytest.mark.parametrize("said", sorted(SMALL))
def test_the_small_inputs_name_real_readme_lines(said):
    assert any(c.startswith(said) for c in readme_commands("Using it"))


def _scratch_home(tmp_path: Path) -> Path:
    """A user's checkout layout: ``examples/`` in it, ``../shared/data`` beside it where the datasets are."""
    home = tmp_path / "wsrn"
    home.mkdir()
    (home / "examples").symlink_to(ROOT / "examples")
    if SHARED_DATA.is_dir():
        (tmp_path / "shared").mkdir()
        (tmp_path / "shared" / "data").symlink_to(SHARED_DATA)
    return home


def _argv(cmd: str, cwd: Path) -> list[str]:
    """The shell's words of ``cmd``: a glob expands (sorted, relative to ``cwd``) and must match."""
    out = []
    for word in shlex.split(cmd):
        if any(c in word for c in "*?["):
            hits = sorted(glob.glob(word, root_dir=cwd))
            assert hits, f"{word}: the README's glob matches nothing"
            out += hits
        else:
            out.append(word)
    return out


def test_the_vision_block_runs_as_written_and_recognises_what_is_there(tmp_path):
    commands = readme_commands("Vision (phase 3)", heading="")
    assert len(commands) >= 7 and all("examples/vision/" in c or c.startswith(("cloud info", "render"))
                                      for c in commands)
    home = _scratch_home(tmp_path)
    printed = {}
    for cmd in commands:
        if "../shared/data" in cmd and not SHARED_DATA.is_dir():
            continue  # the optional COIL line: the user's own data
        r = subprocess.run([sys.executable, "-m", "wsrn.cli", *_argv(cmd, home)], cwd=home,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, f"wsrn {cmd}\n{r.stderr[-2000:]}"
        printed[cmd] = r.stdout
    for made in ("left.mobif.npz", "mug.cloud", "book.cloud"):
        assert (home / made).is_file(), made
    truth = {f: json.loads((ROOT / "examples/vision" / f / "truth.json").read_text())
             for f in ("frame1", "frame2", "frame3")}
    visible = {f: {o["name"] for o in t["objects"] if o["visible_fraction"] > 0.5} for f, t in truth.items()}
    assert visible == {"frame1": {"mug"}, "frame2": {"mug"}, "frame3": {"book"}}
    (frames,) = [c for c in commands if c.startswith("recognize") and "--sequence" not in c]
    results = {Path(r["image"]).parent.name: r for r in json.loads(printed[frames])["results"]}
    assert sorted(results) == ["frame1", "frame2", "frame3"]
    for f, r in results.items():  # each frame: what is in view, and nothing else
        (name,) = visible[f]
        assert r["best"] == name and {d["object"] for d in r["detections"]} == {name}, (f, r)
        x0, y0, x1, y1 = r["detections"][0]["bbox"]
        tx0, ty0, tx1, ty1 = next(o for o in truth[f]["objects"] if o["name"] == name)["bbox_left"]
        assert x0 < tx1 and tx0 < x1 and y0 < ty1 and ty0 < y1, (f, r)  # the box is on the object
    (seq,) = [c for c in commands if "--sequence" in c]
    assert json.loads(printed[seq])["sequence"]["best"] == "mug"
    (stereo,) = [c for c in commands if c.startswith("stereo-distance")]
    st = json.loads(printed[stereo])
    mug = next(o for o in truth["frame1"]["objects"] if o["name"] == "mug")
    assert st["recognised"] and st["object"] == "mug"
    assert st["detection"] == results["frame1"]["detections"][0]  # recognize's decision and box
    assert st["distance_m"] == pytest.approx(mug["surface_depth_m"], rel=0.03)
    (render,) = [c for c in commands if c.startswith("render")]  # no dataset needed: the built-in looks
    rendered = json.loads((home / "runs" / "frame1" / "truth.json").read_text())
    assert rendered["looks"] == "built-in" and {o["name"] for o in rendered["objects"]} >= {"book", "mug"}
    (info,) = [c for c in commands if c.startswith("cloud info")]
    assert "name: mug" in printed[info] and "{" not in printed[info]  # no dict reprs in the build record


def test_the_vision_examples_are_what_their_script_makes(tmp_path):
    """examples/make_vision_examples.py remakes examples/vision/ byte for byte (and it stays small)."""
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "make_vision_examples.py"), "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    shipped = ROOT / "examples" / "vision"
    names = sorted(str(f.relative_to(shipped)) for f in shipped.rglob("*") if f.is_file())
    assert names == sorted(str(f.relative_to(tmp_path)) for f in tmp_path.rglob("*") if f.is_file())
    for n in names:
        assert (shipped / n).read_bytes() == (tmp_path / n).read_bytes(), n
    assert sum((shipped / n).stat().st_size for n in names) < 450_000
