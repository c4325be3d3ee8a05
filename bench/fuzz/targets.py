"""The fuzz targets: one per decoder of untrusted input, each with a seed corpus made by wsrn's own encoders.

A target is ``fn(data: bytes) -> None``: it hands the bytes to its decoder (through a file in a
scratch folder when the decoder reads files). The decoder may return or raise a
:class:`wsrn.errors.WsrnError` (its typed, explanatory error); anything else escaping ``fn`` is a
finding (:mod:`bench.fuzz.engine` classifies it). Seeds are made here, by code, from valid
encodings (frames from a short simulated run, clouds from ``DescriptorCloud.to_bytes``, TOML from
``dump_toml`` of the built-in scenarios and configs, images from ``cv2.imencode``, ...), never
copied from data files.

Decoders that read several files (a run folder, a Plaza1 folder, two CSV logs) take them from
one input split at :data:`SPLIT`; a part that is missing leaves its file out.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import os
import shutil
import tempfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

__all__ = ["SPLIT", "TARGETS", "Target", "scratch"]

#: Separates the files of a multi-file input (unlikely in text, kept by most mutations).
SPLIT = b"\n\x00--8<--\x00\n"

_KEY = bytes(range(16))
_ROBOT_MAC = 0x00124B0000000001


@dataclass(frozen=True)
class Target:
    name: str
    fn: Callable[[bytes], None]
    seeds: Callable[[], list[bytes]]
    decoder: str
    text: bool = False  #: a text format (the mutators also use text tokens)


def shm() -> str | None:
    """/dev/shm when there is a writable one (the file-based targets write every input)."""
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


@functools.cache
def scratch() -> Path:
    """A private scratch folder for file-based decoders.

    A fuzz worker's is under its work folder (``WSRN_FUZZ_SCRATCH``), which its parent removes:
    libFuzzer ends the worker with ``exit()``, so no atexit handler of it runs.
    """
    env = os.environ.get("WSRN_FUZZ_SCRATCH")
    if env:
        d = Path(env)
        d.mkdir(parents=True, exist_ok=True)
        return d
    d = Path(tempfile.mkdtemp(prefix="wsrn-fuzz-", dir=shm()))
    import atexit

    atexit.register(shutil.rmtree, d, True)
    return d


def _file(data: bytes, name: str = "input") -> Path:
    p = scratch() / name
    p.write_bytes(data)
    return p


def _folder(data: bytes, names: tuple[str, ...], folder: str) -> Path:
    d = scratch() / folder
    if d.exists():
        shutil.rmtree(d)
    d.mkdir()
    for name, part in zip(names, data.split(SPLIT)):
        (d / name).write_bytes(part)
    return d


# -- seeds from wsrn's own encoders -----------------------------------------------------------

@functools.cache
def _run_dir() -> Path:
    """A run folder of a short simulated run (indoor, one station), written by wsrn's writers."""
    from wsrn.mission._config import RunConfig
    from wsrn.mission._radio_run import simulate_radio, write_radio_outputs
    from wsrn.radio import LINKTYPE_IEEE802_15_4_TAP, PcapWriter
    from wsrn.world import builtin_scenario

    s = builtin_scenario("indoor")
    s = dataclasses.replace(s, robot=dataclasses.replace(s.robot, stations=s.robot.stations[:1]))
    d = scratch() / "seed-run"
    d.mkdir(exist_ok=True)
    with PcapWriter(d / "radio.pcap", linktype=LINKTYPE_IEEE802_15_4_TAP) as pcap:
        run = simulate_radio(s, RunConfig(), 1, pcap=pcap)
    write_radio_outputs(run, run.summary(), d)
    return d


@functools.cache
def _run_mpdus() -> tuple[bytes, ...]:
    """Every distinct MPDU of the short run (HELLO, SYNC, RSSI_GET, RSSI_REPORT, ...)."""
    from wsrn.radio import mpdus

    out: dict[bytes, None] = {}
    for _t, m, _info in mpdus(_run_dir() / "radio.pcap"):
        out.setdefault(m)
    return tuple(out)


