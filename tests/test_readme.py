"""The README's "Using it" commands run as written on a fresh checkout.

Each ``.venv/bin/wsrn …`` line of the block is run in a scratch copy of the layout a user has
(the checkout's ``examples/`` beside it, ``../shared/data`` where the datasets are), in order,
so that a command that needs a file an earlier one makes finds it. The only changes are the
"small inputs" below, each named: the lines that would run for minutes get a smaller budget.
"""

from __future__ import annotations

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


def readme_commands(section: str) -> list[str]:
    """The ``.venv/bin/wsrn`` command lines of the first sh block after ``## section``."""
    text = (ROOT / "README.md").read_text()
    part = text.split(f"## {section}", 1)[1]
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
