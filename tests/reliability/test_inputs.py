"""Issue 11, section 3: bad files and headers give the typed, one-line error; nothing is allocated
because a header claims it; silently accepted garbage is refused."""

from __future__ import annotations

import dataclasses
import json
import shutil
import struct
import zlib

import numpy as np
import pytest

from wsrn.errors import DataFileError, PathError
from wsrn.mapping import MappingError, PathLossModel, make_mapper
from wsrn.mapping._synthetic import synthetic_problem
from wsrn.vision import CloudError, DescriptorCloud, StereoError, VisionError, build_cloud, extract
from wsrn.vision._image_io import image_size, read_image
from wsrn.vision._stereo import read_pfm


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    from wsrn.cli import main

    base = tmp_path_factory.mktemp("rel")
    assert main(["run", "--until", "map", "--explore", "path", "--stations", "4", "--quiet", "--no-report", "--out",
                 str(base / "run")]) == 0
    return base / "run"


def _png(w: int, h: int) -> bytes:
    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * (w + 1))) + chunk(
        b"IEND", b"")


# -- images: the header's size checked before anything is decoded ----------------------------------------------
def test_a_png_header_claiming_65535x65535_is_refused_before_decoding(tmp_path):
    p = tmp_path / "huge.png"
    p.write_bytes(_png(65535, 65535))  # cv2.imread: a raw cv2.error (or 12 GB)
    assert image_size(p) == (65535, 65535)
    with pytest.raises(DataFileError, match=r"huge.png: 65535x65535 pixels; wsrn reads images of 1..16384 px"):
        read_image(p)


