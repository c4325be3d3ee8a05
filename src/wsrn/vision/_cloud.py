"""Descriptor cloud: the multi-view set of descriptors an object's mote stores (SPEC §4).

SIFT/MoBIF stop matching beyond about 30° of out-of-plane rotation and beyond a couple of
metres of scale change, so an object is described by descriptors gathered from many views
(the paper: 18 directions 20–30° apart, at 1, 3 and 5 m). From photos, the farther distances
are *simulated* by rescaling each photo by ``distances[0] / d``. From every (view, distance)
image only the ``per_view`` most informative descriptors are kept, a descriptor too close
(L2) to one already kept is rejected, and the cloud stops growing at a byte budget (70 kB by
default, the paper's footprint; the mote's 1 MB external flash is the hard limit).

What "informative" means (``selection``)
----------------------------------------
``"response"``
    The detector's response (the contrast of the DoG extremum): strong extrema are the most
    repeatable under noise, blur and the rescaling that stands for distance.
``"spread"``
    Response with spatial non-maximum suppression: keypoints are taken by decreasing
    response, skipping any closer than ``SPREAD_RADIUS_FRACTION`` of the image's shorter side
    to one already taken, so that the kept descriptors cover the object's surface instead of
    crowding on one patch (a partly occluded object keeps some of them). The quota is filled
    by response if suppression leaves too few.
``"distinctive"``
    Within-view uniqueness: the L2 distance from a descriptor to its nearest neighbour among
    the other descriptors of the same image (larger is better, ties broken by response).
    Repeated patterns (a label's repeated letters, a grid) give descriptors that match each
    other and hence make ambiguous matches; this keeps the unambiguous ones.
``"trained"``
    Trained on synthetic robot frames of the object itself (the default with a plain
    background): candidates are every on-object descriptor of every (view, distance, blur)
    image *and* the on-object descriptors of ``TRAIN_CANDIDATE_FRAMES`` synthetic robot
    frames per view (the view shrunk to 0.5–1× its photo, turned a little, in synthetic
    clutter, a quarter hidden, half motion-blurred 3–15 px; positions mapped back to the
    photo). On ``train_frames`` further such frames per view (:func:`trained_wins`) a
    candidate *wins* a frame keypoint when it lies at the right place (the recognizer's pose
    tolerances) and is closer than the 0.8 ratio test allows against descriptors of synthetic
    clutter (standing for the other objects). The cloud takes candidates greedily by the
    wins they add to frames that have fewer than ``TRAIN_SATURATION`` won keypoints, then the
    other winners by wins, then fills up as ``"spread"``. Seeded; only the object's own photos.
``"clutter"``
    Survival in the robot's conditions (:func:`clutter_survival`): the view's object (cut
    out with :func:`object_mask`, so ``background_level`` is required) is pasted into
    random synthetic clutter at several scales (``clutter_scales``, farther than in the
    photo), and a keypoint scores the fraction of those frames in which it is re-detected
    at its place and its descriptor still wins the ratio test there. Outline keypoints and
    weak, fine-scale ones score low. Order: survival, then response, spatially spread as
    ``"spread"``. The clutter is seeded (``seed``), so the cloud is reproducible; it costs
    ``len(clutter_scales) * clutter_trials`` extra extractions per (view, distance) image.

Binary format (versions 1, 2 and 3, all integers little-endian)
---------------------------------------------------------------
``N`` descriptors, ``L`` name bytes, ``K`` virtual distances; ``D = 128``.

==============  ============  ===========  ====================================================
offset          size (bytes)  type         field
==============  ============  ===========  ====================================================
0               7             bytes        magic ``b"WSRNCLD"``
7               1             u8           version (``1``; ``2`` with a build record; ``3``
                                           with a build record and extension sections)
8               1             u8           flags (bit 0: keypoint block present)
9               1             u8           method (0 = ``"sift"``, 1 = ``"mobif"``)
10              2             u16          name length ``L`` (UTF-8 bytes)
12              4             u32          descriptor count ``N``
16              2             u16          descriptor length ``D`` (must be 128)
18              2             u16          number of views the cloud was built from
20              1             u8           number of virtual distances ``K``
21              1             u8           reserved (0)
22              12            3 × f32      object size (width, depth, height) in metres
34              4·K           K × f32      virtual distances in metres (tag ``t`` → entry t)
34+4K           L             bytes        object name, UTF-8
…               2 + R         u16 + bytes  versions 2, 3: build record length ``R``, then
                                           the record (UTF-8 JSON object)
…               N·D           N×D u8       descriptors, row-major
…               2·N           N × u16      view index of each descriptor
…               N             N × u8       distance tag of each descriptor
…               8·N or 0      N×4 f16      keypoint x, y, scale, angle (only if flags bit 0)
…               1             u8           version 3 only: number of sections ``S`` (≥ 1)
…               5 + Lₛ each   u8, u32, …   version 3 only: each section's tag, its length
                                           ``Lₛ`` and its ``Lₛ`` bytes (tags in increasing
                                           order, each at most once)
end − 4         4             u32          CRC-32 (zlib) of every byte before it
==============  ============  ===========  ====================================================

Section tag 1, the exemplar templates (:class:`ExemplarTemplates`; :mod:`wsrn.vision._exemplar`):
``T`` templates of ``n × n`` cells of ``F`` HOG features, ``b`` bits a value, ``P =
ceil(n·n·F·b / 8)`` bytes a template:

==============  ============  ===========  ====================================================
offset          size (bytes)  type         field (from the section's first byte)
==============  ============  ===========  ====================================================
0               1             u8           cells a side ``n``
1               1             u8           pixels a cell
2               1             u8           features a cell ``F``
3               1             u8           bits a value ``b`` (4 or 8)
4               2             u16          template count ``T``
6               2·T           T × u16      view index of each template
6 + 2T          4·T           T × f32      scale of each template (value = level × scale)
6 + 6T          P·T           u8           the levels, row-major (cell rows, cell columns,
                                           features); at 4 bits two a byte, the first in the
                                           low nibble
==============  ============  ===========  ====================================================

Total: ``38 + 4K + L + N·(D + 3) (+ 8N with keypoints)`` bytes (version 2: ``2 + R`` more,
about 250 for :func:`build_cloud`'s record; version 3: ``1 + Σ (5 + Lₛ)`` more, the exemplar
section ``6 + T·(6 + P)``: 11,982 bytes, 11,988 with its tag and length, for 12 templates of
8 × 8 × 31 at 4 bits); with
keypoints a descriptor costs 139 bytes, so 70 kB holds about 500 of them (131 B and about
530 without keypoints), or about 410 beside the exemplar templates.
Keypoint x, y and scale are in the pixels of the (rescaled) image the descriptor came from;
the angle is in degrees, as OpenCV reports it.

The build record (``DescriptorCloud.build``) says how the cloud was built: selection,
background level, virtual blur, per-view quota, the photos' SIFT contrast threshold, and what
the robot should do with its frames to match it (``frame_features``, ``min_inliers``,
``max_log_nfa``), which
:class:`~wsrn.vision.Recognizer` adopts when it is not told otherwise. A cloud without a
record is written as version 1, one without templates as version 2, byte for byte as before.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wsrn._cloud_defaults import (  # noqa: F401  (re-exported: the defaults' home)
    BUILD_DISTANCES_M,
    DEFAULT_BLUR_DIRECTIONS,
    DEFAULT_BUDGET_BYTES,
    DEFAULT_DISTANCES_M,
    DEFAULT_EXEMPLAR,
    DEFAULT_PER_VIEW,
    DEFAULT_VIRTUAL_BLUR_PX,
    FLASH_LIMIT_BYTES,
    PAPER_DISTANCES_M,
    SELECTIONS,
)
from wsrn.config import atomic_write
from wsrn.errors import WsrnError
from wsrn.vision._features import VisionError
from wsrn.vision._synthetic import (
    SILHOUETTE_CLOSE_FRACTION,
    cluttered_background,
    detect_plain_background,
    object_mask,
)

__all__ = [
    "CLOUD_MAGIC",
    "CLOUD_VERSION",
    "DESCRIPTOR_LENGTH",
    "DEFAULT_BUDGET_BYTES",
    "FLASH_LIMIT_BYTES",
    "DEFAULT_DISTANCES_M",
    "BUILD_DISTANCES_M",
    "PAPER_DISTANCES_M",
    "DEFAULT_VIRTUAL_BLUR_PX",
    "DEFAULT_BLUR_DIRECTIONS",
    "FRAME_FEATURES",
    "RECOMMENDED_MIN_INLIERS",
    "RECOMMENDED_MAX_LOG_NFA",
    "DEFAULT_PER_VIEW",
    "DEFAULT_SIMILARITY_THRESHOLD",
    "DEFAULT_SIZE_M",
    "MIN_VIEW_SIDE_PX",
    "SPREAD_RADIUS_FRACTION",
    "SELECTIONS",
    "METHODS",
    "SILHOUETTE_CLOSE_FRACTION",
    "CLUTTER_SCALES",
    "CLUTTER_TRIALS",
    "object_mask",
    "clutter_survival",
    "trained_wins",
    "TRAIN_FRAMES_PER_VIEW",
    "TRAIN_SCALES",
    "CloudError",
    "DescriptorCloud",
    "ExemplarTemplates",
    "SECTION_EXEMPLARS",
    "ExtractFn",
    "sift_extract",
    "build_cloud",
    "cloud_info",
    "cloud_nbytes",
]

CLOUD_MAGIC = b"WSRNCLD"
CLOUD_VERSION = 3
#: Versions this reader knows (1: no build record; 2: no sections).
CLOUD_VERSIONS = (1, 2, 3)
#: Extension section tags (version 3).
SECTION_EXEMPLARS = 1
DESCRIPTOR_LENGTH = 128
#: L2 distance between uint8 SIFT descriptors (norm ≈ 512) below which two are "the same";
#: matches of one physical point across 5° of rotation are typically 100–250 apart.
DEFAULT_SIMILARITY_THRESHOLD = 80.0
DEFAULT_SIZE_M = (0.1, 0.1, 0.1)
#: A rescaled view whose shorter side falls below this is skipped (SIFT finds nothing useful).
MIN_VIEW_SIDE_PX = 32
#: Non-maximum-suppression radius of ``"spread"``, as a fraction of the image's shorter side.
SPREAD_RADIUS_FRACTION = 0.08
#: ``"trained"`` selection: synthetic robot frames made of each view.
TRAIN_FRAMES_PER_VIEW = 8
#: ``"trained"``: the object's size in those frames relative to its photo (log-uniform range).
TRAIN_SCALES = (0.5, 1.0)
#: ``"trained"``: fraction of the object's box hidden by clutter in those frames.
TRAIN_OCCLUSION = 0.25
#: ``"trained"``: motion blur (pixels) of the blurred half of those frames.
TRAIN_BLUR_PX = (3.0, 15.0)
#: ``"trained"``: synthetic clutter frames whose descriptors stand for the other objects'.
TRAIN_NEGATIVE_FRAMES = 4
#: ``"trained"``: synthetic robot frames per view whose object keypoints become candidates.
TRAIN_CANDIDATE_FRAMES = 16
#: ``"trained"``: covered keypoints after which a training frame stops counting.
TRAIN_SATURATION = 6
#: ``"clutter"`` selection: scales (relative to the image) at which a view is pasted into clutter.
CLUTTER_SCALES = (1.0, 0.7, 0.5)
#: ``"clutter"`` selection: random clutter frames per scale.
CLUTTER_TRIALS = 2
METHODS = ("sift", "mobif")
#: The photos' SIFT parameters (:func:`sift_extract`: OpenCV's defaults), recorded in the cloud.
PHOTO_FEATURES = {"contrast_threshold": 0.04}
#: What the robot's frames should be extracted with to match a cloud built here (recorded in
#: the cloud, adopted by :class:`~wsrn.vision.Recognizer`): a lower DoG contrast threshold
#: than OpenCV's 0.04 keeps the low-contrast extrema of a small or blurred object
#: (docs/BENCHMARKS.md "Vision").
FRAME_FEATURES = {"contrast_threshold": 0.02}
#: Inliers a recognizer should ask for with these clouds (recorded; docs/BENCHMARKS.md "Vision"),
#: together with :data:`RECOMMENDED_MAX_LOG_NFA`: 3 pose-consistent inliers are a detection when
#: they are significant in their frame. Held-out rendered frames (``bench.render_threshold``'s,
#: 40 known + 40 unknown): top-1 / false 0.725 / 0.00 with 4 inliers, 0.775 / 0.125 with 3,
#: 0.80 / 0.05 with 3 and NFA ≤ 1, **0.80 / 0.00 with 3 and NFA ≤ 0.1**; ``bench.vision_robot``'s
#: development set: 0.26 / 0.00, 0.35 / 0.01, 0.35 / 0.00, 0.32 / 0.00.
RECOMMENDED_MIN_INLIERS = 3
#: The significance recorded with it (:func:`~wsrn.vision.log_nfa` ≤ this: NFA ≤ 0.1).
RECOMMENDED_MAX_LOG_NFA = -1.0

_FIXED_HEADER = struct.Struct("<7sBBBHIHHBB3f")  # 34 bytes
_CRC = struct.Struct("<I")
_FLAG_KEYPOINTS = 0x01
_U16_MAX = 0xFFFF
_GOLDEN = 0.6180339887498949  # fractional golden ratio: evenly spread blur directions

#: ``extract_fn(image) -> (keypoints (N,5) float32 [x, y, scale, angle, response], descriptors (N,128) uint8)``.
ExtractFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


class CloudError(WsrnError, ValueError):
    """Bytes that are not a valid descriptor cloud, or a cloud that cannot be built as asked.

    The message says what is wrong: bad magic, unsupported version, which field is
    truncated, expected vs. computed checksum, or which counts disagree.
    """


_SECTION_HEAD = struct.Struct("<BI")  # tag, length
_EXEMPLAR_HEAD = struct.Struct("<BBBBH")  # n, cell, features, bits, count
_EXEMPLAR_BITS = (4, 8)


@dataclass(eq=False)
class ExemplarTemplates:
    """The exemplar templates a cloud carries (section tag 1; :mod:`wsrn.vision._exemplar`):
    one quantised exemplar HOG feature ``x`` a view, ``x ≈ levels · scale``.

    Parameters
    ----------
    levels : numpy.ndarray
        ``(T, n, n, F)`` uint8, each below ``2 ** bits``.
    scale : numpy.ndarray
        ``(T,)`` float32, finite and > 0.
    view : numpy.ndarray
        ``(T,)`` uint16, the view each template was made from.
    cell : int
        HOG cell side in pixels.
    bits : int
        Bits a level on the wire (4 or 8).
    """

    levels: np.ndarray
    scale: np.ndarray
    view: np.ndarray
    cell: int = 8
    bits: int = 4

    def __post_init__(self) -> None:
        self.levels = np.ascontiguousarray(self.levels, dtype=np.uint8)
        self.scale = np.ascontiguousarray(self.scale, dtype=np.float32).reshape(-1)
        self.view = np.ascontiguousarray(self.view, dtype=np.uint16).reshape(-1)
        self.cell, self.bits = int(self.cell), int(self.bits)
        self._check()

    def _check(self) -> None:
        q = self.levels
        if q.ndim != 4 or q.shape[1] != q.shape[2] or not 1 <= q.shape[1] <= 255 or not 1 <= q.shape[3] <= 255:
            raise CloudError(f"exemplars: levels must be (T, n, n, F) with 1 <= n, F <= 255, got {q.shape}")
        t = q.shape[0]
        if not 1 <= t <= _U16_MAX:
            raise CloudError(f"exemplars: 1..65535 templates needed, got {t}")
        if self.scale.shape != (t,) or self.view.shape != (t,):
            raise CloudError(f"exemplars: {t} templates but {self.scale.shape[0]} scales and "
                             f"{self.view.shape[0]} views")
        if self.bits not in _EXEMPLAR_BITS:
            raise CloudError(f"exemplars: bits must be one of {_EXEMPLAR_BITS}, got {self.bits}")
        if not 1 <= self.cell <= 255:
            raise CloudError(f"exemplars: cell must be 1..255 px, got {self.cell}")
        if t and int(q.max()) >= 2 ** self.bits:
            raise CloudError(f"exemplars: level {int(q.max())} does not fit {self.bits} bits")
        if not (np.isfinite(self.scale).all() and (self.scale > 0).all()):
            raise CloudError("exemplars: every scale must be finite and > 0")

    @property
    def n_templates(self) -> int:
        return int(self.levels.shape[0])

    def _per_template(self) -> int:
        return (int(np.prod(self.levels.shape[1:])) * self.bits + 7) // 8

    @property
    def nbytes(self) -> int:
        """The section's payload bytes (without its 5-byte tag and length)."""
        return _EXEMPLAR_HEAD.size + self.n_templates * (6 + self._per_template())

    def features(self) -> list[np.ndarray]:
        """The dequantised ``x`` of each template, ``(n, n, F)`` float32."""
        return [q.astype(np.float32) * np.float32(s) for q, s in zip(self.levels, self.scale)]

    def to_bytes(self) -> bytes:
        t, n, _, f = self.levels.shape
        flat = self.levels.reshape(t, -1)
        if self.bits == 4:
            if flat.shape[1] % 2:
                flat = np.concatenate([flat, np.zeros((t, 1), np.uint8)], axis=1)
            packed = (flat[:, 0::2] | (flat[:, 1::2] << 4)).astype(np.uint8)
        else:
            packed = flat
        return b"".join([_EXEMPLAR_HEAD.pack(n, self.cell, f, self.bits, t), self.view.astype("<u2").tobytes(),
                         self.scale.astype("<f4").tobytes(), packed.tobytes()])

    @classmethod
    def from_bytes(cls, b: bytes, base: int = 0) -> ExemplarTemplates:
        """Parse a section's payload; ``base``: its offset in the cloud (for the messages).

        Raises
        ------
        CloudError
            A truncated field (named, with its offset), trailing bytes or bad values.
        """
        def need(fname: str, off: int, size: int) -> None:
            if len(b) < off + size:
                raise CloudError(f"truncated: field {fname!r} needs {size} bytes at offset {base + off}, "
                                 f"got {max(len(b) - off, 0)}")

        need("exemplars.header", 0, _EXEMPLAR_HEAD.size)
        n, cell, f, bits, t = _EXEMPLAR_HEAD.unpack_from(b, 0)
        if bits not in _EXEMPLAR_BITS:
            raise CloudError(f"exemplars: bits must be one of {_EXEMPLAR_BITS}, got {bits} at offset {base + 3}")
        if n < 1 or f < 1 or t < 1:
            raise CloudError(f"exemplars: n, features and count must be >= 1, got {n}, {f}, {t} at offset {base}")
        off = _EXEMPLAR_HEAD.size
        need("exemplars.view", off, 2 * t)
        view = np.frombuffer(b, dtype="<u2", count=t, offset=off).astype(np.uint16)
        off += 2 * t
        need("exemplars.scale", off, 4 * t)
        scale = np.frombuffer(b, dtype="<f4", count=t, offset=off).astype(np.float32)
        off += 4 * t
        values = n * n * f
        per = (values * bits + 7) // 8
        need("exemplars.levels", off, per * t)
        raw = np.frombuffer(b, dtype=np.uint8, count=per * t, offset=off).reshape(t, per)
        off += per * t
        if len(b) != off:
            raise CloudError(f"inconsistent counts: the exemplar section at offset {base} describes {off} bytes, "
                             f"has {len(b)}")
        if bits == 4:
            lv = np.empty((t, 2 * per), np.uint8)
            lv[:, 0::2] = raw & 0x0F
            lv[:, 1::2] = raw >> 4
            lv = lv[:, :values]
        else:
            lv = raw.copy()
        if not (np.isfinite(scale).all() and (scale > 0).all()):
            i = int(np.flatnonzero(~(np.isfinite(scale) & (scale > 0)))[0])
            raise CloudError(f"exemplars: scale[{i}] = {float(scale[i])!r} at offset {base + 6 + 2 * t + 4 * i} "
                             "is not finite and > 0")
        return cls(levels=lv.reshape(t, n, n, f), scale=scale, view=view, cell=cell, bits=bits)


