"""The ``wsrn`` command line: a thin layer over the library.

One convention for every command (README, "Command-line conventions"; the code in
:mod:`wsrn._cli_io`): each command has only the options it uses; ``--out`` is a folder for a
command that writes several files and a file for one that writes one; nothing is written into
an input's folder; an existing output is replaced only with ``--force``; every path problem is
one line before any work starts; ``--config`` is one TOML schema for every command that reads
one; ``--quiet`` everywhere; progress on stderr. Exit status: 0 ok, 1 error (a path, a data
file, a failure), 2 usage (the command line or its config), 130 interrupted. Heavy imports
happen inside the command that needs them, so ``wsrn --help`` is instant.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wsrn._cli_io import (
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    FolderCommit,
    Progress,
    fmt_m,
    fmt_num,
    input_file,
    input_folder,
    output_file,
    output_folder,
    read_config,
)
from wsrn.errors import ConfigError, PathError, WsrnError

__all__ = ["main", "build_parser"]


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {v}")
    return v


# -- the shared options, each with the help of the command that takes it --------------------------
def _seed(p: argparse.ArgumentParser, what: str = "random seed (default 1); same seed, same bytes",
          default: int | None = 1) -> None:
    p.add_argument("--seed", type=_nonneg_int, default=default, help=what)


def _out(p: argparse.ArgumentParser, kind: str, what: str) -> None:
    """``--out``: ``kind`` "folder" (several files) or "file" (one); ``what``: its contents and default."""
    p.add_argument("--out", type=str, default=None, metavar="DIR" if kind == "folder" else "FILE",
                   help=f"output {kind}: {what}; an existing one is refused unless --force")
    p.add_argument("--force", action="store_true", help="replace an existing output")


def _json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the machine-readable result on stdout")


def _quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars or notes on stderr (errors still)")


def _config(p: argparse.ArgumentParser, tables: str) -> None:
    p.add_argument("--config", type=Path, default=None, metavar="FILE.toml",
                   help=f"wsrn's TOML config (one schema for every command: README, \"Configuration\"); "
                        f"this command reads {tables}; options given on the command line win")


def _scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=None,
                   help="built-in scenario name (see `wsrn scenarios`) or a scenario .toml file "
                        "(default: the config's, else indoor)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wsrn",
        description="Wireless sensor and robot networks: discover, map and recognise smart objects "
        "(Bardella et al. 2012). Exit status: 0 ok, 1 error, 2 usage, 130 interrupted.",
    )
    from wsrn import __version__

    parser.add_argument("--version", action="version", version=f"wsrn {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("scenarios", help="list the built-in scenarios, or save one as TOML")
    p.add_argument("--save", metavar="NAME", default=None, help="write built-in scenario NAME as an editable TOML")
    p.add_argument("--objects", type=_positive_int, default=None, metavar="N",
                   help="with --save, the size of a generated family (warehouse: 100..10000 objects)")
    _out(p, "file", "with --save, the scenario TOML (default NAME.toml in the current folder)")
    _json(p)
    _quiet(p)
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("run", help="run the autonomous mission on a scenario: discover, map, recognise, approach")
    _seed(p)
    _out(p, "folder", "the run folder (default runs/<scenario>-<seed>/)")
    _json(p)
    _quiet(p)
    _config(p, "scenario and every table but [mapper]")
    _scenario(p)
    p.add_argument("--objects", type=_positive_int, default=None, metavar="N",
                   help="the generated family's size (warehouse: 100..10000 objects; scenario warehouse-N)")
    p.add_argument("--explore", choices=["information", "path"], default=None,
                   help="how the robot chooses its harvesting stations: by expected information gain per metre "
                        "(default) or the scenario's fixed path (the paper's behaviour)")
    p.add_argument("--stations", type=_positive_int, default=None,
                   help="station budget (default: the scenario's number of stations)")
    p.add_argument("--until", choices=["discover", "map", "approach"], default=None,
                   help="stop after this phase (default approach: the whole mission)")
    p.add_argument("--target", default=None, metavar="NAME",
                   help="approach only the object of this name (default: every object in turn)")
    p.add_argument("--coil", type=Path, default=None,
                   help="dress the objects with COIL-100 photographs from this folder (default: built-in looks)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and mission.mcap")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("ranging", help="RSSI ranging model (eq. 1-2)")
    rsub = p.add_subparsers(dest="ranging_command", metavar="ACTION")
    q = rsub.add_parser("fit", help="fit P0, eta and per-object offsets on runs with known ground truth")
    q.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run folders written by `wsrn run`")
    q.add_argument("--channels", type=_channel_list, default=None, help="use only these channels, e.g. 26 or 11,16")
    _out(q, "file", "the ranging model JSON (default ranging.json)")
    _json(q)
    _quiet(q)
    q.set_defaults(func=cmd_ranging_fit)

    from wsrn.registry import MAPPER_MODULES

    p = sub.add_parser("map", help="map the objects from odometry and ranges")
    p.add_argument("--algorithm", "-a", choices=list(MAPPER_MODULES), default="graph")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", type=Path, help="a run folder written by `wsrn run`")
    src.add_argument("--plaza", type=Path, help="a folder in the layout of shared/data/plaza1")
    src.add_argument("--odometry", type=Path, help="odometry CSV (time_s, delta_dist_m, delta_heading_rad)")
    p.add_argument("--ranges", type=Path, help="ranges CSV (time_s, sender_id, beacon_id, range_m), with --odometry")
    p.add_argument("--initial-pose", type=_pose_arg, default=None, metavar="X,Y,HEADING",
                   help="the robot's pose at the start of the log (m, m, rad; --plaza or --odometry). Default: "
                        "--plaza the first ground-truth pose, its heading turned by pi when it is opposite to the "
                        "direction of motion (reported); --odometry 0,0,0")
    p.add_argument("--range-error", default="auto",
                   choices=["auto", "none", "offset", "offset-per-object", "scale", "offset+scale",
                            "offset-per-object+scale"],
                   help="the ranges' systematic error model (--plaza or --odometry; default auto: chosen from "
                        "the data by the factor graph's BIC and reported; the other mappers get the ranges it "
                        "corrects)")
    p.add_argument("--ranging", type=Path, default=None,
                   help="ranging model JSON from `wsrn ranging fit` (--run; default: calibrate on a separate "
                        "simulated run of the same scenario, seed + 100000, announced and cached: README)")
    p.add_argument("--channels", type=_channel_list, default=None, help="use only these channels (--run)")
    p.add_argument("--plot", action="store_true", help="also write map.png and map.svg (Fig. 5a style) into --out")
    p.add_argument("--g2o", action="store_true",
                   help="also write the factor graph as map.g2o into --out (docs/mapping.md, \"g2o export\")")
    _seed(p, "seed of the randomised mappers, ekf and pf (default: their own, 0); refused for the others",
          default=None)
    _out(p, "folder", "map.json and timing.json, with --plot map.png and map.svg, with --g2o map.g2o "
                      "(default: print only; with --plot or --g2o runs/map-<input>-<algorithm>/)")
    _json(p)
    _quiet(p)
    _config(p, "[mapper.NAME], the mappers' hyperparameters")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("features", help="extract local features (SIFT or MoBIF) from an image")
    p.add_argument("image", type=Path, metavar="IMAGE")
    p.add_argument("--method", choices=["sift", "mobif"], default="sift")
    _out(p, "file", "the features .npz (default <IMAGE name>.<method>.npz in the current folder, never "
                    "beside the image)")
    _json(p)
    _quiet(p)
    p.set_defaults(func=cmd_features)

    p = sub.add_parser("cloud", help="the object's descriptor cloud (what its mote stores)")
    csub = p.add_subparsers(dest="cloud_command", metavar="ACTION")
    from wsrn import _cloud_defaults as cl  # the library's defaults are the command's

    q = csub.add_parser("build", help="build a cloud from photos of the object")
    q.add_argument("views", nargs="+", type=Path, metavar="VIEW.png")
    q.add_argument("--name", required=True, help="the object's name (stored in the cloud)")
    q.add_argument("--size", type=_size_triplet, default=None, help="object size in m, w,d,h")
    q.add_argument("--budget", type=_positive_int, default=cl.DEFAULT_BUDGET_BYTES,
                   help=f"byte budget (default {cl.DEFAULT_BUDGET_BYTES}; 1 MB max)")
    q.add_argument("--per-view", type=_positive_int, default=cl.DEFAULT_PER_VIEW,
                   help=f"descriptors kept per view (default {cl.DEFAULT_PER_VIEW})")
    q.add_argument("--selection", choices=["auto", *cl.SELECTIONS], default="auto",
                   help="what \"informative\" means (default auto: trained, the descriptors that win correct "
                        "matches in synthetic robot frames of the object, when the photos have a plain "
                        "background, else spread)")
    q.add_argument("--plain-background", type=_background_level, default="auto", metavar="LEVEL|auto|none",
                   help="the photos show the object on a plain dark background (pixels <= LEVEL): drop keypoints "
                        "on its outline (default auto: detected from the photos' borders)")
    q.add_argument("--distances", type=_positive_floats, default=cl.DEFAULT_DISTANCES_M, metavar="D1,D2,...",
                   help="virtual distances in m, nearest first (the photos stand for D1; default "
                        f"{','.join(f'{d:g}' for d in cl.DEFAULT_DISTANCES_M)})")
    q.add_argument("--virtual-blur", type=_nonneg_floats, default=cl.DEFAULT_VIRTUAL_BLUR_PX, metavar="PX[,PX...]",
                   help="also keep descriptors of motion-blurred copies of the photos, blur lengths in photo "
                        f"pixels (default {','.join(f'{b:g}' for b in cl.DEFAULT_VIRTUAL_BLUR_PX)}; 0: none)")
    q.add_argument("--blur-directions", type=_positive_int, default=cl.DEFAULT_BLUR_DIRECTIONS,
                   help=f"blur directions per length and view (default {cl.DEFAULT_BLUR_DIRECTIONS}, turning by "
                        "the golden angle)")
    q.add_argument("--no-colour", dest="colour", action="store_false",
                   help="leave the object's colour model out of the cloud (default: recorded for colour photos "
                        "on a plain background; recognition then also uses the object's colours)")
    q.add_argument("--no-exemplar", dest="exemplar", action="store_false",
                   help="leave the exemplar templates (whitened HOG, 996 bytes a view) out of the cloud (default: "
                        "carried for photos on a plain background; recognition then runs the exemplar channel)")
    _out(q, "file", "the cloud (default <name>.cloud in the current folder)")
    _json(q)
    _quiet(q)
    q.set_defaults(func=cmd_cloud_build)
    q = csub.add_parser("info", help="describe a cloud file")
    q.add_argument("cloud", type=Path, metavar="OBJ.cloud")
    _json(q)
    _quiet(q)
    q.set_defaults(func=cmd_cloud_info)

    p = sub.add_parser("recognize", help="recognise objects (by their descriptor clouds) in images (stdout only)")
    p.add_argument("--cloud", type=Path, action="append", required=True, help="an object's cloud (repeatable)")
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    _recognizer_options(p, "; with --sequence and the keypoint decision: 6 per image")
    p.add_argument("--roi", type=_bbox, default=None, metavar="X0,Y0,X1,Y1",
                   help="look only in this region of each image (where the radio map says the object is)")
    p.add_argument("--upsample", type=_positive_float, default=None, metavar="F",
                   help="upsample the image (or the --roi) by F before extracting features (small objects)")
    p.add_argument("--expected-size", type=_positive_float, default=None, metavar="PX",
                   help="the object's expected size in pixels: upsample so that it matches the clouds' views")
    p.add_argument("--sequence", action="store_true",
                   help="the IMAGEs are frames of one scene: accumulate their evidence and decide once "
                        "(adds \"sequence\" to the JSON)")
    p.add_argument("--false-alarm", type=float, default=None, metavar="ALPHA",
                   help="with --sequence: stated false-alarm rate of the decision (default 0.02)")
    p.add_argument("--evidence-model", type=Path, default=None, metavar="MODEL.json",
                   help="with --sequence: evidence model (default: the built-in one for the clouds: combined "
                        "decision for clouds with exemplar templates, else the keypoint model)")
    _json(p)
    _quiet(p)
    p.set_defaults(func=cmd_recognize)

    p = sub.add_parser("stereo-distance", help="recognise an object in a stereo pair (as `wsrn recognize` does in the "
                       "left image) and measure its distance inside the detection's box (eq. 8; stdout only)")
    p.add_argument("--left", type=Path, required=True)
    p.add_argument("--right", type=Path, required=True)
    p.add_argument("--calib", type=Path, required=True, help="Middlebury calib.txt or the project's TOML")
    p.add_argument("--cloud", type=Path, action="append", required=True,
                   help="an object's descriptor cloud (repeatable: the same clouds as `wsrn recognize` give the "
                        "same decision)")
    p.add_argument("--object", default=None, metavar="NAME",
                   help="the object to measure (default: the only cloud's, else the best detection)")
    _recognizer_options(p, "")
    _json(p)
    _quiet(p)
    p.set_defaults(func=cmd_stereo_distance)

    p = sub.add_parser("render", help="render the robot's stereo pair of a scenario, with ground truth")
    _seed(p)
    _out(p, "folder", "left.png, right.png, calib.toml, the truth maps and truth.json "
                      "(default runs/render-<scenario>-<seed>/)")
    _json(p)
    _quiet(p)
    _config(p, "scenario and [camera] (width, height, f_px, baseline_m, height_m, forward_m, light, "
               "coil_dir, textures)")
    _scenario(p)
    p.add_argument("--pose", type=_pose, required=True, metavar="X,Y,HEADING",
                   help="robot pose at mid-exposure (m, m, rad)")
    p.add_argument("--coil", type=Path, default=None,
                   help="dress the objects with COIL-100 views from this folder (obj<N>__<A>.png; or [camera] "
                        "coil_dir in --config); default: the scenario's objects in their built-in looks")
    p.add_argument("--objects", default="5,7,9,13,14",
                   help="with --coil: the COIL ids dressing the scenario's objects in order (cycled; "
                        "default 5,7,9,13,14)")
    p.add_argument("--object-height", type=float, default=0.25, help="objects' height in metres (default 0.25)")
    p.add_argument("--light", type=float, default=None, help="light level, 1 = a lit room (default 1)")
    p.add_argument("--speed", type=float, default=0.0, help="robot speed during the exposure (m/s)")
    p.add_argument("--turn", type=float, default=0.0, help="robot turn rate during the exposure (rad/s)")
    p.add_argument("--shake", type=Path, default=None, help="camera-shake kernel CSV (e.g. Levin et al.'s)")
    p.add_argument("--size", type=_size_pair, default=None, metavar="WxH", help="image size (default 1032x778)")
    p.add_argument("--f-px", type=float, default=None, help="focal length in pixels (default 1000)")
    p.add_argument("--baseline", type=float, default=None, help="stereo baseline in metres (default 0.12)")
    p.add_argument("--textures", choices=("auto", "photo", "synthetic"), default=None,
                   help="the room's surfaces: real photographs as materials (from $WSRN_DATA or ../shared/data) "
                        "or synthetic clutter; auto (default): photo when the photographs are there")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("experiment", help="the paper's experiments")
    esub = p.add_subparsers(dest="experiment", metavar="NAME")
    q = esub.add_parser("table1", help="Table 1: mean localisation error per mapper, single vs multichannel")
    _seed(q, "the first seed (default 1): seeds SEED .. SEED+SEEDS-1")
    q.add_argument("--seeds", type=_positive_int, default=30, help="number of seeds per case (default 30)")
    q.add_argument("--mappers", default="ekf,pf,mds,mds-internode,graph",
                   help="comma-separated mappers (default all five)")
    q.add_argument("--scenarios", default="indoor,outdoor")
    q.add_argument("--workers", type=_positive_int, default=2, help="worker processes (default 2)")
    _out(q, "folder", "table1.json, table1.md, timing.json and the per-object error plots (default runs/table1/)")
    _json(q)
    _quiet(q)
    q.set_defaults(func=cmd_table1)

    p = sub.add_parser("sweep", help="run a Monte Carlo sweep (scenario x mapper x channels x loss x policy x seed) "
                                     "on local processes or a Dask cluster; results in one Parquet table")
    p.add_argument("spec", type=Path, metavar="SPEC.toml",
                   help="the sweep: [sweep] seeds, [grid] lists crossed, [[trials]] (examples/sweep-small.toml)")
    _out(p, "folder", "results.parquet (one row per trial), summary.md, sweep.json, timing.json and parts/ "
                      "(default sweeps/SPEC/); an interrupted sweep's folder is resumed, --force starts it afresh")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, default=2, help="local worker processes (default 2)")
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="an existing Dask scheduler: the trials run on its workers")
    _json(p)
    _quiet(p)
    p.set_defaults(func=cmd_sweep)
    return parser


def _size_triplet(text: str) -> tuple[float, float, float]:
    vals = _floats(text, 3, "w,d,h in metres")
    if min(vals) <= 0:
        raise argparse.ArgumentTypeError(f"expected three positive sizes w,d,h, got {text!r}")
    return vals  # type: ignore[return-value]


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected {what} ({n} finite numbers), got {text!r}")
    return vals


def _pose(text: str) -> tuple[float, float, float]:
    return _floats(text, 3, "X,Y,HEADING")  # type: ignore[return-value]


def _bbox(text: str) -> tuple[float, float, float, float]:
    b = _floats(text, 4, "X0,Y0,X1,Y1")
    if not (b[2] > b[0] and b[3] > b[1]):
        raise argparse.ArgumentTypeError(f"expected X1 > X0 and Y1 > Y0, got {text!r}")
    return b  # type: ignore[return-value]


def _recognizer_options(p: argparse.ArgumentParser, min_inliers_extra: str) -> None:
    """The recognizer's options, shared by `recognize` and `stereo-distance` (one recognizer, one decision)."""
    p.add_argument("--min-inliers", type=_positive_int, default=None,
                   help="geometric inliers to decide (default: what the clouds' build records recommend, "
                        f"else 4{min_inliers_extra})")
    p.add_argument("--method", choices=["sift", "mobif"], default=None,
                   help="the frames' features (default: the clouds' method)")
    p.add_argument("--contrast-threshold", type=_positive_float, default=None, metavar="T",
                   help="SIFT contrast threshold of the frames (default: the clouds' build records', else 0.04)")
    p.add_argument("--no-colour", dest="colour", action="store_false",
                   help="ignore the clouds' colour models (default: used on colour frames where a cloud has one)")
    p.add_argument("--guided", action="store_true",
                   help="guided matching besides the plain pose fit (slower; docs/BENCHMARKS.md)")
    p.add_argument("--no-exemplar", dest="exemplar", action="store_false",
                   help="the keypoint decision alone (default: the exemplar channel and the combined decision "
                        "when every cloud carries templates and there are at least two; docs/vision.md)")


