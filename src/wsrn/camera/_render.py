"""What the robot's stereo rig sees: a ray-casting renderer with exact ground truth.

The simulated cameras of the mission (issue 4 §5). The scene is the scenario's room (floor,
ceiling, four walls) or an open field (floor, a distant backdrop, sky), its obstacles as boxes,
and the smart objects, each shown by its real photographs: a set of turntable views (COIL-100:
72 views, 5 degrees apart, on a black background) of which the one closest to the current
viewing direction is drawn on a vertical planar *sprite* standing at the object's position,
turned to face the rig, with the object's physical height. Every surface is textured with
seeded clutter or real photographs made into materials (:mod:`wsrn.camera._materials`) in world coordinates,
so both cameras, and every frame, see the same world.

Geometry
--------
Two ideal pinhole cameras, rectified by construction (same intrinsics, no distortion, optical
axes parallel and horizontal along the robot's heading, the right camera ``baseline_m`` to the
right of the left one). Each pixel's ray is ``d = f + ((u - cx)/f_px) r - ((v - cy)/f_px) up``,
so the ray parameter of a hit *is* its depth ``Z`` along the optical axis, and the disparity of
a left pixel is exactly ``f_px b / Z`` (eq. 8 with ``doffs = 0``). Every surface is intersected
analytically (planes, axis-aligned boxes by the slab method, a cylinder for the backdrop) and
a z-buffer keeps the nearest; textures are sampled bilinearly from a mip pyramid whose level
follows the pixel's footprint on the surface (no aliasing of distant clutter).

Photometry
----------
Radiance in ``[0, 1]`` (the textures' 8-bit values, times a per-surface shading factor), then a
sensor: auto-exposure ``t = clip(t_ref / level, t_min, t_max)``, electrons
``Poisson(L level (t / t_ref) full_well) + N(0, read_noise)``, a gain that brings the mean back
(``min(max_gain, t_ref / (level t))``), 8-bit quantisation. Dim light (``level < 1``) so costs
twice: longer exposures (more motion blur) and fewer electrons, amplified (more noise).

Motion blur
-----------
Integrated over the exposure: the robot moves along its constant-curvature arc
``(v, omega)`` during ``[t - T/2, t + T/2]``, and the frame is the mean radiance of sub-frames
rendered at poses along it, as many as needed for sub-frames to be at most
``max_subframe_shift_px`` apart in the image. Camera shake (a measured kernel, e.g. Levin et
al. 2009) is a rotation of the whole rig during the exposure, the same image-space kernel for
both cameras, convolved with the integrated radiance before the sensor noise.

Ground truth
------------
With every frame: the left camera's depth and disparity maps and both cameras' label maps at
mid-exposure, and per visible object its boxes in both images (visible pixels), visible
fraction (visible over unoccluded in-frame pixels), depth and range of its centre and the view
drawn.

Notes
-----
A sprite is flat: the object's own relief is not in the disparity. It stands at the object's
front surface (by default half its silhouette width in front of the axis, a round object),
while the truth's depth is the axis': a distance measured on the features is short by about
that much, the error of the paper's "all features at the centroid" approximation. Sprites
are oriented once per exposure (towards the rig at mid-exposure) so that the two cameras and
all sub-frames see one rigid surface.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from wsrn._limits import MAX_RENDER_SIDE
from wsrn.config import atomic_write
from wsrn.vision._features import VisionError
from wsrn.vision._stereo import StereoCalibration, save_calibration_toml, write_pfm
from wsrn.vision._synthetic import BACKGROUND_LEVEL, object_mask

from ._materials import resolve_textures, surface_texture

__all__ = [
    "NO_OBJECT",
    "StereoRig",
    "Lighting",
    "Motion",
    "ObjectAppearance",
    "PlacedObject",
    "Scene",
    "ObjectTruth",
    "StereoFrame",
    "render_stereo",
    "save_frame",
    "load_coil_appearance",
    "load_blur_kernel",
    "TEXELS_PER_M",
]

#: Texture resolution of walls, floor and boxes (texels per metre).
TEXELS_PER_M = 200.0
#: Label of pixels that show no object (walls, floor, boxes, sky).
NO_OBJECT = -1
_MIP_LEVELS = 6
_MAX_TEXELS = 4096  # largest texture side; longer surfaces tile
_REMAP_COLS = 1024
_SKY = np.array([0.80, 0.72, 0.62], np.float32)  # BGR, a pale sky


# --------------------------------------------------------------------------- configuration


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise VisionError(f"{name}: must be a finite number > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class StereoRig:
    """A horizontal, rectified stereo pair on the robot.

    Attributes
    ----------
    width, height : int
        Image size (pixels); default 1032 x 778, the paper's frames.
    f_px : float
        Focal length (pixels), both cameras.
    baseline_m : float
        Distance between the optical centres (metres).
    height_m : float
        Height of the optical axes above the floor (metres).
    forward_m : float
        Mounting offset of the rig's centre ahead of the robot's axle (metres).
    """

    width: int = 1032
    height: int = 778
    f_px: float = 1000.0
    baseline_m: float = 0.12
    height_m: float = 0.6
    forward_m: float = 0.1

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 8 <= v <= MAX_RENDER_SIDE:
                raise VisionError(f"{name}: must be an integer in 8..{MAX_RENDER_SIDE}, got {v!r}")
        for name in ("f_px", "baseline_m", "height_m"):
            _positive(name, getattr(self, name))
        if not math.isfinite(float(self.forward_m)):
            raise VisionError(f"forward_m: must be finite, got {self.forward_m!r}")

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0

    def calibration(self) -> StereoCalibration:
        """The pair's :class:`StereoCalibration` (already rectified: identity maps, ``doffs = 0``)."""
        k = np.array([[self.f_px, 0.0, self.cx], [0.0, self.f_px, self.cy], [0.0, 0.0, 1.0]])
        return StereoCalibration(k, k.copy(), self.baseline_m, self.width, self.height, 0.0)

    def camera_centres(self, pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """World positions ``(3,)`` of the left and right optical centres for a robot pose."""
        x, y, th = (float(p) for p in pose)
        fwd = np.array([math.cos(th), math.sin(th), 0.0])
        right = np.array([math.sin(th), -math.cos(th), 0.0])
        mid = np.array([x, y, self.height_m]) + self.forward_m * fwd
        return mid - 0.5 * self.baseline_m * right, mid + 0.5 * self.baseline_m * right


@dataclass(frozen=True)
class Lighting:
    """Scene light and the camera's sensor (see the module's Photometry section).

    Attributes
    ----------
    level : float
        Scene illumination relative to a normally lit room (1.0); 0.05 is a dim room.
    full_well_e : float
        Electrons of a white pixel at ``level = 1`` and the reference exposure.
    read_noise_e : float
        Read-noise standard deviation (electrons).
    t_ref_s, t_min_s, t_max_s : float
        Reference exposure (at ``level = 1``) and the auto-exposure's limits (seconds).
    max_gain : float
        Largest gain the camera applies to compensate for a short-of-light exposure.
    noise : bool
        Whether to add shot and read noise (off: the ideal, noise-free image).
    """

    level: float = 1.0
    full_well_e: float = 10000.0
    read_noise_e: float = 10.0
    t_ref_s: float = 0.01
    t_min_s: float = 0.001
    t_max_s: float = 0.066
    max_gain: float = 16.0
    noise: bool = True

    def __post_init__(self) -> None:
        for name in ("level", "full_well_e", "t_ref_s", "t_min_s", "t_max_s", "max_gain"):
            _positive(name, getattr(self, name))
        if not (math.isfinite(float(self.read_noise_e)) and self.read_noise_e >= 0):
            raise VisionError(f"read_noise_e: must be >= 0, got {self.read_noise_e!r}")
        if self.t_min_s > self.t_max_s:
            raise VisionError(f"t_min_s ({self.t_min_s}) must not exceed t_max_s ({self.t_max_s})")

    def exposure_s(self) -> float:
        """Auto-exposure time for this light level."""
        return float(np.clip(self.t_ref_s / self.level, self.t_min_s, self.t_max_s))


@dataclass(frozen=True)
class Motion:
    """The robot's motion during the exposure, and camera shake.

    Attributes
    ----------
    v_m_s : float
        Forward speed (m/s).
    omega_rad_s : float
        Turn rate (rad/s, counter-clockwise positive).
    shake_kernel : numpy.ndarray, optional
        A camera-shake point spread function (non-negative, summing to 1), e.g.
        :func:`load_blur_kernel`; applied to both cameras.
    max_subframe_shift_px : float
        Image motion allowed between consecutive sub-frames.
    max_subframes : int
        Cap on the number of sub-frames.
    """

    v_m_s: float = 0.0
    omega_rad_s: float = 0.0
    shake_kernel: np.ndarray | None = None
    max_subframe_shift_px: float = 1.0
    max_subframes: int = 48

    def __post_init__(self) -> None:
        for name in ("v_m_s", "omega_rad_s"):
            if not math.isfinite(float(getattr(self, name))):
                raise VisionError(f"{name}: must be finite, got {getattr(self, name)!r}")
        _positive("max_subframe_shift_px", self.max_subframe_shift_px)
        if int(self.max_subframes) < 1:
            raise VisionError(f"max_subframes: must be >= 1, got {self.max_subframes!r}")
        if self.shake_kernel is not None:
            k = np.asarray(self.shake_kernel, dtype=np.float64)
            if k.ndim != 2 or k.size == 0 or not np.all(np.isfinite(k)) or (k < 0).any() or k.sum() <= 0:
                raise VisionError(
                    "shake_kernel: must be a non-empty 2-D array of finite values >= 0 with a positive sum")
            object.__setattr__(self, "shake_kernel", _centred_kernel(k / k.sum()))


def _centred_kernel(k: np.ndarray) -> np.ndarray:
    """A PSF padded so that its centroid is its centre pixel (to within half a pixel).

    A measured kernel (Levin et al.'s are up to 3 px off) would otherwise shift the image
    against its ground truth; shake is taken as blur about the mid-exposure position.
    """
    ys, xs = np.mgrid[: k.shape[0], : k.shape[1]]
    cy, cx = float((ys * k).sum()), float((xs * k).sum())
    dy = int(round(2 * cy - (k.shape[0] - 1)))
    dx = int(round(2 * cx - (k.shape[1] - 1)))
    k = np.pad(k, ((max(0, -dy), max(0, dy)), (max(0, -dx), max(0, dx))))
    return k.astype(np.float32)


# --------------------------------------------------------------------------- appearance


@dataclass(frozen=True)
class ObjectAppearance:
    """An object's turntable photographs and its physical size.

    Attributes
    ----------
    name : str
    views : numpy.ndarray
        ``(V, h, w, 3)`` uint8 BGR photographs on a dark background.
    angles_deg : numpy.ndarray
        ``(V,)`` turntable angle of each view (degrees): view ``a`` is what a camera sees when
        it looks at the object from direction ``yaw + a`` (the object's yaw, see
        :class:`PlacedObject`).
    height_m : float
        The object's physical height; fixes the photographs' scale (metres per pixel).
    background_level : int
        Pixels darker than this in every channel are the photographs' background.
    """

    name: str
    views: np.ndarray
    angles_deg: np.ndarray
    height_m: float = 0.2
    background_level: int = BACKGROUND_LEVEL
    masks: np.ndarray = field(init=False, repr=False)
    widths_m: np.ndarray = field(init=False, repr=False)
    m_per_px: float = field(init=False)
    base_row: float = field(init=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.views)
        if v.ndim != 4 or v.shape[3] != 3 or v.dtype != np.uint8 or v.shape[0] == 0:
            raise VisionError(f"views of {self.name!r}: must be (V, h, w, 3) uint8, got {v.shape} {v.dtype}")
        a = np.asarray(self.angles_deg, dtype=np.float64).ravel()
        if a.shape[0] != v.shape[0] or not np.all(np.isfinite(a)):
            raise VisionError(
                f"angles_deg of {self.name!r}: need one finite angle per view ({v.shape[0]}), got {a.shape[0]}")
        _positive(f"height_m of {self.name!r}", self.height_m)
        # the silhouette (closing + flood fill from the border), not a threshold: an object's own
        # dark parts (print, a shadowed side) stay opaque
        masks = np.stack([object_mask(im, self.background_level - 1) for im in v]).astype(bool)
        rows = np.flatnonzero(masks.any(axis=(0, 2)))
        if rows.size == 0:
            raise VisionError(
                f"views of {self.name!r}: no pixel brighter than the background level {self.background_level}")
        extent = float(np.median([np.ptp(np.flatnonzero(m.any(axis=1))) + 1 for m in masks if m.any()]))
        object.__setattr__(self, "views", v)
        object.__setattr__(self, "angles_deg", np.mod(a, 360.0))
        object.__setattr__(self, "masks", masks)
        object.__setattr__(self, "m_per_px", float(self.height_m) / extent)
        cols = [np.flatnonzero(m.any(axis=0)) for m in masks]
        object.__setattr__(self, "widths_m", np.array([(np.ptp(c) + 1 if c.size else 0) * self.m_per_px for c in cols]))
        object.__setattr__(self, "base_row", float(rows.max()) + 1.0)  # the bottom edge of the last row

    def view_for(self, angle_deg: float) -> int:
        """Index of the view closest to a viewing angle (degrees)."""
        diff = np.abs(np.angle(np.exp(1j * np.radians(self.angles_deg - angle_deg))))
        return int(np.argmin(diff))


def load_coil_appearance(directory: str | Path, obj_id: int, height_m: float = 0.2, name: str | None = None
                         ) -> ObjectAppearance:
    """An :class:`ObjectAppearance` from a COIL-100 folder (``obj<N>__<A>.png``, every 5 degrees).

    Raises
    ------
    VisionError
        A missing folder, no views of the object, or an unreadable image (named).
    """
    d = Path(directory)
    if not d.is_dir():
        raise VisionError(f"{d}: no such directory")
    files = []
    for f in d.glob(f"obj{int(obj_id)}__*.png"):
        try:
            files.append((float(f.stem.split("__")[1]), f))
        except ValueError:
            raise VisionError(f"{f}: expected obj<N>__<angle>.png with a numeric angle") from None
    files = [f for _, f in sorted(files)]
    if not files:
        raise VisionError(f"{d}: no views obj{int(obj_id)}__<angle>.png")
    views, angles = [], []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None:
            raise VisionError(f"{f}: not a readable image")
        views.append(img)
        angles.append(float(f.stem.split("__")[1]))  # checked above
    if len({im.shape for im in views}) != 1:
        raise VisionError(f"{d}: the views of object {obj_id} differ in size")
    return ObjectAppearance(name or f"obj{int(obj_id)}", np.stack(views), np.array(angles), height_m)


def load_blur_kernel(path: str | Path) -> np.ndarray:
    """A blur kernel from a CSV file (one image row per line), normalised to sum 1."""
    p = Path(path)
    try:
        k = np.loadtxt(p, delimiter=",", dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise VisionError(f"{p}: not a readable kernel CSV ({exc})") from None
    if k.size == 0 or not np.all(np.isfinite(k)) or (k < 0).any() or k.sum() <= 0:
        raise VisionError(f"{p}: a kernel needs finite values >= 0 with a positive sum")
    return k / k.sum()


# --------------------------------------------------------------------------- scene


@dataclass(frozen=True)
class PlacedObject:
    """An object in the scene.

    Attributes
    ----------
    appearance : ObjectAppearance
    position : tuple of float
        ``(x, y, z_base)``: the turntable axis on the floor plan and the height of the object's
        base (metres).
    yaw_rad : float
        Direction (world frame) from which the camera sees view 0.
    label : int
        Index used in the label maps and the ground truth.
    front_offset_m : float, optional
        How far in front of the axis (towards the viewer) the visible surface is, where the
        photograph is drawn. Default: half the silhouette width of the view drawn (a round
        object's front); ``0`` draws it on the axis. The ground truth depth is the axis', so a
        stereo distance measured on the surface shows the paper's centroid approximation.
    """

    appearance: ObjectAppearance
    position: tuple[float, float, float]
    yaw_rad: float = 0.0
    label: int = 0
    front_offset_m: float | None = None

    def front_offset(self, view: int) -> float:
        """Offset of the drawn surface for a view (metres)."""
        if self.front_offset_m is not None:
            return float(self.front_offset_m)
        return 0.5 * float(self.appearance.widths_m[view])


@dataclass
class _Texture:
    levels: list[np.ndarray]  # mip pyramid, float32 BGR in [0, 1]
    shade: float


class Scene:
    """Room (or open field), boxes and objects, with seeded textures in world coordinates.

    Parameters
    ----------
    objects : sequence of PlacedObject
    room : tuple, optional
        ``((x0, y0, 0), (x1, y1, h))`` of a closed room; ``None`` for an open field (floor,
        a backdrop cylinder of radius ``backdrop_radius_m`` around ``backdrop_centre`` and sky).
    boxes : sequence of tuple, optional
        Axis-aligned boxes ``((x0, y0, z0), (x1, y1, z1))`` (furniture, shelving, pedestals).
    seed : int
        Seed of every texture.
    textures : {"synthetic", "photo", "auto"}
        The surfaces' texture set (:mod:`wsrn.camera._materials`): seeded synthetic clutter,
        or real photographs made into the surfaces' materials (read from ``texture_dir``);
        ``"auto"``: ``"photo"`` when the photographs are there, else ``"synthetic"`` with a
        notice. :attr:`textures` is the set used. Geometry and ground truth do not depend on it.
    texture_dir : str or pathlib.Path, optional
        The data folder holding the photographs (default ``$WSRN_DATA`` or ``../shared/data``).
    materials : dict, optional
        Surface key (``"floor"``, ``"ceiling"``, ``"walls"``, ``"box<i>"``, ``"ground"``) ->
        material name (:data:`wsrn.world.MATERIALS`) for the photo textures; default concrete
        walls and floor, ceiling board, wooden boxes.
    """

    def __init__(
        self,
        objects: Sequence[PlacedObject] = (),
        room: tuple[Sequence[float], Sequence[float]] | None = ((0.0, 0.0, 0.0), (10.0, 4.0, 3.0)),
        boxes: Sequence[tuple[Sequence[float], Sequence[float]]] = (),
        seed: int = 0,
        backdrop_radius_m: float = 40.0,
        backdrop_centre: Sequence[float] = (0.0, 0.0),
        backdrop_height_m: float = 6.0,
        textures: str = "synthetic",
        texture_dir: str | Path | None = None,
        materials: dict[str, str] | None = None,
    ) -> None:
        self.textures, self.texture_dir = resolve_textures(textures, texture_dir)
        self.materials = {"floor": "concrete", "ceiling": "ceiling_board", "walls": "concrete", "ground": "concrete",
                          **(materials or {})}
        self.objects = list(objects)
        labels = [o.label for o in self.objects]
        if len(set(labels)) != len(labels):
            raise VisionError(f"object labels must be distinct, got {labels}")
        for i, o in enumerate(self.objects):
            if isinstance(o.label, bool) or not isinstance(o.label, (int, np.integer)) or not 0 <= o.label < 65535:
                raise VisionError(f"objects[{i}] ({o.appearance.name!r}): label must be an integer in [0, 65535), "
                                  f"got {o.label!r}")
        self.room = None if room is None else (np.asarray(room[0], float), np.asarray(room[1], float))
        if self.room is not None and not np.all(self.room[1] > self.room[0]):
            raise VisionError(f"room: hi corner {self.room[1].tolist()} must exceed lo {self.room[0].tolist()}")
        self.boxes = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in boxes]
        for i, (lo, hi) in enumerate(self.boxes):
            if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
                raise VisionError(
                    f"boxes[{i}]: need (lo, hi) 3-D corners with hi > lo, got {lo.tolist()}, {hi.tolist()}")
        self.seed = int(seed)
        self.backdrop_radius_m = _positive("backdrop_radius_m", backdrop_radius_m)
        self.backdrop_centre = np.asarray(backdrop_centre, float)
        self.backdrop_height_m = _positive("backdrop_height_m", backdrop_height_m)
        self._textures: dict[str, _Texture] = {}
        self._views: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray, float]] = {}

    def with_objects(self, objects: Sequence[PlacedObject],
                     boxes: Sequence[tuple[Sequence[float], Sequence[float]]] | None = None) -> Scene:
        """The same room and textures with other objects (and, optionally, other boxes).

        Cheap: the textures are shared, not regenerated (a box's texture is keyed by its index
        and tiles over any size).
        """
        new = Scene(objects, self.room and (tuple(self.room[0]), tuple(self.room[1])),
                    self.boxes if boxes is None else boxes, self.seed, self.backdrop_radius_m,
                    tuple(self.backdrop_centre), self.backdrop_height_m, textures=self.textures,
                    texture_dir=self.texture_dir, materials=self.materials)
        new._textures = self._textures
        return new

    @classmethod
    def from_scenario(cls, scenario: Any, appearances: Sequence[ObjectAppearance], seed: int = 0,
                      pedestals: bool = True, textures: str = "synthetic",
                      texture_dir: str | Path | None = None) -> Scene:
        """The scene of a :class:`wsrn.world.Scenario`: its room, obstacles and objects.

        ``appearances[i]`` dresses ``scenario.objects[i]`` (cycled when there are fewer). The
        object stands with its base at ``z - height/2`` of its position; with ``pedestals`` a
        box (a stand) fills the space between the floor and an object that is off the floor.
        Each object's yaw is seeded. The photo textures dress each surface as the scenario's
        material (walls, floor, ceiling, each obstacle's; the stands are metal).
        """
        if not appearances:
            raise VisionError("from_scenario needs at least one ObjectAppearance")
        env = scenario.environment
        room = None
        if env.kind == "room":
            room = ((0.0, 0.0, 0.0), tuple(float(s) for s in env.size_m))
        boxes = [(tuple(o.lo), tuple(o.hi)) for o in scenario.obstacles]
        materials = {"floor": env.floor, "ceiling": env.ceiling, "walls": env.walls, "ground": env.floor,
                     **{f"box{i}": o.material for i, o in enumerate(scenario.obstacles)}}
        rng = np.random.default_rng([int(seed), 0x5EED])
        objs = []
        for i, so in enumerate(scenario.objects):
            app = appearances[i % len(appearances)]
            x, y, z = (float(c) for c in so.position)
            base = max(0.0, z - 0.5 * app.height_m)
            objs.append(PlacedObject(app, (x, y, base), float(rng.uniform(-math.pi, math.pi)), label=i))
            if pedestals and base > 0.02:
                half = 0.4 * app.m_per_px * app.views.shape[2] / 2
                materials[f"box{len(boxes)}"] = "metal"
                boxes.append(((x - half, y - half, 0.0), (x + half, y + half, base)))
        size = env.size_m
        return cls(objs, room, boxes, seed, backdrop_centre=(size[0] / 2, size[1] / 2), textures=textures,
                   texture_dir=texture_dir, materials=materials)

    # ------------------------------------------------------------------ textures

    def _texture(self, key: str, size_m: tuple[float, float], shade: float) -> _Texture:
        tex = self._textures.get(key)
        if tex is None:
            w = int(np.clip(round(size_m[0] * TEXELS_PER_M), 16, _MAX_TEXELS))
            h = int(np.clip(round(size_m[1] * TEXELS_PER_M), 16, _MAX_TEXELS))
            rng = np.random.default_rng([self.seed, *key.encode()])
            kind = ("wall" if key.startswith("wall") else key if key in ("floor", "backdrop") else "surface")
            material = self.materials.get("walls" if kind == "wall" else key, "wood" if key.startswith("box")
                                          else "concrete")
            img = surface_texture(self.textures, self.texture_dir, (h, w), rng, material, kind, TEXELS_PER_M)
            levels = [img]
            for _ in range(_MIP_LEVELS - 1):
                if min(levels[-1].shape[:2]) < 4:
                    break
                levels.append(cv2.pyrDown(levels[-1]))
            tex = _Texture(levels, shade)
            self._textures[key] = tex
        return tex

    def _object_view(self, obj: PlacedObject, view: int, factor: float) -> tuple[np.ndarray, np.ndarray, float]:
        """The view (float BGR) and its mask, pre-shrunk by ``factor <= 1`` (rounded to 1/8 steps)."""
        q = 8 if factor >= 1 else max(1, int(round(factor * 8)))
        key = (obj.label, view, q)
        hit = self._views.get(key)
        if hit is None:
            img = obj.appearance.views[view].astype(np.float32) / 255.0
            mask = obj.appearance.masks[view].astype(np.float32)
            s = q / 8.0
            if s < 1:
                size = (max(2, round(img.shape[1] * s)), max(2, round(img.shape[0] * s)))
                img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
                mask = cv2.resize(mask, size, interpolation=cv2.INTER_AREA)
                s = size[0] / obj.appearance.views.shape[2]
            hit = (img, mask, s)
            self._views[key] = hit
        return hit


