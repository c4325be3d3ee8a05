"""Camera: the robot's simulated stereo rig (a ray-casting renderer with exact ground truth) and the objects' looks.

Part of the simulated world (``docs/rendering.md``): what the cameras see, rendered from the
scenario. The robot's algorithms over the images are in :mod:`wsrn.vision`. The names are
loaded on first use (PEP 562), so importing the package costs nothing until a name is used.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "_appearance": (
        "CLOUD_DISTANCES_M",
        "CLOUD_OPTIONS",
        "CLOUD_PER_VIEW",
        "CLOUD_STEP_DEG",
        "LOOK_VIEWS",
        "appearances_for",
        "builtin_appearance",
        "cloud_views",
        "coil_appearance",
        "object_cloud",
    ),
    "_render": (
        "NO_OBJECT",
        "TEXELS_PER_M",
        "Lighting",
        "Motion",
        "ObjectAppearance",
        "ObjectTruth",
        "PlacedObject",
        "Scene",
        "StereoFrame",
        "StereoRig",
        "load_blur_kernel",
        "load_coil_appearance",
        "render_stereo",
        "save_frame",
    ),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
