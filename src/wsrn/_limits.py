"""The stated limits of wsrn's inputs (docs/RELIABILITY.md lists them) and one range check.

Sizes are bounded before anything is allocated: a header, a TOML value or a command-line
argument that claims more than these is refused with an error naming the user's field, rather
than ending in a MemoryError, an endless simulation or a raw traceback.
"""

from __future__ import annotations

import math
import numbers

__all__ = [
    "MAX_IMAGE_PIXELS", "MAX_IMAGE_SIDE", "MAX_SIFT_PIXELS", "MAX_MOBIF_PIXELS", "MAX_RENDER_SIDE",
    "MAX_OBJECTS", "MAX_STATIONS", "MAX_OBSTACLES", "MAX_SIDE_M", "MAX_FLOOR_AREA_M2", "MAX_REPEATS",
    "MAX_SIM_TIME_S", "MAX_PHASE_TIMEOUT_S", "MAX_RENDEZVOUS_S", "MAX_CLOUD_KEYPOINTS", "MAX_FEATURES",
    "MAX_SWEEP_TRIALS",
    "check_range",
]

#: An image read from a file: at most this many pixels (4096 x 4096), each side at most MAX_IMAGE_SIDE.
MAX_IMAGE_PIXELS = 4096 * 4096
MAX_IMAGE_SIDE = 16384
#: SIFT needs about 240 bytes per pixel (measured: 1 GB at 2000 x 2000): 4096 x 4096 is about 4 GB.
MAX_SIFT_PIXELS = 4096 * 4096
#: MoBIF (the blur estimate, per-region masks and deconvolution) about 950 bytes per pixel: 2048 x 2048.
MAX_MOBIF_PIXELS = 2048 * 2048
#: The renderer's and the stereo calibration's image side (render --size, [camera] width/height).
MAX_RENDER_SIDE = 4096
#: Smart objects, harvesting stations and obstacles in one scenario (the warehouse target of issue 10).
MAX_OBJECTS = 10_000
MAX_STATIONS = 10_000
MAX_OBSTACLES = 10_000
#: A scenario's environment: each side at most 1 km, the floor at most 100,000 m^2 (the planner's
#: 5 cm occupancy grid: 40 million cells).
MAX_SIDE_M = 1000.0
MAX_FLOOR_AREA_M2 = 100_000.0
#: protocol.harvest.repeats: rounds per channel at a station.
MAX_REPEATS = 100
#: Any one simulated duration given by the user (a phase's timeout, the table expiry, ...): one day.
MAX_SIM_TIME_S = 86_400.0
MAX_PHASE_TIMEOUT_S = MAX_SIM_TIME_S
#: A SYNC's rendezvous is a 32-bit count of microseconds: at most 4294 s ahead.
MAX_RENDEZVOUS_S = (2**32 - 1) * 1e-6
#: Keypoints in one descriptor cloud.
MAX_CLOUD_KEYPOINTS = 65_535
#: Features in one file read by load_features (``wsrn features`` output): 148 MB of arrays.
MAX_FEATURES = 1_000_000
#: Trials of one sweep (combinations times seeds, every family), and seeds of one family: checked
#: before the lists are made (``seeds = "0-99999999999"`` asked for 10^11 of them).
MAX_SWEEP_TRIALS = 100_000


def check_range(name: str, value: object, lo: float | None = None, hi: float | None = None, *,
                lo_open: bool = False, hi_open: bool = False, unit: str = "", integer: bool = False) -> None:
    """Raise ``ValueError("NAME: must be ..., got VALUE")`` unless ``lo <= value <= hi``.

    ``lo_open``/``hi_open`` make a bound strict; ``None`` leaves that side open. NaN and
    infinities are always refused; ``integer`` refuses non-integers. The message starts with
    ``name`` so that :func:`wsrn.config.from_dict` can prefix the dotted path of the table.
    """
    u = f" {unit}" if unit else ""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range: out of any range given
        v = math.inf if value > 0 else -math.inf
    if integer and not isinstance(value, numbers.Integral) and not v.is_integer():
        raise ValueError(f"{name}: must be an integer, got {value!r}")
    ok = math.isfinite(v)
    if ok and lo is not None:
        ok = v > lo if lo_open else v >= lo
    if ok and hi is not None:
        ok = v < hi if hi_open else v <= hi
    if ok:
        return
    if lo is not None and hi is not None:
        rng = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"
        if integer and not lo_open and not hi_open:
            rng = f"in {lo:g}..{hi:g}{u}"
    elif lo is not None:
        rng = f"{'>' if lo_open else '>='} {lo:g}{u}"
    elif hi is not None:
        rng = f"{'<' if hi_open else '<='} {hi:g}{u}"
    else:
        rng = "finite"
    raise ValueError(f"{name}: must be {rng}, got {value!r}")
