"""Surface textures of the rendered room: real photographs made into materials, or synthetic clutter.

Two texture sets (``Scene(textures=...)``, ``[camera] textures``):

``"photo"``
    Walls, floor, ceiling and furniture dressed with *real photographs* (issue 9 §5): crops of
    the Oxford affine scenes and the Middlebury stereo scenes in ``../shared/data`` (never the
    COIL turntable photos, which are the objects' own looks), tiled and scaled to the surface's
    size, and made into the surface's material (the scenario's ``walls``/``floor``/``ceiling``
    and each obstacle's ``material``): the photo's luminance detail (large-scale shading
    removed) modulates the material's colour, with little of the photo's own chroma. Concrete
    is grey with the photo's fine structure, wood a brown with the photo stretched along its
    grain in planks, metal a blue-grey brushed along the vertical with door seams, ceiling
    board white tiles on a 0.6 m grid. The walls carry a few framed posters: real photo crops
    in their own colours, the sort of busy real content a lab's walls have. The images are
    read at run time (they are research-use data, not shipped with the package).
``"synthetic"``
    The seeded clutter of :func:`wsrn.vision._synthetic.cluttered_background` on every surface
    (random rectangles, ellipses, lines and stripes in saturated colours): the renderer's looks
    before issue 9.

Both are deterministic functions of the scene's seed, the surface's key and size (and, for
``"photo"``, of the images in the data folder). ``"auto"`` is ``"photo"`` when the data folder
holds the photographs, else ``"synthetic"`` with a one-line notice; an explicit ``"photo"``
without them falls back the same way, with a warning. The geometry (depth, labels, every
ground truth) does not depend on the texture set.
"""

from __future__ import annotations

import functools
import os
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np

from wsrn.vision._features import VisionError
from wsrn.vision._synthetic import cluttered_background

__all__ = ["TEXTURE_SETS", "PHOTO_SOURCES", "default_texture_dir", "resolve_textures", "check_textures",
           "surface_texture"]

#: Accepted values of ``textures``.
TEXTURE_SETS = ("auto", "photo", "synthetic")
#: The real photographs used as raw material, relative to the data folder (no COIL: those are the objects).
PHOTO_SOURCES = (
    "oxford_affine/boat/img1.png",
    "oxford_affine/leuven/img1.png",
    "oxford_affine/bikes/img1.png",
    "oxford_affine/graf/img1.png",
    "middlebury/Adirondack/im0.png",
    "middlebury/Motorcycle/im0.png",
    "middlebury/Piano/im0.png",
)