def _cloud(n: int = 12, keypoints: bool = True, build: bool = True):
    import numpy as np

    from wsrn.vision import DescriptorCloud

    rng = np.random.default_rng(n)
    return DescriptorCloud(
        name=f"box-{n}",
        size_m=(0.2, 0.1, 0.3),
        descriptors=rng.integers(0, 256, (n, 128), dtype=np.uint8),
        view_index=rng.integers(0, 3, n).astype(np.uint16),
        distance_tag=rng.integers(0, 2, n).astype(np.uint8),
        distances=(0.5, 1.0),
        n_views=3,
        keypoints=np.column_stack([rng.uniform(0, 100, (n, 2)), rng.uniform(1, 8, n), rng.uniform(0, 6, n)])
        if keypoints else None,
        build={"method": "fuzz seed", "views": 3} if build else {},
    )


def _transfer_mpdus() -> list[bytes]:
    from wsrn.protocol import DescriptorRequest
    from wsrn.protocol._transfer import DescriptorData, cloud_fragments, data_frame, request_frame
    from wsrn.radio import AddrMode, encode_frame

    cloud = _cloud(2).to_bytes()
    header, chunks = cloud_fragments(cloud, 90)
    out = [encode_frame(data_frame(1, 0x00124B0000000101, header))]
    out += [encode_frame(data_frame(2 + i, 0x00124B0000000101, DescriptorData(i + 1, c), pending=True))
            for i, c in enumerate(chunks[:2])]
    out.append(encode_frame(request_frame(9, 0x00124B0000000101, DescriptorRequest())))
    out.append(encode_frame(request_frame(10, 7, DescriptorRequest(first=3, bitmap=b"\x05\xff", tail=True),
                                          AddrMode.SHORT)))
    return out


def _frame_seeds() -> list[bytes]:
    from wsrn.radio import MacFrame, encode_frame

    return [*_run_mpdus(), *_transfer_mpdus(), encode_frame(MacFrame.ack(7)),
            encode_frame(MacFrame.ack(200, frame_pending=True))]


def _payload(mpdu: bytes) -> bytes:
    from wsrn.radio import decode_frame

    return decode_frame(mpdu).payload


def _message_seeds() -> list[bytes]:
    # the payloads alone, and whole frames (frame_message checks the addressing too)
    frames = [*_run_mpdus(), *_transfer_mpdus()]
    return [_payload(m) for m in frames] + frames


def _robot_security():
    from wsrn.radio._security import LinkSecurity, SecurityLevel

    def lookup(short: int) -> int | None:
        return _ROBOT_MAC if short == 0 else 0x00124B0000000100 + short

    return LinkSecurity(_KEY, 0x00124B00000000FF, SecurityLevel.ENC_MIC_32, lookup=lookup)


def _secured_seeds() -> list[bytes]:
    from wsrn.radio import decode_frame
    from wsrn.radio._security import LinkSecurity, SecurityLevel

    out = []
    for i, m in enumerate(_run_mpdus()[:12] + tuple(_transfer_mpdus()[:2])):
        f = decode_frame(m)
        src = f.src if f.src_mode.name == "EXTENDED" else (_ROBOT_MAC if f.src == 0 else 0x00124B0000000100 + f.src)
        for level in (SecurityLevel.ENC_MIC_32, SecurityLevel.MIC_64, SecurityLevel.ENC_MIC_128):
            if len(m) + 6 + 16 > 127:
                continue
            out.append(LinkSecurity(_KEY, src, level, frame_counter=i + 1).outgoing(m))
    return out


def _pcap_seeds() -> list[bytes]:
    from wsrn.radio import LINKTYPE_IEEE802_15_4_WITHFCS, PcapWriter

    tap = (_run_dir() / "radio.pcap").read_bytes()
    p = scratch() / "seed.pcap"
    with PcapWriter(p, linktype=LINKTYPE_IEEE802_15_4_WITHFCS) as w:
        for k, m in enumerate(_run_mpdus()[:6]):
            w.write(0.25 * k, m)
    plain = p.read_bytes()
    return [tap[:4096], plain]


def _cloud_seeds() -> list[bytes]:
    return [_cloud(3).to_bytes(), _cloud(12).to_bytes(), _cloud(5, keypoints=False).to_bytes(),
            _cloud(4, build=False).to_bytes()]


