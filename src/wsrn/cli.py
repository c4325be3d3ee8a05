"""The ``wsrn`` command line: a thin layer over the library.

Every command takes ``--seed``, ``--out DIR`` (default ``runs/<scenario>-<seed>/``), ``--json``
(machine-readable result on stdout) and ``--config FILE.toml``. Known errors
(:class:`wsrn.errors.WsrnError`) become one line on stderr and exit status 1; heavy imports
happen inside the command that needs them, so ``wsrn --help`` is instant.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from wsrn.errors import ConfigError, WsrnError

__all__ = ["main", "build_parser"]


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {v}")
    return v


def _common(p: argparse.ArgumentParser, scenario: bool = True) -> None:
    p.add_argument("--seed", type=_nonneg_int, default=1, help="random seed (default 1); same seed, same bytes")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<scenario>-<seed>/)")
    p.add_argument("--json", action="store_true", help="print the machine-readable result on stdout")
    p.add_argument("--config", type=Path, default=None, help="TOML file overriding the run configuration")
    if scenario:
        p.add_argument(
            "--scenario",
            default=None,
            help="built-in scenario name (see `wsrn scenarios`) or a scenario .toml file (default indoor)",
        )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wsrn",
        description="Wireless sensor and robot networks: discover, map and recognise smart objects "
        "(Bardella et al. 2012).",
    )
    from wsrn import __version__

    parser.add_argument("--version", action="version", version=f"wsrn {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("scenarios", help="list the built-in scenarios")
    _common(p, scenario=False)
    p.add_argument("--save", metavar="NAME", default=None,
                   help="write built-in scenario NAME as TOML into --out (default .)")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("run", help="run the autonomous mission on a scenario: discover, map, recognise, approach")
    _common(p)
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
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("ranging", help="RSSI ranging model (eq. 1-2)")
    rsub = p.add_subparsers(dest="ranging_command", metavar="ACTION")
    q = rsub.add_parser("fit", help="fit P0, eta and per-object offsets on runs with known ground truth")
    _common(q, scenario=False)
    q.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run folders written by `wsrn run`")
    q.add_argument("--channels", type=_channel_list, default=None, help="use only these channels, e.g. 26 or 11,16")
    q.set_defaults(func=cmd_ranging_fit)

    from wsrn.registry import MAPPER_MODULES

    p = sub.add_parser("map", help="map the objects from odometry and ranges")
    _common(p, scenario=False)
    p.add_argument("--algorithm", "-a", choices=list(MAPPER_MODULES), default="graph")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", type=Path, help="a run folder written by `wsrn run`")
    src.add_argument("--plaza", type=Path, help="a folder in the layout of shared/data/plaza1")
    src.add_argument("--odometry", type=Path, help="odometry CSV (time_s, delta_dist_m, delta_heading_rad)")
    p.add_argument("--ranges", type=Path, help="ranges CSV (time_s, sender_id, beacon_id, range_m), with --odometry")
    p.add_argument("--ranging", type=Path, default=None,
                   help="ranging model JSON from `wsrn ranging fit` (--run; default: calibrate on a separate "
                        "simulated run of the same scenario, seed + 100000)")
    p.add_argument("--channels", type=_channel_list, default=None, help="use only these channels (--run)")
    p.add_argument("--plot", action="store_true", help="also write map.png/map.svg (Fig. 5a style) into --out")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("features", help="extract local features (SIFT or MoBIF) from an image")
    _common(p, scenario=False)
    p.add_argument("image", type=Path, metavar="IMAGE")
    p.add_argument("--method", choices=["sift", "mobif"], default="sift")
    p.set_defaults(func=cmd_features)

    p = sub.add_parser("cloud", help="the object's descriptor cloud (what its mote stores)")
    csub = p.add_subparsers(dest="cloud_command", metavar="ACTION")
    from wsrn import _cloud_defaults as cl  # the library's defaults are the command's

    q = csub.add_parser("build", help="build a cloud from photos of the object")
    _common(q, scenario=False)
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
    q.set_defaults(func=cmd_cloud_build)
    q = csub.add_parser("info", help="describe a cloud file")
    _common(q, scenario=False)
    q.add_argument("cloud", type=Path, metavar="OBJ.cloud")
    q.set_defaults(func=cmd_cloud_info)

    p = sub.add_parser("recognize", help="recognise objects (by their descriptor clouds) in images")
    _common(p, scenario=False)
    p.add_argument("--cloud", type=Path, action="append", required=True, help="an object's cloud (repeatable)")
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    p.add_argument("--min-inliers", type=_positive_int, default=None,
                   help="geometric inliers to decide (default: what the clouds' build records recommend, "
                        "else 4; 6 with --sequence)")
    p.add_argument("--method", choices=["sift", "mobif"], default=None,
                   help="the frames' features (default: the clouds' method)")
    p.add_argument("--contrast-threshold", type=_positive_float, default=None, metavar="T",
                   help="SIFT contrast threshold of the frames (default: the clouds' build records', else 0.04)")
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
                   help="with --sequence: evidence model (default: the built-in COIL robot-case model)")
    p.set_defaults(func=cmd_recognize)

    p = sub.add_parser("stereo-distance", help="distance of a recognised object from a rectified stereo pair (eq. 8)")
    _common(p, scenario=False)
    p.add_argument("--left", type=Path, required=True)
    p.add_argument("--right", type=Path, required=True)
    p.add_argument("--calib", type=Path, required=True, help="Middlebury calib.txt or the project's TOML")
    p.add_argument("--cloud", type=Path, required=True, help="the object's descriptor cloud")
    p.add_argument("--method", choices=["sift", "mobif"], default="sift")
    p.add_argument("--spatial", action="store_true",
                   help="RANSAC over the object (depth and image extent from the cloud's size), not depth alone")
    p.add_argument("--region", type=_bbox, default=None, metavar="X0,Y0,X1,Y1",
                   help="the object's box in the rectified left image (for a rectified pair, as `wsrn recognize` "
                        "gives it): measure inside it")
    p.set_defaults(func=cmd_stereo_distance)

    p = sub.add_parser("render", help="render the robot's stereo pair of a scenario, with ground truth "
                       "(default --out runs/render-<scenario>-<seed>/)")
    _common(p)
    p.add_argument("--pose", type=_pose, required=True, metavar="X,Y,HEADING",
                   help="robot pose at mid-exposure (m, m, rad)")
    p.add_argument("--coil", type=Path, required=True, help="folder of COIL-100 views (obj<N>__<A>.png)")
    p.add_argument("--objects", default="5,7,9,13,14",
                   help="COIL ids dressing the scenario's objects in order (cycled; default 5,7,9,13,14)")
    p.add_argument("--object-height", type=float, default=0.25, help="objects' height in metres (default 0.25)")
    p.add_argument("--light", type=float, default=1.0, help="light level, 1 = a lit room (default 1)")
    p.add_argument("--speed", type=float, default=0.0, help="robot speed during the exposure (m/s)")
    p.add_argument("--turn", type=float, default=0.0, help="robot turn rate during the exposure (rad/s)")
    p.add_argument("--shake", type=Path, default=None, help="camera-shake kernel CSV (e.g. Levin et al.'s)")
    p.add_argument("--size", type=_size_pair, default=(1032, 778), metavar="WxH", help="image size (default 1032x778)")
    p.add_argument("--f-px", type=float, default=1000.0, help="focal length in pixels (default 1000)")
    p.add_argument("--baseline", type=float, default=0.12, help="stereo baseline in metres (default 0.12)")
    p.add_argument("--textures", choices=("auto", "photo", "synthetic"), default="auto",
                   help="the room's surfaces: real photographs as materials (from $WSRN_DATA or ../shared/data) "
                        "or synthetic clutter; auto (default): photo when the photographs are there")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("experiment", help="the paper's experiments")
    esub = p.add_subparsers(dest="experiment", metavar="NAME")
    q = esub.add_parser("table1", help="Table 1: mean localisation error per mapper, single vs multichannel")
    _common(q, scenario=False)
    q.add_argument("--seeds", type=_positive_int, default=30, help="number of seeds per case (default 30)")
    q.add_argument("--mappers", default="ekf,pf,mds,mds-internode,graph",
                   help="comma-separated mappers (default all five)")
    q.add_argument("--scenarios", default="indoor,outdoor")
    q.add_argument("--workers", type=_positive_int, default=2, help="worker processes (default 2)")
    q.set_defaults(func=cmd_table1)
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


def _size_pair(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 1032x778, got {text!r}") from None
    if w < 8 or h < 8:
        raise argparse.ArgumentTypeError(f"image size must be at least 8x8, got {text!r}")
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
def cmd_scenarios(args: argparse.Namespace) -> int:
    from wsrn.world import BUILTIN_SCENARIOS, save_scenario

    if args.save:
        from wsrn.world import builtin_scenario

        sc = builtin_scenario(args.save)
        out = args.out or Path(".")
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{sc.name}.toml"
        save_scenario(sc, path)
        if args.json:
            print(json.dumps({"saved": str(path)}))
        else:
            print(f"wrote {path}")
        return 0
    rows = {name: make().summary_line() for name, make in BUILTIN_SCENARIOS.items()}
    if args.json:
        print(json.dumps({"scenarios": [{"name": k, "description": v} for k, v in rows.items()]}, indent=2))
    else:
        width = max(map(len, rows))
        for name, line in rows.items():
            print(f"{name:<{width}}  {line}")
    return 0


def _with_progress(enabled: bool, total_label: str, fn: Callable[[Callable[[int, int], None]], Any]) -> Any:
    """Run ``fn(progress_callback)`` under a rich progress bar (on stderr) when enabled."""
    if not enabled:
        return fn(lambda done, total: None)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task(total_label, total=None)

        def cb(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        return fn(cb)


def _load_config(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from wsrn.mission import load_run_config

    cfg = load_run_config(args.config)
    if getattr(args, "scenario", None):
        cfg = replace(cfg, scenario=args.scenario)
    mission = {k: getattr(args, k) for k in ("explore", "stations", "until", "target")
               if getattr(args, k, None) is not None}
    if mission:
        try:
            cfg = replace(cfg, mission=replace(cfg.mission, **mission))
        except ValueError as exc:
            raise ConfigError(f"mission: {exc}") from None
    if getattr(args, "coil", None) is not None:
        if not args.coil.is_dir():
            raise ConfigError(f"--coil {args.coil}: no such directory")
        cfg = replace(cfg, camera=replace(cfg.camera, coil_dir=str(args.coil)))
    cfg.resolve_scenario()
    return cfg


def cmd_run(args: argparse.Namespace) -> int:
    from wsrn.mission import run_mission_to_dir

    cfg = _load_config(args)
    name = Path(cfg.scenario).stem if cfg.scenario.endswith(".toml") else cfg.scenario
    out = args.out or Path("runs") / f"{name}-{args.seed}"
    t0 = time.perf_counter()
    show = not args.quiet and not args.json

    def progress(msg: str) -> None:
        if show:
            print(f"  [{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    result, summary = run_mission_to_dir(cfg, args.seed, out, progress=progress, report=not args.no_report)
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    d = summary["discovery"]
    losses = summary["losses"]
    m = summary["mission"]
    print(f"scenario {summary['scenario']} seed {args.seed}: {summary['sim_time_s']:.1f} s simulated in {wall:.1f} s "
          f"({m['explore']} policy, {len(summary['stations'])} stations, until {m['until']})")
    print(f"  objects synchronised: {d['objects_synchronised']}/{len(summary['objects'])}"
          + (f" (all by {d['all_synchronised_at_s']:.2f} s)" if d["all_synchronised_at_s"] is not None else ""))
    print(f"  harvest: {summary['rounds']} rounds at {len(summary['harvest'])} stations, "
          f"{summary['samples']} RSSI samples; reports {losses['reports_received']}/{losses['reports_expected']}")
    print(f"  frames on air {losses['frames_on_air']}, PHY losses {losses['phy_losses']} "
          f"(collisions {losses['collisions']}), loss-model drops {losses['model_losses']}")

    def cm(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f} cm"

    def mm(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f} m"

    for o in summary["objects"]:
        why = f" ({o['reason']})" if o.get("reason") else ""
        print(f"  {o['name']:<12} {o['outcome']:<15} map {mm(o.get('map_error_m')):>7}  "
              f"fused {mm(o.get('fused_error_m')):>7}  approach {cm(o.get('approach_error_m')):>8}{why}")
    files = sorted(p.name for p in Path(out).iterdir())
    print(f"  outputs in {out}/: {' '.join(files)}")
    if "report.html" in files:
        print(f"  report: {Path(out) / 'report.html'}")
    return 0


def cmd_ranging_fit(args: argparse.Namespace) -> int:
    from wsrn.config import atomic_write
    from wsrn.mapping._from_run import calibrate, load_run

    model = calibrate([load_run(r) for r in args.runs], channels=args.channels)
    data = {"ranging_model": model.to_dict(), "runs": [str(r) for r in args.runs],
            "channels": list(args.channels) if args.channels else None}
    out = args.out or Path("ranging.json")
    if out.suffix != ".json":
        out.mkdir(parents=True, exist_ok=True)
        out = out / "ranging.json"
    atomic_write(out, json.dumps(data, indent=2) + "\n")
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print(f"P0 = {model.p0_dbm:.2f} dBm at {model.d0_m:g} m, eta = {model.eta:.3f}, "
              f"sigma = {model.sigma_db:.2f} dB "
              f"({model.n} station-object means, {len(model.offsets_db or {})} per-object offsets) -> {out}")
    return 0


def _ranging_for_run(args: argparse.Namespace, run_dir: Path) -> Any:
    from wsrn.errors import DataFileError
    from wsrn.mapping import PathLossModel

    if args.ranging is not None:
        try:
            data = json.loads(args.ranging.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DataFileError(f"{args.ranging}: cannot read the ranging model ({exc})") from None
        return PathLossModel.from_dict(data.get("ranging_model", data), str(args.ranging))
    # Calibration data with known distances: a separate run of the same world.
    import tempfile

    from wsrn.mapping._from_run import calibrate, load_run
    from wsrn.mission import load_run_config, run_radio_to_dir

    cfg = load_run_config(run_dir / "config.toml") if (run_dir / "config.toml").is_file() else None
    if cfg is None:
        raise DataFileError(f"{run_dir}: no config.toml to calibrate from; give --ranging MODEL.json")
    if (run_dir / "scenario.toml").is_file():
        from dataclasses import replace

        cfg = replace(cfg, scenario=str(run_dir / "scenario.toml"))
    seed = json.loads((run_dir / "summary.json").read_text()).get("seed", 0) + 100_000
    with tempfile.TemporaryDirectory() as tmp:
        run_radio_to_dir(cfg, seed, Path(tmp) / "cal")
        return calibrate([load_run(Path(tmp) / "cal")], channels=args.channels)


def _mapper_params(args: argparse.Namespace) -> dict[str, Any]:
    """Hyperparameters from ``--config``: the table ``[mapper.NAME]`` (e.g. ``[mapper.graph]``)."""
    if args.config is None:
        return {}
    import inspect

    from wsrn.config import load_toml
    from wsrn.mapping._base import MAPPERS, make_mapper

    data = load_toml(args.config)
    unknown = set(data) - {"mapper"}
    if unknown:
        raise ConfigError(f"{args.config}: unknown table {sorted(unknown)[0]!r} (known: mapper)")
    params = dict(data.get("mapper", {}).get(args.algorithm, {}))
    make_mapper(args.algorithm)  # registers it
    sig = inspect.signature(MAPPERS[args.algorithm].__init__)
    for key in params:
        if key not in sig.parameters or key == "self":
            known = ", ".join(p for p in sig.parameters if p != "self")
            raise ConfigError(f"{args.config}: mapper.{args.algorithm}.{key}: unknown parameter (known: {known})")
    return params


def cmd_map(args: argparse.Namespace) -> int:
    from wsrn.mapping import make_mapper

    truth = None
    if args.run is not None:
        from wsrn.mapping._from_run import load_run, observations_from_run

        run = load_run(args.run)
        obs = observations_from_run(run, _ranging_for_run(args, args.run), channels=args.channels)
        truth = run.ground_truth()
        label = args.run.name
    elif args.plaza is not None:
        from wsrn.mapping._plaza import load_plaza

        obs, truth = load_plaza(args.plaza)
        label = "plaza"
    else:
        if args.ranges is None:
            raise ConfigError("--odometry needs --ranges")
        from wsrn.mapping._plaza import load_csv_logs

        obs = load_csv_logs(args.odometry, args.ranges)
        label = args.odometry.stem
    mapper = make_mapper(args.algorithm, **_mapper_params(args))
    result = mapper.locate(obs)
    out = result.to_json(truth)
    if truth is not None and args.plaza is not None:
        from wsrn.mapping._plaza import align_rigid_2d

        _, _, aligned = align_rigid_2d(result.positions, truth.object_xy)
        import numpy as np

        out["mean_error_aligned_m"] = float(np.mean(np.linalg.norm(aligned - truth.object_xy, axis=1)))
    if args.out is not None or args.plot:
        from wsrn.config import atomic_write

        folder = args.out or Path("runs") / f"map-{label}-{args.algorithm}"
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write(folder / "map.json", json.dumps(out, indent=2) + "\n")  # the seed's bytes: no wall clock
        atomic_write(folder / "timing.json", json.dumps({"mapper_s": round(result.seconds, 4)}, indent=2) + "\n")
        if args.plot:
            from wsrn.report import plot_map

            plot_map(result, truth, obs, folder / "map.png")
            plot_map(result, truth, obs, folder / "map.svg")
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{args.algorithm}: {len(result.object_ids)} objects in {result.seconds:.2f} s")
        for o in out["objects"]:
            err = f"  error {o['error_m']:.2f} m" if o.get("error_m") is not None else ""
            x, y = o["x"], o["y"]
            pos = f"({x:7.2f}, {y:7.2f})" if x is not None else "(not placed)"
            print(f"  {o['id']}  {pos}{err}")
        if "mean_error_m" in out:
            print(f"  mean error {out['mean_error_m']:.2f} m")
        if "mean_error_aligned_m" in out:
            print(f"  mean error after rigid alignment {out['mean_error_aligned_m']:.2f} m")
    return 0


def _read_image(path: Path) -> Any:
    import cv2

    from wsrn.errors import DataFileError

    if not path.is_file():
        raise DataFileError(f"{path}: no such image")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DataFileError(f"{path}: not an image OpenCV can read")
    return img


def cmd_features(args: argparse.Namespace) -> int:
    from wsrn.vision import extract, save_features

    feats = extract(_read_image(args.image), method=args.method)
    out = args.out or args.image.with_suffix(f".{args.method}.npz")
    save_features(out, feats)
    info = {"image": str(args.image), "method": args.method, "features": int(len(feats.keypoints)), "out": str(out)}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{args.image}: {info['features']} {args.method} features -> {out}")
    return 0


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

    views = [_read_image(p) for p in args.views]
    cloud = build_cloud(views, args.name, size_m=args.size or DEFAULT_SIZE_M, per_view=args.per_view,
                        budget_bytes=args.budget, selection=args.selection,
                        background_level=args.plain_background, virtual_blur_px=args.virtual_blur,
                        virtual_blur_directions=args.blur_directions, distances=args.distances)
    out = args.out or Path(f"{args.name}.cloud")
    if out.is_dir():
        out = out / f"{args.name}.cloud"
    cloud.save(out)
    info = {"path": str(out), **cloud_info(cloud)}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{out}: {info['count']} descriptors from {info['views_used']}/{info['views']} views, "
              f"{info['bytes']} bytes, checksum {info['checksum']}")
    return 0


def cmd_cloud_info(args: argparse.Namespace) -> int:
    from wsrn.vision._cloud import DescriptorCloud, cloud_info

    info = {"path": str(args.cloud), **cloud_info(DescriptorCloud.load(args.cloud))}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for k, v in info.items():
            print(f"{k:>12}: {v}")
    return 0


def cmd_recognize(args: argparse.Namespace) -> int:
    if not args.sequence:
        if args.false_alarm is not None or args.evidence_model is not None:
            raise ConfigError("--false-alarm and --evidence-model need --sequence")
        from wsrn.vision._recognition import recognize_images

        extra: dict[str, Any] = {"method": args.method}
        if args.contrast_threshold is not None:
            extra["feature_params"] = {"contrast_threshold": args.contrast_threshold}
        out = recognize_images([str(p) for p in args.images], [str(c) for c in args.cloud],
                               min_inliers=args.min_inliers, roi=args.roi, upsample=args.upsample,
                               expected_size_px=args.expected_size, **extra)
    else:
        if any(v is not None for v in (args.method, args.contrast_threshold, args.roi, args.upsample,
                                       args.expected_size)):
            raise ConfigError("--method, --contrast-threshold, --roi, --upsample and --expected-size are "
                              "per-image options: not with --sequence")
        from wsrn.vision._sequence import DEFAULT_FALSE_ALARM, recognize_sequence

        if args.false_alarm is not None and not 0.0 < args.false_alarm < 1.0:
            raise ConfigError(f"--false-alarm must be in (0, 1), got {args.false_alarm}")
        out = recognize_sequence([str(p) for p in args.images], [str(c) for c in args.cloud],
                                 min_inliers=6 if args.min_inliers is None else args.min_inliers,
                                 false_alarm=DEFAULT_FALSE_ALARM if args.false_alarm is None else args.false_alarm,
                                 model=args.evidence_model)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for r in out["results"]:
            dets = ", ".join(f"{d['object']} ({d['inliers']} inliers)" for d in r["detections"]) or "nothing"
            print(f"{r['image']}: best {r['best']}; {dets}")
        if "sequence" in out:
            q = out["sequence"]
            print(f"sequence of {len(out['results'])} frames ({q['frames_used']} used): best {q['best']}; "
                  f"evidence {q['score']:.2f} (threshold {q['threshold']:.2f}, false-alarm rate {q['false_alarm']})")
    return 0


def cmd_stereo_distance(args: argparse.Namespace) -> int:
    from wsrn.vision._cloud import DescriptorCloud
    from wsrn.vision._stereo import load_calibration, stereo_distance_json, stereo_object_distance

    calib = load_calibration(args.calib)
    cloud = DescriptorCloud.load(args.cloud)
    res = stereo_object_distance(_read_image(args.left), _read_image(args.right), calib, cloud, method=args.method,
                                 spatial=args.spatial, region=args.region)
    out = stereo_distance_json(res)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        f = out["features"]
        dist = f"{out['distance_m']:.3f} m" if out["distance_m"] is not None else "-"
        print(f"recognised: {out['recognised']}  distance: {dist}  features: both {f['both']}, "
              f"left only {f['left_only']}, right only {f['right_only']}, background {f['background']}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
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

    try:
        ids = [int(v) for v in args.objects.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--objects: expected comma-separated COIL ids, got {args.objects!r}") from None
    if not ids:
        raise ConfigError("--objects: at least one COIL id is needed")
    if args.config is not None:
        raise ConfigError("render: --config is not used by this command (set the camera and light with its options)")
    scenario = resolve_scenario(args.scenario or "indoor")
    apps = [load_coil_appearance(args.coil, i, args.object_height) for i in ids]
    scene = Scene.from_scenario(scenario, apps, seed=args.seed, textures=args.textures)
    rig = StereoRig(width=args.size[0], height=args.size[1], f_px=args.f_px, baseline_m=args.baseline)
    kernel = None if args.shake is None else load_blur_kernel(args.shake)
    frame = render_stereo(scene, rig, args.pose, Lighting(level=args.light),
                          Motion(v_m_s=args.speed, omega_rad_s=args.turn, shake_kernel=kernel), rng=args.seed)
    out = args.out or Path("runs") / f"render-{scenario.name}-{args.seed}"
    meta = {"scenario": scenario.name, "pose": list(args.pose), "seed": args.seed, "coil_ids": ids,
            "textures": scene.textures}
    files = save_frame(frame, rig, out, meta)
    if args.json:
        print(json.dumps({**frame.truth_dict(), "out": str(out), "files": [f.name for f in files]}, indent=2))
    else:
        seen = ", ".join(f"{o.name} at {o.depth_m:.2f} m ({100 * o.visible_fraction:.0f} % visible)"
                         for o in frame.objects) or "no object"
        print(f"{out}: {len(files)} files; exposure {1000 * frame.exposure_s:.0f} ms, "
              f"{frame.subframes} sub-frames; {seen}")
    return 0


def cmd_table1(args: argparse.Namespace) -> int:
    from wsrn.config import atomic_write
    from wsrn.experiments._table1 import format_table1, run_table1
    from wsrn.registry import MAPPER_MODULES

    mappers = [m.strip() for m in args.mappers.split(",") if m.strip()]
    for m in mappers:
        if m not in MAPPER_MODULES:
            raise ConfigError(f"--mappers: unknown mapper {m!r} (known: {', '.join(MAPPER_MODULES)})")
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    seeds = range(args.seed, args.seed + args.seeds)
    show = sys.stderr.isatty()
    rows, raw = _with_progress(show, "table1: runs", lambda cb: run_table1(
        seeds, scenarios, ("single", "multi"), mappers, workers=args.workers, progress=cb))
    # the wall clock stays out of table1.json (same seeds, same bytes): each mapper's seconds go to timing.json
    timing = []
    for rec in raw["per_seed"]:
        secs = {k.split(":")[0]: rec.pop(k) for k in [k for k in rec if k.endswith(":seconds")]}
        timing.append({"scenario": rec["scenario"], "mode": rec["mode"], "seed": rec["seed"], "mapper_s": secs})
    data = {"rows": [r.as_dict() for r in rows], **raw, "seeds": list(seeds)}
    out = args.out or Path("runs") / "table1"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "table1.json", json.dumps(data, indent=2) + "\n")
    atomic_write(out / "timing.json", json.dumps({"per_seed": timing}, indent=2) + "\n")
    atomic_write(out / "table1.md", format_table1(rows) + "\n")
    from wsrn.experiments._table1 import plot_per_object_errors

    plot_per_object_errors(raw, out, mappers)
    if args.json:
        print(json.dumps({"rows": data["rows"]}, indent=2))
    else:
        print(format_table1(rows))
        print(f"(mean over {len(seeds)} seeds, 95 % confidence intervals; written to {out}/)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"wsrn: error: {exc}", file=sys.stderr)
        return 2
    except WsrnError as exc:
        print(f"wsrn: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        # one line, not a traceback; a run folder being written is left as it was (its hidden
        # temporary folder is removed by the next run into the same place)
        print("wsrn: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # an output path that cannot be written (a file where a folder goes, no permission)
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"wsrn: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