def _size_pair(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 1032x778, got {text!r}") from None
    if w < 8 or h < 8:
        raise argparse.ArgumentTypeError(f"image size must be at least 8x8, got {text!r}")
    from wsrn._limits import MAX_RENDER_SIDE

    if w > MAX_RENDER_SIDE or h > MAX_RENDER_SIDE:
        raise argparse.ArgumentTypeError(f"image size must be at most {MAX_RENDER_SIDE}x{MAX_RENDER_SIDE}, "
                                         f"got {text!r}")
    return w, h


def _positive_int(text: str) -> int:
    v = _nonneg_int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _channel_list(text: str) -> tuple[int, ...]:
    try:
        chans = tuple(int(c) for c in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected channels like 26 or 11,16,21,26, got {text!r}") from None
    for c in chans:
        if not 11 <= c <= 26:
            raise argparse.ArgumentTypeError(f"channel {c} is not a 2.4 GHz 802.15.4 channel (11..26)")
    return chans


# -- commands -------------------------------------------------------------------------------------
def _usage(msg: str) -> ConfigError:
    """A usage error (exit status 2): options that do not go together."""
    return ConfigError(msg)


def _scenario_file(name: str | None) -> list[Path]:
    """A scenario given as a .toml path is an input (checked like any other)."""
    if name and name.endswith(".toml"):
        return [input_file(Path(name), "scenario file")]
    return []


def cmd_scenarios(args: argparse.Namespace) -> int:
    from wsrn.world import BUILTIN_SCENARIOS, save_scenario

    if args.save is None:
        if args.out is not None or args.force or args.objects is not None:
            raise _usage("--out, --force and --objects go with --save NAME (the list goes to stdout)")
        rows = {name: make().summary_line() for name, make in BUILTIN_SCENARIOS.items()}
        if args.json:
            print(json.dumps({"scenarios": [{"name": k, "description": v} for k, v in rows.items()]}, indent=2))
        else:
            width = max(map(len, rows))
            for name, line in rows.items():
                print(f"{name:<{width}}  {line}")
        return EXIT_OK
    if args.save not in BUILTIN_SCENARIOS:
        raise _usage(f"--save: unknown scenario {args.save!r} (built-in: {', '.join(BUILTIN_SCENARIOS)})")
    from wsrn.world import builtin_scenario, family_name

    name = family_name(args.save, args.objects) if args.objects is not None else args.save
    path = output_file(args.out or Path(f"{name}.toml"), args.force)
    sc = builtin_scenario(name)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_scenario(sc, path)
    if args.json:
        print(json.dumps({"saved": str(path)}))
    else:
        print(f"wrote {path}")
    return EXIT_OK


def _run_config(args: argparse.Namespace, data: dict[str, Any]) -> Any:
    """The mission's RunConfig: the config file's run tables, then the command line's options."""
    from dataclasses import replace

    from wsrn.mission import RunConfig

    cfg = RunConfig().with_overrides({k: v for k, v in data.items() if k != "mapper"})
    if args.scenario:
        cfg = replace(cfg, scenario=args.scenario)
    if getattr(args, "objects", None) is not None:
        from wsrn.world import family_name

        cfg = replace(cfg, scenario=family_name(cfg.scenario, args.objects))
    mission = {k: getattr(args, k) for k in ("explore", "stations", "until", "target")
               if getattr(args, k, None) is not None}
    if mission:
        try:
            cfg = replace(cfg, mission=replace(cfg.mission, **mission))
        except ValueError as exc:
            raise ConfigError(f"mission: {exc}") from None
    if args.coil is not None:
        cfg = replace(cfg, camera=replace(cfg.camera, coil_dir=str(args.coil)))
    cfg.resolve_scenario()
    return cfg


def cmd_run(args: argparse.Namespace) -> int:
    from wsrn.mission import CALIBRATION_SEEDS, run_mission_to_dir
    from wsrn.mission._calibration import calibration_seeds

    inputs = _scenario_file(args.scenario)
    if args.coil is not None:
        inputs.append(input_folder(args.coil, "folder"))
    data = read_config(args.config, "run", args.quiet)
    cfg = _run_config(args, data)
    inputs += _scenario_file(cfg.scenario) + ([args.config] if args.config else [])
    name = Path(cfg.scenario).stem if cfg.scenario.endswith(".toml") else cfg.scenario
    out = output_folder(args.out or Path("runs") / f"{name}-{args.seed}", args.force, inputs)
    t0 = time.perf_counter()
    seeds = calibration_seeds(args.seed)
    with Progress(f"run {name} seed {args.seed}", enabled=not args.quiet) as bar:
        bar.note(f"wsrn: run: calibrating the robot's ranging model first, on {len(CALIBRATION_SEEDS)} separate "
                 f"simulated runs of the fixed path (seeds {', '.join(map(str, seeds))}, never the mission's; "
                 "docs/design.md, \"The mission\")")
        bar.update(what="calibrating")

        def progress(msg: str) -> None:
            if msg.startswith("station ") and "/" in msg:
                k, n = msg.split()[1].split("/")
                bar.update(int(k) - 1, int(n), msg)
            else:
                bar.update(what=msg)

        result, summary = run_mission_to_dir(cfg, args.seed, out, progress=progress, report=not args.no_report)
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps(summary, indent=2))
        return EXIT_OK
    d = summary["discovery"]
    losses = summary["losses"]
    m = summary["mission"]
    n_st = len(summary["stations"])
    print(f"scenario {summary['scenario']} seed {args.seed}: {summary['sim_time_s']:.1f} s simulated in {wall:.1f} s "
          f"({m['explore']} policy, {n_st} station{'s' * (n_st != 1)}, until {m['until']})")
    print(f"  objects synchronised: {d['objects_synchronised']}/{len(summary['objects'])}"
          + (f" (all by {d['all_synchronised_at_s']:.2f} s)" if d["all_synchronised_at_s"] is not None else ""))
    print(f"  harvest: {summary['rounds']} rounds at {len(summary['harvest'])} stations, "
          f"{summary['samples']} RSSI samples; reports {losses['reports_received']}/{losses['reports_expected']}")
    print(f"  frames on air {losses['frames_on_air']}, PHY losses {losses['phy_losses']} "
          f"(collisions {losses['collisions']}), loss-model drops {losses['model_losses']}")

    def cm(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f} cm"

    for o in summary["objects"]:
        why = f" ({o['reason']})" if o.get("reason") else ""
        print(f"  {o['name']:<12} {o['outcome']:<15} map {fmt_m(o.get('map_error_m')):>7}  "
              f"fused {fmt_m(o.get('fused_error_m')):>7}  approach {cm(o.get('approach_error_m')):>8}{why}")
    files = sorted(p.name for p in Path(out).iterdir())
    print(f"  outputs in {out}/: {' '.join(files)}")
    if "report.html" in files:
        print(f"  report: {Path(out) / 'report.html'}")
    return EXIT_OK


def cmd_ranging_fit(args: argparse.Namespace) -> int:
    from wsrn.config import atomic_write
    from wsrn.mapping._from_run import calibrate, load_run

    runs = [input_folder(r, "run folder") for r in args.runs]
    out = output_file(args.out or Path("ranging.json"), args.force, runs)
    model = calibrate([load_run(r) for r in runs], channels=args.channels)
    data = {"ranging_model": model.to_dict(), "runs": [str(r) for r in runs],
            "channels": list(args.channels) if args.channels else None}
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, json.dumps(data, indent=2) + "\n")
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        n_off = len(model.offsets_db or {})
        print(f"P0 = {model.p0_dbm:.2f} dBm at {model.d0_m:g} m, eta = {model.eta:.3f}, "
              f"sigma = {model.sigma_db:.2f} dB "
              f"({model.n} station-object means, {n_off} per-object offset{'s' * (n_off != 1)}) -> {out}")
    return EXIT_OK