def _calibration_seeds() -> list[bytes]:
    import numpy as np

    from wsrn.vision._stereo import StereoCalibration, save_calibration_toml

    k = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    p = scratch() / "seed-calib.toml"
    out = []
    for calib in (StereoCalibration(k, k, 0.12, 640, 480),
                  StereoCalibration(k, k, 0.1, 320, 240, 2.5, np.zeros(5), np.zeros(5), np.eye(3),
                                    np.array([-0.1, 0, 0]))):
        save_calibration_toml(calib, p)
        out.append(p.read_bytes())
    # Middlebury calib.txt, the other format load_calibration reads
    out.append(b"cam0=[500 0 320; 0 500 240; 0 0 1]\ncam1=[500 0 322; 0 500 240; 0 0 1]\ndoffs=2\n"
               b"baseline=120\nwidth=640\nheight=480\nndisp=64\n")
    return out


def _scenario_seeds() -> list[bytes]:
    from wsrn.config import dump_toml
    from wsrn.world import BUILTIN_SCENARIOS

    return [dump_toml(BUILTIN_SCENARIOS[name]()).encode() for name in ("indoor", "outdoor")]


def _run_toml_seeds() -> list[bytes]:
    from wsrn.config import dump_toml
    from wsrn.mission._config import RunConfig

    full = dump_toml(RunConfig()).encode()
    small = (b'scenario = "indoor"\n[protocol.discovery]\ntc_s = 1.0\n[faults]\ndie_fraction = 0.2\n'
             b'[security]\nkey_hex = "000102030405060708090a0b0c0d0e0f"\nmic_bytes = 4\n'
             b'[attack]\nspoof_hello = 2\n')
    return [full, small]


def _sweep_seeds() -> list[bytes]:
    import tomli_w

    grid = {"sweep": {"seeds": "1-4"}, "grid": {"scenario": ["indoor"], "channels": ["single", "multi"],
                                                 "mapper": ["ekf", "mds"], "explore": ["path"], "loss": [0.0]}}
    fam = {"sweep": {"seeds": [1, 2]}, "trials": [{"mapper": "graph", "explore": "information", "seeds": "1-2"},
                                                  {"mapper": ["ekf"], "scenario": "outdoor"}]}
    return [tomli_w.dumps(grid).encode(), tomli_w.dumps(fam).encode()]


_CSV_LOGS = ("odometry.csv", "ranges.csv")
_PLAZA = ("odometry.csv", "ranges.csv", "beacons.csv", "ground_truth_poses.csv")
_RUN_FILES = ("summary.json", "rssi.csv", "odometry.csv", "truth_path.csv", "scenario.toml")


def _csv_rows(header: tuple[str, ...], rows) -> bytes:
    from wsrn.mission._radio_run import _rows_csv

    return _rows_csv(header, rows).encode()


def _plaza_parts() -> list[bytes]:
    from wsrn.mapping._plaza import BEACONS_COLUMNS, GROUND_TRUTH_COLUMNS, ODOMETRY_COLUMNS, RANGES_COLUMNS

    od = [(0.1 * (k + 1), 0.05, 0.01) for k in range(8)]
    rg = [(0.1 * k + 0.05, 1, 100 + k % 3, 1.5 + 0.1 * k) for k in range(8)]
    bc = [(100, 0.0, 2.0), (101, 3.0, 0.0), (102, -1.0, -1.0)]
    gt = [(0.1 * k, 0.05 * k, 0.0, 0.01 * k) for k in range(9)]
    buf = io.StringIO()
    import csv

    w = csv.writer(buf, lineterminator="\n")
    w.writerow(BEACONS_COLUMNS)
    w.writerows(bc)
    return [_csv_rows(ODOMETRY_COLUMNS, od), _csv_rows(RANGES_COLUMNS, rg), buf.getvalue().encode(),
            _csv_rows(GROUND_TRUTH_COLUMNS, gt)]


def _csv_log_seeds() -> list[bytes]:
    parts = _plaza_parts()
    return [SPLIT.join(parts[:2]), SPLIT.join([(_run_dir() / "odometry.csv").read_bytes(), parts[1]])]


def _plaza_seeds() -> list[bytes]:
    return [SPLIT.join(_plaza_parts())]


def _run_folder_seeds() -> list[bytes]:
    d = _run_dir()
    full = SPLIT.join((d / n).read_bytes() for n in _RUN_FILES)
    return [full, SPLIT.join((d / n).read_bytes() for n in _RUN_FILES[:3])]


def _image_seeds() -> list[bytes]:
    import cv2
    import numpy as np

    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    grey = rng.integers(0, 256, (16, 16), dtype=np.uint8)
    out = [bytes(cv2.imencode(ext, img)[1]) for ext in (".png", ".jpg", ".bmp", ".ppm", ".tiff", ".webp")]
    out.append(bytes(cv2.imencode(".pgm", grey)[1]))
    out.append(bytes(cv2.imencode(".png", grey)[1]))
    return out


