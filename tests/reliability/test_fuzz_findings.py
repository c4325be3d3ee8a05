"""Regression tests for what fuzzing the decoders found (``python -m bench.fuzz``; docs/RELIABILITY.md §2).

Each input below once escaped its decoder as something other than wsrn's typed error (or asked
for memory a length field claimed); now each gives the typed, explanatory error.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import struct
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from wsrn.config import load_toml
from wsrn.errors import ConfigError, DataFileError
from wsrn.mapping import PathLossModel
from wsrn.mapping._from_run import load_run
from wsrn.mapping._ranging import RangingModelError
from wsrn.mission._config import load_run_config
from wsrn.sweep import load_sweep
from wsrn.vision import Features
from wsrn.vision._features import VisionError, load_features, save_features
from wsrn.vision._stereo import StereoError, load_calibration

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

BIG = "1" + "0" * 400  # beyond the float range
HUGE = "9" * 5000  # beyond Python's 4300-digit str-to-int limit


# -- feature files (.npz) ----------------------------------------------------------------------

def _features_npz(tmp_path: Path) -> bytes:
    p = tmp_path / "f.npz"
    rng = np.random.default_rng(0)
    save_features(p, Features(rng.uniform(0, 9, (3, 5)).astype(np.float32),
                              rng.integers(0, 256, (3, 128), dtype=np.uint8)))
    return p.read_bytes()


def _patch_headers(data: bytes, offset_local: int, offset_central: int, value: bytes) -> bytes:
    """Set a field in every local (PK\\3\\4) and central (PK\\1\\2) header of a zip."""
    b = bytearray(data)
    for sig, off in ((b"PK\x03\x04", offset_local), (b"PK\x01\x02", offset_central)):
        i = b.find(sig)
        while i >= 0:
            b[i + off:i + off + len(value)] = value
            i = b.find(sig, i + 4)
    return bytes(b)


def test_a_feature_file_whose_npy_header_claims_terabytes_is_refused_before_allocating(tmp_path):
    buf = io.BytesIO()
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False,
                                                  "shape": (1_000_000, 1_000_000)})
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("keypoints.npy", header.getvalue() + b"\0" * 64)
        zf.writestr("descriptors.npy", header.getvalue())
    p = tmp_path / "claims.npz"
    p.write_bytes(buf.getvalue())
    with pytest.raises(VisionError, match=r"claims .*1000000, 1000000.* bytes\), the member holds"):
        load_features(p)  # was np.load: a MemoryError (or the allocation) for 4 TB


@pytest.mark.parametrize("what, local, central, value, match", [
    ("encrypted", 6, 8, struct.pack("<H", 1), "is encrypted"),  # was RuntimeError: password required
    ("shrunk", 8, 10, struct.pack("<H", 1), "compressed with zip method 1"),  # was NotImplementedError
    ("zip version", 4, 6, struct.pack("<H", 165), "zip file version 16.5"),  # was NotImplementedError
])
def test_a_feature_file_zipfile_cannot_read_gives_the_typed_error(tmp_path, what, local, central, value, match):
    p = tmp_path / f"{what.replace(' ', '-')}.npz"
    p.write_bytes(_patch_headers(_features_npz(tmp_path), local, central, value))
    with pytest.raises(VisionError, match=match):
        load_features(p)


def test_a_valid_feature_file_still_loads(tmp_path):
    p = tmp_path / "ok.npz"
    p.write_bytes(_features_npz(tmp_path))
    f = load_features(p)
    assert f.keypoints.shape == (3, 5) and f.descriptors.shape == (3, 128)


# -- numbers beyond the float range, or beyond 4300 digits ------------------------------------

def test_a_toml_integer_of_5000_digits_is_a_config_error(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text(f"seed = {HUGE}\n")
    with pytest.raises(ConfigError, match=r"invalid TOML: Exceeds the limit \(4300 digits\)"):
        load_toml(p)  # was a raw ValueError from tomllib's int()


def test_a_run_config_float_given_a_400_digit_integer_names_the_field(tmp_path):
    p = tmp_path / "run.toml"
    p.write_text(f"[protocol.discovery]\ntc_s = {BIG}\n")
    with pytest.raises(ConfigError, match=r"protocol\.discovery\.tc_s: expected a finite number, got an integer "
                                          r"of 401 digits"):
        load_run_config(p)  # was OverflowError: int too large to convert to float


def test_a_range_checked_integer_field_given_a_400_digit_integer_is_out_of_range(tmp_path):
    p = tmp_path / "run.toml"
    p.write_text(f"[protocol.harvest]\nn_channels = {BIG}\n")
    with pytest.raises(ConfigError, match=r"protocol\.harvest\.n_channels: must be in 1\.\.16, got 1000"):
        load_run_config(p)  # was OverflowError in check_range (found by the fallback driver)


@pytest.mark.parametrize("text, match", [
    (f"baseline_m = {BIG}\n", "baseline_m"),
    (f"baseline_m = 0.1\n[left]\ndist = [{BIG}, 0, 0, 0, 0]\n", "left.dist"),
    (f"baseline_m = 0.1\n[extrinsics]\nT = [{BIG}, 0, 0]\n", "extrinsics.T"),
    (f"baseline_m = {HUGE}\n", "valid TOML"),
])
def test_a_calibration_with_an_out_of_range_integer_is_a_stereo_error(tmp_path, text, match):
    cam = "fx = 500.0\nfy = 500.0\ncx = 320.0\ncy = 240.0\n"
    body = "width = 640\nheight = 480\n" + text
    if "[left]" in text:
        body = body.replace("[left]\n", "[left]\n" + cam)
    else:
        body += "[left]\n" + cam
    body += "[right]\n" + cam
    p = tmp_path / "calib.toml"
    p.write_text(body)
    with pytest.raises(StereoError, match=match):
        load_calibration(p)


def test_a_ranging_model_with_a_400_digit_integer_is_refused():
    with pytest.raises(RangingModelError, match="p0_dbm: must be in .* got an integer of 401 digits"):
        PathLossModel.from_dict({"p0_dbm": int(BIG), "eta": 2.0, "sigma_db": 3.0})


@pytest.mark.parametrize("text", [f'{{"p0_dbm": {BIG}, "eta": 2, "sigma_db": 3}}',
                                  f'{{"p0_dbm": {HUGE}, "eta": 2, "sigma_db": 3}}'])
def test_map_ranging_json_with_out_of_range_numbers_is_a_data_file_error(tmp_path, text):
    from wsrn.cli import _ranging_for_run

    p = tmp_path / "ranging.json"
    p.write_text(text)
    with pytest.raises(DataFileError, match=str(p)):
        _ranging_for_run(argparse.Namespace(ranging=p), tmp_path)  # was OverflowError / ValueError


# -- run folders ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    from bench.fuzz.targets import _run_dir

    d = tmp_path_factory.mktemp("run") / "run"
    shutil.copytree(_run_dir(), d)
    return d


def test_a_run_summary_with_a_400_digit_coordinate_or_a_5000_digit_number_is_refused(run_folder, tmp_path):
    d = tmp_path / "r"
    shutil.copytree(run_folder, d)
    s = json.loads((d / "summary.json").read_text())
    text = json.dumps(s).replace(json.dumps(s["robot"]["start"]), f"[{BIG}, 0, 0]", 1)
    (d / "summary.json").write_text(text)
    with pytest.raises(DataFileError, match=r"robot\.start: expected 3 finite numbers"):
        load_run(d)  # was OverflowError from math.isfinite
    (d / "summary.json").write_text(text.replace(BIG, HUGE))
    with pytest.raises(DataFileError, match=r"summary\.json: not a wsrn run summary \(Exceeds the limit"):
        load_run(d)  # was a raw ValueError from json


def test_an_rssi_csv_integer_beyond_64_bits_names_file_line_and_column(run_folder, tmp_path):
    d = tmp_path / "r"
    shutil.copytree(run_folder, d)
    lines = (d / "rssi.csv").read_text().splitlines()
    f = lines[1].split(",")
    f[1] = "99999999999999999999"
    lines[1] = ",".join(f)
    (d / "rssi.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFileError, match=r"rssi\.csv, line 2, column 2 \(station\): .* out of range"):
        load_run(d)  # was OverflowError: Python int too large to convert to C long


# -- sweeps -----------------------------------------------------------------------------------

@pytest.mark.parametrize("text, match", [
    ('[sweep]\nseeds = "0-99999999999"\n[grid]\nmapper = ["ekf"]\n', r"sweep\.seeds: '0-99999999999': more than "
                                                                     r"100,000 seeds"),
    ("[grid]\nloss = [" + ", ".join(str(i / 1000) for i in range(400)) + "]\nstations = ["
     + ", ".join(str(i) for i in range(400)) + "]\n", r"grid: 160,000 combinations; a sweep runs at most 100,000"),
    ('[sweep]\nseeds = "0-999"\n[grid]\nstations = [' + ", ".join(str(i) for i in range(101)) + "]\n",
     r"101,000 trials"),
    (f"[grid]\nloss = [{BIG}]\n", r"grid\.loss: must be a finite number"),
])
def test_a_sweep_is_bounded_before_its_trials_are_made(tmp_path, text, match):
    p = tmp_path / "sweep.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_sweep(p)  # the seeds range was a list of 10^11 ints (MemoryError), the loss an OverflowError


# -- the sequence recognizer's evidence model (JSON) --------------------------------------------

@pytest.mark.parametrize("change, match", [
    ({"min_inliers": 1e400}, "bad field"),  # json gives inf: int(inf) was an OverflowError
    ({"llr": [int(BIG), int(BIG)]}, "bad field"),  # float() of a 400-digit integer
    ({"pose_llr": int(BIG)}, "bad field"),
    ({"llr": [1000.0, 1000.0]}, r"llr\[0\] implies a detection probability below 0"),  # math.exp overflowed
])
def test_an_evidence_model_with_out_of_range_numbers_is_a_vision_error(tmp_path, change, match):
    from wsrn.vision._sequence import DEFAULT_MODEL, EvidenceModel

    d = {**DEFAULT_MODEL.to_dict(), **change}
    if "llr" in change:
        d["confuser_llr"] = None
        d["confuser_prior"] = 0.0
    p = tmp_path / "model.json"
    p.write_text(json.dumps(d).replace("Infinity", "1e400"))
    with pytest.raises(VisionError, match=match):
        EvidenceModel.load(p)


def test_an_evidence_model_json_with_a_5000_digit_integer_is_a_vision_error(tmp_path):
    from wsrn.vision._sequence import EvidenceModel

    p = tmp_path / "model.json"
    p.write_text(f'{{"min_inliers": {HUGE}, "llr": [0, 1]}}')
    with pytest.raises(VisionError, match="cannot read the evidence model"):
        EvidenceModel.load(p)
