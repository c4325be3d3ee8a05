"""Make the README's vision inputs, examples/vision/, with wsrn's own renderer (no dataset needed).

    .venv/bin/python examples/make_vision_examples.py [--out examples/vision]

Everything is a deterministic function of this script: the same files, byte for byte, each time.
Nothing comes from ../shared/data (its licences forbid shipping it): the objects are the mission's
built-in looks (:func:`wsrn.camera.builtin_appearance`, the printed boxes the indoor scenario's
objects wear), the room its synthetic clutter textures.

What it writes (about 300 kB):

``mug/view-AAA.png``, ``book/view-AAA.png``
    Turntable photos of the indoor scenario's "mug" and "book" (the object on black, as COIL's
    are), every 20 degrees over the side the frames below see, at the pixel size the rig sees
    the object at 1 m (:func:`wsrn.camera.cloud_views`): what ``wsrn cloud build`` reads.
``frame1/``: ``left.jpg``, ``right.jpg``, ``calib.toml``, ``truth.json``
    A stereo pair of the indoor scenario, the robot standing 1.6 m from the mug (``wsrn
    stereo-distance`` reads it; ``truth.json`` is ``wsrn render``'s ground truth: each object's
    boxes, visible fraction, depth, front-surface depth).
``frame2/``: ``left.jpg``, ``truth.json``
    The mug 2.5 m away, the robot driving (0.3 m/s) and turning (0.2 rad/s): motion blur.
``frame3/``: ``left.jpg``, ``truth.json``
    The robot looking at the book instead: no mug in view.

The frames are JPEG (quality 90) to keep the folder small; 480 x 360 pixels, f = 470 px, a
0.12 m baseline.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np

from wsrn.camera import Lighting, Motion, Scene, StereoRig, appearances_for, cloud_views, render_stereo
from wsrn.vision._stereo import save_calibration_toml
from wsrn.world import resolve_scenario

HERE = Path(__file__).resolve().parent
RIG = StereoRig(width=480, height=360, f_px=470.0, baseline_m=0.12)
SEED = 1
#: The photographed side of each object: turntable angles (degrees) of its photos.
VIEWS_DEG = {"mug": range(40, 120, 20), "book": range(80, 160, 20)}
#: name -> (object looked at, distance m, direction from the object to the robot (rad), motion)
FRAMES = {
    "frame1": ("mug", 1.6, math.pi + 0.3, Motion()),
    "frame2": ("mug", 2.55, math.pi + 0.1, Motion(v_m_s=0.3, omega_rad_s=0.2)),
    "frame3": ("book", 2.2, -math.pi / 2 - 0.3, Motion()),
}
JPEG = [cv2.IMWRITE_JPEG_QUALITY, 90]


def _png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    assert ok, path
    path.write_bytes(buf.tobytes())


def _jpg(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".jpg", img, JPEG)
    assert ok, path
    path.write_bytes(buf.tobytes())


def pose_facing(xy: tuple[float, float], distance_m: float, around_rad: float) -> tuple[float, float, float]:
    """The robot pose ``distance_m`` from ``xy`` in the direction ``around_rad``, facing it."""
    ang = around_rad
    x, y = xy[0] + distance_m * math.cos(ang), xy[1] + distance_m * math.sin(ang)
    return round(x, 3), round(y, 3), round(math.atan2(xy[1] - y, xy[0] - x), 4)


def make(out: Path) -> list[Path]:
    """Write the examples into ``out``; returns the files written."""
    scenario = resolve_scenario("indoor")
    apps = appearances_for(scenario)  # the built-in looks, seeded by each object's MAC
    looks = {a.name: a for a in apps}
    where = {o.name: (float(o.position[0]), float(o.position[1])) for o in scenario.objects}
    written = []
    for name, angles in VIEWS_DEG.items():
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        views = cloud_views(looks[name], RIG.f_px, 1.0, step_deg=5.0)  # all 72, at the rig's 1 m pixel size
        for a in angles:
            _png(d / f"view-{a:03d}.png", views[a // 5])
            written.append(d / f"view-{a:03d}.png")
    scene = Scene.from_scenario(scenario, apps, seed=SEED, textures="synthetic")
    rig = {k: getattr(RIG, k) for k in ("width", "height", "f_px", "baseline_m", "height_m", "forward_m")}
    for frame, (target, dist, around, motion) in FRAMES.items():
        d = out / frame
        d.mkdir(parents=True, exist_ok=True)
        pose = pose_facing(where[target], dist, around)
        fr = render_stereo(scene, RIG, pose, Lighting(level=1.0), motion, rng=SEED)
        _jpg(d / "left.jpg", fr.left)
        written.append(d / "left.jpg")
        if frame == "frame1":
            _jpg(d / "right.jpg", fr.right)
            save_calibration_toml(RIG.calibration(), d / "calib.toml")
            written += [d / "right.jpg", d / "calib.toml"]
        truth = {**fr.truth_dict(), "rig": rig, "scenario": scenario.name, "pose": list(pose), "seed": SEED,
                 "looks": "built-in", "textures": scene.textures,
                 "motion": {"v_m_s": motion.v_m_s, "omega_rad_s": motion.omega_rad_s}}
        (d / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
        written.append(d / "truth.json")
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=HERE / "vision", help="output folder (default examples/vision)")
    args = ap.parse_args(argv)
    files = make(args.out)
    total = sum(f.stat().st_size for f in files)
    print(f"{args.out}: {len(files)} files, {total / 1000:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