def _pfm_seeds() -> list[bytes]:
    import numpy as np

    from wsrn.vision._stereo import write_pfm

    p = scratch() / "seed.pfm"
    write_pfm(p, np.arange(12, dtype=np.float32).reshape(3, 4))
    return [p.read_bytes()]


def _features_seeds() -> list[bytes]:
    import numpy as np

    from wsrn.vision import Features
    from wsrn.vision._features import save_features

    rng = np.random.default_rng(2)
    p = scratch() / "seed.npz"
    out = []
    for n in (0, 3):
        save_features(p, Features(rng.uniform(0, 50, (n, 5)).astype(np.float32),
                                  rng.integers(0, 256, (n, 128), dtype=np.uint8)))
        out.append(p.read_bytes())
    return out


def _ranging_seeds() -> list[bytes]:
    from wsrn.mapping import PathLossModel

    m = PathLossModel(-45.0, 2.2, 4.0)
    return [json.dumps({"ranging_model": m.to_dict(), "runs": ["runs/x"]}).encode(),
            json.dumps(PathLossModel(-40.0, 2.0, 3.0, 1.0, 10, {"a": 1.5}, 0.0, -90.0).to_dict()).encode()]


def _kernel_seeds() -> list[bytes]:
    import numpy as np

    from wsrn.vision._features import motion_blur_kernel

    out = []
    for length, angle in ((5.0, 0.3), (9.0, 1.2)):
        buf = io.StringIO()
        np.savetxt(buf, motion_blur_kernel(length, angle), delimiter=",", fmt="%.6g")
        out.append(buf.getvalue().encode())
    return out


def _evidence_seeds() -> list[bytes]:
    from wsrn.vision._sequence import DEFAULT_MODEL

    p = scratch() / "seed-evidence.json"
    DEFAULT_MODEL.save(p)
    return [p.read_bytes()]


# -- the targets ------------------------------------------------------------------------------

class UnexplainedError(AssertionError):
    """A typed error without a message: not the explanatory error the contract asks for."""


def _try(decode: Callable, *args):
    """``decode(*args)``, its typed error swallowed (one with an empty message is a finding)."""
    from wsrn.errors import WsrnError

    try:
        return decode(*args)
    except WsrnError as exc:
        if not str(exc).strip():
            raise UnexplainedError(f"{type(exc).__name__} with an empty message") from exc
        return None


def _fix_fcs(data: bytes) -> bytes:
    from wsrn.radio import crc16_kermit

    return data[:-2] + crc16_kermit(data[:-2]).to_bytes(2, "little") if len(data) >= 3 else data


def t_frame(data: bytes) -> None:
    from wsrn.radio import decode_frame, encode_frame

    _try(decode_frame, data)
    f = _try(decode_frame, _fix_fcs(data))  # past the FCS check: the header parser itself
    if f is not None:
        assert decode_frame(encode_frame(f)) == f, "a decoded frame re-encodes to a different frame"


def t_frame_secured(data: bytes) -> None:
    from wsrn.radio._security import parse_secured, unsecure_mpdu

    _robot_security().incoming(data)  # the incoming procedure: None or the frame in the clear
    _try(_robot_security().check, data)
    _try(parse_secured, data)
    _try(unsecure_mpdu, data, _KEY, _ROBOT_MAC)


def t_message(data: bytes) -> None:
    from wsrn.protocol import decode_message, frame_message
    from wsrn.radio import decode_frame

    _try(decode_message, data)
    f = _try(decode_frame, _fix_fcs(data))
    if f is not None:
        _try(frame_message, f)


def t_pcap(data: bytes) -> None:
    from wsrn.radio import mpdus, read_pcap

    p = _file(data, "input.pcap")
    _try(read_pcap, p)
    _try(mpdus, p)


def t_cloud(data: bytes) -> None:
    from wsrn.vision import DescriptorCloud

    _try(DescriptorCloud.from_bytes, data)
    if len(data) >= 4:  # with the CRC-32 recomputed: the parser past the checksum
        _try(DescriptorCloud.from_bytes, data[:-4] + (zlib.crc32(data[:-4]) & 0xFFFFFFFF).to_bytes(4, "little"))