def test_a_10000x10000_png_is_refused_before_sift_allocates(tmp_path, capsys):
    import cv2

    from wsrn.cli import main

    p = tmp_path / "big.png"
    assert cv2.imwrite(str(p), np.zeros((10000, 10000), np.uint8))  # ~100 kB on disk, 6 GB for SIFT before
    assert main(["features", str(p), "--out", str(tmp_path / "f.npz"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "10000x10000 pixels" in err and err.startswith("wsrn: error: ")


@pytest.mark.parametrize("fmt, shape", [(".jpg", (40, 70, 3)), (".bmp", (33, 21, 3)), (".pgm", (17, 19)),
                                        (".tif", (23, 29, 3)), (".webp", (31, 37, 3)), (".png", (12, 13, 3))])
def test_image_size_reads_each_format_s_header(tmp_path, fmt, shape):
    import cv2

    p = tmp_path / f"x{fmt}"
    assert cv2.imwrite(str(p), np.full(shape, 128, np.uint8))
    assert image_size(p) == (shape[1], shape[0])
    assert read_image(p).shape[:2] == shape[:2]


def test_not_an_image_and_a_folder_are_typed_errors(tmp_path):
    (tmp_path / "x.png").write_bytes(b"hello")
    with pytest.raises(DataFileError, match="not an image wsrn reads"):
        read_image(tmp_path / "x.png")
    with pytest.raises(PathError, match="is a folder"):
        read_image(tmp_path)


def test_feature_extraction_bounds_the_pixels_it_allocates_for():
    big = np.zeros((2049, 2048), np.uint8)
    with pytest.raises(VisionError, match=r"MOBIF extracts from at most 4,194,304 pixels"):
        extract(big, method="mobif")
    with pytest.raises(VisionError, match=r"SIFT extracts from at most 16,777,216 pixels"):
        extract(np.zeros((4097, 4096), np.uint8))


def test_render_size_and_camera_size_are_bounded(capsys):
    from wsrn.camera import StereoRig
    from wsrn.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["render", "--size", "40000x40000", "--coil", "."])
    assert exc.value.code == 2 and "image size must be at most 4096x4096" in capsys.readouterr().err
    with pytest.raises(VisionError, match="width: must be an integer in 8..4096"):
        StereoRig(width=40000)


def test_a_calibration_with_width_100000_is_refused_before_any_allocation(tmp_path):
    from wsrn.vision import load_calibration

    p = tmp_path / "cal.toml"
    p.write_text("baseline_m = 0.1\nwidth = 100000\nheight = 100000\n[left]\nfx = 500\nfy = 500\ncx = 1\ncy = 1\n"
                 "[right]\nfx = 500\nfy = 500\ncx = 1\ncy = 1\n")
    with pytest.raises(StereoError, match=r"cal.toml: width, height: 100000x100000 beyond wsrn's stated limit"):
        load_calibration(p)


@pytest.mark.parametrize("header", [b"Pf\n2 -1\n-1.0\n", b"Pf\n-2 -3\n-1.0\n", b"Pf\n0 5\n-1.0\n",
                                    b"Pf\n3 2\nnan\n", b"Pf\n99999 99999\n-1.0\n", b"Pf\n4 4\n-1.0\n"])
def test_pfm_headers_with_bad_sizes_are_refused(tmp_path, header):
    p = tmp_path / "d.pfm"
    p.write_bytes(header + np.zeros(6, "<f4").tobytes())  # before: 2 -1 gave a 1x2 image silently
    with pytest.raises(StereoError, match="d.pfm: PFM"):
        read_pfm(p)


def test_a_pfm_round_trips(tmp_path):
    from wsrn.vision._stereo import write_pfm

    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    write_pfm(tmp_path / "a.pfm", a)
    assert np.array_equal(read_pfm(tmp_path / "a.pfm"), a)


# -- clouds -------------------------------------------------------------------------------------------------------
def _cloud(**kw) -> DescriptorCloud:
    n = 3
    base = dict(name="cup", size_m=(0.1, 0.1, 0.1), descriptors=np.zeros((n, 128), np.uint8),
                view_index=np.zeros(n), distance_tag=np.zeros(n), keypoints=np.ones((n, 4), np.float32))
    base.update(kw)
    return DescriptorCloud(**base)


@pytest.mark.parametrize("change, message", [
    ({"keypoints": np.array([[np.nan, 1, 1, 0]] * 3, np.float32)}, r"keypoints\[0\]: not finite"),
    ({"keypoints": np.array([[1, 1, 1, 0], [1, 1, -2, 0], [1, 1, 1, 0]], np.float32)}, r"keypoints\[1\]: .*scale > 0"),
    ({"size_m": (0.1, float("nan"), 0.1)}, "size_m: every side must be in"),
    ({"size_m": (0.1, -1.0, 0.1)}, "size_m: every side must be in"),
    ({"distances": (0.5, float("inf"))}, "distances: must be in"),
])
def test_a_cloud_with_nan_or_negative_values_is_refused_in_memory_and_from_bytes(change, message):
    with pytest.raises(CloudError, match=message):
        _cloud(**change)
    good = _cloud().to_bytes()
    assert len(DescriptorCloud.from_bytes(good)) == 3


def test_a_cloud_file_with_nan_keypoints_is_refused_when_read(monkeypatch):
    c = _cloud()
    c.keypoints[0, 0] = np.nan
    with monkeypatch.context() as m:  # written by some other tool: without wsrn's checks
        m.setattr(DescriptorCloud, "_check", lambda self: None)
        data = c.to_bytes()
        assert np.isnan(DescriptorCloud.from_bytes(data).keypoints[0, 0])  # what was accepted before
    with pytest.raises(CloudError, match=r"keypoints\[0\]: not finite"):
        DescriptorCloud.from_bytes(data)


def test_blank_photos_give_an_error_not_an_empty_cloud():
    blank = np.full((200, 200, 3), 90, np.uint8)
    with pytest.raises(CloudError, match="no features: the 2 photo"):
        build_cloud([blank, blank], "blank", background_level=None)


@pytest.mark.parametrize("level", [-5, 999, 2.5, True])
def test_a_plain_background_level_outside_0_254_is_refused(level):
    photo = np.full((64, 64, 3), 90, np.uint8)
    with pytest.raises(CloudError, match="background_level must be a level in 0..254"):
        build_cloud([photo], "x", background_level=level)


# -- ranging models -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("data, message", [
    ([1, 2, 3], "expected a JSON object"),
    ({"p0_dbm": -40, "eta": float("inf"), "sigma_db": 3}, r"eta: must be in \[0, 10\]"),  # was: all at one point
    ({"p0_dbm": -40, "eta": 2, "sigma_db": 3, "offsets_db": [1]}, "offsets_db: expected an object"),
    ({"p0_dbm": -40, "eta": 2, "sigma_db": 3, "offsets_db": {"a": "x"}}, "offsets_db.a: expected a number"),
    ({"p0_dbm": "loud", "eta": 2, "sigma_db": 3}, "p0_dbm: expected a number"),
    ({"eta": 2, "sigma_db": 3}, "p0_dbm: missing"),
])
def test_a_malformed_ranging_model_names_the_file_and_the_key(data, message):
    with pytest.raises(DataFileError, match=message) as exc:
        PathLossModel.from_dict(data, "m.json")
    assert str(exc.value).startswith("m.json: ")