def _ranging_for_run(args: argparse.Namespace, run_dir: Path) -> Any:
    """The ranging model for ``map --run``: ``--ranging``'s, else calibrated (announced, and cached on disk)."""
    from wsrn.errors import DataFileError
    from wsrn.mapping import PathLossModel

    if args.ranging is not None:
        try:
            data = json.loads(args.ranging.read_text())
        except (OSError, ValueError, RecursionError) as exc:  # ValueError: not UTF-8, not JSON, a 4300-digit int
            raise DataFileError(f"{args.ranging}: cannot read the ranging model ({exc})") from None
        if isinstance(data, dict) and "ranging_model" in data:
            data = data["ranging_model"]
        return PathLossModel.from_dict(data, str(args.ranging))
    # Calibration data with known distances: a separate run of the same world.
    import tempfile
    from dataclasses import replace

    from wsrn import __version__
    from wsrn._cli_io import cache_dir, config_hash
    from wsrn.config import atomic_write
    from wsrn.mapping._from_run import calibrate, load_run
    from wsrn.mission import load_run_config, run_radio_to_dir

    if not (run_dir / "config.toml").is_file():
        raise DataFileError(f"{run_dir}: no config.toml to calibrate from; give --ranging MODEL.json")
    cfg = load_run_config(run_dir / "config.toml")
    scen = run_dir / "scenario.toml"
    if scen.is_file():
        cfg = replace(cfg, scenario=str(scen))
    cfg = replace(cfg, security=None, attack=None, faults=None)  # the channel is the same (as in the mission)
    try:
        seed = int(json.loads((run_dir / "summary.json").read_text()).get("seed", 0)) + 100_000
    except (OSError, ValueError) as exc:
        raise DataFileError(f"{run_dir / 'summary.json'}: cannot read the run's seed ({exc})") from None
    from wsrn.config import dump_toml

    key = config_hash(__version__, dump_toml(cfg.resolve_scenario()), dump_toml(replace(cfg, scenario="")), str(seed),
                      ",".join(map(str, args.channels or ())))
    cached = cache_dir() / f"calibration-{key}.json"
    note = Progress("", enabled=not args.quiet)
    if cached.is_file():
        try:
            model = PathLossModel.from_dict(json.loads(cached.read_text()), str(cached))
            note.note(f"wsrn: map: no --ranging: the calibration of this run's scenario and config (seed {seed}) "
                      f"from the cache, {cached}")
            return model
        except (OSError, ValueError, WsrnError):
            pass  # a damaged entry: calibrate again and replace it
    note.note(f"wsrn: map: no --ranging: calibrating on a separate simulated run of this run's scenario and config "
              f"(seed {seed}), cached as {cached}")
    with tempfile.TemporaryDirectory() as tmp, Progress("calibration run", enabled=not args.quiet) as bar:
        run_radio_to_dir(cfg, seed, Path(tmp) / "cal", progress=lambda done, total: bar.update(done, total))
        model = calibrate([load_run(Path(tmp) / "cal")], channels=args.channels)
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(cached, json.dumps(model.to_dict(), indent=2) + "\n")
    except OSError as exc:
        note.note(f"wsrn: map: could not cache the calibration in {cached} ({exc.strerror or exc})")
    return model