def t_calibration(data: bytes) -> None:
    from wsrn.vision._stereo import load_calibration

    _try(load_calibration, _file(data, "calib.toml"))


def t_scenario(data: bytes) -> None:
    from wsrn.world import load_scenario

    _try(load_scenario, _file(data, "scenario.toml"))


def t_run_toml(data: bytes) -> None:
    from wsrn.mission._config import load_run_config

    _try(load_run_config, _file(data, "run.toml"))


def t_sweep(data: bytes) -> None:
    from wsrn.sweep import load_sweep

    _try(load_sweep, _file(data, "sweep.toml"))


def t_csv_logs(data: bytes) -> None:
    from wsrn.mapping._plaza import load_csv_logs

    d = _folder(data, _CSV_LOGS, "logs")
    _try(load_csv_logs, d / _CSV_LOGS[0], d / _CSV_LOGS[1])


def t_plaza(data: bytes) -> None:
    from wsrn.mapping._plaza import load_plaza

    _try(load_plaza, _folder(data, _PLAZA, "plaza"))


def t_run_folder(data: bytes) -> None:
    from wsrn.mapping._from_run import load_run

    _try(load_run, _folder(data, _RUN_FILES, "run"))


def t_image(data: bytes) -> None:
    from wsrn.vision._image_io import read_image

    _try(read_image, _file(data, "image"))


def t_pfm(data: bytes) -> None:
    from wsrn.vision._stereo import read_pfm

    _try(read_pfm, _file(data, "disparity.pfm"))


def t_features(data: bytes) -> None:
    from wsrn.vision._features import load_features

    _try(load_features, _file(data, "features.npz"))


def t_ranging_json(data: bytes) -> None:
    import argparse

    from wsrn.cli import _ranging_for_run

    _try(_ranging_for_run, argparse.Namespace(ranging=_file(data, "ranging.json")), scratch())


def t_blur_kernel(data: bytes) -> None:
    from wsrn.camera import load_blur_kernel

    _try(load_blur_kernel, _file(data, "kernel.csv"))


def t_evidence_model(data: bytes) -> None:
    from wsrn.vision._sequence import EvidenceModel

    _try(EvidenceModel.load, _file(data, "evidence.json"))


TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("frame", t_frame, _frame_seeds, "radio.decode_frame (802.15.4 MPDU)"),
    Target("frame_secured", t_frame_secured, _secured_seeds,
           "radio._security: LinkSecurity.incoming, parse_secured, unsecure_mpdu (AES-CCM*)"),
    Target("message", t_message, _message_seeds, "protocol.decode_message, frame_message"),
    Target("pcap", t_pcap, _pcap_seeds, "radio.read_pcap, mpdus (TAP and plain)"),
    Target("cloud", t_cloud, _cloud_seeds, "vision.DescriptorCloud.from_bytes"),
    Target("calibration", t_calibration, _calibration_seeds, "vision.load_calibration (TOML, Middlebury)", True),
    Target("scenario_toml", t_scenario, _scenario_seeds, "world.load_scenario", True),
    Target("run_toml", t_run_toml, _run_toml_seeds, "mission.load_run_config", True),
    Target("sweep_toml", t_sweep, _sweep_seeds, "sweep.load_sweep", True),
    Target("csv_logs", t_csv_logs, _csv_log_seeds, "mapping.load_csv_logs (odometry + ranges CSV)", True),
    Target("plaza", t_plaza, _plaza_seeds, "mapping.load_plaza (4 CSV)", True),
    Target("run_folder", t_run_folder, _run_folder_seeds, "mapping.load_run (summary.json, CSV, scenario.toml)",
           True),
    Target("image", t_image, _image_seeds, "vision._image_io.read_image (PNG, JPEG, BMP, PNM, TIFF, WebP)"),
    Target("pfm", t_pfm, _pfm_seeds, "vision._stereo.read_pfm"),
    Target("features", t_features, _features_seeds, "vision._features.load_features (.npz)"),
    Target("ranging_json", t_ranging_json, _ranging_seeds, "the ranging model JSON of `wsrn map --ranging`", True),
    Target("blur_kernel", t_blur_kernel, _kernel_seeds, "camera.load_blur_kernel (CSV of `wsrn render --shake`)",
           True),
    Target("evidence_model", t_evidence_model, _evidence_seeds, "vision._sequence.EvidenceModel.load (JSON)", True),
)}
