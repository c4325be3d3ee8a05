"""Reading an image file with its size checked first: a header that claims more pixels than wsrn's
stated limit (:data:`wsrn._limits.MAX_IMAGE_PIXELS`) is refused before anything is decoded.

``cv2.imread`` allocates what the header claims (a 114 kB PNG can claim 10000 x 10000) and, beyond
OpenCV's own 2^30-pixel cap, ends in a raw ``cv2.error``; :func:`image_size` reads the size from the
header of PNG, JPEG, BMP, PNM/PFM, TIFF and WebP files without decoding them, and
:func:`read_image` decodes only files whose size it could read and that fit the limit.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from wsrn._limits import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE
from wsrn.config import read_head
from wsrn.errors import DataFileError

__all__ = ["image_size", "read_image", "check_image_size"]

_HEAD_BYTES = 64 * 1024


def _png(h: bytes) -> tuple[int, int] | None:
    if h[:8] == b"\x89PNG\r\n\x1a\n" and h[12:16] == b"IHDR" and len(h) >= 24:
        return struct.unpack(">II", h[16:24])
    return None


def _jpeg(h: bytes) -> tuple[int, int] | None:
    if h[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 <= len(h):
        if h[i] != 0xFF:
            return None
        marker = h[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        if marker == 0xFF:
            i += 1
            continue
        (length,) = struct.unpack(">H", h[i + 2:i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            hh, ww = struct.unpack(">HH", h[i + 5:i + 9])
            return ww, hh
        i += 2 + length
    return None


def _bmp(h: bytes) -> tuple[int, int] | None:
    if h[:2] == b"BM" and len(h) >= 26:
        (hdr,) = struct.unpack("<I", h[14:18])
        if hdr == 12:
            return struct.unpack("<HH", h[18:22])
        w, hh = struct.unpack("<ii", h[18:26])
        return abs(w), abs(hh)
    return None


def _pnm(h: bytes) -> tuple[int, int] | None:
    if len(h) < 3 or h[0:1] != b"P" or h[1:2] not in b"123456fF" or h[1:2] == b"":
        return None
    tokens: list[bytes] = []
    for line in h[2:].split(b"\n"):
        line = line.split(b"#", 1)[0]
        tokens += line.split()
        if len(tokens) >= 2:
            break
    try:
        return int(tokens[0]), int(tokens[1])
    except (IndexError, ValueError):
        return None


def _tiff(h: bytes) -> tuple[int, int] | None:
    if h[:4] not in (b"II*\x00", b"MM\x00*") or len(h) < 8:
        return None
    e = "<" if h[:2] == b"II" else ">"
    (off,) = struct.unpack(e + "I", h[4:8])
    if off + 2 > len(h):
        return None
    (n,) = struct.unpack(e + "H", h[off:off + 2])
    size: dict[int, int] = {}
    for k in range(n):
        p = off + 2 + 12 * k
        if p + 12 > len(h):
            return None
        tag, typ = struct.unpack(e + "HH", h[p:p + 4])
        if tag in (256, 257):
            size[tag] = struct.unpack(e + ("H" if typ == 3 else "I"), h[p + 8:p + (10 if typ == 3 else 12)])[0]
    return (size[256], size[257]) if len(size) == 2 else None


def _webp(h: bytes) -> tuple[int, int] | None:
    if h[:4] != b"RIFF" or h[8:12] != b"WEBP" or len(h) < 30:
        return None
    kind = h[12:16]
    if kind == b"VP8X":
        return 1 + int.from_bytes(h[24:27], "little"), 1 + int.from_bytes(h[27:30], "little")
    if kind == b"VP8 ":
        w, hh = struct.unpack("<HH", h[26:30])
        return w & 0x3FFF, hh & 0x3FFF
    if kind == b"VP8L":
        b = int.from_bytes(h[21:25], "little")
        return 1 + (b & 0x3FFF), 1 + ((b >> 14) & 0x3FFF)
    return None


def image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` as the file's header states it, without decoding the image.

    Raises
    ------
    PathError
        The file is missing, a folder or unreadable.
    DataFileError
        Not a PNG, JPEG, BMP, PNM/PFM, TIFF or WebP file, or a header too short to hold a size.
    """
    p = Path(path)
    head = read_head(p, _HEAD_BYTES, "an image")
    for parse in (_png, _jpeg, _bmp, _pnm, _tiff, _webp):
        try:
            size = parse(head)
        except (struct.error, IndexError, ValueError):
            size = None
        if size is not None:
            return int(size[0]), int(size[1])
    raise DataFileError(f"{p}: not an image wsrn reads (PNG, JPEG, BMP, PNM, PFM, TIFF, WebP), or its header "
                        "is truncated")


def check_image_size(width: int, height: int, what: str, most: int = MAX_IMAGE_PIXELS) -> None:
    """Refuse a size beyond the stated limits (``most`` pixels, :data:`MAX_IMAGE_SIDE` a side)."""
    if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE and width * height <= most):
        raise DataFileError(f"{what}: {width}x{height} pixels; wsrn reads images of 1..{MAX_IMAGE_SIDE} px a side "
                            f"and at most {most:,} pixels (docs/RELIABILITY.md)")


def read_image(path: str | Path, flags: int | None = None) -> np.ndarray:
    """Decode an image file (``cv2.IMREAD_COLOR`` by default) once its header's size is within the limits.

    Raises
    ------
    PathError
        Missing, a folder or unreadable.
    DataFileError
        Not an image, a size beyond the limits, or data OpenCV cannot decode.
    """
    import cv2

    p = Path(path)
    w, h = image_size(p)
    check_image_size(w, h, str(p))
    try:
        img = cv2.imread(str(p), cv2.IMREAD_COLOR if flags is None else flags)
    except cv2.error as exc:
        raise DataFileError(f"{p}: OpenCV cannot decode it ({str(exc).strip().splitlines()[-1]})") from None
    if img is None or img.size == 0:
        raise DataFileError(f"{p}: not an image OpenCV can read")
    if img.shape[0] * img.shape[1] > MAX_IMAGE_PIXELS:  # a header that lied about its size
        raise DataFileError(f"{p}: decoded to {img.shape[1]}x{img.shape[0]} pixels, beyond the limit")
    return img
