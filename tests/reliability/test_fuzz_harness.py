"""The fuzzing harness (bench/fuzz, issue 11 section 2) cannot rot: every target takes its seed corpus.

Fast (a few seconds in all): each target's function on its seeds, on a few mutations of them
(the fallback driver's) and on seeds with bytes spliced in (hypothesis); the runner's
classification of a planted bug and a planted hang; one short end-to-end run of the fallback
driver. The real budget is ``make bench``
(``python -m bench.fuzz``; docs/BENCHMARKS.md, "Fuzzing").
"""

from __future__ import annotations

import functools
import json
import random
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.fuzz.engine import Mutator, Runner  # noqa: E402
from bench.fuzz.targets import SPLIT, TARGETS  # noqa: E402

DECODERS = {"frame", "frame_secured", "message", "pcap", "cloud", "calibration", "scenario_toml", "run_toml",
            "sweep_toml", "csv_logs", "plaza", "run_folder", "image", "pfm", "features", "ranging_json", "blur_kernel",
            "evidence_model"}


def test_there_is_a_target_for_every_decoder():
    assert DECODERS <= set(TARGETS)


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_every_target_takes_its_seeds_and_their_mutations(name):
    t = TARGETS[name]
    seeds = t.seeds()
    assert seeds and all(isinstance(s, bytes) and s for s in seeds)
    for s in seeds:
        t.fn(s)  # nothing but the typed error (swallowed by the target) may escape
    mutate = Mutator(seeds, t.text, random.Random(0), 4096)
    for _ in range(25):
        t.fn(mutate())


@functools.cache
def _seeds(name: str) -> list[bytes]:
    return TARGETS[name].seeds()


@given(name=st.sampled_from(sorted(TARGETS)), data=st.data())
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_every_decoder_gives_only_its_typed_error_on_a_seed_with_bytes_spliced_in(name, data):
    seeds = _seeds(name)
    seed = seeds[data.draw(st.integers(0, len(seeds) - 1))]
    i = data.draw(st.integers(0, len(seed)))
    j = data.draw(st.integers(i, min(len(seed), i + 64)))
    TARGETS[name].fn(seed[:i] + data.draw(st.binary(max_size=32)) + seed[j:])


def test_multi_file_seeds_split_into_their_files():
    assert len(TARGETS["run_folder"].seeds()[0].split(SPLIT)) == 5
    assert len(TARGETS["plaza"].seeds()[0].split(SPLIT)) == 4


def test_the_runner_saves_a_finding_once_per_place_and_a_hang(tmp_path):
    def buggy(data: bytes) -> None:
        if data.startswith(b"x"):
            {}["missing"]
        if data == b"spin":
            while True:
                pass

    out, work = tmp_path / "out", tmp_path / "work"
    out.mkdir()
    work.mkdir()
    r = Runner("buggy", buggy, out, work, timeout_s=0.3, rss_jump_mb=10_000, driver="fallback")
    assert r.execute(b"fine") is None
    f = r.execute(b"x1")
    assert f["kind"] == "exception" and f["message"].startswith("KeyError") and "buggy" in f["where"]
    r.execute(b"x2")
    assert f["count"] == 2 and len(r.findings) == 1
    assert Path(f["reproducer"]).read_bytes() == b"x1"
    h = r.execute(b"spin")
    assert h["kind"] == "hang"
    r.write_stats()
    stats = json.loads((work / "stats.json").read_text())
    assert stats["executions"] == 4 and len(stats["findings"]) == 2


def test_a_short_fallback_run_writes_its_results(tmp_path):
    from bench.fuzz import run

    doc = run(seconds=1.0, only=["frame"], driver="fallback", out_root=tmp_path)
    res = doc["targets"]["frame"]
    assert doc["driver"] == "fallback" and res["executions"] > len(TARGETS["frame"].seeds())
    assert res["findings"] == [] and (tmp_path / "fuzz_frame.json").is_file()
