"""The objects' looks: built-in printed boxes or COIL photographs, and the cloud their motes store.

So that the whole mission runs without any dataset, :func:`builtin_appearance` makes an
object's turntable photographs procedurally: a box of the object's size whose four sides carry
printed labels (a header word, a logo, lines of text, colour patches, a barcode), seeded, so
that every object looks different and the same seed always gives the same look. Each of the
72 views (5 degrees apart, as COIL-100's) is a perspective rendering of the box from that
direction, on a black background, each face shaded by its angle to the viewer (a light at
the camera, as on a turntable).

:func:`appearances_for` dresses a scenario's objects: COIL photographs when a folder is given,
else the built-in looks seeded by each object's MAC; objects of the same name are the same
kind of object (the paper's critical case: nearly identical objects close together) and get
the same look.

:func:`object_cloud` builds what the object's mote stores (SPEC §4): the views 20 degrees apart
(18 directions), scaled to the pixel size the rig sees the object at 1 m, the farther
distances (3 and 5 m) simulated by downscaling (:func:`~wsrn.vision.build_cloud`), with the
selection measured best on the rendered scenes (``docs/BENCHMARKS.md``, Vision).

Every builder is cached per process (the looks and clouds are pure functions of their
arguments); the returned arrays are read-only and shared.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from wsrn.camera._render import ObjectAppearance, load_coil_appearance
from wsrn.vision._cloud import DEFAULT_BUDGET_BYTES, DescriptorCloud, build_cloud
from wsrn.vision._features import VisionError
from wsrn.vision._synthetic import BACKGROUND_LEVEL

__all__ = [
    "LOOK_VIEWS",
    "LOOK_STEP_DEG",
    "LOOK_MAX_SIDE_PX",
    "LOOK_PX_PER_M",
    "COIL_PREFERRED_IDS",
    "CLOUD_STEP_DEG",
    "CLOUD_DISTANCES_M",
    "CLOUD_PER_VIEW",
    "CLOUD_OPTIONS",
    "builtin_appearance",
    "coil_appearance",
    "appearances_for",
    "cloud_views",
    "object_cloud",
]

#: Turntable views of a built-in look (COIL-100's: 72, 5 degrees apart).
LOOK_VIEWS = 72
LOOK_STEP_DEG = 360.0 / LOOK_VIEWS
#: Pixels per metre of a built-in look (at the object's centre) ...
LOOK_PX_PER_M = 1000.0
#: ... unless its view would be larger than this on its longer side.
LOOK_MAX_SIDE_PX = 320
#: Distance of the virtual turntable camera (metres): sets the views' perspective.
_LOOK_CAMERA_M = 1.5
#: Texture resolution of the labels, relative to the view's pixels (supersampled, then warped).
_TEXTURE_OVERSAMPLE = 1.5
_MARGIN_FRACTION = 0.06
#: COIL objects tried first (the vision bench's ten known objects), then any other in the folder.
COIL_PREFERRED_IDS = (5, 7, 9, 13, 14, 18, 24, 26, 39, 43)

#: The cloud's directions: 18, 20 degrees apart (SPEC §4: 18 directions, 20-30 degrees apart).
CLOUD_STEP_DEG = 20.0
#: SPEC §4: photographed at 1, 3 and 5 m (the farther ones simulated by downscaling).
CLOUD_DISTANCES_M = (1.0, 3.0, 5.0)
#: SPEC §4: about 10 descriptors per image.
CLOUD_PER_VIEW = 10
#: The selection measured best on rendered scenes (docs/BENCHMARKS.md, Vision): keypoints that
#: survive a paste into clutter, outline keypoints on the black background dropped. No exemplar
#: templates: the mission looks for one target at a time (a one-cloud recognizer, where the
#: exemplar channel's decision, log-odds against the other known objects, does not run), so
#: they would only take 12 kB of descriptors (docs/BENCHMARKS.md "Exemplar channel").
CLOUD_OPTIONS: dict[str, Any] = {"selection": "clutter", "background_level": BACKGROUND_LEVEL, "exemplar": False}

_WORDS = ("ACME", "NOVA", "ZETA", "ORBIT", "PIXEL", "DELTA", "LUMEN", "VIVO", "KORA", "TEMPO", "RIVA", "SOLO",
          "QUARK", "MIRA", "BOREAL", "FJORD", "GAMMA", "HELIX", "IONIC", "JUNO", "KAPPA", "LYNX", "MAGMA", "NEXO",
          "OPAL", "PRISM", "QUBIT", "RUBY", "SIGMA", "TANGO", "ULTRA", "VEGA", "WAVE", "XENON", "YUKON", "ZINC")
_FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_COMPLEX, cv2.FONT_HERSHEY_TRIPLEX)


# --------------------------------------------------------------------------- printed labels


def _colour(g: np.random.Generator, light: bool) -> tuple[int, int, int]:
    """A BGR colour: a light pastel (a label's paper) or a saturated ink."""
    hue = float(g.uniform(0, 180))
    sat, val = (g.uniform(20, 110), g.uniform(190, 250)) if light else (g.uniform(150, 255), g.uniform(60, 200))
    hsv = np.array([[[hue, sat, val]]], np.float32)
    bgr = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
    return tuple(int(c) for c in bgr)


def _fit_text(img: np.ndarray, text: str, box: tuple[int, int, int, int], colour, font: int, thick: int) -> None:
    """Draw ``text`` as large as fits in ``box = (x0, y0, x1, y1)``."""
    x0, y0, x1, y1 = box
    (tw, th), base = cv2.getTextSize(text, font, 1.0, thick)
    scale = min((x1 - x0) / max(tw, 1), (y1 - y0) / max(th + base, 1))
    if scale <= 0.05:
        return
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    org = (int(x0 + (x1 - x0 - tw) / 2), int(y0 + (y1 - y0 + th) / 2))
    cv2.putText(img, text, org, font, scale, colour, thick, cv2.LINE_AA)


def _logo(img: np.ndarray, box: tuple[int, int, int, int], g: np.random.Generator) -> None:
    """A seeded logo: concentric rings, a star or a random polygon, in two inks."""
    x0, y0, x1, y1 = box
    c = ((x0 + x1) // 2, (y0 + y1) // 2)
    r = max(3, min(x1 - x0, y1 - y0) // 2)
    a, b = _colour(g, False), _colour(g, False)
    kind = int(g.integers(0, 3))
    if kind == 0:
        for k, rr in enumerate(np.linspace(r, r * 0.2, int(g.integers(2, 5)))):
            cv2.circle(img, c, int(rr), a if k % 2 == 0 else b, -1, cv2.LINE_AA)
        cv2.line(img, (c[0] - r, c[1]), (c[0] + r, c[1] - int(r * g.uniform(-0.8, 0.8))), b, max(1, r // 8))
    elif kind == 1:
        n = int(g.integers(5, 9))
        ang = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False) + g.uniform(0, np.pi)
        rad = np.where(np.arange(2 * n) % 2 == 0, r, r * g.uniform(0.35, 0.6))
        pts = np.stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(img, [pts], a, cv2.LINE_AA)
        cv2.circle(img, c, max(2, r // 3), b, -1, cv2.LINE_AA)
    else:
        n = int(g.integers(4, 8))
        ang = np.sort(g.uniform(0, 2 * np.pi, n))
        rad = g.uniform(0.5, 1.0, n) * r
        pts = np.stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(img, [pts], a, cv2.LINE_AA)
        cv2.polylines(img, [pts], True, b, max(1, r // 10), cv2.LINE_AA)
        cv2.rectangle(img, (c[0] - r // 4, c[1] - r // 4), (c[0] + r // 5, c[1] + r // 6), b, -1)


def _barcode(img: np.ndarray, box: tuple[int, int, int, int], g: np.random.Generator) -> None:
    x0, y0, x1, y1 = box
    cv2.rectangle(img, (x0, y0), (x1, y1), (250, 250, 250), -1)
    x = x0 + 3
    unit = max(1, (x1 - x0) // 70)
    while x < x1 - 3:
        w = unit * int(g.integers(1, 4))
        if g.random() < 0.55:
            cv2.rectangle(img, (x, y0 + 2), (min(x + w, x1 - 3) - 1, y1 - 2), (20, 20, 20), -1)
        x += w


def _label(width_px: int, height_px: int, g: np.random.Generator) -> np.ndarray:
    """One printed side: paper colour, a header word, a logo, text lines, patches, a barcode."""
    w, h = int(width_px), int(height_px)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = _colour(g, True)
    m = max(2, int(0.05 * min(w, h)))  # the paper's blank rim: the silhouette stays closed
    header = int(h * g.uniform(0.18, 0.28))
    ink = _colour(g, False)
    if g.random() < 0.5:  # a coloured band with a light word, or a dark word on the paper
        cv2.rectangle(img, (m, m), (w - m, m + header), ink, -1)
        word_colour = _colour(g, True)
    else:
        word_colour = ink
    word = str(g.choice(_WORDS)) + ("-" + str(int(g.integers(2, 99))) if g.random() < 0.5 else "")
    _fit_text(img, word, (m + 2, m + 2, w - m - 2, m + header - 2), word_colour, int(g.choice(_FONTS)),
              max(1, header // 12))
    body_top = m + header + m
    body_h = h - body_top - m
    if body_h < 8:
        return np.clip(img, 0, 255).astype(np.uint8)
    logo_right = bool(g.random() < 0.5)
    lw = min(body_h, int(0.38 * w))
    lx0 = w - m - lw if logo_right else m
    _logo(img, (lx0, body_top, lx0 + lw, body_top + lw), g)
    tx0, tx1 = (m, lx0 - m) if logo_right else (m + lw + m, w - m)
    # text lines and a barcode beside the logo
    n_lines = int(g.integers(2, 5))
    bar_h = int(body_h * 0.3)
    line_h = max(4, (body_h - bar_h - m) // n_lines)
    font = int(g.choice(_FONTS))
    for k in range(n_lines):
        text = " ".join(str(g.choice(_WORDS)).lower() if g.random() < 0.6 else str(int(g.integers(10, 9999)))
                        for _ in range(int(g.integers(1, 3))))
        y = body_top + k * line_h
        _fit_text(img, text, (tx0, y + 1, tx1, y + line_h - 1), _colour(g, False), font, 1)
    by0 = body_top + n_lines * line_h + 1
    if tx1 - tx0 > 20 and h - m - by0 > 6:
        split = tx0 + int((tx1 - tx0) * g.uniform(0.45, 0.65))
        _barcode(img, (tx0, by0, split, h - m), g)
        # colour patches
        n_p = int(g.integers(2, 5))
        pw = max(2, (tx1 - split - m) // n_p)
        for k in range(n_p):
            px = split + m + k * pw
            cv2.rectangle(img, (px, by0), (px + pw - 2, h - m), _colour(g, False), -1)
    if lw < body_h - 8:  # room below the logo: a second, smaller word
        _fit_text(img, str(g.choice(_WORDS)), (lx0, body_top + lw + 2, lx0 + lw, h - m), ink, font, 1)
    grain = img.astype(np.float32) + g.normal(0.0, 3.0, size=img.shape).astype(np.float32)  # print grain
    return np.clip(np.rint(grain), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- the box's views


def _box_faces(size_m: tuple[float, float, float]) -> list[tuple[np.ndarray, float]]:
    """The four vertical faces: ``(outward normal (2,), width)`` in the object's frame."""
    w, d, _ = size_m
    return [(np.array([1.0, 0.0]), d), (np.array([0.0, 1.0]), w), (np.array([-1.0, 0.0]), d),
            (np.array([0.0, -1.0]), w)]


def _render_box_view(labels: list[np.ndarray], size_m: tuple[float, float, float], angle_deg: float,
                     px_per_m: float, shape: tuple[int, int]) -> np.ndarray:
    """The box seen from direction ``angle_deg`` (object frame) in perspective, on black."""
    w, d, h = size_m
    H, W = shape
    a = math.radians(angle_deg)
    cam = np.array([_LOOK_CAMERA_M * math.cos(a), _LOOK_CAMERA_M * math.sin(a), h / 2])
    fwd = -np.array([math.cos(a), math.sin(a), 0.0])
    right = np.array([-math.sin(a), math.cos(a), 0.0])
    focal = px_per_m * _LOOK_CAMERA_M
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    out = np.zeros((H, W, 3), np.float32)
    for (n, face_w), tex in zip(_box_faces(size_m), labels):
        half_depth = (w if n[0] else d) / 2.0
        centre = np.array([n[0] * half_depth, n[1] * half_depth, 0.0])
        to_cam = cam[:2] - centre[:2]
        cos_view = float(n @ to_cam) / float(np.hypot(*to_cam))
        if cos_view <= 0.02:
            continue
        t_right = np.array([-n[1], n[0], 0.0])  # the face's rightward axis seen from outside
        corners = [centre + s * 0.5 * face_w * t_right + np.array([0, 0, z]) for s, z in ((-1, h), (1, h), (1, 0),
                                                                                        (-1, 0))]
        pts = []
        for p in corners:
            rel = p - cam
            z = rel @ fwd
            pts.append((cx + focal * (rel @ right) / z, cy - focal * (rel[2] - 0.0) / z + 0.0))
        th, tw = tex.shape[:2]
        src = np.float32([[0, 0], [tw, 0], [tw, th], [0, th]])
        hom = cv2.getPerspectiveTransform(src, np.float32(pts))
        warped = cv2.warpPerspective(tex.astype(np.float32), hom, (W, H), flags=cv2.INTER_AREA)
        mask = cv2.warpPerspective(np.ones((th, tw), np.float32), hom, (W, H), flags=cv2.INTER_LINEAR)
        shade = 0.55 + 0.45 * cos_view
        out = out * (1 - mask[..., None]) + warped * shade
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _look_geometry(size_m: tuple[float, float, float]) -> tuple[float, tuple[int, int]]:
    """Pixels per metre and the view shape ``(H, W)`` of a box's look."""
    w, d, h = size_m
    diag = math.hypot(w, d)
    mag = _LOOK_CAMERA_M / (_LOOK_CAMERA_M - diag / 2)  # the perspective enlarges the nearest edge
    width, height = diag * mag, h * mag
    ppm = min(LOOK_PX_PER_M, LOOK_MAX_SIDE_PX * (1 - 2 * _MARGIN_FRACTION) / max(width, height))
    H = int(math.ceil(height * ppm / (1 - 2 * _MARGIN_FRACTION)))
    W = int(math.ceil(width * ppm / (1 - 2 * _MARGIN_FRACTION)))
    return ppm, (min(LOOK_MAX_SIDE_PX, H + H % 2), min(LOOK_MAX_SIDE_PX, W + W % 2))


def _size(size_m: Sequence[float]) -> tuple[float, float, float]:
    s = tuple(float(v) for v in size_m)
    if len(s) != 3 or not all(math.isfinite(v) and v > 0 for v in s):
        raise VisionError(f"size_m: need three finite sizes > 0 (w, d, h), got {tuple(size_m)!r}")
    return s  # type: ignore[return-value]


def builtin_appearance(name: str, seed: int, size_m: Sequence[float] = (0.3, 0.2, 0.2)) -> ObjectAppearance:
    """A procedurally printed box: 72 turntable views, deterministic from the seed.

    Parameters
    ----------
    name : str
        The appearance's name (the object's).
    seed : int
        Seed of the four printed sides (labels, logos, colours, barcodes).
    size_m : tuple of float
        ``(w, d, h)``: the box's width (object x), depth (object y) and height, metres.

    Returns
    -------
    ObjectAppearance
        ``views`` ``(72, H, W, 3)`` uint8 (at most :data:`LOOK_MAX_SIDE_PX` on the longer
        side), view ``k`` seen from direction ``5 k`` degrees of the object's frame, on black;
        ``height_m = h``. Cached: the same arguments return the same (read-only) object.

    Raises
    ------
    VisionError
        A size that is not three positive numbers.
    """
    return _builtin_appearance(str(name), int(seed), _size(size_m))


@functools.lru_cache(maxsize=64)
def _builtin_appearance(name: str, seed: int, size_m: tuple[float, float, float]) -> ObjectAppearance:
    ppm, shape = _look_geometry(size_m)
    g = np.random.default_rng([seed & 0xFFFFFFFF, seed >> 32 & 0xFFFFFFFF, 0x100C])
    res = ppm * _TEXTURE_OVERSAMPLE
    labels = [_label(max(8, round(fw * res)), max(8, round(size_m[2] * res)), g) for _, fw in _box_faces(size_m)]
    angles = np.arange(LOOK_VIEWS) * LOOK_STEP_DEG
    views = np.stack([_render_box_view(labels, size_m, float(a), ppm, shape) for a in angles])
    views.setflags(write=False)
    return ObjectAppearance(name, views, angles, height_m=size_m[2])


def coil_appearance(coil_dir: str | Path, obj_id: int, height_m: float, name: str | None = None) -> ObjectAppearance:
    """:func:`~wsrn.camera.load_coil_appearance`, cached per process (read-only views)."""
    return _coil_appearance(str(Path(coil_dir).resolve()), int(obj_id), float(height_m), name)


@functools.lru_cache(maxsize=64)
def _coil_appearance(coil_dir: str, obj_id: int, height_m: float, name: str | None) -> ObjectAppearance:
    app = load_coil_appearance(coil_dir, obj_id, height_m, name)
    app.views.setflags(write=False)
    return app


def _coil_ids(coil_dir: Path) -> list[int]:
    found = set()
    for f in coil_dir.glob("obj*__*.png"):
        try:
            found.add(int(f.name[3:].split("__")[0]))
        except ValueError:
            continue
    return [i for i in COIL_PREFERRED_IDS if i in found] + sorted(found - set(COIL_PREFERRED_IDS))


def appearances_for(scenario: Any, coil_dir: str | Path | None = None) -> list[ObjectAppearance]:
    """One appearance per object of a scenario (``scenario.objects`` order).

    Objects with the same name are the same kind of object and get the same look (SPEC §4's
    critical case: nearly identical objects). Without ``coil_dir``: :func:`builtin_appearance`
    of the object's size, seeded by the MAC of the first object of that name. With it: distinct
    COIL objects (:data:`COIL_PREFERRED_IDS` first), in order of the names' first appearance,
    scaled to the object's height (``size_m[2]``).

    Parameters
    ----------
    scenario : wsrn.world.Scenario
    coil_dir : path-like, optional
        A COIL-100 folder (``obj<N>__<A>.png``).

    Returns
    -------
    list of ObjectAppearance
        Named after the objects; ``Scene.from_scenario(scenario, appearances)`` dresses each.

    Raises
    ------
    VisionError
        A COIL folder that is missing or holds fewer objects than the scenario's names.
    """
    objects = list(scenario.objects)
    first: dict[str, Any] = {}
    for o in objects:
        first.setdefault(o.name, o)
    ids: dict[str, int] = {}
    if coil_dir is not None:
        d = Path(coil_dir)
        if not d.is_dir():
            raise VisionError(f"{d}: no such directory (COIL-100 views obj<N>__<A>.png)")
        available = _coil_ids(d)
        if len(available) < len(first):
            raise VisionError(f"{d}: {len(available)} COIL objects for {len(first)} distinct object names")
        ids = dict(zip(first, available))
    out = []
    for o in objects:
        ref = first[o.name]
        if coil_dir is None:
            out.append(builtin_appearance(o.name, int(ref.mac), ref.size_m))
        else:
            out.append(coil_appearance(coil_dir, ids[o.name], float(ref.size_m[2]), o.name))
    return out


# --------------------------------------------------------------------------- the mote's cloud


def cloud_views(appearance: ObjectAppearance, f_px: float = 1000.0, distance_m: float = 1.0,
                step_deg: float = CLOUD_STEP_DEG) -> list[np.ndarray]:
    """The photographs a cloud is built from: views ``step_deg`` apart at the rig's pixel size.

    Each view is the appearance's view nearest to ``0, step, 2 step, ...`` degrees, resized so
    that the object's height is ``f_px * height_m / distance_m`` pixels: what a camera of focal
    length ``f_px`` sees at ``distance_m``.
    """
    if not (math.isfinite(step_deg) and 0 < step_deg <= 360):
        raise VisionError(f"step_deg must be in (0, 360], got {step_deg!r}")
    if not (math.isfinite(f_px) and f_px > 0 and math.isfinite(distance_m) and distance_m > 0):
        raise VisionError(f"f_px and distance_m must be > 0, got {f_px!r}, {distance_m!r}")
    factor = f_px * appearance.m_per_px / distance_m  # photo pixels -> rig pixels
    interp = cv2.INTER_AREA if factor < 1 else cv2.INTER_CUBIC
    out = []
    for a in np.arange(0.0, 360.0 - 1e-9, float(step_deg)):
        v = appearance.views[appearance.view_for(float(a))]
        out.append(v if abs(factor - 1) < 1e-6 else cv2.resize(v, None, fx=factor, fy=factor, interpolation=interp))
    return out


def object_cloud(appearance: ObjectAppearance, name: str | None = None, f_px: float = 1000.0,
                 step_deg: float = CLOUD_STEP_DEG, distances: Sequence[float] = CLOUD_DISTANCES_M,
                 per_view: int = CLOUD_PER_VIEW, budget_bytes: int = DEFAULT_BUDGET_BYTES, seed: int = 0,
                 **build_options: Any) -> DescriptorCloud:
    """The descriptor cloud the object's mote stores (SPEC §4), built from its appearance.

    Views ``step_deg`` apart (:func:`cloud_views`, at the pixel size a camera of focal length
    ``f_px`` sees at ``distances[0]``), the farther ``distances`` simulated by downscaling,
    ``per_view`` descriptors per image, within ``budget_bytes`` (the paper's 70 kB), with
    :data:`CLOUD_OPTIONS` (overridden by ``build_options``, passed to
    :func:`~wsrn.vision.build_cloud`). Cached per process on all arguments. Build time and the
    recognition it gives: docs/BENCHMARKS.md, "The mission's visual fix".

    Parameters
    ----------
    appearance : ObjectAppearance
    name : str, optional
        The cloud's name (default the appearance's).
    f_px : float
        The robot's camera focal length (pixels).
    step_deg, distances, per_view, budget_bytes, seed
        See :func:`cloud_views` and :func:`~wsrn.vision.build_cloud`.

    Returns
    -------
    DescriptorCloud
        ``size_m = (width, width, height)`` of the widest view (COIL gives no depth).
    """
    opts = {**CLOUD_OPTIONS, **build_options}
    key = (id(appearance), name, float(f_px), float(step_deg), tuple(float(d) for d in distances), int(per_view),
           int(budget_bytes), int(seed), tuple(sorted((k, _hashable(v)) for k, v in opts.items())))
    hit = _CLOUDS.get(key)
    if hit is not None and hit[0] is appearance:
        return hit[1]
    views = cloud_views(appearance, f_px, float(distances[0]), step_deg)
    wide = float(np.max(appearance.widths_m))
    cloud = build_cloud(views, name or appearance.name, size_m=(wide, wide, appearance.height_m),
                        distances=tuple(distances), per_view=per_view, budget_bytes=budget_bytes, seed=seed, **opts)
    _CLOUDS[key] = (appearance, cloud)  # the appearance is kept alive, so its id stays its own
    return cloud


_CLOUDS: dict[tuple, tuple[ObjectAppearance, DescriptorCloud]] = {}


def _hashable(v: Any) -> Any:
    return tuple(v) if isinstance(v, (list, tuple)) else v