def _mapper_params(args: argparse.Namespace, data: dict[str, Any]) -> dict[str, Any]:
    """The mapper's hyperparameters: ``[mapper.NAME]`` of --config (checked by read_config), then --seed."""
    import inspect

    from wsrn.mapping._base import MAPPERS, make_mapper

    params = dict(data.get("mapper", {}).get(args.algorithm, {}))
    if args.seed is not None:
        make_mapper(args.algorithm)  # registers it
        if "seed" not in inspect.signature(MAPPERS[args.algorithm].__init__).parameters:
            raise _usage(f"--seed: the {args.algorithm} mapper is deterministic (ekf and pf take a seed)")
        params["seed"] = args.seed
    return params


def _run_object_names(run: Path) -> dict[str, str]:
    """Object id -> name, from a run folder's summary.json (what the HELLO profiles said)."""
    summary = json.loads((run / "summary.json").read_text())
    return {o["id"]: o["name"] for o in summary.get("objects", []) if "id" in o and "name" in o}


def _map_look(args: argparse.Namespace, result: Any, truth: Any) -> dict[str, Any]:
    """The map plot's title (scenario, seed, mapper, mean error), object names and floor plan (a run's)."""
    from wsrn.report._plots import map_title

    if args.run is None:
        return {"title": map_title(result, truth, "plaza" if args.plaza is not None else args.odometry.stem)}
    from wsrn.world import resolve_scenario

    summary = json.loads((args.run / "summary.json").read_text())
    names = _run_object_names(args.run)
    scen = args.run / "scenario.toml"
    scenario = resolve_scenario(str(scen)) if scen.is_file() else None
    title = map_title(result, truth, summary.get("scenario"), summary.get("seed"))
    return {"title": title, "names": names, "scenario": scenario}