def test_map_with_a_malformed_ranging_json_is_one_line(tmp_path, small_run, capsys):
    from wsrn.cli import main

    bad = tmp_path / "m.json"
    for text in ("[1, 2]", '{"ranging_model": 5}', b"\xff\xfe"):
        bad.write_bytes(text if isinstance(text, bytes) else text.encode())
        assert main(["map", "--run", str(small_run), "--ranging", str(bad), "--quiet",
                     "--out", str(tmp_path / "o")]) == 1
        err = capsys.readouterr().err
        assert err.startswith(f"wsrn: error: {bad}") and err.count("\n") == 1


# -- run folders --------------------------------------------------------------------------------------------------
def _broken(tmp_path, small_run, edit):
    d = tmp_path / "run"
    shutil.copytree(small_run, d)
    s = json.loads((d / "summary.json").read_text())
    edit(s)
    (d / "summary.json").write_text(json.dumps(s))
    return d


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.__setitem__("objects", {"a": 1}), "summary.json: objects: expected a list"),
    (lambda s: s["objects"][0].pop("true_xy"), r"summary.json: objects\[0\].true_xy: expected 2 finite numbers"),
    (lambda s: s["objects"][1].__setitem__("id", 7), r"summary.json: objects\[1\].id: expected the object's id"),
    (lambda s: s["stations"].__setitem__(0, "x"), r"summary.json: stations\[0\]: expected a table"),
    (lambda s: s["robot"].pop("start"), "summary.json: robot.start: expected 3 finite numbers"),
    (lambda s: s.pop("robot"), "summary.json: robot: missing"),
    (lambda s: s.__setitem__("seed", "one"), "summary.json: seed: expected an integer"),
])
def test_a_malformed_run_folder_names_the_file_and_the_key(tmp_path, small_run, edit, message):
    from wsrn.mapping._from_run import load_run

    d = _broken(tmp_path, small_run, edit)  # before: KeyError, TypeError or AttributeError
    with pytest.raises(DataFileError, match=message):
        load_run(d)


def test_a_run_folder_with_bad_bytes_or_nan_is_refused(tmp_path, small_run):
    from wsrn.mapping._from_run import load_run

    d = tmp_path / "run"
    shutil.copytree(small_run, d)
    (d / "summary.json").write_text("[]")
    with pytest.raises(DataFileError, match="not a wsrn run summary"):
        load_run(d)
    shutil.copy(small_run / "summary.json", d / "summary.json")
    lines = (d / "odometry.csv").read_text().splitlines()
    (d / "odometry.csv").write_text("\n".join([lines[0], "nan,0.1,0.0", *lines[1:]]) + "\n")
    with pytest.raises(DataFileError, match=r"odometry.csv, line 2, column 1 \(time_s\): 'nan' is not finite"):
        load_run(d)
    shutil.copy(small_run / "odometry.csv", d / "odometry.csv")
    (d / "rssi.csv").write_bytes((small_run / "rssi.csv").read_bytes() + b"\xff\xfe\n")
    with pytest.raises(DataFileError, match="rssi.csv, .*not UTF-8"):
        load_run(d)
    shutil.copy(small_run / "rssi.csv", d / "rssi.csv")
    (d / "scenario.toml").write_text("robot = 5\n")
    with pytest.raises(DataFileError, match="scenario.toml: robot: expected a table"):
        load_run(d)


def test_an_incomplete_run_folder_is_refused_by_map(tmp_path, small_run, capsys):
    from wsrn.cli import main

    d = tmp_path / ".run.run-killed"  # what a run killed before its commit leaves
    shutil.copytree(small_run, d)
    (d / "INCOMPLETE").write_text("")
    assert main(["map", "--run", str(d), "--quiet", "--out", str(tmp_path / "o")]) == 1
    assert "an incomplete run folder" in capsys.readouterr().err


# -- mappers that cannot solve ------------------------------------------------------------------------------------
def test_an_indeterminate_system_is_one_mapping_error_line():
    obs, _ = synthetic_problem(4, 3, seed=1)
    r = obs.ranges
    bad = dataclasses.replace(obs, ranges=dataclasses.replace(r, sigma_m=np.full_like(r.sigma_m, 1e-150)))
    with pytest.raises(MappingError, match=r"^graph: cannot solve: the linear system is indeterminate") as exc:
        make_mapper("graph").locate(bad)  # before: gtsam's RuntimeError with its multi-line essay
    assert "\n" not in str(exc.value)


def test_absurd_but_finite_ranges_are_refused():
    obs, _ = synthetic_problem(4, 3, seed=1)
    r = obs.ranges
    with pytest.raises(MappingError, match=r"ranges.range_m must be finite and in \[0, 100000\] m"):
        dataclasses.replace(obs, ranges=dataclasses.replace(r, range_m=r.range_m * 1e300))
