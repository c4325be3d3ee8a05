"""Built-in scenarios: the paper's indoor and outdoor testbeds (Figs. 5a, 6a), a warehouse, and
the generated warehouse family ``warehouse-N`` (N = 100 .. 10,000 objects, :func:`warehouse_family`).

Per-mote parameters (clock phase and drift, RSSI offset) are drawn from a generator seeded by
the scenario's name, so a built-in scenario is the same world on every machine and every run;
the run's ``--seed`` changes only what happens in it.
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Callable

import numpy as np

from wsrn.errors import ScenarioError
from wsrn.world._scenario import Environment, Obstacle, RadioParams, Robot, Scenario, SmartObject

__all__ = ["BUILTIN_SCENARIOS", "GENERATED_FAMILIES", "builtin_scenario", "family_name", "indoor", "outdoor",
           "warehouse", "warehouse_family", "WAREHOUSE_FAMILY_RANGE"]

#: OUI of TI (CC2420's vendor) for the built-in motes' extended addresses.
MAC_BASE = 0x00124B0000000000

#: CC2420 datasheet: RSSI accuracy +/- 6 dB; we draw device offsets N(0, 2.5) clipped to that.
RSSI_OFFSET_STD_DB = 2.5
RSSI_OFFSET_MAX_DB = 6.0
#: Typical 32 kHz watch crystal tolerance.
CLOCK_DRIFT_MAX_PPM = 40.0
#: Default ON-OFF period the clock phases are spread over.
DEFAULT_TC_S = 1.0


def _rng(name: str) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(name.encode()))


def _motes(
    name: str, positions: list[tuple[float, float, float]], labels: list[tuple[str, str]],
    tx_power_dbm: float = 0.0,
) -> tuple[SmartObject, ...]:
    rng = _rng(name)
    out = []
    for i, (pos, (obj_name, profile)) in enumerate(zip(positions, labels)):
        out.append(
            SmartObject(
                mac=MAC_BASE + 0x100 + i + 1,
                name=obj_name,
                profile=profile,
                position=tuple(round(float(c), 3) for c in pos),
                size_m=(0.3, 0.2, 0.2),
                clock_offset_s=round(float(rng.uniform(0, DEFAULT_TC_S)), 6),
                clock_drift_ppm=round(float(rng.uniform(-CLOCK_DRIFT_MAX_PPM, CLOCK_DRIFT_MAX_PPM)), 3),
                rssi_offset_db=round(
                    float(np.clip(rng.normal(0, RSSI_OFFSET_STD_DB), -RSSI_OFFSET_MAX_DB, RSSI_OFFSET_MAX_DB)),
                    2,
                ),
                tx_power_dbm=tx_power_dbm,
            )
        )
    return tuple(out)


def indoor() -> Scenario:
    """About 10 m x 4 m lab (the paper's Fig. 5a): 5 objects, a loop through the room, 10 stations.

    The path goes down the room at y = 1.4 m and back at y = 2.6 m: from a straight line a
    range-only map has a mirror ambiguity across the line, which a real robot's path (the
    paper's Fig. 5a) does not leave.
    """
    positions = [(1.2, 0.4, 0.8), (3.6, 3.6, 1.0), (5.4, 0.5, 0.4), (7.4, 3.5, 1.2), (9.4, 1.3, 0.8)]
    labels = [("blue box", "box"), ("ball", "toy"), ("plush", "toy"), ("book", "book"), ("mug", "cup")]
    stations = tuple((round(1.0 + 2.0 * i, 2), 1.4) for i in range(5)) + tuple(
        (round(8.0 - 2.0 * i, 2), 2.6) for i in range(5)
    )
    return Scenario(
        name="indoor",
        description="the paper's indoor testbed (Fig. 5a): lab with desks and a metal cabinet",
        environment=Environment("room", (10.0, 4.0, 3.0), walls="concrete", floor="concrete",
                                ceiling="ceiling_board"),
        obstacles=(
            Obstacle("desk", (2.5, 3.3, 0.0), (4.5, 4.0, 0.75), material="wood", loss_db=3.0),
            Obstacle("cabinet", (6.2, 0.0, 0.0), (6.8, 0.6, 1.8), material="metal", loss_db=12.0),
            Obstacle("bench", (8.0, 0.0, 0.0), (9.0, 0.8, 0.9), material="chipboard", loss_db=4.0),
        ),
        objects=_motes("indoor", positions, labels),
        robot=Robot(start=(0.3, 1.4, 0.0), stations=stations, antenna_height_m=0.4),
        # Direct ray eta 2.4 (antennas near the floor and the objects' own bodies, first Fresnel
        # zone obstructed); with the reverberant diffuse field the fitted eta is ~1.8, as in real
        # rooms (Guelph: 1.89). Temporal 2 dB: people moving in a lab.
        radio=RadioParams(path_loss_exponent=2.4, shadowing_sigma_db=2.0, shadowing_corr_m=1.5,
                          temporal_sigma_db=2.0, reflection_order=2, diffuse_paths=300,
                          diffuse_k_1m_db=10.0, diffuse_decay_ns=15.0),
    )


def outdoor() -> Scenario:
    """About 15 m x 8 m open area (Fig. 6a): 5 objects on the ground, a loop, 11 stations."""
    positions = [(1.5, 1.2, 0.3), (4.5, 6.8, 0.3), (7.5, 1.0, 0.3), (10.5, 7.0, 0.3), (13.5, 2.0, 0.3)]
    labels = [("blue box", "box"), ("ball", "toy"), ("plush", "toy"), ("book", "book"), ("mug", "cup")]
    stations = tuple((round(1.0 + 2.5 * i, 2), 3.0) for i in range(6)) + tuple(
        (round(12.5 - 2.5 * i, 2), 5.0) for i in range(5)
    )
    return Scenario(
        name="outdoor",
        description="the paper's outdoor testbed (Fig. 6a): open ground, two-ray reflection",
        environment=Environment("open", (15.0, 8.0, 10.0), floor="medium_dry_ground"),
        objects=_motes("outdoor", positions, labels),
        robot=Robot(start=(0.3, 3.0, 0.0), stations=stations, antenna_height_m=0.4),
        # Open ground, but buildings and trees around the area: a weak diffuse field with long
        # delays (tens of metres of excess path).
        radio=RadioParams(path_loss_exponent=2.1, shadowing_sigma_db=2.5, shadowing_corr_m=3.0,
                          temporal_sigma_db=1.0, reflection_order=1, diffuse_paths=150,
                          diffuse_k_1m_db=18.0, diffuse_decay_ns=50.0),
    )


def warehouse() -> Scenario:
    """60 m x 40 m warehouse: 200 objects on 6 rows of metal shelving, serpentine path."""
    rng = _rng("warehouse-layout")
    shelf_rows_y = [6.0, 12.0, 18.0, 24.0, 30.0, 36.0]
    obstacles = tuple(
        Obstacle(f"shelf{r + 1}", (5.0, y - 0.5, 0.0), (55.0, y + 0.5, 3.0), material="metal", loss_db=10.0)
        for r, y in enumerate(shelf_rows_y)
    )
    positions = []
    for i in range(200):
        row = i % len(shelf_rows_y)
        side = 1 if (i // len(shelf_rows_y)) % 2 else -1
        x = float(rng.uniform(5.5, 54.5))
        y = shelf_rows_y[row] + side * 0.55
        z = float(rng.choice([0.3, 1.0, 1.7, 2.4]))
        positions.append((x, y, z))
    labels = [(f"item{i + 1:03d}", "parcel") for i in range(200)]
    aisles_y = [3.0, 9.0, 15.0, 21.0, 27.0, 33.0, 38.5]
    stations = []
    for a, y in enumerate(aisles_y):
        xs = [5.0 + 5.0 * k for k in range(11)]
        stations.extend((x, y) for x in (xs if a % 2 == 0 else xs[::-1]))
    return Scenario(
        name="warehouse",
        description="scale test: 200 parcels on metal shelving, 77 stations along the aisles",
        environment=Environment("room", (60.0, 40.0, 8.0), walls="concrete", floor="concrete",
                                ceiling="metal"),
        obstacles=obstacles,
        objects=_motes("warehouse", positions, labels),
        robot=Robot(start=(2.0, 3.0, 0.0), stations=tuple(stations), antenna_height_m=0.4, speed_m_s=1.0),
        # A metal-roofed hall is strongly reverberant: long diffuse tail.
        radio=RadioParams(path_loss_exponent=2.0, shadowing_sigma_db=3.0, shadowing_corr_m=3.0,
                          temporal_sigma_db=1.0, reflection_order=1, diffuse_paths=200,
                          diffuse_k_1m_db=12.0, diffuse_decay_ns=40.0),
    )


#: How many objects a generated warehouse may hold.
WAREHOUSE_FAMILY_RANGE = (100, 10_000)
#: The family's layout: shelf rows 1 m deep, 3 m aisles (4 m pitch), 5 m cross aisles at both
#: ends, slots 1.5 m apart along each face at four heights, a station every 5 m of aisle.
_ROW_PITCH_M = 4.0
_SHELF_DEPTH_M = 1.0
_END_AISLE_M = 5.0
_SLOT_PITCH_M = 1.5
_LEVELS_M = (0.3, 1.0, 1.7, 2.4)
_STATION_SPACING_M = 5.0
#: Fill of the slots (the rest stay empty): objects per metre of shelf row.
_OBJECTS_PER_ROW_M = 4.0


def warehouse_family(n_objects: int) -> Scenario:
    """A generated warehouse of ``n_objects`` parcels (100 .. 10,000): scenario ``warehouse-N``.

    Rows of metal shelving along x (1 m deep, 3 m aisles between them, a 5 m cross aisle at
    each end), about square: ``R = max(2, round(sqrt(N / 16)))`` rows of ``N / (4 R)`` metres
    (at least 10 m, a multiple of 5). The parcels fill slots 1.5 m apart on both faces of every
    row at four heights (0.3 .. 2.4 m), chosen at random without replacement (seeded by the
    scenario's name: the same N is the same world everywhere). The robot tours every aisle,
    serpentine, with a station every 5 m: about ``N / 16`` stations for ``N`` objects
    (10,000 objects: 25 rows of 100 m, 110 m x 104 m, 546 stations, a 2.8 km tour).

    Radio: a hall full of racking is cluttered (path-loss exponent 3.0, first-order reflections
    off the concrete walls, floor and ceiling, no reverberant field: it is absorbed over such
    distances; shadowing 3 dB over 3 m, each crossing of a shelf row 10 dB), and the motes of a
    dense deployment transmit at -20 dBm (the robot's mote too), which keeps each mote's radio
    neighbourhood to a few tens of metres (about 15 m median range along an aisle). Measured
    with the exact gains (docs/BENCHMARKS.md "Warehouse scale"), the first-order ceiling
    reflection passes over the 3 m shelving: at 10,000 objects the robot can detect 210-660
    objects from a station, 99 % of them within 45 m (the farthest 67 m), not only those of its
    own and the neighbouring aisles.
    """
    lo, hi = WAREHOUSE_FAMILY_RANGE
    if isinstance(n_objects, bool) or not isinstance(n_objects, int) or not lo <= n_objects <= hi:
        raise ScenarioError(f"warehouse: --objects must be an integer in {lo}..{hi}, got {n_objects!r}")
    name = family_name("warehouse", n_objects)
    n_rows = max(2, round(math.sqrt(n_objects / (4 * _OBJECTS_PER_ROW_M))))
    row_len = max(10.0, _STATION_SPACING_M * math.ceil(n_objects / (_OBJECTS_PER_ROW_M * n_rows) / _STATION_SPACING_M))
    x0, x1 = _END_AISLE_M, _END_AISLE_M + row_len
    size = (row_len + 2 * _END_AISLE_M, _ROW_PITCH_M * n_rows + _ROW_PITCH_M, 8.0)
    rows_y = [_ROW_PITCH_M * (r + 1) for r in range(n_rows)]
    obstacles = tuple(
        Obstacle(f"shelf{r + 1}", (x0, y - _SHELF_DEPTH_M / 2, 0.0), (x1, y + _SHELF_DEPTH_M / 2, 3.0),
                 material="metal", loss_db=10.0)
        for r, y in enumerate(rows_y)
    )
    cols = int(row_len // _SLOT_PITCH_M)
    xs = x0 + _SLOT_PITCH_M * (np.arange(cols) + 0.5) + (row_len - cols * _SLOT_PITCH_M) / 2
    slots = [(float(x), y + side * (_SHELF_DEPTH_M / 2 + 0.05), z)
             for y in rows_y for side in (-1, 1) for z in _LEVELS_M for x in xs]
    rng = _rng(name + "-layout")
    pick = np.sort(rng.choice(len(slots), n_objects, replace=False))
    positions = [slots[k] for k in pick]
    width = len(str(n_objects))
    labels = [(f"item{i + 1:0{width}d}", "parcel") for i in range(n_objects)]
    aisles_y = [_ROW_PITCH_M * a + _ROW_PITCH_M / 2 for a in range(n_rows + 1)]
    sx = [x0 + _STATION_SPACING_M * k for k in range(int(round(row_len / _STATION_SPACING_M)) + 1)]
    stations: list[tuple[float, float]] = []
    for a, y in enumerate(aisles_y):
        stations.extend((float(x), float(y)) for x in (sx if a % 2 == 0 else sx[::-1]))
    path_m = sum(math.dist(a, b) for a, b in zip(stations, stations[1:]))
    return Scenario(
        name=name,
        description=(f"generated warehouse: {n_objects} parcels on {n_rows} rows of metal shelving, "
                     f"{len(stations)} stations along {n_rows + 1} aisles ({path_m / 1000:.1f} km)"),
        environment=Environment("room", size, walls="concrete", floor="concrete", ceiling="concrete"),
        obstacles=obstacles,
        objects=_motes(name, positions, labels, tx_power_dbm=-20.0),
        robot=Robot(start=(2.0, aisles_y[0], 0.0), stations=tuple(stations), antenna_height_m=0.4, speed_m_s=1.0,
                    tx_power_dbm=-20.0),
        radio=RadioParams(path_loss_exponent=3.0, shadowing_sigma_db=3.0, shadowing_corr_m=3.0,
                          temporal_sigma_db=1.0, reflection_order=1, diffuse_paths=0),
    )


BUILTIN_SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "indoor": indoor,
    "outdoor": outdoor,
    "warehouse": warehouse,
}

#: Scenario families generated for a size: ``NAME-N`` (``wsrn run --scenario NAME --objects N``).
GENERATED_FAMILIES: dict[str, Callable[[int], Scenario]] = {
    "warehouse": warehouse_family,
}

_FAMILY_NAME = re.compile(r"^([a-z]+)-([0-9]+)$")


def family_name(name: str, n_objects: int) -> str:
    """The scenario name of family ``name`` with ``n_objects`` objects: ``warehouse-1000``.

    Raises :class:`ScenarioError` if ``name`` is not a generated family.
    """
    if name not in GENERATED_FAMILIES:
        raise ScenarioError(
            f"--objects: scenario {name!r} has a fixed size; generated families: {', '.join(GENERATED_FAMILIES)}"
        )
    return f"{name}-{int(n_objects)}"


def builtin_scenario(name: str) -> Scenario:
    """A built-in scenario by name, or a generated family's ``NAME-N`` (e.g. ``warehouse-1000``)."""
    m = _FAMILY_NAME.match(name)
    if m and m.group(1) in GENERATED_FAMILIES:
        return GENERATED_FAMILIES[m.group(1)](int(m.group(2)))
    try:
        return BUILTIN_SCENARIOS[name]()
    except KeyError:
        raise ScenarioError(
            f"unknown scenario {name!r} (built in: {', '.join(BUILTIN_SCENARIOS)}; generated: "
            f"{', '.join(f'{k}-N' for k in GENERATED_FAMILIES)}; or give a .toml file)"
        ) from None