# --------------------------------------------------------------------------- sampling


def _remap(img: np.ndarray, u: np.ndarray, v: np.ndarray, border: int) -> np.ndarray:
    """Bilinear samples of ``img`` at (u, v) (1-D arrays of any length), via cv2.remap."""
    n = u.size
    if n == 0:
        return np.zeros((0, *img.shape[2:]), np.float32)
    rows = -(-n // _REMAP_COLS)
    pad = rows * _REMAP_COLS - n
    mu = np.pad(u.astype(np.float32), (0, pad)).reshape(rows, _REMAP_COLS)
    mv = np.pad(v.astype(np.float32), (0, pad)).reshape(rows, _REMAP_COLS)
    out = np.empty((rows, _REMAP_COLS, *img.shape[2:]), np.float32)
    for r0 in range(0, rows, 16000):  # remap maps must stay below SHRT_MAX rows
        r1 = min(rows, r0 + 16000)
        out[r0:r1] = cv2.remap(img, mu[r0:r1], mv[r0:r1], cv2.INTER_LINEAR, borderMode=border).reshape(
            r1 - r0, _REMAP_COLS, *img.shape[2:])
    return out.reshape(rows * _REMAP_COLS, *img.shape[2:])[:n]


def _sample_texture(tex: _Texture, s_m: np.ndarray, t_m: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
    """Colour at surface coordinates (metres), mip level from the pixel footprint (metres)."""
    level = np.clip(np.floor(np.log2(np.maximum(footprint_m * TEXELS_PER_M, 1.0))), 0, len(tex.levels) - 1).astype(int)
    out = np.empty((s_m.size, 3), np.float32)
    for lv in np.unique(level):
        sel = level == lv
        scale = TEXELS_PER_M / (2.0**lv)
        out[sel] = _remap(tex.levels[lv], s_m[sel] * scale - 0.5, t_m[sel] * scale - 0.5, cv2.BORDER_WRAP)
    return out * tex.shade


# --------------------------------------------------------------------------- ray casting


@dataclass
class _Buffers:
    depth: np.ndarray  # (N,) ray parameter = optical-axis depth; inf where nothing was hit
    colour: np.ndarray  # (N, 3) float32 radiance
    label: np.ndarray  # (N,) int object label or NO_OBJECT
    full: dict[int, int]  # object label -> in-frame pixels of its unoccluded sprite


def _closer(buf: _Buffers, t: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return valid & (t > 1e-6) & (t < buf.depth)


def _footprint(t: np.ndarray, cos_inc: np.ndarray, f_px: float) -> np.ndarray:
    return t / f_px / np.maximum(np.abs(cos_inc), 0.05)


def _cast_plane(buf, origin, dirs, dnorm, f_px, axis, value, tex, coords) -> None:
    """Intersect rays with the plane ``x[axis] = value``; ``coords(hit)`` -> surface (s, t) metres."""
    d = dirs[:, axis]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (value - origin[axis]) / d
    ok = _closer(buf, t, np.isfinite(t))
    if not ok.any():
        return
    idx = np.flatnonzero(ok)
    hit = origin + t[idx, None] * dirs[idx]
    s, tt, inside = coords(hit)
    idx, hit, s, tt = idx[inside], hit[inside], s[inside], tt[inside]
    fp = _footprint(t[idx], d[idx] / dnorm[idx], f_px)
    buf.colour[idx] = _sample_texture(tex, s, tt, fp)
    buf.depth[idx] = t[idx]
    buf.label[idx] = NO_OBJECT


def _cast_room(scene: Scene, buf, origin, dirs, dnorm, f_px) -> None:
    """The room's inside: every ray leaves the box through one face (slab method, one pass)."""
    lo, hi = scene.room
    ext = hi - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        t_face = np.where(dirs > 0, (hi - origin) / dirs, np.where(dirs < 0, (lo - origin) / dirs, np.inf))
    axis = np.argmin(t_face, axis=1)
    t = t_face[np.arange(dirs.shape[0]), axis]
    positive = dirs[np.arange(dirs.shape[0]), axis] > 0
    # (face axis, hi side?) -> texture key, size (s, t) in metres, coordinates, shade
    faces = (
        (2, False, "floor", (ext[0], ext[1]), lambda p: (p[:, 0] - lo[0], p[:, 1] - lo[1]), 0.85),
        (2, True, "ceiling", (ext[0], ext[1]), lambda p: (p[:, 0] - lo[0], p[:, 1] - lo[1]), 1.05),
        (0, False, "wall00", (ext[1], ext[2]), lambda p: (p[:, 1] - lo[1], hi[2] - p[:, 2]), 0.95),
        (0, True, "wall01", (ext[1], ext[2]), lambda p: (p[:, 1] - lo[1], hi[2] - p[:, 2]), 0.9),
        (1, False, "wall10", (ext[0], ext[2]), lambda p: (p[:, 0] - lo[0], hi[2] - p[:, 2]), 1.0),
        (1, True, "wall11", (ext[0], ext[2]), lambda p: (p[:, 0] - lo[0], hi[2] - p[:, 2]), 0.92),
    )
    closer = np.isfinite(t) & (t > 1e-6) & (t < buf.depth)
    for ax, high, key, size, coords, shade in faces:
        idx = np.flatnonzero(closer & (axis == ax) & (positive == high))
        if idx.size == 0:
            continue
        hit = origin + t[idx, None] * dirs[idx]
        s_m, t_m = coords(hit)
        fp = _footprint(t[idx], dirs[idx, ax] / dnorm[idx], f_px)
        buf.colour[idx] = _sample_texture(scene._texture(key, size, shade), s_m, t_m, fp)
        buf.depth[idx] = t[idx]
        buf.label[idx] = NO_OBJECT


def _cast_open(scene: Scene, buf, origin, dirs, dnorm, f_px) -> None:
    r = scene.backdrop_radius_m
    big = 2 * r
    _cast_plane(buf, origin, dirs, dnorm, f_px, 2, 0.0, scene._texture("ground", (20.0, 20.0), 0.8),
                lambda p: (p[:, 0], p[:, 1], np.hypot(p[:, 0] - scene.backdrop_centre[0],
                                                      p[:, 1] - scene.backdrop_centre[1]) < big))
    # backdrop cylinder: |o + t d - c|^2 = r^2 in the floor plane, the far root
    oc = origin[:2] - scene.backdrop_centre
    a = dirs[:, 0] ** 2 + dirs[:, 1] ** 2
    b = 2 * (dirs[:, 0] * oc[0] + dirs[:, 1] * oc[1])
    c = oc @ oc - r * r
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b + np.sqrt(disc)) / (2 * a)
    z = origin[2] + t * dirs[:, 2]
    ok = _closer(buf, t, (disc > 0) & (z >= 0) & (z <= scene.backdrop_height_m))
    if ok.any():
        idx = np.flatnonzero(ok)
        hit = origin[:2] + t[idx, None] * dirs[idx, :2] - scene.backdrop_centre
        ang = np.arctan2(hit[:, 1], hit[:, 0])
        tiles = max(8, math.ceil(2 * math.pi * r * TEXELS_PER_M / _MAX_TEXELS))
        tex = scene._texture("backdrop", (2 * math.pi * r / tiles, scene.backdrop_height_m), 0.9)
        s = np.mod(ang, 2 * math.pi / tiles) * r  # the backdrop's texture repeats `tiles` times around
        normal_cos = (hit[:, 0] * dirs[idx, 0] + hit[:, 1] * dirs[idx, 1]) / (r * dnorm[idx])
        fp = _footprint(t[idx], normal_cos, f_px)
        buf.colour[idx] = _sample_texture(tex, s, scene.backdrop_height_m - z[idx], fp)
        buf.depth[idx] = t[idx]
        buf.label[idx] = NO_OBJECT


def _screen_rect(rig: StereoRig, origin: np.ndarray, heading: float, corners: np.ndarray) -> np.ndarray | None:
    """Indices of the rays inside the screen rectangle of some 3-D corners (all rays if one is
    behind the camera); ``None`` when the rectangle is off screen."""
    fwd = np.array([math.cos(heading), math.sin(heading), 0.0])
    right = np.array([math.sin(heading), -math.cos(heading), 0.0])
    rel = corners - origin
    z = rel @ fwd
    if (z <= 0.05).any():
        return np.arange(rig.width * rig.height) if (z > 0).any() else None
    u = rig.cx + rig.f_px * (rel @ right) / z
    v = rig.cy - rig.f_px * rel[:, 2] / z
    u0, u1 = max(0, int(math.floor(u.min())) - 1), min(rig.width - 1, int(math.ceil(u.max())) + 1)
    v0, v1 = max(0, int(math.floor(v.min())) - 1), min(rig.height - 1, int(math.ceil(v.max())) + 1)
    if u0 > u1 or v0 > v1:
        return None
    return (np.arange(v0, v1 + 1)[:, None] * rig.width + np.arange(u0, u1 + 1)[None, :]).ravel()


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _cast_box(scene: Scene, i: int, buf, origin, dirs_all, dnorm_all, f_px, sel: np.ndarray) -> None:
    lo, hi = scene.boxes[i]
    dirs, dnorm = dirs_all[sel], dnorm_all[sel]
    depth_all = buf.depth
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        t0 = (lo - origin) * inv
        t1 = (hi - origin) * inv
    tmin = np.minimum(t0, t1)
    tmax = np.maximum(t0, t1)
    # rays parallel to a slab: inside it no constraint, outside it a miss
    par = dirs == 0
    outside = par & ((origin < lo) | (origin > hi))
    tmin[par & ~outside], tmax[par & ~outside] = -np.inf, np.inf
    enter_axis = np.argmax(tmin, axis=1)
    t_enter = tmin.max(axis=1)
    t_exit = tmax.min(axis=1)
    ok = (t_enter <= t_exit) & ~outside.any(axis=1) & (t_enter > 1e-6) & (t_enter < depth_all[sel])
    if not ok.any():
        return
    idx = np.flatnonzero(ok)
    hit = origin + t_enter[idx, None] * dirs[idx]
    axis = enter_axis[idx]
    ext = hi - lo
    tex = scene._texture(f"box{i}", (float(ext[0] + ext[1]), float(max(ext[2], ext[0], ext[1]))), 0.93)
    # faces unrolled onto one texture: x-faces use (y, z), y-faces (x + ext_y, z), top/bottom (x, y)
    s = np.where(axis == 0, hit[:, 1] - lo[1], np.where(axis == 1, hit[:, 0] - lo[0] + ext[1], hit[:, 0] - lo[0]))
    tt = np.where(axis == 2, hit[:, 1] - lo[1], hi[2] - hit[:, 2])
    cos_inc = dirs[idx, axis] / dnorm[idx]
    colour = _sample_texture(tex, s, tt, _footprint(t_enter[idx], cos_inc, f_px))
    t_hit = t_enter[idx]
    idx = sel[idx]
    buf.colour[idx] = colour
    buf.depth[idx] = t_hit
    buf.label[idx] = NO_OBJECT


def _sprite_frame(obj: PlacedObject, towards_xy: np.ndarray) -> tuple[np.ndarray, int]:
    """Sprite normal (unit, horizontal, towards the rig) and the index of the view it shows."""
    p = np.asarray(obj.position[:2], float)
    n = towards_xy - p
    norm = float(np.hypot(*n))
    n = np.array([1.0, 0.0]) if norm < 1e-9 else n / norm
    view = obj.appearance.view_for(math.degrees(math.atan2(n[1], n[0]) - obj.yaw_rad))
    return n, view


def _sprite_origin(obj: PlacedObject, n2: np.ndarray, view: int) -> np.ndarray:
    """Where the sprite's axis meets its base: the object's axis moved to its front surface."""
    return np.asarray(obj.position, float) + obj.front_offset(view) * np.array([n2[0], n2[1], 0.0])


def _sprite_corners(obj: PlacedObject, n2: np.ndarray, view: int) -> np.ndarray:
    app = obj.appearance
    half = 0.5 * app.views.shape[2] * app.m_per_px
    top = app.base_row * app.m_per_px
    right = np.array([-n2[1], n2[0], 0.0])
    P = _sprite_origin(obj, n2, view)
    return np.array([P + a * half * right + np.array([0, 0, h]) for a in (-1, 1) for h in (-0.05, top + 0.05)])


def _cast_sprite(scene: Scene, obj: PlacedObject, frame: tuple, buf, origin, dirs_all, f_px, count_full: bool,
                 sel: np.ndarray) -> None:
    n2, view = frame
    dirs = dirs_all[sel]
    app = obj.appearance
    P = _sprite_origin(obj, n2, view)
    n = np.array([n2[0], n2[1], 0.0])
    # the viewer faces f = -n; a camera facing f has its right at (f_y, -f_x) = (-n_y, n_x)
    right = np.array([-n2[1], n2[0], 0.0])
    denom = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((P - origin) @ n) / denom
    cand = np.isfinite(t) & (t > 1e-6) & (denom < 0)
    if not cand.any():
        return
    idx = np.flatnonzero(cand)
    hit = origin + t[idx, None] * dirs[idx]
    # pixel footprint on the sprite ~ t / f_px: shrink the photo to match (no aliasing)
    depth_c = float(np.median(t[idx]))
    factor = min(1.0, app.m_per_px * f_px / max(depth_c, 1e-6))
    img, mask, s = scene._object_view(obj, view, factor)
    h0, w0 = app.views.shape[1:3]
    u = ((hit - P) @ right / app.m_per_px + w0 / 2.0) * s - 0.5
    v = (app.base_row - (hit[:, 2] - P[2]) / app.m_per_px) * s - 0.5
    inside = (u > -0.5) & (v > -0.5) & (u < w0 * s - 0.5) & (v < h0 * s - 0.5)
    idx, u, v = idx[inside], u[inside], v[inside]
    alpha = _remap(mask, u, v, cv2.BORDER_CONSTANT)
    on = alpha >= 0.5
    idx, u, v = idx[on], u[on], v[on]
    if count_full:
        buf.full[obj.label] = int(idx.size)
    near = t[idx] < buf.depth[sel[idx]]
    idx, u, v = idx[near], u[near], v[near]
    g = sel[idx]
    buf.colour[g] = _remap(img, u, v, cv2.BORDER_REPLICATE)
    buf.depth[g] = t[idx]
    buf.label[g] = obj.label


def _rays(rig: StereoRig, heading: float) -> np.ndarray:
    """Unnormalised ray directions (N, 3) with unit forward component (so t = depth)."""
    u = (np.arange(rig.width) - rig.cx) / rig.f_px
    v = (np.arange(rig.height) - rig.cy) / rig.f_px
    uu, vv = np.meshgrid(u, v)
    fwd = np.array([math.cos(heading), math.sin(heading), 0.0])
    right = np.array([math.sin(heading), -math.cos(heading), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    return (fwd[None] + uu.reshape(-1, 1) * right[None] - vv.reshape(-1, 1) * up[None]).astype(np.float64)


def _render_view(scene: Scene, rig: StereoRig, origin: np.ndarray, heading: float, frames: dict,
                 truth: bool, rays: tuple[np.ndarray, np.ndarray]) -> _Buffers:
    dirs, dnorm = rays
    n = dirs.shape[0]
    buf = _Buffers(np.full(n, np.inf), np.tile(_SKY, (n, 1)), np.full(n, NO_OBJECT, np.int32), {})
    if scene.room is not None:
        _cast_room(scene, buf, origin, dirs, dnorm, rig.f_px)
    else:
        _cast_open(scene, buf, origin, dirs, dnorm, rig.f_px)
    for i, (lo, hi) in enumerate(scene.boxes):
        sel = _screen_rect(rig, origin, heading, _box_corners(lo, hi))
        if sel is not None:
            _cast_box(scene, i, buf, origin, dirs, dnorm, rig.f_px, sel)
    for obj in scene.objects:
        n2, view = frames[obj.label]
        sel = _screen_rect(rig, origin, heading, _sprite_corners(obj, n2, view))
        if sel is not None:
            _cast_sprite(scene, obj, frames[obj.label], buf, origin, dirs, rig.f_px, truth, sel)
    return buf


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class ObjectTruth:
    """Ground truth of one object in a stereo frame (mid-exposure).

    Attributes
    ----------
    label : int
    name : str
    bbox_left, bbox_right : tuple of int or None
        ``(x0, y0, x1, y1)`` (exclusive ends) of the object's visible pixels; ``None`` when not
        visible in that image.
    visible_fraction : float
        Visible pixels over the pixels its unoccluded sprite covers in the left frame.
    depth_m : float
        Depth of the object's centre (its axis at half height) along the left camera's optical
        axis.
    surface_depth_m : float
        Depth of the drawn front surface at the axis (what the features' disparities measure).
    range_m : float
        Euclidean distance from the left optical centre to the object's centre.
    view : int
        Index of the photograph drawn (left camera).
    """

    label: int
    name: str
    bbox_left: tuple[int, int, int, int] | None
    bbox_right: tuple[int, int, int, int] | None
    visible_fraction: float
    depth_m: float
    surface_depth_m: float
    range_m: float
    view: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "label": self.label, "label_png": self.label + 1, "name": self.name,
            "bbox_left": None if self.bbox_left is None else list(self.bbox_left),
            "bbox_right": None if self.bbox_right is None else list(self.bbox_right),
            "visible_fraction": self.visible_fraction, "depth_m": self.depth_m,
            "surface_depth_m": self.surface_depth_m,
            "range_m": self.range_m, "view": self.view,
        }


@dataclass
class StereoFrame:
    """A rendered stereo pair with its ground truth.

    Attributes
    ----------
    left, right : numpy.ndarray
        ``(H, W, 3)`` uint8 BGR images (rectified).
    depth_left : numpy.ndarray
        ``(H, W)`` float32 optical-axis depth (metres) of the left image at mid-exposure;
        ``inf`` for the sky.
    disparity_left : numpy.ndarray
        ``(H, W)`` float32 exact disparity ``f_px b / depth`` (pixels): left pixel ``(x, y)``
        shows the point the right image shows at ``(x - d, y)``.
    labels_left, labels_right : numpy.ndarray
        ``(H, W)`` int32 object label per pixel, :data:`NO_OBJECT` elsewhere.
    objects : list of ObjectTruth
        The objects visible in at least one image.
    exposure_s : float
    subframes : int
        Sub-frames integrated for the motion blur.
    """

    left: np.ndarray
    right: np.ndarray
    depth_left: np.ndarray
    disparity_left: np.ndarray
    labels_left: np.ndarray
    labels_right: np.ndarray
    objects: list[ObjectTruth]
    exposure_s: float
    subframes: int

    def truth_dict(self) -> dict[str, Any]:
        """JSON-ready ground truth (no images)."""
        return {"exposure_s": self.exposure_s, "subframes": self.subframes,
                "objects": [o.as_dict() for o in self.objects]}


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return None
    return int(xs.min()), int(ys.min()), int(xs.max() + 1), int(ys.max() + 1)


def _arc_pose(pose: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    x, y, th = pose
    if abs(w) < 1e-9:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    return np.array([x + v / w * (math.sin(th + w * dt) - math.sin(th)),
                     y - v / w * (math.cos(th + w * dt) - math.cos(th)), th + w * dt])


def _subframe_count(rig: StereoRig, motion: Motion, exposure: float, nearest_m: float) -> int:
    shift = (abs(motion.omega_rad_s) * rig.f_px + abs(motion.v_m_s) * rig.f_px * 0.5 / max(nearest_m, 0.3)) * exposure
    n = int(np.clip(math.ceil(shift / motion.max_subframe_shift_px) + 1, 1, motion.max_subframes))
    # odd, so that one sub-frame is at mid-exposure (the ground truth's instant)
    return n if n % 2 else max(1, n - 1)


def _sensor(radiance: np.ndarray, lighting: Lighting, exposure: float, rng: np.random.Generator) -> np.ndarray:
    light = lighting.level * exposure / lighting.t_ref_s
    gain = min(lighting.max_gain, 1.0 / light)
    if lighting.noise:
        electrons = rng.poisson(np.clip(radiance, 0, None) * light * lighting.full_well_e).astype(np.float32)
        electrons += rng.normal(0.0, lighting.read_noise_e, size=radiance.shape).astype(np.float32)
    else:
        electrons = radiance * light * lighting.full_well_e
    dn = electrons / lighting.full_well_e * 255.0 * gain
    return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def render_stereo(
    scene: Scene,
    rig: StereoRig,
    pose: Sequence[float],
    lighting: Lighting | None = None,
    motion: Motion | None = None,
    rng: np.random.Generator | int | None = 0,
) -> StereoFrame:
    """Render the rig's two images at a robot pose, with motion blur, noise and ground truth.

    Parameters
    ----------
    scene : Scene
    rig : StereoRig
    pose : sequence of float
        Robot pose ``(x, y, heading)`` at mid-exposure (world frame, metres and radians).
    lighting : Lighting, optional
        Default: a normally lit room, with sensor noise.
    motion : Motion, optional
        Default: the robot stands still, no shake.
    rng : numpy.random.Generator or int, optional
        Source of the sensor noise (the frame is a deterministic function of it).

    Returns
    -------
    StereoFrame
    """
    lighting = lighting or Lighting()
    motion = motion or Motion()
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    p = np.asarray(pose, dtype=np.float64).ravel()
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise VisionError(f"pose: need finite (x, y, heading), got {pose!r}")
    mid_l, mid_r = rig.camera_centres(p)
    if scene.room is not None:
        lo, hi = scene.room
        for c in (mid_l, mid_r):
            if not (np.all(c > lo) and np.all(c < hi)):
                raise VisionError(f"pose {p.tolist()}: a camera centre {c.round(3).tolist()} is outside the room")
    exposure = lighting.exposure_s()
    mid = 0.5 * (mid_l + mid_r)
    frames = {o.label: _sprite_frame(o, mid[:2]) for o in scene.objects}
    nearest = min([float(np.hypot(*(np.asarray(o.position[:2]) - mid[:2]))) for o in scene.objects] + [3.0])
    n_sub = _subframe_count(rig, motion, exposure, nearest)
    H, W = rig.height, rig.width
    acc = [np.zeros((H * W, 3), np.float32), np.zeros((H * W, 3), np.float32)]
    truth: list[_Buffers] = []
    offsets = [0.0] if n_sub == 1 else list(np.linspace(-0.5, 0.5, n_sub) * exposure)
    # render the mid-exposure pose first: it also gives the ground truth
    offsets.sort(key=abs)
    for k, dt in enumerate(offsets):
        q = _arc_pose(p, motion.v_m_s, motion.omega_rad_s, dt)
        cl, cr = rig.camera_centres(q)
        dirs = _rays(rig, float(q[2]))  # both eyes share the heading
        rays = (dirs, np.linalg.norm(dirs, axis=1))
        for eye, c in enumerate((cl, cr)):
            buf = _render_view(scene, rig, c, float(q[2]), frames, truth=k == 0, rays=rays)
            acc[eye] += buf.colour
            if k == 0:
                truth.append(buf)
    images = []
    for eye in range(2):
        radiance = (acc[eye] / n_sub).reshape(H, W, 3)
        if motion.shake_kernel is not None:
            radiance = cv2.filter2D(radiance, -1, motion.shake_kernel[::-1, ::-1], borderType=cv2.BORDER_REFLECT)
        images.append(_sensor(radiance, lighting, exposure, g))
    tl, tr = truth
    depth = tl.depth.reshape(H, W).astype(np.float32)
    with np.errstate(divide="ignore"):
        disparity = (rig.f_px * rig.baseline_m / depth).astype(np.float32)
    lab_l, lab_r = tl.label.reshape(H, W), tr.label.reshape(H, W)
    objects = []
    for o in scene.objects:
        bl, br = _bbox(lab_l == o.label), _bbox(lab_r == o.label)
        if bl is None and br is None:
            continue
        centre = np.array([o.position[0], o.position[1], o.position[2] + 0.5 * o.appearance.height_m])
        fwd = np.array([math.cos(p[2]), math.sin(p[2]), 0.0])
        full = tl.full.get(o.label, 0)
        visible = int((lab_l == o.label).sum())
        objects.append(ObjectTruth(
            label=o.label, name=o.appearance.name, bbox_left=bl, bbox_right=br,
            visible_fraction=float(visible / full) if full else 0.0,
            depth_m=float((centre - mid_l) @ fwd),
            surface_depth_m=float((_sprite_origin(o, *frames[o.label]) - mid_l) @ fwd),
            range_m=float(np.linalg.norm(centre - mid_l)),
            view=int(frames[o.label][1]),
        ))
    return StereoFrame(images[0], images[1], depth, disparity, lab_l.astype(np.int32), lab_r.astype(np.int32),
                       objects, float(exposure), n_sub)


def save_frame(frame: StereoFrame, rig: StereoRig, out_dir: str | Path,
               meta: dict[str, Any] | None = None) -> list[Path]:
    """Write a frame where stereo and recognition tools read it.

    ``left.png``, ``right.png``; the ground truth: ``disparity_left.pfm`` and
    ``depth_left.pfm`` (float32, Middlebury's PFM, ``inf`` for the sky), ``labels_left.png``
    and ``labels_right.png`` (16-bit, object label + 1, 0 where no object), ``calib.toml``
    (:func:`wsrn.vision.load_calibration` reads it) and ``truth.json`` (objects, exposure,
    and ``meta``), written last. Every file is written atomically.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def png(name: str, img: np.ndarray) -> None:
        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise VisionError(f"{out / name}: PNG encoding failed")
        atomic_write(out / name, buf.tobytes())
        written.append(out / name)

    png("left.png", frame.left)
    png("right.png", frame.right)
    png("labels_left.png", (frame.labels_left + 1).astype(np.uint16))
    png("labels_right.png", (frame.labels_right + 1).astype(np.uint16))
    for name, arr in (("disparity_left.pfm", frame.disparity_left), ("depth_left.pfm", frame.depth_left)):
        write_pfm(out / name, arr)
        written.append(out / name)
    save_calibration_toml(rig.calibration(), out / "calib.toml")
    written.append(out / "calib.toml")
    truth = {**frame.truth_dict(), "rig": {k: getattr(rig, k) for k in
                                          ("width", "height", "f_px", "baseline_m", "height_m", "forward_m")},
             **(meta or {})}
    atomic_write(out / "truth.json", json.dumps(truth, indent=2) + "\n")
    written.append(out / "truth.json")
    return written