def default_texture_dir() -> Path:
    """``$WSRN_DATA`` if set, else the checkout's ``../shared/data`` (where the real data sets live)."""
    env = os.environ.get("WSRN_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[4] / "shared" / "data"


def check_textures(textures: str) -> str:
    """``textures`` if it is one of :data:`TEXTURE_SETS`, else a clear error."""
    if textures not in TEXTURE_SETS:
        raise VisionError(f"textures: must be one of {', '.join(repr(t) for t in TEXTURE_SETS)}, got {textures!r}")
    return textures


def _photos_present(d: Path) -> list[str]:
    return [s for s in PHOTO_SOURCES if (d / s).is_file()]


def resolve_textures(textures: str, texture_dir: str | Path | None = None) -> tuple[str, Path | None]:
    """The texture set actually used, and the data folder for ``"photo"``.

    ``"auto"`` without the photographs gives ``"synthetic"`` and prints a one-line notice
    (stderr); an explicit ``"photo"`` without them gives ``"synthetic"`` with a ``UserWarning``.
    """
    check_textures(textures)
    if textures == "synthetic":
        return "synthetic", None
    d = Path(texture_dir) if texture_dir else default_texture_dir()
    if _photos_present(d):
        return "photo", d
    msg = (f"scene textures: no real photographs ({', '.join(sorted({s.split('/')[0] for s in PHOTO_SOURCES}))}) "
           f"in {d}; using the synthetic clutter textures")
    if textures == "photo":
        warnings.warn(msg, UserWarning, stacklevel=3)
    else:
        _notice(msg)
    return "synthetic", None


@functools.lru_cache(maxsize=8)
def _notice(msg: str) -> None:  # once per process and message
    print(msg, file=sys.stderr)


@functools.lru_cache(maxsize=16)
def _photo(path: str) -> np.ndarray:
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise VisionError(f"{path}: not a readable image")
    out = img.astype(np.float32) / 255.0
    out.setflags(write=False)
    return out


# --------------------------------------------------------------------------- materials

# name -> (base colour BGR, contrast of the photo's detail, photo chroma kept, look)
_MATERIALS: dict[str, tuple[tuple[float, float, float], float, float, str]] = {
    "concrete": ((0.64, 0.66, 0.67), 0.10, 0.04, "plain"),
    "brick": ((0.30, 0.36, 0.58), 0.30, 0.10, "brick"),
    "plasterboard": ((0.78, 0.80, 0.82), 0.16, 0.05, "plain"),
    "ceiling_board": ((0.84, 0.86, 0.87), 0.12, 0.0, "ceiling"),
    "wood": ((0.22, 0.36, 0.52), 0.38, 0.10, "planks"),
    "floorboard": ((0.25, 0.40, 0.55), 0.36, 0.10, "planks"),
    "chipboard": ((0.42, 0.55, 0.66), 0.30, 0.06, "plain"),
    "metal": ((0.58, 0.55, 0.50), 0.22, 0.03, "brushed"),
    "glass": ((0.70, 0.68, 0.60), 0.25, 0.20, "plain"),
}


def _material(name: str) -> tuple[tuple[float, float, float], float, float, str]:
    return _MATERIALS.get(name, _MATERIALS["concrete"])


def _reflect_index(i: np.ndarray, n: int) -> np.ndarray:
    """Mirror-tiling index (seamless repeats of a photo of ``n`` pixels)."""
    i = np.mod(i, 2 * n)
    return np.where(i < n, i, 2 * n - 1 - i)


def _photo_layer(photo: np.ndarray, h: int, w: int, rng: np.random.Generator, scale: float,
                 stretch: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """A ``(h, w, 3)`` layer: the photo resized by ``scale`` (x ``stretch``), mirror-tiled from a random offset."""
    sx, sy = scale * stretch[0], scale * stretch[1]
    ph, pw = photo.shape[:2]
    # crop first (never resize more than is needed), then resize
    need_w = min(pw, int(np.ceil(w / sx)) + 2)
    need_h = min(ph, int(np.ceil(h / sy)) + 2)
    x0 = int(rng.integers(0, pw - need_w + 1))
    y0 = int(rng.integers(0, ph - need_h + 1))
    crop = photo[y0:y0 + need_h, x0:x0 + need_w]
    big = cv2.resize(crop, (max(2, round(need_w * sx)), max(2, round(need_h * sy))),
                     interpolation=cv2.INTER_AREA if sx * sy < 1 else cv2.INTER_LINEAR)
    oy, ox = int(rng.integers(0, big.shape[0])), int(rng.integers(0, big.shape[1]))
    rows = _reflect_index(np.arange(h) + oy, big.shape[0])
    cols = _reflect_index(np.arange(w) + ox, big.shape[1])
    return big[rows][:, cols]


def _detail(layer: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Normalised luminance detail (large-scale shading removed) and the chroma of a photo layer."""
    lum = cv2.cvtColor(layer, cv2.COLOR_BGR2GRAY)
    d = lum - cv2.GaussianBlur(lum, (0, 0), sigma)
    d /= max(float(d.std()), 1e-3)
    return np.clip(d, -3.0, 3.0), layer - lum[..., None]


def _pick(rng: np.random.Generator, paths: list[Path]) -> np.ndarray:
    return _photo(str(paths[int(rng.integers(len(paths)))]))


def _planks(h: int, w: int, texels_per_m: float, rng, photos, along_s: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Detail and chroma of planks ~0.15 m wide, grain stretched x8 along the plank, each plank its own crop."""
    width = max(4, int(round(0.15 * texels_per_m)))
    det = np.empty((h, w), np.float32)
    chroma = np.empty((h, w, 3), np.float32)
    n_across = h if along_s else w
    for p0 in range(0, n_across, width):
        p1 = min(n_across, p0 + width)
        if along_s:
            layer = _photo_layer(_pick(rng, photos), p1 - p0, w, rng, 0.5, (8.0, 1.0))
            d, c = _detail(layer, 12.0)
            det[p0:p1], chroma[p0:p1] = d, c
            det[p0] = -2.5  # the seam
        else:
            layer = _photo_layer(_pick(rng, photos), h, p1 - p0, rng, 0.5, (1.0, 8.0))
            d, c = _detail(layer, 12.0)
            det[:, p0:p1], chroma[:, p0:p1] = d, c
            det[:, p0] = -2.5
        det[p0:p1] += float(rng.normal(0.0, 0.4)) if along_s else 0.0  # plank-to-plank tone
    return det, chroma


def _posters(img: np.ndarray, texels_per_m: float, rng, photos, wall_height_m: float) -> None:
    """A few framed real-photo posters on a wall texture (row 0 = the ceiling), in their own colours."""
    h, w = img.shape[:2]
    width_m = w / texels_per_m
    n = int(rng.integers(max(1, int(width_m / 3.0)), max(2, int(width_m / 1.6)) + 1))
    slots = np.sort(rng.choice(max(n, int(width_m // 1.2)), size=n, replace=False))
    slot_w = width_m / max(n, int(width_m // 1.2))
    for k in slots:
        pw = float(rng.uniform(0.45, min(1.0, 0.85 * slot_w)))
        ph = pw * float(rng.uniform(0.6, 1.4))
        cx = (k + 0.5) * slot_w + float(rng.uniform(-0.1, 0.1)) * slot_w
        cz = float(rng.uniform(1.2, 1.7))  # centre height above the floor
        if cz + ph / 2 > wall_height_m - 0.15:
            continue
        x0 = int(round((cx - pw / 2) * texels_per_m))
        y0 = int(round((wall_height_m - cz - ph / 2) * texels_per_m))
        pwt, pht = int(round(pw * texels_per_m)), int(round(ph * texels_per_m))
        if x0 < 0 or y0 < 0 or x0 + pwt > w or y0 + pht > h or pwt < 16 or pht < 16:
            continue
        photo = _pick(rng, photos)
        fh, fw = photo.shape[:2]
        cw = int(rng.integers(fw // 3, fw + 1))
        ch = min(fh, max(8, int(round(cw * pht / pwt))))
        cx0, cy0 = int(rng.integers(0, fw - cw + 1)), int(rng.integers(0, fh - ch + 1))
        art = cv2.resize(photo[cy0:cy0 + ch, cx0:cx0 + cw], (pwt, pht), interpolation=cv2.INTER_AREA)
        frame = max(2, int(round(0.025 * texels_per_m)))
        img[y0:y0 + pht, x0:x0 + pwt] = (0.12, 0.12, 0.13)  # a dark frame
        img[y0 + frame:y0 + pht - frame, x0 + frame:x0 + pwt - frame] = 0.92  # the white mount
        m = 2 * frame
        img[y0 + m:y0 + pht - m, x0 + m:x0 + pwt - m] = art[m:pht - m, m:pwt - m]


def _photo_texture(h: int, w: int, rng: np.random.Generator, material: str, texels_per_m: float,
                   photos: list[Path], kind: str) -> np.ndarray:
    base, contrast, chroma_keep, look = _material(material)
    if kind == "backdrop":  # the open field's distant scenery: the photos themselves, muted
        layer = _photo_layer(_pick(rng, photos), h, w, rng, h / 700.0)
        grey = cv2.cvtColor(layer, cv2.COLOR_BGR2GRAY)[..., None]
        return np.clip(0.5 * layer + 0.5 * grey, 0, 1).astype(np.float32)
    if look == "planks":
        det, chroma = _planks(h, w, texels_per_m, rng, photos, along_s=True)
    elif kind == "floor":  # floor tiles: 0.5 m squares, each its own crop and tone, dark joints
        step = int(round(0.5 * texels_per_m))
        det = np.empty((h, w), np.float32)
        chroma = np.empty((h, w, 3), np.float32)
        for r0 in range(0, h, step):
            for c0 in range(0, w, step):
                r1, c1 = min(h, r0 + step), min(w, c0 + step)
                layer = _photo_layer(_pick(rng, photos), r1 - r0, c1 - c0, rng, 1.0)
                d, c = _detail(layer, 4.0)
                det[r0:r1, c0:c1] = 1.3 * d + float(rng.normal(0.0, 0.8))
                chroma[r0:r1, c0:c1] = c
        det[::step] = -4.0
        det[:, ::step] = -4.0
    else:
        brushed = look == "brushed"
        layer = _photo_layer(_pick(rng, photos), h, w, rng, 0.8 if brushed else 1.0,
                             (1.0, 6.0) if brushed else (1.0, 1.0))
        det, chroma = _detail(layer, 20.0 if brushed else 4.0)
    img = np.asarray(base, np.float32)[None, None, :] * (1.0 + contrast * det[..., None]) + chroma_keep * chroma
    if look == "ceiling":  # suspended-ceiling board: 0.6 m tiles with dark joints
        step = int(round(0.6 * texels_per_m))
        img[::step] *= 0.55
        img[:, ::step] *= 0.55
    elif look == "brushed":  # cabinet doors: vertical seams every 0.3 m, a horizontal one at the top rows
        step = int(round(0.3 * texels_per_m))
        img[:, ::step] *= 0.35
    elif look == "brick":
        bh, bw = int(round(0.075 * texels_per_m)), int(round(0.225 * texels_per_m))
        img[::bh] = 0.75
        for r0 in range(0, h, bh):
            off = 0 if (r0 // bh) % 2 == 0 else bw // 2
            img[r0:r0 + bh, off::bw] = 0.75
    img = np.clip(img, 0.0, 1.0)
    if kind == "wall":
        _posters(img, texels_per_m, rng, photos, h / texels_per_m)
    return img.astype(np.float32)


def surface_texture(textures: str, texture_dir: Path | None, shape: tuple[int, int], rng: np.random.Generator,
                    material: str = "concrete", kind: str = "surface", texels_per_m: float = 200.0) -> np.ndarray:
    """A ``(h, w, 3)`` float32 BGR texture in ``[0, 1]`` for one surface.

    Parameters
    ----------
    textures : {"photo", "synthetic"}
        A resolved texture set (:func:`resolve_textures`).
    texture_dir : pathlib.Path or None
        The data folder of the photographs (``"photo"``).
    shape : (h, w)
        Texels; ``texels_per_m`` of them per metre of surface.
    rng : numpy.random.Generator
        Seeded per surface; the texture is a deterministic function of it (and of the photos).
    material : str
        A :data:`wsrn.world.MATERIALS` name (unknown ones look like concrete).
    kind : {"surface", "wall", "floor", "backdrop"}
        Walls get posters, the floor tiles; the backdrop is distant scenery.
    """
    h, w = shape
    if textures == "synthetic" or texture_dir is None:
        return cluttered_background((h, w), rng).astype(np.float32) / 255.0
    photos = [texture_dir / s for s in PHOTO_SOURCES if (texture_dir / s).is_file()]
    if not photos:
        raise VisionError(f"{texture_dir}: none of the photographs {', '.join(PHOTO_SOURCES)}")
    return _photo_texture(h, w, rng, material, texels_per_m, photos, kind)