def cloud_nbytes(count: int, name_len: int, n_distances: int, keypoints: bool = True,
                 record_len: int | None = None, sections: Sequence[int] = ()) -> int:
    """Serialized size in bytes of a cloud with the given counts.

    Parameters
    ----------
    count : int
        Number of descriptors ``N``.
    name_len : int
        Length of the UTF-8 name in bytes.
    n_distances : int
        Number of virtual distances ``K``.
    keypoints : bool
        Whether the keypoint block is present.
    record_len : int, optional
        Length of the build record in bytes (version 2); ``None``: no record (version 1).
    sections : sequence of int
        Payload lengths of the extension sections (version 3, which has a record).

    Returns
    -------
    int
        ``34 + 4K + L + N·(131 + 8·keypoints) + 4`` (``+ 2 + R`` with a record, ``+ 1 +
        Σ (5 + Lₛ)`` with sections).
    """
    per = DESCRIPTOR_LENGTH + 3 + (8 if keypoints else 0)
    extra = 0 if record_len is None else 2 + int(record_len)
    if len(sections):
        extra += 1 + sum(_SECTION_HEAD.size + int(v) for v in sections)
    return _FIXED_HEADER.size + 4 * n_distances + name_len + extra + per * count + _CRC.size


@dataclass(eq=False)
class DescriptorCloud:
    """The descriptors an object's mote stores, with the object's profile.

    Parameters
    ----------
    name : str
        Object name (UTF-8, at most 65535 bytes).
    size_m : tuple of float
        Object size (width, depth, height) in metres.
    descriptors : numpy.ndarray
        ``(N, 128)`` uint8.
    view_index : numpy.ndarray
        ``(N,)`` uint16, index of the source view of each descriptor.
    distance_tag : numpy.ndarray
        ``(N,)`` uint8, index into ``distances`` of the virtual distance.
    distances : tuple of float
        The virtual distances in metres.
    n_views : int
        Number of views the cloud was built from.
    keypoints : numpy.ndarray or None
        ``(N, 4)`` float32 ``x, y, scale, angle`` in the source image (stored as float16).
    method : str
        ``"sift"`` or ``"mobif"``.
    build : dict
        How the cloud was built (JSON-serialisable; see the module docstring); empty for a
        cloud of unknown origin (written as version 1).
    exemplars : ExemplarTemplates or None
        The exemplar templates (section tag 1; needs a build record: version 3).
    """

    name: str
    size_m: tuple[float, float, float]
    descriptors: np.ndarray
    view_index: np.ndarray
    distance_tag: np.ndarray
    distances: tuple[float, ...] = PAPER_DISTANCES_M
    n_views: int = 1
    keypoints: np.ndarray | None = None
    method: str = "sift"
    build: dict = field(default_factory=dict)
    exemplars: ExemplarTemplates | None = None

    def __post_init__(self) -> None:
        self.build = dict(self.build or {})
        self.size_m = tuple(float(v) for v in self.size_m)  # type: ignore[assignment]
        self.distances = tuple(float(v) for v in self.distances)
        self.descriptors = np.ascontiguousarray(self.descriptors, dtype=np.uint8)
        self.view_index = np.ascontiguousarray(self.view_index, dtype=np.uint16).reshape(-1)
        self.distance_tag = np.ascontiguousarray(self.distance_tag, dtype=np.uint8).reshape(-1)
        if self.keypoints is not None:
            self.keypoints = np.ascontiguousarray(self.keypoints, dtype=np.float32)
        self._check()

    def _check(self) -> None:
        if len(self.size_m) != 3:
            raise CloudError(f"inconsistent counts: size_m needs 3 values (w, d, h), got {len(self.size_m)}")
        if not all(math.isfinite(v) and 0 < v <= 100 for v in self.size_m):
            raise CloudError(f"size_m: every side must be in (0, 100] m, got {self.size_m}")
        if not all(math.isfinite(v) and 0 < v <= 1000 for v in self.distances):
            raise CloudError(f"distances: must be in (0, 1000] m, got {self.distances}")
        kp = self.keypoints
        if kp is not None and kp.ndim == 2 and kp.shape[1] == 4 and kp.shape[0]:
            bad = ~np.isfinite(kp).all(axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise CloudError(f"keypoints[{i}]: not finite ({kp[i].tolist()}); {int(bad.sum())} such keypoints")
            bad = (kp[:, 0] < 0) | (kp[:, 1] < 0) | (kp[:, 2] <= 0)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise CloudError(f"keypoints[{i}]: x, y must be >= 0 and the scale > 0, got {kp[i].tolist()}")
        if self.method not in METHODS:
            raise CloudError(f"unknown method {self.method!r}: expected one of {METHODS}")
        if self.exemplars is not None:
            if not isinstance(self.exemplars, ExemplarTemplates):
                raise CloudError(f"exemplars must be ExemplarTemplates, got {type(self.exemplars).__name__}")
            if not self.build:
                raise CloudError("exemplars need a build record (version 3)")
            ev = self.exemplars.view
            if ev.size and int(ev.max()) >= max(self.n_views, 1):
                raise CloudError(f"inconsistent counts: exemplar view {int(ev.max())} but only {self.n_views} views")
            if self.exemplars.nbytes > 0xFFFFFFFF:
                raise CloudError("the exemplar section is longer than 4 GB")
        if len(self.name.encode("utf-8")) > _U16_MAX:
            raise CloudError("name is longer than 65535 UTF-8 bytes")
        if len(self._record()) > _U16_MAX:
            raise CloudError("build record is longer than 65535 bytes")
        self.colour  # noqa: B018  (raises CloudError on a malformed colour model)
        d = self.descriptors
        if d.ndim != 2 or d.shape[1] != DESCRIPTOR_LENGTH:
            raise CloudError(f"inconsistent counts: descriptors must be (N, {DESCRIPTOR_LENGTH}), got {d.shape}")
        n = d.shape[0]
        if self.view_index.shape[0] != n:
            raise CloudError(f"inconsistent counts: {n} descriptors but {self.view_index.shape[0]} view indices")
        if self.distance_tag.shape[0] != n:
            raise CloudError(f"inconsistent counts: {n} descriptors but {self.distance_tag.shape[0]} distance tags")
        if self.keypoints is not None and self.keypoints.shape != (n, 4):
            raise CloudError(f"inconsistent counts: keypoints must be ({n}, 4), got {self.keypoints.shape}")
        if not 0 <= self.n_views <= _U16_MAX:
            raise CloudError(f"inconsistent counts: n_views must be in [0, 65535], got {self.n_views}")
        if not 1 <= len(self.distances) <= 255:
            raise CloudError(f"inconsistent counts: 1..255 distances needed, got {len(self.distances)}")
        if n and int(self.view_index.max()) >= self.n_views:
            raise CloudError(
                f"inconsistent counts: view index {int(self.view_index.max())} but only {self.n_views} views"
            )
        if n and int(self.distance_tag.max()) >= len(self.distances):
            raise CloudError(
                f"inconsistent counts: distance tag {int(self.distance_tag.max())} "
                f"but only {len(self.distances)} distances"
            )

    def __len__(self) -> int:
        return int(self.descriptors.shape[0])

    @property
    def colour(self) -> np.ndarray | None:
        """The object's colour model (:mod:`wsrn.vision._colour`: ``N_BINS`` probabilities)
        from the build record, ``None`` when the cloud has none.

        Raises
        ------
        CloudError
            A malformed ``"colour"`` entry.
        """
        from wsrn.vision._colour import model_from_record

        try:
            return model_from_record(self.build.get("colour"))
        except VisionError as exc:
            raise CloudError(str(exc)) from None

    def _record(self) -> bytes:
        if not self.build:
            return b""
        try:
            return json.dumps(self.build, sort_keys=True, separators=(",", ":")).encode("utf-8")
        except (TypeError, ValueError) as exc:
            raise CloudError(f"build record is not JSON-serialisable: {exc}") from None

    @property
    def nbytes(self) -> int:
        """Serialized size in bytes."""
        rec = self._record()
        return cloud_nbytes(len(self), len(self.name.encode("utf-8")), len(self.distances), self.keypoints is not None,
                            len(rec) if rec else None, self._sections())

    def _sections(self) -> tuple[int, ...]:
        return () if self.exemplars is None else (self.exemplars.nbytes,)

    @property
    def version(self) -> int:
        """The format version :meth:`to_bytes` writes: 1 without a build record, 2 with
        one, 3 with extension sections (the exemplar templates)."""
        return 3 if self.exemplars is not None else (2 if self.build else 1)

    def to_bytes(self) -> bytes:
        """Serialize to the versioned binary format (see the module docstring).

        Returns
        -------
        bytes
            The bytes that go into the mote's flash and over the air.
        """
        self._check()
        name_b = self.name.encode("utf-8")
        flags = _FLAG_KEYPOINTS if self.keypoints is not None else 0
        record = self._record()
        head = _FIXED_HEADER.pack(
            CLOUD_MAGIC,
            self.version,
            flags,
            METHODS.index(self.method),
            len(name_b),
            len(self),
            DESCRIPTOR_LENGTH,
            self.n_views,
            len(self.distances),
            0,
            *self.size_m,
        )
        parts = [
            head,
            np.asarray(self.distances, dtype="<f4").tobytes(),
            name_b,
            (struct.pack("<H", len(record)) + record) if record else b"",
            self.descriptors.tobytes(),
            self.view_index.astype("<u2").tobytes(),
            self.distance_tag.tobytes(),
        ]
        if self.keypoints is not None:
            parts.append(self.keypoints.astype("<f2").tobytes())
        if self.exemplars is not None:
            sec = self.exemplars.to_bytes()
            parts += [bytes([1]), _SECTION_HEAD.pack(SECTION_EXEMPLARS, len(sec)), sec]
        body = b"".join(parts)
        return body + _CRC.pack(zlib.crc32(body) & 0xFFFFFFFF)

    @classmethod
    def from_bytes(cls, b: bytes) -> DescriptorCloud:
        """Parse bytes written by :meth:`to_bytes`.

        Parameters
        ----------
        b : bytes
            The serialized cloud.

        Returns
        -------
        DescriptorCloud

        Raises
        ------
        CloudError
            Bad magic, unsupported version, truncated field (named), checksum mismatch
            (expected vs. got), or inconsistent counts.
        """
        b = bytes(b)
        if len(b) < len(CLOUD_MAGIC):
            raise CloudError(f"truncated: field 'magic' needs {len(CLOUD_MAGIC)} bytes at offset 0, got {len(b)}")
        if b[: len(CLOUD_MAGIC)] != CLOUD_MAGIC:
            raise CloudError(f"bad magic: expected {CLOUD_MAGIC!r}, got {b[: len(CLOUD_MAGIC)]!r}")
        # Fixed header, field by field so a truncation names the field.
        fields = [
            ("version", 1),
            ("flags", 1),
            ("method", 1),
            ("name_length", 2),
            ("count", 4),
            ("descriptor_length", 2),
            ("n_views", 2),
            ("n_distances", 1),
            ("reserved", 1),
            ("size_m", 12),
        ]
        off = len(CLOUD_MAGIC)
        for fname, size in fields:
            if len(b) < off + size:
                raise CloudError(f"truncated: field {fname!r} needs {size} bytes at offset {off}, got {len(b) - off}")
            if fname == "version" and b[off] not in CLOUD_VERSIONS:
                raise CloudError(f"unsupported version {b[off]}: this reader knows versions 1, 2 and 3")
            off += size
        (_, _, flags, method_code, name_len, count, dlen, n_views, n_dist, _reserved, *size_m) = (
            _FIXED_HEADER.unpack_from(b, 0)
        )
        if dlen != DESCRIPTOR_LENGTH:
            raise CloudError(f"inconsistent counts: descriptor length {dlen}, expected {DESCRIPTOR_LENGTH}")
        if method_code >= len(METHODS):
            raise CloudError(f"inconsistent counts: unknown method code {method_code}")
        has_kp = bool(flags & _FLAG_KEYPOINTS)
        version = b[len(CLOUD_MAGIC)]
        blocks = [
            ("distances", 4 * n_dist),
            ("name", name_len),
        ]
        spans: dict[str, tuple[int, int]] = {}
        for fname, size in blocks:
            if len(b) < off + size:
                raise CloudError(f"truncated: field {fname!r} needs {size} bytes at offset {off}, got {len(b) - off}")
            spans[fname] = (off, off + size)
            off += size
        if version >= 2:
            if len(b) < off + 2:
                raise CloudError(f"truncated: field 'record_length' needs 2 bytes at offset {off}, got {len(b) - off}")
            (rec_len,) = struct.unpack_from("<H", b, off)
            off += 2
            blocks = [("record", rec_len)]
        else:
            blocks = []
        blocks += [
            ("descriptors", count * DESCRIPTOR_LENGTH),
            ("view_index", 2 * count),
            ("distance_tag", count),
        ]
        if has_kp:
            blocks.append(("keypoints", 8 * count))
        for fname, size in blocks:
            if len(b) < off + size:
                raise CloudError(f"truncated: field {fname!r} needs {size} bytes at offset {off}, got {len(b) - off}")
            spans[fname] = (off, off + size)
            off += size
        sections: dict[int, tuple[int, int]] = {}
        if version >= 3:
            if len(b) < off + 1:
                raise CloudError(f"truncated: field 'section_count' needs 1 bytes at offset {off}, got {len(b) - off}")
            n_sec = b[off]
            if n_sec < 1:
                raise CloudError(f"inconsistent counts: version 3 with 0 sections at offset {off}")
            off += 1
            last = 0
            for _ in range(n_sec):
                if len(b) < off + _SECTION_HEAD.size:
                    raise CloudError(f"truncated: field 'section_header' needs {_SECTION_HEAD.size} bytes at offset "
                                     f"{off}, got {len(b) - off}")
                tag, length = _SECTION_HEAD.unpack_from(b, off)
                if tag != SECTION_EXEMPLARS:
                    raise CloudError(f"unknown section tag {tag} at offset {off}: this reader knows tag "
                                     f"{SECTION_EXEMPLARS} (exemplars)")
                if tag <= last:
                    raise CloudError(f"section tag {tag} at offset {off} repeated or out of order")
                last = tag
                off += _SECTION_HEAD.size
                if len(b) < off + length + _CRC.size:
                    raise CloudError(f"truncated: field 'section {tag}' needs {length} bytes at offset {off}, "
                                     f"got {max(len(b) - off - _CRC.size, 0)}")
                sections[tag] = (off, off + length)
                off += length
        if len(b) < off + _CRC.size:
            raise CloudError(f"truncated: field 'crc32' needs {_CRC.size} bytes at offset {off}, got {len(b) - off}")
        spans["crc32"] = (off, off + _CRC.size)
        off += _CRC.size
        if len(b) != off:
            raise CloudError(f"inconsistent counts: header describes {off} bytes, got {len(b)} ({len(b) - off} extra)")
        (expected,) = _CRC.unpack_from(b, off - _CRC.size)
        got = zlib.crc32(b[: off - _CRC.size]) & 0xFFFFFFFF
        if expected != got:
            raise CloudError(f"checksum mismatch: stored CRC-32 0x{expected:08x}, computed 0x{got:08x}")

        def block(fname: str) -> bytes:
            s, e = spans[fname]
            return b[s:e]

        try:
            name = block("name").decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CloudError(f"name is not valid UTF-8: {exc}") from None
        distances = tuple(float(v) for v in np.frombuffer(block("distances"), dtype="<f4"))
        desc = np.frombuffer(block("descriptors"), dtype=np.uint8).reshape(count, DESCRIPTOR_LENGTH).copy()
        views = np.frombuffer(block("view_index"), dtype="<u2").astype(np.uint16)
        tags = np.frombuffer(block("distance_tag"), dtype=np.uint8).copy()
        kps = None
        if has_kp:
            kps = np.frombuffer(block("keypoints"), dtype="<f2").reshape(count, 4).astype(np.float32)
        exemplars = None
        if SECTION_EXEMPLARS in sections:
            s0, s1 = sections[SECTION_EXEMPLARS]
            exemplars = ExemplarTemplates.from_bytes(b[s0:s1], s0)
        build: dict = {}
        if "record" in spans:
            try:
                build = json.loads(block("record").decode("utf-8"))
            except (UnicodeDecodeError, ValueError) as exc:
                raise CloudError(f"build record is not valid UTF-8 JSON: {exc}") from None
            if not isinstance(build, dict):
                raise CloudError("build record is not a JSON object")
        return cls(
            name=name,
            size_m=tuple(size_m),  # type: ignore[arg-type]
            descriptors=desc,
            view_index=views,
            distance_tag=tags,
            distances=distances,
            n_views=n_views,
            keypoints=kps,
            method=METHODS[method_code],
            build=build,
            exemplars=exemplars,
        )

    def save(self, path: str | Path) -> None:
        """Write the cloud to ``path`` atomically (temp file + rename)."""
        atomic_write(path, self.to_bytes())

    @classmethod
    def load(cls, path: str | Path) -> DescriptorCloud:
        """Read a cloud written by :meth:`save`.

        Raises
        ------
        CloudError
            If the file is not a valid cloud; the message starts with the path.
        """
        try:
            data = Path(path).read_bytes()
        except OSError as exc:
            raise CloudError(f"{path}: cannot read the cloud file ({exc.strerror or exc})") from None
        try:
            return cls.from_bytes(data)
        except CloudError as exc:
            raise CloudError(f"{path}: {exc}") from None


# --------------------------------------------------------------------------- extraction


def sift_extract(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run OpenCV SIFT on an image.

    Parameters
    ----------
    image : numpy.ndarray
        ``(H, W)`` grey or ``(H, W, 3)`` BGR uint8 image.

    Returns
    -------
    keypoints : numpy.ndarray
        ``(N, 5)`` float32 ``x, y, scale (size), angle (degrees), response``.
    descriptors : numpy.ndarray
        ``(N, 128)`` uint8.
    """
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    kps, desc = cv2.SIFT_create().detectAndCompute(img, None)
    if desc is None or not kps:
        return np.zeros((0, 5), np.float32), np.zeros((0, DESCRIPTOR_LENGTH), np.uint8)
    kp = np.array([(k.pt[0], k.pt[1], k.size, k.angle, k.response) for k in kps], dtype=np.float32)
    return kp, np.clip(np.rint(desc), 0, 255).astype(np.uint8)


def _on_object(img: np.ndarray, kp: np.ndarray, level: int, margin: float) -> np.ndarray:
    """Keypoints whose support disc (``margin * size``) lies inside the object's silhouette."""
    import cv2

    fg = object_mask(img, level)
    dist = cv2.distanceTransform(fg.astype(np.uint8), cv2.DIST_L2, 3)
    x = np.clip(np.rint(kp[:, 0]).astype(int), 0, img.shape[1] - 1)
    y = np.clip(np.rint(kp[:, 1]).astype(int), 0, img.shape[0] - 1)
    return dist[y, x] >= margin * kp[:, 2]


def _rescale(image: np.ndarray, factor: float) -> np.ndarray:
    import cv2

    if factor == 1.0:
        return image
    h, w = image.shape[:2]
    size = (max(1, round(w * factor)), max(1, round(h * factor)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def clutter_survival(
    image: np.ndarray,
    kp: np.ndarray,
    desc: np.ndarray,
    level: int,
    extract_fn: ExtractFn | None = None,
    scales: Sequence[float] = CLUTTER_SCALES,
    trials: int = CLUTTER_TRIALS,
    rng: np.random.Generator | int | None = 0,
    ratio: float = 0.8,
    min_side_px: int = MIN_VIEW_SIDE_PX,
) -> np.ndarray:
    """How often each keypoint of a photo is re-detected and matched when the object is in clutter.

    The robot sees the object farther away and on a cluttered background, not on the
    photo's black one: keypoints on the outline change (their support straddles the
    background) and weak ones vanish when the object shrinks. So the photo's object
    (:func:`object_mask`) is pasted into ``trials`` random cluttered frames at each scale of
    ``scales``, features are extracted there, and a keypoint *survives* one trial when its
    descriptor's nearest frame descriptor passes the ratio test against the second nearest
    and lies where the keypoint should be: within ``max(2, 0.5 * size)`` pixels (the
    predicted size) of its predicted position, with a size within half an octave of the
    predicted one.

    Parameters
    ----------
    image : numpy.ndarray
        The photo (grey or BGR uint8), object on a plain dark background.
    kp : numpy.ndarray
        ``(N, 5)`` keypoints of ``image`` (``x, y, size, angle, response``).
    desc : numpy.ndarray
        ``(N, 128)`` their descriptors.
    level : int
        Background level of :func:`object_mask`.
    extract_fn : callable, optional
        The extractor (default :func:`sift_extract`).
    scales : sequence of float
        Paste scales (``< 1``: farther than in the photo); a scale that makes the shorter
        side smaller than ``min_side_px`` is skipped.
    trials : int
        Clutter frames per scale.
    rng : numpy.random.Generator or int, optional
        Randomness of the clutter (a fixed seed makes the cloud reproducible).
    ratio : float
        Ratio-test threshold in ``(0, 1]``.
    min_side_px : int
        See ``scales``.

    Returns
    -------
    numpy.ndarray
        ``(N,)`` float in ``[0, 1]``: the fraction of (scale, trial) frames in which the
        keypoint survived; zeros when no scale is usable.

    Raises
    ------
    CloudError
        Bad parameters.
    """
    import cv2

    if trials < 1:
        raise CloudError(f"clutter trials must be >= 1, got {trials}")
    if not scales or any(not (np.isfinite(s_) and s_ > 0) for s_ in scales):
        raise CloudError(f"clutter scales must be positive numbers, got {tuple(scales)!r}")
    if not 0.0 < ratio <= 1.0:
        raise CloudError(f"ratio must be in (0, 1], got {ratio}")
    kp = np.asarray(kp, dtype=np.float32).reshape(-1, 5)
    desc = np.asarray(desc, dtype=np.uint8).reshape(-1, DESCRIPTOR_LENGTH)
    n = kp.shape[0]
    hits = np.zeros(n, dtype=np.float64)
    if n == 0:
        return hits
    extract = extract_fn if extract_fn is not None else sift_extract
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    img = np.asarray(image)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    fg = object_mask(img, level).astype(np.float32)
    h, w = img.shape[:2]
    query = desc.astype(np.float32)
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    done = 0
    for s_ in scales:
        size = (max(1, round(w * s_)), max(1, round(h * s_)))
        if min(size) < min_side_px:
            continue
        interp = cv2.INTER_AREA if s_ < 1 else cv2.INTER_LINEAR
        obj = cv2.resize(img, size, interpolation=interp)
        m = cv2.resize(fg, size, interpolation=interp) >= 0.5
        pad = max(8, min(size) // 4)
        # predicted position / size of each photo keypoint in the frame (pixel centres)
        px = (kp[:, 0] + 0.5) * (size[0] / w) - 0.5 + pad
        py = (kp[:, 1] + 0.5) * (size[1] / h) - 0.5 + pad
        psize = kp[:, 2] * s_
        for _ in range(int(trials)):
            frame = cluttered_background((size[1] + 2 * pad, size[0] + 2 * pad), g)
            region = frame[pad : pad + size[1], pad : pad + size[0]]
            region[m] = obj[m]
            fkp, fdesc = extract(frame)
            fkp = np.asarray(fkp, dtype=np.float32).reshape(-1, 5)
            done += 1
            if fkp.shape[0] < 2:
                continue
            for q, pair in enumerate(matcher.knnMatch(query, np.asarray(fdesc, dtype=np.float32), k=2)):
                if len(pair) < 2 or not pair[0].distance < ratio * pair[1].distance:
                    continue
                f = fkp[pair[0].trainIdx]
                tol = max(2.0, 0.5 * float(psize[q]))
                if (
                    np.hypot(f[0] - px[q], f[1] - py[q]) <= tol
                    and abs(np.log2(max(float(f[2]), 1e-3) / max(float(psize[q]), 1e-3))) <= 0.5
                ):
                    hits[q] += 1.0
    return hits / done if done else hits


# --------------------------------------------------------------------------- selection


def _select(
    kp: np.ndarray,
    desc: np.ndarray,
    k: int,
    selection: str,
    shape: tuple[int, ...],
    survival: np.ndarray | None = None,
) -> np.ndarray:
    """Indices of the ``k`` most informative descriptors, best first.

    ``survival`` (``"clutter"`` only) is :func:`clutter_survival`'s score; the order is by
    survival, then response, with the spatial suppression of ``"spread"``.
    """
    n = desc.shape[0]
    if n == 0 or k <= 0:
        return np.zeros(0, dtype=np.intp)
    response = kp[:, 4].astype(np.float64)
    by_response = np.lexsort((np.arange(n), -response))
    if selection == "response":
        return by_response[:k]
    if selection in ("spread", "clutter"):
        if selection == "clutter":
            if survival is None or survival.shape != (n,):
                raise CloudError("selection 'clutter' needs one survival score per keypoint")
            by_response = np.lexsort((np.arange(n), -response, -np.asarray(survival, dtype=np.float64)))
        radius = SPREAD_RADIUS_FRACTION * min(shape[0], shape[1])
        taken: list[int] = []
        rest: list[int] = []
        for i in by_response:
            if len(taken) >= k:
                break
            if taken:
                dxy = kp[taken, :2] - kp[i, :2]
                if np.min(np.einsum("ij,ij->i", dxy, dxy)) < radius * radius:
                    rest.append(int(i))
                    continue
            taken.append(int(i))
        out = taken + rest[: max(0, k - len(taken))]
        return np.asarray(out, dtype=np.intp)
    if selection == "distinctive":
        if n == 1:
            return np.zeros(1, dtype=np.intp)
        f = desc.astype(np.float32)
        sq = np.einsum("ij,ij->i", f, f)
        d2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * (f @ f.T), 0.0)
        np.fill_diagonal(d2, np.inf)
        uniqueness = np.sqrt(d2.min(axis=1))
        return np.lexsort((np.arange(n), -response, -uniqueness))[:k]
    raise CloudError(f"unknown selection {selection!r}: expected one of {SELECTIONS}")


# --------------------------------------------------------------------------- trained selection


def _training_frame(
    photo: np.ndarray,
    fg: np.ndarray,
    g: np.random.Generator,
    scales: tuple[float, float],
    occlusion: float,
    blur_px: tuple[float, float],
    blur_share: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One synthetic robot frame of a photo: ``(frame, A, visible)``, ``A`` the 2x3 photo-to-frame
    map, ``visible`` the object's unoccluded pixels.

    The object (``fg``, its silhouette) is shrunk to a random scale in ``scales`` (log-uniform),
    turned by up to ±15° in the image plane and squashed horizontally by up to 20 % (a small
    out-of-plane turn), pasted into synthetic clutter (:func:`cluttered_background`) with a
    margin of half its size, ``occlusion`` of its box covered by fresh clutter, and with
    probability ``blur_share`` motion-blurred by a length in ``blur_px`` in a random direction.
    """
    import cv2

    from wsrn.vision._features import apply_motion_blur

    if photo.ndim == 2:
        photo = cv2.cvtColor(photo, cv2.COLOR_GRAY2BGR)
    elif photo.shape[2] == 4:
        photo = cv2.cvtColor(photo, cv2.COLOR_BGRA2BGR)
    h, w = photo.shape[:2]
    s = float(np.exp(g.uniform(np.log(scales[0]), np.log(scales[1]))))
    size = (max(1, round(w * s)), max(1, round(h * s)))
    obj = cv2.resize(photo, size, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    m = cv2.resize(fg.astype(np.float32), size, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    sx, sy = size[0] / w, size[1] / h
    pad = max(8, max(size) // 2)
    fw, fh = size[0] + 2 * pad, size[1] + 2 * pad
    rot = np.radians(g.uniform(-15.0, 15.0))
    squash = float(g.uniform(0.8, 1.0))
    c, sn = np.cos(rot), np.sin(rot)
    lin = np.array([[c, -sn], [sn, c]]) @ np.diag([squash, 1.0])
    centre = np.array([(size[0] - 1) / 2.0, (size[1] - 1) / 2.0])
    t = np.array([(fw - 1) / 2.0, (fh - 1) / 2.0]) - lin @ centre
    warp = np.hstack([lin, t[:, None]])
    frame = cluttered_background((fh, fw), g)
    wobj = cv2.warpAffine(obj, warp, (fw, fh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    wm = cv2.warpAffine(m, warp, (fw, fh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT) >= 0.5
    frame[wm] = wobj[wm]
    if occlusion > 0 and wm.any():
        ys, xs = np.nonzero(wm)
        x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
        bw, bh = x1 - x0, y1 - y0
        area = occlusion * bw * bh
        aspect = float(g.uniform(0.5, 2.0))
        ow = int(np.clip(round(np.sqrt(area * aspect)), 1, bw))
        oh = int(np.clip(round(area / max(ow, 1)), 1, bh))
        ox, oy = x0 + int(g.integers(0, bw - ow + 1)), y0 + int(g.integers(0, bh - oh + 1))
        frame[oy : oy + oh, ox : ox + ow] = cluttered_background((oh, ow), g)
        wm[oy : oy + oh, ox : ox + ow] = False
    if g.uniform() < blur_share:
        frame = apply_motion_blur(frame, float(g.uniform(*blur_px)), float(g.uniform(0.0, np.pi)))
    # photo pixel -> resized pixel (pixel centres) -> frame
    pre = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5]])
    a = np.vstack([warp, [0.0, 0.0, 1.0]]) @ np.vstack([pre, [0.0, 0.0, 1.0]])
    return frame, a[:2], wm


def _frame_candidates(
    views: Sequence[np.ndarray],
    level: int,
    frame_extract: ExtractFn,
    frames_per_view: int,
    g: np.random.Generator,
    margin: float = 1.0,
) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray, float]]:
    """Candidate descriptors taken from synthetic robot frames of each view.

    The descriptors a robot computes on a small, blurred, partly hidden object differ from
    the photo's; so frames like the robot's (:func:`_training_frame`) are made of each view
    and their keypoints whose support lies on the visible object become candidates too, their
    position, size and orientation mapped back into the photo's pixels.

    Returns
    -------
    list of (view, kp (n, 4) x, y, size, angle in photo pixels, desc (n, 128), frame scale)
    """
    import cv2

    out = []
    for vi, photo in enumerate(views):
        photo = np.asarray(photo)
        fg = object_mask(photo, level)
        for _ in range(int(frames_per_view)):
            frame, a, vis = _training_frame(photo, fg, g, TRAIN_SCALES, TRAIN_OCCLUSION, TRAIN_BLUR_PX, 0.5)
            fkp, fdesc = frame_extract(frame)
            fkp = np.asarray(fkp, dtype=np.float32).reshape(-1, 5)
            fdesc = np.asarray(fdesc, dtype=np.uint8).reshape(-1, DESCRIPTOR_LENGTH)
            if not len(fkp):
                continue
            dist = cv2.distanceTransform(vis.astype(np.uint8), cv2.DIST_L2, 3)
            x = np.clip(np.rint(fkp[:, 0]).astype(int), 0, vis.shape[1] - 1)
            y = np.clip(np.rint(fkp[:, 1]).astype(int), 0, vis.shape[0] - 1)
            keep = dist[y, x] >= margin * fkp[:, 2]
            if not keep.any():
                continue
            fkp, fdesc = fkp[keep], fdesc[keep]
            s = float(np.sqrt(abs(np.linalg.det(a[:, :2]))))
            rot = float(np.degrees(np.arctan2(a[1, 0], a[0, 0])))
            inv = np.linalg.inv(a[:, :2])
            xy = (fkp[:, :2].astype(np.float64) - a[:, 2]) @ inv.T
            kp4 = np.column_stack([xy, fkp[:, 2] / s, (fkp[:, 3] - rot) % 360.0]).astype(np.float64)
            out.append((vi, kp4, fdesc, s))
    return out


def trained_wins(
    views: Sequence[np.ndarray],
    pool_view: np.ndarray,
    pool_xy: np.ndarray,
    pool_size: np.ndarray,
    pool_angle: np.ndarray,
    pool_desc: np.ndarray,
    level: int,
    frame_extract: ExtractFn,
    frames_per_view: int = TRAIN_FRAMES_PER_VIEW,
    scales: tuple[float, float] = TRAIN_SCALES,
    occlusion: float = TRAIN_OCCLUSION,
    blur_px: tuple[float, float] = TRAIN_BLUR_PX,
    blur_share: float = 0.5,
    negatives: np.ndarray | None = None,
    ratio: float = 0.8,
    rng: np.random.Generator | int | None = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which candidate descriptors win correct matches in synthetic robot frames of their own views.

    For every view, ``frames_per_view`` frames are made (:func:`_training_frame`: the object
    shrunk to ``scales`` of its photo, turned a little, in synthetic clutter, ``occlusion`` of it
    hidden, half of them motion-blurred) and their features extracted with ``frame_extract``
    (what the robot will use). A candidate ``c`` of that view *wins* a frame keypoint ``f``
    when ``f`` lies where ``c`` should be (within ``max(2.5, 6 s)`` pixels of its mapped
    position, ``s`` the frame's scale; size within 0.6 octave, orientation within 30°: the
    recognizer's pose tolerances) and ``d(f, c) < ratio * d(f, negatives)``: closer than the
    ratio test allows against descriptors of other things (``negatives``: descriptors of
    synthetic clutter standing for the other objects' clouds). Only a cloud's own views are
    used; the frames are seeded (``rng``).

    Returns
    -------
    frame_of_event, keypoint_of_event, candidate_of_event : numpy.ndarray
        One entry per win: the training frame's index, the frame keypoint's index (unique
        across frames), the candidate's index.
    """
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    cand = np.asarray(pool_desc, dtype=np.float32)
    csq = np.einsum("ij,ij->i", cand, cand)
    neg = None if negatives is None or len(negatives) == 0 else np.asarray(negatives, dtype=np.float32)
    nsq = None if neg is None else np.einsum("ij,ij->i", neg, neg)
    ev_t: list[np.ndarray] = []
    ev_f: list[np.ndarray] = []
    ev_c: list[np.ndarray] = []
    t = 0
    f_off = 0
    for vi, photo in enumerate(views):
        photo = np.asarray(photo)
        rows = np.flatnonzero(pool_view == vi)
        fg = object_mask(photo, level)
        for _ in range(int(frames_per_view)):
            frame, a, _ = _training_frame(photo, fg, g, scales, occlusion, blur_px, blur_share)
            fkp, fdesc = frame_extract(frame)
            fkp = np.asarray(fkp, dtype=np.float32).reshape(-1, 5)
            fd = np.asarray(fdesc, dtype=np.float32).reshape(-1, DESCRIPTOR_LENGTH)
            nf = fkp.shape[0]
            if nf and rows.size:
                s = float(np.sqrt(abs(np.linalg.det(a[:, :2]))))
                rot = float(np.degrees(np.arctan2(a[1, 0], a[0, 0])))
                fsq = np.einsum("ij,ij->i", fd, fd)
                if neg is not None:
                    dn2 = np.maximum(fsq[:, None] + nsq[None, :] - 2.0 * (fd @ neg.T), 0.0).min(1)
                else:
                    dn2 = np.full(nf, np.inf)
                dc2 = np.maximum(fsq[:, None] + csq[None, rows] - 2.0 * (fd @ cand[rows].T), 0.0)
                ok = dc2 < (ratio * ratio) * dn2[:, None]
                pxy = pool_xy[rows] @ a[:, :2].T + a[:, 2]
                dxy = fkp[:, None, :2] - pxy[None, :, :]
                tol = max(2.5, 6.0 * s)
                ok &= np.einsum("ijk,ijk->ij", dxy, dxy) <= tol * tol
                ls = np.log2(np.maximum(fkp[:, None, 2], 1e-3) / np.maximum(s * pool_size[rows][None, :], 1e-3))
                ok &= np.abs(ls) < 0.6
                dang = (fkp[:, None, 3] - pool_angle[rows][None, :] - rot + 180.0) % 360.0 - 180.0
                ok &= np.abs(dang) < 30.0
                fi, ci = np.nonzero(ok)
                ev_t.append(np.full(fi.size, t, dtype=np.int64))
                ev_f.append(fi.astype(np.int64) + f_off)
                ev_c.append(rows[ci].astype(np.int64))
            f_off += nf
            t += 1
    if not ev_t:
        z = np.zeros(0, dtype=np.int64)
        return z, z, z
    return np.concatenate(ev_t), np.concatenate(ev_f), np.concatenate(ev_c)


def _greedy_cover(
    ev_t: np.ndarray, ev_f: np.ndarray, ev_c: np.ndarray, n_cand: int, saturation: int = TRAIN_SATURATION
) -> list[int]:
    """Candidates in greedy order of the correct matches they add to frames not yet saturated.

    A frame keypoint counts once (the first chosen candidate that wins it covers it) and a
    frame stops counting once ``saturation`` of its keypoints are covered: the recognizer
    needs a few inliers in many frames, not many in a few. Stops when nothing adds any.
    """
    if ev_c.size == 0:
        return []
    _, f_idx = np.unique(ev_f, return_inverse=True)
    t_of_f = np.zeros(int(f_idx.max()) + 1, dtype=np.int64)
    t_of_f[f_idx] = ev_t
    n_t = int(ev_t.max()) + 1
    # events grouped by candidate
    order = np.argsort(ev_c, kind="stable")
    c_sorted, f_sorted = ev_c[order], f_idx[order]
    starts = np.searchsorted(c_sorted, np.arange(n_cand + 1))
    covered_f = np.zeros(t_of_f.size, dtype=bool)
    covered_t = np.zeros(n_t, dtype=np.int64)
    gain = np.bincount(ev_c, minlength=n_cand).astype(np.float64)
    # lazy greedy: gains only shrink, so a stale gain is an upper bound
    import heapq

    heap = [(-gain[c], int(c)) for c in np.flatnonzero(gain > 0)]
    heapq.heapify(heap)
    out: list[int] = []
    while heap:
        neg_g, c = heapq.heappop(heap)
        fs = f_sorted[starts[c] : starts[c + 1]]
        fs = fs[~covered_f[fs]]
        fs = fs[covered_t[t_of_f[fs]] < saturation]
        g_now = float(fs.size)
        if g_now <= 0:
            continue
        if heap and g_now < -heap[0][0]:
            heapq.heappush(heap, (-g_now, c))
            continue
        out.append(c)
        # a frame keypoint can be won by several candidates: cover it once; cap each frame
        for f in fs:
            t = t_of_f[f]
            if covered_t[t] < saturation:
                covered_f[f] = True
                covered_t[t] += 1
    # then the other winners, most wins first
    rest = np.setdiff1d(np.flatnonzero(np.bincount(ev_c, minlength=n_cand) > 0), np.asarray(out, dtype=np.int64))
    wins = np.bincount(ev_c, minlength=n_cand)
    out.extend(int(c) for c in rest[np.argsort(-wins[rest], kind="stable")])
    return out


# --------------------------------------------------------------------------- builder


def build_cloud(
    views: Sequence[np.ndarray],
    name: str,
    size_m: tuple[float, float, float] = DEFAULT_SIZE_M,
    distances: Sequence[float] = DEFAULT_DISTANCES_M,
    per_view: int = DEFAULT_PER_VIEW,
    budget_bytes: int = DEFAULT_BUDGET_BYTES,
    similarity_threshold: float = DEFAULT_SIMILARITY_THRESHOLD,
    selection: str = "auto",
    extract_fn: ExtractFn | None = None,
    method: str = "sift",
    keep_keypoints: bool = True,
    min_side_px: int = MIN_VIEW_SIDE_PX,
    background_level: int | str | None = "auto",
    object_margin: float = 1.0,
    clutter_scales: Sequence[float] = CLUTTER_SCALES,
    clutter_trials: int = CLUTTER_TRIALS,
    virtual_blur_px: float | Sequence[float] = DEFAULT_VIRTUAL_BLUR_PX,
    virtual_blur_directions: int = DEFAULT_BLUR_DIRECTIONS,
    seed: int = 0,
    train_frames: int = TRAIN_FRAMES_PER_VIEW,
    colour: bool = True,
    exemplar: bool = DEFAULT_EXEMPLAR,
) -> DescriptorCloud:
    """Build an object's descriptor cloud from photos of it.

    Every view is taken as seen from ``distances[0]``; a farther distance ``d`` is simulated
    by rescaling the photo by ``distances[0] / d`` (skipped when the shorter side would fall
    below ``min_side_px``). From each (view, distance) image the ``per_view`` most
    informative descriptors are chosen (see ``selection`` in the module docstring). They are
    then added rank by rank across all images (every image's best one first, then every
    image's second best, ...; within a rank all views at the nearest distance, then all at
    the next), so that a binding budget cuts the least informative ones evenly over the
    directions rather than dropping the last views. A descriptor closer than
    ``similarity_threshold`` (L2) to one already in the cloud is rejected; adding stops when
    the serialized size would exceed ``budget_bytes``.

    Parameters
    ----------
    views : sequence of numpy.ndarray
        Photos of the object (grey or BGR uint8), one per direction; one view is allowed.
    name : str
        Object name.
    size_m : tuple of float
        Object size (width, depth, height) in metres.
    distances : sequence of float
        Virtual distances in metres, nearest first (the photos stand for ``distances[0]``).
    per_view : int
        Descriptors kept per (view, distance) image.
    budget_bytes : int
        Serialized-size budget; at most :data:`FLASH_LIMIT_BYTES`.
    similarity_threshold : float
        L2 distance below which a descriptor duplicates one already kept (0 disables).
    selection : {"auto", "response", "distinctive", "spread", "clutter", "trained"}
        What "informative" means. ``"auto"`` (default): ``"trained"`` when the photos have a
        plain background (``background_level`` given or detected), else ``"spread"`` (the
        best measured of each kind, docs/BENCHMARKS.md "Vision"). ``"clutter"``: the keypoints that best survive a paste
        of the view into synthetic clutter at ``clutter_scales`` (:func:`clutter_survival`),
        then by response, spatially spread as ``"spread"``; it needs ``background_level``
        (the photo's plain background tells what the object is).
    extract_fn : callable, optional
        ``image -> (keypoints (N,5) float32, descriptors (N,128) uint8)``; default
        :func:`sift_extract`.
    method : {"sift", "mobif"}
        Recorded in the cloud (which extractor ``extract_fn`` stands for).
    keep_keypoints : bool
        Store the keypoint block (8 bytes a descriptor).
    background_level : int, "auto" or None
        The photos show the object on a plain dark background (COIL-style): pixels at or
        below this level in every channel are background. ``"auto"`` (default): detected
        from the photos' borders (:func:`~wsrn.vision._synthetic.detect_plain_background`; ``None`` when
        they are not plain); ``None``: no plain background. Keypoints whose support (a disc of
        ``object_margin`` times their size) reaches the background are dropped: they describe
        the outline against that background, which a cluttered scene will not reproduce.
    object_margin : float
        See ``background_level``.
    clutter_scales : sequence of float
        ``"clutter"`` selection: paste scales relative to each (rescaled) view.
    clutter_trials : int
        ``"clutter"`` selection: clutter frames per scale.
    virtual_blur_px : float or sequence of float
        Motion blur the robot's frames are expected to have, in photo pixels (one length or
        several; default :data:`DEFAULT_VIRTUAL_BLUR_PX`, 6 px; 0: none). Like the
        virtual distances, each (view, distance) image is then also used motion-blurred (a
        linear blur of this length whose direction turns by the golden angle from view to
        view, so that the cloud covers all directions), as a further image of the same view
        and distance with its own ``per_view`` quota; within a rank the sharp images come
        first. The descriptors of a blurred structure differ from the sharp ones (SIFT is not
        blur-invariant), and a moving robot's frames show the blurred ones. At most 1 px
        (0 included) adds no copies: a blur within a pixel changes nothing.
    seed : int
        ``"clutter"`` / ``"trained"`` selection: seed of the synthetic clutter (the cloud is
        reproducible).
    train_frames : int
        ``"trained"`` selection: scoring frames per view.
    min_side_px : int
        Smallest shorter side of a rescaled view that is still used.
    colour : bool
        Record the object's colour model (:mod:`wsrn.vision._colour`, about 120 bytes of the
        budget) when the photos are in colour and have a plain background (which tells the
        object's pixels); :class:`~wsrn.vision.Recognizer` then also uses the object's
        colour. Default on (``bench.vision_robot``, docs/BENCHMARKS.md "Colour").
    exemplar : bool
        Carry the exemplar templates (section tag 1, :class:`ExemplarTemplates`;
        :mod:`wsrn.vision._exemplar`): one a view, the mean HOG of the view pasted into
        synthetic clutter (seeded by ``seed``), quantised to 4 bits (996 bytes a view, out of
        the budget: the descriptors make room). Only for photos on a plain background (which
        tells the object's pixels); :class:`~wsrn.vision.Recognizer` then runs the exemplar
        channel. Default on (docs/BENCHMARKS.md "Exemplar channel"); the record's
        ``"exemplar"`` entry says so.

    Returns
    -------
    DescriptorCloud

    Raises
    ------
    CloudError
        No views, bad parameters, or a budget above the 1 MB flash or below an empty cloud.
    """
    if len(views) == 0:
        raise CloudError("no views: a cloud needs at least one photo of the object")
    if len(views) > _U16_MAX:
        raise CloudError(f"too many views: {len(views)} > 65535")
    if background_level is not None and not isinstance(background_level, str) and (
            isinstance(background_level, bool) or not isinstance(background_level, (int, np.integer))
            or not 0 <= background_level <= 254):
        raise CloudError(f"background_level must be a level in 0..254, 'auto' or None, got {background_level!r}")
    if isinstance(background_level, str):
        if background_level != "auto":
            raise CloudError(f"background_level must be an int, 'auto' or None, got {background_level!r}")
        background_level = detect_plain_background(views)
    if selection == "auto":
        selection = "trained" if background_level is not None else "spread"
    if selection not in SELECTIONS:
        raise CloudError(f"unknown selection {selection!r}: expected one of {SELECTIONS + ('auto',)}")
    if method not in METHODS:
        raise CloudError(f"unknown method {method!r}: expected one of {METHODS}")
    if selection in ("clutter", "trained") and background_level is None:
        raise CloudError(
            f"selection {selection!r} needs background_level (CLI: --plain-background): the object is cut out of its "
            "plain background to be pasted into clutter"
        )
    blurs = _blur_lengths(virtual_blur_px)
    if int(virtual_blur_directions) < 1:
        raise CloudError(f"virtual_blur_directions must be >= 1, got {virtual_blur_directions!r}")
    if selection == "clutter" and (int(clutter_trials) < 1 or not len(clutter_scales)):
        raise CloudError(f"clutter_trials must be >= 1 and clutter_scales non-empty, got {clutter_trials}, "
                         f"{tuple(clutter_scales)!r}")
    dist = tuple(float(d) for d in distances)
    if not 1 <= len(dist) <= 255 or any(not d > 0 for d in dist) or list(dist) != sorted(dist):
        raise CloudError(f"distances must be 1..255 positive values, nearest first, got {dist}")
    if per_view < 1:
        raise CloudError(f"per_view must be >= 1, got {per_view}")
    if budget_bytes > FLASH_LIMIT_BYTES:
        raise CloudError(
            f"budget {budget_bytes} bytes exceeds the mote's {FLASH_LIMIT_BYTES}-byte (1 MB) external flash"
        )
    if not isinstance(exemplar, (bool, np.bool_)):
        raise CloudError(f"exemplar must be True or False, got {exemplar!r}")
    templates = None
    if exemplar and background_level is not None:
        from wsrn.vision import _exemplar as ex

        xs = ex.cloud_exemplars([np.asarray(v) for v in views], int(seed))
        qs = [ex.quantise(x, ex.DEFAULT_BITS) for x in xs]
        templates = ExemplarTemplates(levels=np.stack([q for q, _ in qs]), scale=np.array([sc for _, sc in qs]),
                                      view=np.arange(len(views)), cell=ex.CELL, bits=ex.DEFAULT_BITS)
    sections = () if templates is None else (templates.nbytes,)
    name_len = len(name.encode("utf-8"))
    empty = cloud_nbytes(0, name_len, len(dist), keep_keypoints, None, sections)
    if budget_bytes < empty:
        raise CloudError(f"budget {budget_bytes} bytes is below the {empty} bytes of an empty cloud")
    if selection == "trained" and int(train_frames) < 1:
        raise CloudError(f"train_frames must be >= 1, got {train_frames!r}")
    extract = extract_fn if extract_fn is not None else sift_extract
    trained = selection == "trained"
    # "trained": every candidate of every image, with its keypoint in the photo's own pixels
    pool: list[tuple[int, int, np.ndarray, np.ndarray, float]] = []

    # Per (view, distance) image: the chosen descriptors, best first.
    ranked: list[tuple[int, int, int, np.ndarray, np.ndarray]] = []
    for vi, photo in enumerate(views):
        photo = np.asarray(photo)
        if photo.ndim not in (2, 3) or photo.size == 0:
            raise CloudError(f"view {vi}: expected an (H, W) or (H, W, C) image, got shape {photo.shape}")
        copies = [photo]
        if blurs:
            from wsrn.vision._features import apply_motion_blur

            nd = int(virtual_blur_directions)
            for li, length in enumerate(blurs):
                for di in range(nd):
                    turn = ((vi + li * 0.5) * _GOLDEN + di / nd) % 1.0
                    copies.append(apply_motion_blur(photo, length, float(np.pi * turn)))
        for (bi, view), (ti, d) in ((c, t) for c in enumerate(copies) for t in enumerate(dist)):
            factor = dist[0] / d
            if min(view.shape[0], view.shape[1]) * factor < min_side_px:
                continue
            img = _rescale(view, factor)
            kp, desc = extract(img)
            kp = np.asarray(kp, dtype=np.float32).reshape(-1, 5)
            desc = np.asarray(desc, dtype=np.uint8).reshape(-1, DESCRIPTOR_LENGTH)
            if background_level is not None and len(kp):
                keep = _on_object(img, kp, background_level, object_margin)
                kp, desc = kp[keep], desc[keep]
            survival = None
            if selection == "clutter":
                survival = clutter_survival(
                    img,
                    kp,
                    desc,
                    background_level,  # type: ignore[arg-type]
                    extract_fn=extract,
                    scales=clutter_scales,
                    trials=clutter_trials,
                    rng=np.random.default_rng((int(seed), vi, ti) if bi == 0 else (int(seed), vi, ti, bi)),
                    min_side_px=min_side_px,
                )
            if trained:
                pool.append((vi, ti, kp, desc, factor))
            idx = _select(kp, desc, per_view, "spread" if trained else selection, img.shape, survival)
            ranked.append((vi, ti, bi, kp[idx], desc[idx]))

    # Within one rank: every view at the nearest distance first, then every view at the next
    # (sharp images before their blurred copies).
    ranked.sort(key=lambda r: (r[1], r[2], r[0]))
    per = DESCRIPTOR_LENGTH + 3 + (8 if keep_keypoints else 0)
    capacity = (budget_bytes - empty) // per
    thr2 = float(similarity_threshold) ** 2
    kept_desc = np.zeros((capacity, DESCRIPTOR_LENGTH), dtype=np.float32)
    kept_views: list[int] = []
    kept_tags: list[int] = []
    kept_kp: list[np.ndarray] = []
    n = 0

    def add(f: np.ndarray, vi: int, ti: int, kp4: np.ndarray) -> bool:
        nonlocal n
        if n and thr2 > 0:
            diff = kept_desc[:n] - f
            if float(np.min(np.einsum("ij,ij->i", diff, diff))) < thr2:
                return False
        kept_desc[n] = f
        kept_views.append(vi)
        kept_tags.append(ti)
        kept_kp.append(kp4)
        n += 1
        return True

    n_trained = 0
    if trained:
        # at most as many as the other selections' quotas allow (per_view per image)
        capacity = min(capacity, int(per_view) * len(ranked))
    if trained and pool:
        g = np.random.default_rng((int(seed), 7919))
        frame_extract = extract if extract_fn is not None else _frame_extract
        # photo candidates: keypoint as stored (in the rescaled image) and in photo pixels
        p_view = [np.full(len(p[2]), p[0], dtype=np.int64) for p in pool]
        p_tag = [np.full(len(p[2]), p[1], dtype=np.int64) for p in pool]
        p_kp = [np.asarray(p[2][:, :4], dtype=np.float64) for p in pool]
        p_desc = [p[3] for p in pool]
        p_photo = [np.column_stack([(p[2][:, :2] + 0.5) / p[4] - 0.5, p[2][:, 2] / p[4], p[2][:, 3]]) for p in pool]
        # frame candidates: stored at the virtual distance nearest their frame scale
        log_f = np.log(np.asarray([dist[0] / d for d in dist]))
        for vi, kp4, desc, s_ in _frame_candidates(views, int(background_level), frame_extract,  # type: ignore[arg-type]
                                                  TRAIN_CANDIDATE_FRAMES, g):
            ti = int(np.argmin(np.abs(log_f - np.log(s_))))
            fac = dist[0] / dist[ti]
            p_view.append(np.full(len(kp4), vi, dtype=np.int64))
            p_tag.append(np.full(len(kp4), ti, dtype=np.int64))
            p_kp.append(np.column_stack([(kp4[:, :2] + 0.5) * fac - 0.5, kp4[:, 2] * fac, kp4[:, 3]]))
            p_desc.append(desc)
            p_photo.append(kp4)
        p_view, p_tag = np.concatenate(p_view), np.concatenate(p_tag)
        p_kp = np.concatenate(p_kp).astype(np.float32)
        p_desc = np.concatenate(p_desc).reshape(-1, DESCRIPTOR_LENGTH)
        p_photo = np.concatenate(p_photo)
        neg_parts = [frame_extract(cluttered_background((240, 320), g))[1] for _ in range(TRAIN_NEGATIVE_FRAMES)]
        negatives = np.concatenate([np.asarray(d, dtype=np.uint8).reshape(-1, DESCRIPTOR_LENGTH) for d in neg_parts])
        ev_t, ev_f, ev_c = trained_wins(
            [np.asarray(v) for v in views], p_view, p_photo[:, :2], p_photo[:, 2], p_photo[:, 3], p_desc,
            int(background_level),  # type: ignore[arg-type]
            frame_extract, frames_per_view=int(train_frames), negatives=negatives, rng=g,
        )
        for c in _greedy_cover(ev_t, ev_f, ev_c, p_desc.shape[0]):
            if n >= capacity:
                break
            if add(p_desc[c].astype(np.float32), int(p_view[c]), int(p_tag[c]), p_kp[c]):
                n_trained += 1
    max_rank = max((r[4].shape[0] for r in ranked), default=0)
    for rank in range(max_rank):
        if n >= capacity:
            break
        for vi, ti, _, kp, desc in ranked:
            if n >= capacity:
                break
            if rank >= desc.shape[0]:
                continue
            add(desc[rank].astype(np.float32), vi, ti, kp[rank, :4])
    record = {
        "selection": selection,
        "background_level": None if background_level is None else int(background_level),
        "per_view": int(per_view),
        "budget_bytes": int(budget_bytes),
        "similarity_threshold": float(similarity_threshold),
        "virtual_blur_px": list(blurs),
        "virtual_blur_directions": int(virtual_blur_directions) if blurs else 0,
        "photo_features": dict(PHOTO_FEATURES) if extract_fn is None else "custom",
        "frame_features": dict(FRAME_FEATURES),
        "min_inliers": int(RECOMMENDED_MIN_INLIERS),
        "max_log_nfa": float(RECOMMENDED_MAX_LOG_NFA),
        # the object size (pixels) the virtual distances are centred on: the photos' shorter
        # side at the geometric mean of the nearest and farthest distance
        "view_px": round(float(np.median([min(np.asarray(v).shape[:2]) for v in views]))
                         * dist[0] / float(np.sqrt(dist[0] * dist[-1])), 1),
    }
    if selection == "clutter":
        record.update(clutter_scales=[float(v) for v in clutter_scales], clutter_trials=int(clutter_trials),
                      seed=int(seed))
    if trained:
        record.update(train_frames=int(train_frames), candidate_frames=int(TRAIN_CANDIDATE_FRAMES), seed=int(seed))
    if templates is not None:
        from wsrn.vision import _exemplar as ex

        record["exemplar"] = {"bits": int(ex.DEFAULT_BITS), "pastes": int(ex.N_PASTES), "seed": int(seed),
                              "threshold": float(ex.DEFAULT_THRESHOLD)}
    if colour and background_level is not None:
        from wsrn.vision._colour import colour_model, model_to_record

        arrs = [np.asarray(v) for v in views]
        model = colour_model(arrs, [object_mask(v, int(background_level)) for v in arrs])
        if model is not None:
            record["colour"] = model_to_record(model)
    rec_len = len(json.dumps(record, sort_keys=True, separators=(",", ":")).encode("utf-8"))
    while n and cloud_nbytes(n, name_len, len(dist), keep_keypoints, rec_len, sections) > budget_bytes:
        n -= 1  # the record's bytes come out of the budget
        kept_views.pop()
        kept_tags.pop()
        kept_kp.pop()
    if n == 0:
        raise CloudError(
            f"no features: the {len(views)} photo(s) gave no {method.upper()} keypoints on the object (blank, "
            "featureless or too small images?); a cloud needs at least one descriptor")
    return DescriptorCloud(
        build=record,
        name=name,
        size_m=size_m,
        descriptors=kept_desc[:n].astype(np.uint8),
        view_index=np.asarray(kept_views, dtype=np.uint16),
        distance_tag=np.asarray(kept_tags, dtype=np.uint8),
        distances=dist,
        n_views=len(views),
        keypoints=(np.asarray(kept_kp, dtype=np.float32).reshape(-1, 4) if keep_keypoints else None),
        method=method,
        exemplars=templates,
    )


def _frame_extract(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The robot's frame features (:data:`FRAME_FEATURES`), as :class:`~wsrn.vision.Recognizer` extracts them."""
    from wsrn.vision._features import extract

    f = extract(image, "sift", **FRAME_FEATURES)
    return f.keypoints, f.descriptors


def _blur_lengths(virtual_blur_px: float | Sequence[float]) -> tuple[float, ...]:
    """The blur lengths of the blurred copies (those above 1 px), validated."""
    vals = (virtual_blur_px,) if np.isscalar(virtual_blur_px) else tuple(virtual_blur_px)  # type: ignore[arg-type]
    out = []
    for v in vals:
        try:
            f = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise CloudError(f"virtual_blur_px must be finite numbers >= 0, got {virtual_blur_px!r}") from None
        if not (np.isfinite(f) and f >= 0):
            raise CloudError(f"virtual_blur_px must be finite numbers >= 0, got {virtual_blur_px!r}")
        if f > 1.0:
            out.append(f)
    return tuple(out)


def cloud_info(cloud: DescriptorCloud) -> dict:
    """Summary of a cloud (what ``wsrn cloud info`` prints).

    Returns
    -------
    dict
        ``name``, ``size_m``, ``method``, ``version``, ``count``, ``bytes``, ``views`` (views it
        was built from), ``views_used`` (views contributing a descriptor), ``per_distance``
        (``{distance_m: count}``), ``keypoints`` (bool), ``checksum`` (``"0x%08x"`` CRC-32),
        ``build`` (the build record, ``{}`` if none).
    """
    b = cloud.to_bytes()
    (crc,) = _CRC.unpack_from(b, len(b) - _CRC.size)
    counts = np.bincount(cloud.distance_tag, minlength=len(cloud.distances))
    return {
        "name": cloud.name,
        "size_m": tuple(cloud.size_m),
        "method": cloud.method,
        "version": cloud.version,
        "exemplar_templates": 0 if cloud.exemplars is None else cloud.exemplars.n_templates,
        "exemplar_bytes": 0 if cloud.exemplars is None else cloud.exemplars.nbytes,
        "count": len(cloud),
        "bytes": len(b),
        "views": cloud.n_views,
        "views_used": int(np.unique(cloud.view_index).size),
        "per_distance": {float(d): int(c) for d, c in zip(cloud.distances, counts)},
        "keypoints": cloud.keypoints is not None,
        "checksum": f"0x{crc:08x}",
        "build": dict(cloud.build),
    }