def _pose_arg(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected X,Y,HEADING (three numbers: m, m, rad), got {text!r}")
    return vals  # type: ignore[return-value]


def cmd_map(args: argparse.Namespace) -> int:
    from wsrn.mapping import make_mapper

    # every input and option checked before any work
    if args.ranges is not None and args.odometry is None:
        raise _usage("--ranges goes with --odometry")
    if args.odometry is not None and args.ranges is None:
        raise _usage("--odometry needs --ranges")
    if args.run is None and (args.ranging is not None or args.channels is not None):
        raise _usage("--ranging and --channels go with --run")
    if args.run is not None and (args.initial_pose is not None or args.range_error != "auto"):
        raise _usage("--initial-pose and --range-error go with --plaza or --odometry (a run's RSSI ranges are "
                     "calibrated by --ranging)")
    inputs: list[Path] = []
    if args.run is not None:
        inputs.append(input_folder(args.run, "run folder"))
        label = args.run.resolve().name
    elif args.plaza is not None:
        inputs.append(input_folder(args.plaza, "folder"))
        label = "plaza"
    else:
        inputs += [input_file(args.odometry), input_file(args.ranges)]
        label = args.odometry.stem
    if args.ranging is not None:
        inputs.append(input_file(args.ranging))
    data = read_config(args.config, "map", args.quiet)
    params = _mapper_params(args, data)
    folder = None
    if args.out is not None or args.plot or args.g2o:
        folder = output_folder(args.out or Path("runs") / f"map-{label}-{args.algorithm}", args.force,
                               inputs + ([args.config] if args.config else []))

    truth = None
    if args.run is not None:
        from wsrn.mapping._from_run import load_run, observations_from_run

        run = load_run(args.run)
        obs = observations_from_run(run, _ranging_for_run(args, args.run), channels=args.channels)
        truth = run.ground_truth()
    elif args.plaza is not None:
        from wsrn.mapping._plaza import load_plaza

        start: dict[str, Any] = {}
        obs, truth = load_plaza(args.plaza, initial_pose=args.initial_pose, report=start)
    else:
        from wsrn.mapping._plaza import load_csv_logs

        obs = load_csv_logs(args.odometry, args.ranges, initial_pose=args.initial_pose or (0.0, 0.0, 0.0))
        start = {"initial_pose": [float(v) for v in obs.initial_pose],
                 "source": "given" if args.initial_pose is not None else "default (no ground truth)"}
    range_error = None
    if args.run is None:
        from wsrn.mapping._range_error import MODEL_SETTINGS, calibrate_ranges

        if args.algorithm == "graph":
            params["bias"], params["scale"] = MODEL_SETTINGS[args.range_error]
        elif args.range_error != "none":  # the graph's calibration, served to this mapper
            with Progress("range error model (graph)", enabled=not args.quiet) as bar:
                bar.update(what="choosing and estimating the ranges' systematic error")
                obs, range_error = calibrate_ranges(obs, args.range_error)
            range_error = {**range_error, "estimated_by": "graph", "applied_to": args.algorithm}
    mapper = make_mapper(args.algorithm, **params)
    with Progress(f"map ({args.algorithm})", enabled=not args.quiet) as bar:
        bar.update(what="locating the objects")
        result = mapper.locate(obs)
    out = result.to_json(truth)
    if args.run is None:
        out["initial_pose"] = start
        if range_error is None and args.algorithm == "graph":
            info = result.info or {}
            range_error = info.get("range_error_model") or {
                "selected": args.range_error, "offset_m": info.get("bias_m"),
                "scale_value": float(info.get("scale") or 0.0), "reason": f"--range-error {args.range_error}"}
        out["range_error_model"] = range_error or {"selected": "none", "reason": "--range-error none"}
    if truth is not None and args.plaza is not None:
        from wsrn.mapping._plaza import align_rigid_2d

        _, _, aligned = align_rigid_2d(result.positions, truth.object_xy)
        import numpy as np

        out["mean_error_aligned_m"] = float(np.mean(np.linalg.norm(aligned - truth.object_xy, axis=1)))
    if folder is not None:
        from wsrn.config import atomic_write

        with FolderCommit(folder) as tmp:
            atomic_write(tmp / "map.json", json.dumps(out, indent=2) + "\n")  # the seed's bytes: no wall clock
            atomic_write(tmp / "timing.json", json.dumps({"mapper_s": round(result.seconds, 4)}, indent=2) + "\n")
            if args.plot:
                from wsrn.report import plot_map

                look = _map_look(args, result, truth)
                plot_map(result, truth, obs, tmp / "map.png", **look)
                plot_map(result, truth, obs, tmp / "map.svg", **look)
            if args.g2o:
                from wsrn.mapping import write_g2o

                write_g2o(tmp / "map.g2o", obs, result)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        n = len(result.object_ids)
        print(f"{args.algorithm}: {n} object{'s' * (n != 1)} in {result.seconds:.2f} s"
              + (f"; written to {folder}/" if folder is not None else ""))
        names = _run_object_names(args.run) if args.run is not None else {}
        width = max((len(v) for v in names.values()), default=0)
        for o in out["objects"]:
            err = f"  error {o['error_m']:.2f} m" if o.get("error_m") is not None else ""
            x, y = o["x"], o["y"]
            pos = f"({x:7.2f}, {y:7.2f}) m" if x is not None else "(not placed)"
            who = f"{names.get(o['id'], ''):<{width}}  {o['id']}" if names else o["id"]
            print(f"  {who}  {pos}{err}")
        if out.get("mean_error_m") is not None:
            print(f"  mean error {out['mean_error_m']:.2f} m")
        if "mean_error_aligned_m" in out:
            print(f"  mean error after rigid alignment {out['mean_error_aligned_m']:.2f} m")
        rem = out.get("range_error_model")
        if rem is not None:
            off, sc = rem.get("offset_m"), float(rem.get("scale_value") or 0.0)
            off_s = "" if off is None else (f", offset {off:+.3f} m" if not isinstance(off, list) else
                                             ", offsets " + " ".join("-" if v is None else f"{v:+.2f}" for v in off)
                                             + " m")
            how = f" (chosen by {rem['criterion'].upper()})" if "criterion" in rem else ""
            print(f"  range error model: {rem['selected']}{how}{off_s}" + (f", scale {sc:+.4f}" if sc else ""))
        check = out.get("initial_pose", {}).get("heading_check")
        if check and check.get("flipped"):
            print("  initial heading: the log's heading is opposite to its direction of motion "
                  f"(offset {check['heading_offset_rad']:+.2f} rad); turned by pi (--initial-pose to give it)")
    return EXIT_OK


def _read_image(path: Path) -> Any:
    from wsrn.vision._image_io import read_image  # the header's size checked before decoding

    input_file(path, "image")
    return read_image(path)


def cmd_features(args: argparse.Namespace) -> int:
    from wsrn.vision import extract, save_features

    img = input_file(args.image, "image")
    out = output_file(args.out or Path(f"{img.stem}.{args.method}.npz"), args.force, [img])
    with Progress(f"features ({args.method})", enabled=not args.quiet) as bar:
        bar.update(what=str(img))
        feats = extract(_read_image(img), method=args.method)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_features(out, feats)
    info = {"image": str(img), "method": args.method, "features": int(len(feats.keypoints)), "out": str(out)}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{img}: {info['features']} {args.method} features -> {out}")
    return EXIT_OK


def _background_level(text: str) -> int | str | None:
    """``--plain-background``: a level 0..254, ``auto`` or ``none``."""
    t = text.strip().lower()
    if t in ("auto", "none"):
        return None if t == "none" else "auto"
    try:
        v = int(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a level 0..254, 'auto' or 'none', got {text!r}") from None
    if not 0 <= v <= 254:
        raise argparse.ArgumentTypeError(f"level must be in 0..254, got {v}")
    return v


def _number_list(text: str, positive: bool) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not vals or any(not math.isfinite(v) or v < 0 or (positive and v == 0) for v in vals):
        raise argparse.ArgumentTypeError(f"expected {'positive' if positive else 'non-negative'} numbers, got {text!r}")
    return vals


def _positive_floats(text: str) -> tuple[float, ...]:
    return _number_list(text, True)


def _nonneg_floats(text: str) -> tuple[float, ...]:
    return _number_list(text, False)


def cmd_cloud_build(args: argparse.Namespace) -> int:
    from wsrn.vision._cloud import DEFAULT_SIZE_M, build_cloud, cloud_info

    paths = [input_file(p, "image") for p in args.views]
    out = output_file(args.out or Path(f"{args.name}.cloud"), args.force, paths)
    views = [_read_image(p) for p in paths]
    with Progress(f"cloud build {args.name}", enabled=not args.quiet) as bar:
        bar.update(what=f"{len(views)} view{'s' * (len(views) != 1)}")
        cloud = build_cloud(views, args.name, size_m=args.size or DEFAULT_SIZE_M, per_view=args.per_view,
                            budget_bytes=args.budget, selection=args.selection,
                            background_level=args.plain_background, virtual_blur_px=args.virtual_blur,
                            virtual_blur_directions=args.blur_directions, distances=args.distances,
                            colour=args.colour, exemplar=args.exemplar)
    out.parent.mkdir(parents=True, exist_ok=True)
    cloud.save(out)
    info = {"path": str(out), **cloud_info(cloud)}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{out}: {info['count']} descriptors from {info['views_used']}/{info['views']} views, "
              f"{info['bytes']} bytes, checksum {info['checksum']}")
    return EXIT_OK


def _cloud_text(info: dict[str, Any]) -> list[str]:
    """``wsrn cloud info`` for people: names and units, numbers as written."""
    w, d, h = info["size_m"]
    lines = [
        f"{'name':>12}: {info['name']}",
        f"{'size':>12}: {fmt_num(w)} x {fmt_num(d)} x {fmt_num(h)} m (w x d x h)",
        f"{'method':>12}: {info['method']}",
        f"{'version':>12}: {info['version']}",
        f"{'descriptors':>12}: {info['count']} ({info['bytes']} bytes)",
        f"{'views':>12}: {info['views_used']} of {info['views']} contribute",
        f"{'distances':>12}: " + ", ".join(f"{fmt_num(k)} m: {v}" for k, v in info["per_distance"].items()),
        f"{'keypoints':>12}: {'stored' if info['keypoints'] else 'not stored'}",
        f"{'exemplars':>12}: " + (f"{info['exemplar_templates']} templates ({info['exemplar_bytes']} bytes)"
                                  if info.get("exemplar_templates") else "none"),
        f"{'checksum':>12}: {info['checksum']}",
    ]
    for k, v in (info.get("build") or {}).items():
        # a table of the record (the frames' or photos' extraction) as 'key value, ...', not a dict's repr
        text = ", ".join(f"{kk} {fmt_num(vv)}" for kk, vv in v.items()) if isinstance(v, dict) else fmt_num(v)
        lines.append(f"{'build ' + k if len(k) < 7 else k:>12}: {text}")
    return lines


def cmd_cloud_info(args: argparse.Namespace) -> int:
    from wsrn.vision._cloud import DescriptorCloud, cloud_info

    path = input_file(args.cloud, "cloud file")
    info = {"path": str(path), **cloud_info(DescriptorCloud.load(path))}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{'path':>12}: {path}")
        print("\n".join(_cloud_text(info)))
    return EXIT_OK


def _box(b: Sequence[float]) -> str:
    x0, y0, x1, y1 = b
    return f"box ({x0:.0f}, {y0:.0f})-({x1:.0f}, {y1:.0f}) px"


def cmd_recognize(args: argparse.Namespace) -> int:
    clouds = [input_file(c, "cloud file") for c in args.cloud]
    images = [input_file(p, "image") for p in args.images]
    if args.evidence_model is not None:
        input_file(args.evidence_model)
    if not args.sequence:
        if args.false_alarm is not None or args.evidence_model is not None:
            raise ConfigError("--false-alarm and --evidence-model need --sequence")
        rec = _recognizer(args, clouds)
        results = []
        with Progress("recognize", enabled=not args.quiet, total=len(images)) as bar:
            for k, p in enumerate(images):
                bar.update(k, what=str(p))
                r = rec.recognize(_read_image(p), roi=args.roi, upsample=args.upsample,
                                  expected_size_px=args.expected_size)
                results.append({"image": str(p), **rec.result_json(r)})
            bar.update(len(images))
        out: dict[str, Any] = {"results": results}
    else:
        if any(v is not None for v in (args.method, args.contrast_threshold, args.roi, args.upsample,
                                       args.expected_size)):
            raise ConfigError("--method, --contrast-threshold, --roi, --upsample and --expected-size are "
                              "per-image options: not with --sequence")
        from wsrn.vision._sequence import DEFAULT_FALSE_ALARM, recognize_sequence

        if args.false_alarm is not None and not 0.0 < args.false_alarm < 1.0:
            raise ConfigError(f"--false-alarm must be in (0, 1), got {args.false_alarm}")
        with Progress("recognize --sequence", enabled=not args.quiet) as bar:
            bar.update(what=f"{len(images)} frames")
            out = recognize_sequence([str(p) for p in images], [str(c) for c in clouds],
                                     min_inliers=args.min_inliers,
                                     false_alarm=DEFAULT_FALSE_ALARM if args.false_alarm is None else args.false_alarm,
                                     model=args.evidence_model, exemplar=args.exemplar)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for r in out["results"]:
            dets = "; ".join(f"{d['object']}: {d['inliers']} inliers, {_box(d['bbox'])}"
                             + (f", log-odds {d['score']:.2f} (exemplar z {d['exemplar_z']:.1f})"
                                if d.get("exemplar_z") is not None else "") for d in r["detections"])
            c = r.get("candidate")
            near = "" if r["best"] or c is None or c["log_odds"] is None else (
                f"; closest {c['object']}, log-odds {c['log_odds']:.2f} ({c['threshold']:.2f} needed)")
            print(f"{r['image']}: " + (f"recognised {r['best']} ({dets})" if r["best"] else
                                       (f"nothing decided ({dets})" if dets else "nothing recognised")) + near)
        if "sequence" in out:
            q = out["sequence"]
            best = q["best"] if q["best"] else "nothing recognised"
            score = "no frame usable" if q["score"] is None else (
                f"evidence {q['score']:.2f} (threshold {q['threshold']:.2f}, "
                f"false-alarm rate {fmt_num(q['false_alarm'])})")
            print(f"sequence of {len(out['results'])} frames ({q['frames_used']} used, {q['mode']} decision): "
                  f"{best}; {score}")
    return EXIT_OK


def _recognizer(args: argparse.Namespace, clouds: Sequence[Path]) -> Any:
    """The recognizer of `recognize` and `stereo-distance`: one construction, so one decision on one frame.

    What the options leave out (inliers, significance, method, the frames' contrast threshold)
    comes from the clouds' build records, as :class:`~wsrn.vision.Recognizer` chooses.
    """
    from wsrn.vision import DescriptorCloud, Recognizer

    fp = None if args.contrast_threshold is None else {"contrast_threshold": args.contrast_threshold}
    return Recognizer([DescriptorCloud.load(c) for c in clouds], min_inliers=args.min_inliers, method=args.method,
                      feature_params=fp, colour=args.colour, guided=args.guided, exemplar=args.exemplar)


def cmd_stereo_distance(args: argparse.Namespace) -> int:
    from wsrn.vision import Rectifier, object_fix
    from wsrn.vision._stereo import load_calibration

    for p, what in ((args.left, "image"), (args.right, "image"), (args.calib, "calibration file"),
                    *((c, "cloud file") for c in args.cloud)):
        input_file(p, what)
    calib = load_calibration(args.calib)
    rec = _recognizer(args, args.cloud)
    if args.object is not None and args.object not in rec.names:
        raise ConfigError(f"--object: no cloud named {args.object!r} (the clouds: {', '.join(rec.names)})")
    left, right = _read_image(args.left), _read_image(args.right)
    with Progress("stereo-distance", enabled=not args.quiet) as bar:
        bar.update(what="features of the pair")
        rect = Rectifier(calib)
        rl, rr = rect.rectify(left, right)
        feats = (rec.extract_frame(rl), rec.extract_frame(rr))
        target = args.object or (rec.names[0] if len(rec.names) == 1 else None)
        if target is None:  # several clouds: the best detection, as `recognize` decides it
            bar.update(what="recognising")
            target = rec.recognize_features(feats[0], rl.shape, image=rl).best
        fix = None
        if target is not None:
            bar.update(what=f"measuring {target}")
            fix = object_fix(left, right, rect, rec, target, features=feats, rectified_left=rl)
    det = None if fix is None or not fix.recognised else fix.detection
    counts = fix.counts() if fix is not None else {"both": 0, "left_only": 0, "right_only": 0,
                                                   "background": len(feats[0]) + len(feats[1])}
    out: dict[str, Any] = {
        "image": str(args.left),
        "object": target,
        "recognised": det is not None,
        "detection": None if det is None else det.as_json(),
        "distance_m": None if fix is None else fix.distance_m,
        "range_m": None if fix is None else fix.range_m,
        "bearing_rad": None if fix is None else fix.bearing_rad,
        "sigma_range_m": None if fix is None else fix.sigma_range_m,
        "sigma_bearing_rad": None if fix is None else fix.sigma_bearing_rad,
        "stereo_pairs": 0 if fix is None else fix.n_both,
        "distance_source": None if fix is None else fix.distance_source,
        "axis_distance_m": None if fix is None else fix.axis_distance_m,
        "features": counts,
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        name = target or "nothing"
        if det is None:
            head = f"{name}: not recognised" if target else "nothing recognised"
        else:
            head = f"{name}: recognised ({det.inliers} inliers, {_box(det.bbox)})"
            if fix.distance_m is None:
                head += f", no distance ({fix.n_both} stereo pairs agree on a depth, 4 needed)"
            else:
                how = (f"{fix.n_both} stereo pairs" if fix.distance_source == "pairs" else
                       f"its box matched along the epipolar lines: {fix.n_both} stereo pairs agree, 4 needed")
                head += (f" at {fix.distance_m:.2f} m (its axis {fix.axis_distance_m:.2f} m; range "
                         f"{fix.range_m:.2f} ± {fix.sigma_range_m:.2f} m, "
                         f"bearing {math.degrees(fix.bearing_rad):.1f}°, {how})")
        f = counts
        print(f"{head}; features: in both images {f['both']}, left only {f['left_only']}, "
              f"right only {f['right_only']}, background {f['background']}")
    return EXIT_OK


def _render_settings(args: argparse.Namespace, data: dict[str, Any]) -> dict[str, Any]:
    """The rig, light and textures: the command line, else [camera] of --config, else render's defaults."""
    cam = data.get("camera", {})
    pick = {
        "width": args.size[0] if args.size else cam.get("width", 1032),
        "height": args.size[1] if args.size else cam.get("height", 778),
        "f_px": args.f_px if args.f_px is not None else cam.get("f_px", 1000.0),
        "baseline_m": args.baseline if args.baseline is not None else cam.get("baseline_m", 0.12),
        "light": args.light if args.light is not None else cam.get("light", 1.0),
        "textures": args.textures or cam.get("textures", "auto"),
        "coil": args.coil if args.coil is not None else (Path(cam["coil_dir"]) if cam.get("coil_dir") else None),
        "scenario": args.scenario or data.get("scenario", "indoor"),
    }
    pick["rig_extra"] = {k: cam[k] for k in ("height_m", "forward_m") if k in cam}
    return pick


def cmd_render(args: argparse.Namespace) -> int:
    try:
        ids = [int(v) for v in args.objects.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--objects: expected comma-separated COIL ids, got {args.objects!r}") from None
    if not ids:
        raise ConfigError("--objects: at least one COIL id is needed")
    data = read_config(args.config, "render", args.quiet)
    s = _render_settings(args, data)
    inputs = [*_scenario_file(s["scenario"])]
    if s["coil"] is not None:
        inputs.append(input_folder(s["coil"], "folder"))
    if args.shake is not None:
        inputs.append(input_file(args.shake))
    if args.config is not None:
        inputs.append(args.config)
    from wsrn.camera import (
        Lighting,
        Motion,
        Scene,
        StereoRig,
        load_blur_kernel,
        load_coil_appearance,
        render_stereo,
        save_frame,
    )
    from wsrn.world import resolve_scenario

    scenario = resolve_scenario(s["scenario"])
    out = output_folder(args.out or Path("runs") / f"render-{scenario.name}-{args.seed}", args.force, inputs)
    rig = StereoRig(width=s["width"], height=s["height"], f_px=s["f_px"], baseline_m=s["baseline_m"],
                    **s["rig_extra"])
    kernel = None if args.shake is None else load_blur_kernel(args.shake)
    with Progress(f"render {scenario.name}", enabled=not args.quiet) as bar:
        bar.update(what="loading the objects' views")
        if s["coil"] is not None:
            apps = [load_coil_appearance(s["coil"], i, args.object_height) for i in ids]
        else:  # the scenario's own objects in their built-in looks, as the mission sees them
            from wsrn.camera import appearances_for

            apps = appearances_for(scenario)
        scene = Scene.from_scenario(scenario, apps, seed=args.seed, textures=s["textures"])
        bar.update(what=f"ray-casting {s['width']}x{s['height']} x 2")
        frame = render_stereo(scene, rig, args.pose, Lighting(level=s["light"]),
                              Motion(v_m_s=args.speed, omega_rad_s=args.turn, shake_kernel=kernel), rng=args.seed)
    meta = {"scenario": scenario.name, "pose": list(args.pose), "seed": args.seed,
            "looks": "coil" if s["coil"] is not None else "built-in",
            "coil_ids": ids if s["coil"] is not None else None, "textures": scene.textures}
    with FolderCommit(out) as tmp:
        files = save_frame(frame, rig, tmp, meta)
    files = [out / f.name for f in files]
    if args.json:
        print(json.dumps({**frame.truth_dict(), "out": str(out), "files": [f.name for f in files]}, indent=2))
    else:
        seen = ", ".join(f"{o.name} at {o.depth_m:.2f} m ({100 * o.visible_fraction:.0f} % visible)"
                         for o in frame.objects) or "no object"
        print(f"{out}: {len(files)} files; exposure {1000 * frame.exposure_s:.0f} ms, "
              f"{frame.subframes} sub-frames; {seen}")
    return EXIT_OK


def cmd_table1(args: argparse.Namespace) -> int:
    from wsrn.config import atomic_write
    from wsrn.experiments._table1 import format_table1, plot_per_object_errors, run_table1
    from wsrn.registry import MAPPER_MODULES

    mappers = [m.strip() for m in args.mappers.split(",") if m.strip()]
    for m in mappers:
        if m not in MAPPER_MODULES:
            raise ConfigError(f"--mappers: unknown mapper {m!r} (known: {', '.join(MAPPER_MODULES)})")
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    from wsrn.world import BUILTIN_SCENARIOS

    for s in scenarios:
        if s not in BUILTIN_SCENARIOS:
            raise ConfigError(f"--scenarios: unknown scenario {s!r} (built-in: {', '.join(BUILTIN_SCENARIOS)})")
    out = output_folder(args.out or Path("runs") / "table1", args.force)
    seeds = range(args.seed, args.seed + args.seeds)
    with Progress("table1: runs", enabled=not args.quiet) as bar:
        rows, raw = run_table1(seeds, scenarios, ("single", "multi"), mappers, workers=args.workers,
                               progress=lambda done, total: bar.update(done, total))
    # the wall clock stays out of table1.json (same seeds, same bytes): each mapper's seconds go to timing.json
    timing = []
    for rec in raw["per_seed"]:
        secs = {k.split(":")[0]: rec.pop(k) for k in [k for k in rec if k.endswith(":seconds")]}
        timing.append({"scenario": rec["scenario"], "mode": rec["mode"], "seed": rec["seed"], "mapper_s": secs})
    data = {"rows": [r.as_dict() for r in rows], **raw, "seeds": list(seeds)}
    with FolderCommit(out) as tmp:
        atomic_write(tmp / "table1.json", json.dumps(data, indent=2) + "\n")
        atomic_write(tmp / "timing.json", json.dumps({"per_seed": timing}, indent=2) + "\n")
        atomic_write(tmp / "table1.md", format_table1(rows) + "\n")
        plot_per_object_errors(raw, tmp, mappers)
    if args.json:
        print(json.dumps({"rows": data["rows"]}, indent=2))
    else:
        print(format_table1(rows))
        n = len(seeds)
        ci = ", 95 % confidence intervals" if n > 1 else " (one seed: no confidence interval)"
        print(f"(mean over {n} seed{'s' * (n != 1)}{ci}; written to {out}/)")
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    import shutil

    from wsrn._json import json_safe
    from wsrn.config import atomic_write
    from wsrn.sweep import load_sweep, run_sweep, summarise
    from wsrn.sweep._summary import format_summary

    spec = load_sweep(input_file(args.spec, "sweep file"))
    out = Path(args.out) if args.out else Path("sweeps") / args.spec.stem
    if out.exists() and not out.is_dir():
        raise PathError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if args.force:
            shutil.rmtree(out)
        elif not (out / "parts").is_dir():
            raise PathError(f"{out}: exists and is not a sweep folder; pass --force to replace it")
        elif not args.quiet:
            print(f"wsrn: note: {out}: resuming the sweep there (trials already done are kept)", file=sys.stderr)
    with Progress("sweep: trials", enabled=not args.quiet) as bar:
        res = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                        progress=lambda done, total, what: bar.update(done, total, what))
    summary = summarise(res.rows)
    text = format_summary(summary)
    atomic_write(out / "summary.md", text + "\n")
    if args.json:
        print(json.dumps(json_safe({"summary": summary, "results": str(out / "results.parquet")}), indent=2))
    else:
        print(text)
        failed = sum(r["status"] != "ok" for r in res.rows)
        note = f"; {failed} failed (their message is in the table)" if failed else ""
        print(f"({len(res.rows)} trials: {res.ran} run now, {res.resumed} found done{note}; "
              f"written to {out}/results.parquet)")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; the exit status: 0 ok, 1 error, 2 usage, 130 interrupted (README)."""
    parser = build_parser()
    args = parser.parse_args(argv)  # a usage error exits 2 with argparse's message
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"wsrn: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except WsrnError as exc:
        print(f"wsrn: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except BrokenPipeError:
        return EXIT_OK
    except KeyboardInterrupt:
        # one line, not a traceback; a run folder being written is left as it was (its hidden
        # temporary folder is removed by the next run into the same place)
        print("wsrn: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:  # an output path that cannot be written (a file where a folder goes, no permission)
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"wsrn: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
