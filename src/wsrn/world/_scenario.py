"""Scenario: the world a run takes place in, and its ground truth.

A scenario is pure data (frozen dataclasses, TOML round trip): the environment's geometry and
materials, optional obstacles, the smart objects (MAC, profile, true position, the mote's clock
and RSSI offsets), the robot (start pose, antenna height, harvesting stations along its path)
and the radio channel's parameters (eq. 1 of Bardella et al. 2012 plus multipath and
shadowing). Nothing here depends on the run's seed: the same scenario file is the same world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from wsrn._limits import MAX_FLOOR_AREA_M2, MAX_OBJECTS, MAX_OBSTACLES, MAX_SIDE_M, MAX_STATIONS, check_range
from wsrn.config import from_dict, load_toml, save_toml, to_dict
from wsrn.errors import ConfigError, ScenarioError
from wsrn.world._materials import MATERIALS

__all__ = [
    "Environment",
    "Obstacle",
    "SmartObject",
    "Robot",
    "RadioParams",
    "Scenario",
    "load_scenario",
    "save_scenario",
]


def _check_material(name: str, what: str) -> None:
    if name not in MATERIALS:
        raise ValueError(f"{what}: unknown material {name!r} (known: {', '.join(sorted(MATERIALS))})")


@dataclass(frozen=True)
class Environment:
    """Room box (indoor) or open ground (outdoor).

    Parameters
    ----------
    kind : {"room", "open"}
        ``room``: a box ``[0, Lx] x [0, Ly] x [0, Lz]`` whose walls, floor and ceiling reflect
        (image sources). ``open``: only the ground plane ``z = 0`` reflects (two-ray model);
        ``size_m`` is then the extent of the area the robot explores.
    size_m : (Lx, Ly, Lz)
    walls, floor, ceiling : str
        Material names from :data:`wsrn.world.MATERIALS`; ``floor`` is the ground outdoors.
    """

    kind: Literal["room", "open"] = "room"
    size_m: tuple[float, float, float] = (10.0, 4.0, 3.0)
    walls: str = "concrete"
    floor: str = "concrete"
    ceiling: str = "ceiling_board"

    def __post_init__(self) -> None:
        if any(not 0 < s <= MAX_SIDE_M for s in self.size_m):
            raise ValueError(f"size_m: every side must be in (0, {MAX_SIDE_M:g}] m, got {self.size_m}")
        if self.size_m[0] * self.size_m[1] > MAX_FLOOR_AREA_M2:
            raise ValueError(f"size_m: the floor may be at most {MAX_FLOOR_AREA_M2:,.0f} m^2 (the planner's 5 cm "
                             "grid), "
                             f"got {self.size_m[0] * self.size_m[1]:,.0f} m^2")
        for what in ("walls", "floor", "ceiling"):
            _check_material(getattr(self, what), what)

    def contains(self, xyz: tuple[float, ...], margin: float = 0.0) -> bool:
        return all(margin - 1e-9 <= c <= s - margin + 1e-9 for c, s in zip(xyz, self.size_m))


@dataclass(frozen=True)
class Obstacle:
    """An axis-aligned box that blocks rays: each crossing costs ``loss_db``.

    Obstacles enter the channel as a frequency-flat blockage loss (the part of the fading
    that channel averaging cannot remove, Zanella & Bardella 2014).
    """

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    material: str = "wood"
    loss_db: float = 6.0

    def __post_init__(self) -> None:
        if any(a >= b for a, b in zip(self.lo, self.hi)):
            raise ValueError(f"obstacle {self.name!r}: lo must be < hi, got {self.lo} / {self.hi}")
        if self.loss_db < 0:
            raise ValueError(f"obstacle {self.name!r}: loss_db must be >= 0")
        _check_material(self.material, f"obstacle {self.name!r}")


@dataclass(frozen=True)
class SmartObject:
    """An item carrying a mote.

    Parameters
    ----------
    mac : int
        64-bit IEEE extended address of the mote; :attr:`id` is its 16-digit hex form.
    name, profile : str
        What the HELLO carries (the object's profile: name, kind, size).
    size_m : (w, d, h)
    position : (x, y, z)
        True position of the mote's antenna, metres.
    clock_offset_s : float
        Phase of the mote's ON-OFF cycle at t = 0 (when its first ON phase starts).
    clock_drift_ppm : float
        Crystal error; the mote's timers run ``1 + ppm * 1e-6`` times slow.
    rssi_offset_db : float
        The mote's CC2420 RSSI reading error (added to every RSSI it measures); the datasheet
        allows +/- 6 dB.
    tx_power_dbm : float
        Transmit power setting (CC2420: -25 ... 0 dBm).
    """

    mac: int
    name: str
    position: tuple[float, float, float]
    profile: str = "object"
    size_m: tuple[float, float, float] = (0.2, 0.2, 0.2)
    clock_offset_s: float = 0.0
    clock_drift_ppm: float = 0.0
    rssi_offset_db: float = 0.0
    tx_power_dbm: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.mac < 2**64:
            raise ValueError(f"object {self.name!r}: mac must be a 64-bit positive integer")
        if not -25.0 <= self.tx_power_dbm <= 0.0:
            raise ValueError(f"object {self.name!r}: tx_power_dbm must be in [-25, 0]")
        if abs(self.clock_drift_ppm) > 1000:
            raise ValueError(f"object {self.name!r}: clock_drift_ppm must be within +/-1000")
        if len(self.name.encode()) > 32 or len(self.profile.encode()) > 32:
            raise ValueError(f"object {self.name!r}: name and profile must be <= 32 bytes")

    @property
    def id(self) -> str:
        return f"{self.mac:016x}"


@dataclass(frozen=True)
class Robot:
    """The robot: a differential-drive base with a mote on USB.

    Parameters
    ----------
    start : (x, y, heading_rad)
    stations : list of (x, y)
        Harvesting stations, in visiting order (the path runs through them).
    antenna_height_m : float
    speed_m_s : float
        Cruise speed between stations.
    turn_rate_rad_s : float
        The differential drive turns in place to face the next station at this rate.
    odometry_sigma_dist_frac, odometry_sigma_heading_rad_per_m, odometry_sigma_heading_rad_per_step : float
        Wheel-odometry noise: each increment's distance is off by this fraction (std), its
        heading by a random walk per metre and per step (wheel slip, unequal wheel radii).
    mac : int
        The robot mote's extended address.
    rssi_offset_db, tx_power_dbm : float
        As for :class:`SmartObject`.
    radius_m : float
        Radius of the disc that contains the robot's footprint: the floor plan's obstacles are
        inflated by it (:class:`wsrn.mission.OccupancyGrid`).
    """

    start: tuple[float, float, float]
    stations: tuple[tuple[float, float], ...]
    antenna_height_m: float = 0.4
    speed_m_s: float = 0.3
    mac: int = 0x00124B0000000000
    rssi_offset_db: float = 0.0
    tx_power_dbm: float = 0.0
    turn_rate_rad_s: float = 0.8
    odometry_sigma_dist_frac: float = 0.03
    odometry_sigma_heading_rad_per_m: float = 0.02
    odometry_sigma_heading_rad_per_step: float = 0.001
    radius_m: float = 0.2

    def __post_init__(self) -> None:
        check_range("radius_m", self.radius_m, 0, 10, lo_open=True, unit="m")
        check_range("turn_rate_rad_s", self.turn_rate_rad_s, 0, 100, lo_open=True, unit="rad/s")
        for name in ("odometry_sigma_dist_frac", "odometry_sigma_heading_rad_per_m",
                     "odometry_sigma_heading_rad_per_step"):
            check_range(name, getattr(self, name), 0, 1)
        if not self.stations:
            raise ValueError("stations: at least one station is needed")
        check_range("speed_m_s", self.speed_m_s, 0, 10, lo_open=True, unit="m/s")
        check_range("antenna_height_m", self.antenna_height_m, 0, 100, unit="m")
        check_range("tx_power_dbm", self.tx_power_dbm, -25, 0, unit="dBm")
        check_range("rssi_offset_db", self.rssi_offset_db, -20, 20, unit="dB")
        if not 0 < self.mac < 2**64:
            raise ValueError(f"mac: must be a 64-bit positive integer, got {self.mac!r}")


@dataclass(frozen=True)
class RadioParams:
    """Channel model parameters (eq. 1 plus multipath and shadowing).

    ``Prx = Ptx + K - 10 eta log10(d / d0) + F(f) + X + Z`` with ``K = -path_loss_d0_db``,
    ``F`` the deterministic multipath gain at carrier ``f`` relative to the direct ray
    (image sources up to ``reflection_order``), ``X`` spatially correlated log-normal
    shadowing (std ``shadowing_sigma_db``, decorrelation distance ``shadowing_corr_m``) plus the
    blockage loss of obstacles, ``Z`` a small temporal fluctuation (people moving).

    The diffuse (reverberant) multipath that the specular rays leave out -- clutter,
    furniture, people, and the many high-order reflections -- is ``diffuse_paths`` rays via
    random points of the environment, with an exponential power-delay profile of decay
    constant ``diffuse_decay_ns`` and a total power that is the same everywhere in the room
    (room electromagnetics: Andersen et al. 2007, Steinböck et al. 2013). It is set by the
    Rician K-factor at 1 m, ``diffuse_k_1m_db``; the K-factor then falls as ``1/d^2``. Its
    excess delays, tens of ns, are what makes indoor fading frequency selective over the
    75 MHz band, and what averaging over channels removes.
    """

    path_loss_d0_db: float = 40.2
    path_loss_exponent: float = 1.9
    d0_m: float = 1.0
    shadowing_sigma_db: float = 4.0
    shadowing_corr_m: float = 1.5
    temporal_sigma_db: float = 0.8
    reflection_order: int = 2
    diffuse_paths: int = 0
    diffuse_k_1m_db: float = 10.0
    diffuse_decay_ns: float = 15.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.path_loss_exponent <= 6.0:
            raise ValueError(f"path_loss_exponent must be in [1, 6], got {self.path_loss_exponent}")
        if self.d0_m <= 0 or self.shadowing_corr_m <= 0:
            raise ValueError("d0_m and shadowing_corr_m must be > 0")
        if self.shadowing_sigma_db < 0 or self.temporal_sigma_db < 0:
            raise ValueError("sigmas must be >= 0")
        if not 0 <= self.diffuse_paths <= 2000:
            raise ValueError(f"diffuse_paths must be in 0..2000, got {self.diffuse_paths}")
        if self.diffuse_decay_ns <= 0:
            raise ValueError(f"diffuse_decay_ns must be > 0, got {self.diffuse_decay_ns}")
        if not 0 <= self.reflection_order <= 4:
            raise ValueError(f"reflection_order must be in 0..4, got {self.reflection_order}")


@dataclass(frozen=True)
class Scenario:
    """A complete world: geometry, smart objects, robot, radio channel."""

    name: str
    environment: Environment
    objects: tuple[SmartObject, ...]
    robot: Robot
    radio: RadioParams = field(default_factory=RadioParams)
    obstacles: tuple[Obstacle, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        for what, items, most in (("objects", self.objects, MAX_OBJECTS), ("robot.stations", self.robot.stations,
                                  MAX_STATIONS), ("obstacles", self.obstacles, MAX_OBSTACLES)):
            if len(items) > most:
                raise ScenarioError(f"scenario {self.name!r}: {what}: at most {most:,} (wsrn's stated limit, "
                                    f"docs/RELIABILITY.md), got {len(items):,}")
        macs = [o.mac for o in self.objects] + [self.robot.mac]
        if len(set(macs)) != len(macs):
            raise ScenarioError(f"scenario {self.name!r}: MAC addresses must be unique")
        for i, o in enumerate(self.objects):
            if not self.environment.contains(o.position):
                raise ScenarioError(
                    f"scenario {self.name!r}: objects[{i}] ({o.name}) at {o.position} lies outside "
                    f"the environment {self.environment.size_m}"
                )
        for i, s in enumerate(self.robot.stations):
            if not self.environment.contains((*s, self.robot.antenna_height_m)):
                raise ScenarioError(
                    f"scenario {self.name!r}: robot.stations[{i}] {s} lies outside the environment"
                )

    # -- convenient views -------------------------------------------------------------------
    @property
    def n_objects(self) -> int:
        return len(self.objects)

    def object_positions(self) -> np.ndarray:
        """(n, 3) array of true object positions."""
        return np.array([o.position for o in self.objects], dtype=float).reshape(-1, 3)

    def station_positions(self) -> np.ndarray:
        """(m, 3) array of station antenna positions."""
        h = self.robot.antenna_height_m
        return np.array([(x, y, h) for x, y in self.robot.stations], dtype=float)

    def path_length_m(self) -> float:
        pts = [self.robot.start[:2], *self.robot.stations]
        return float(sum(math.dist(a, b) for a, b in zip(pts, pts[1:])))

    def with_radio(self, **changes: object) -> Scenario:
        return replace(self, radio=replace(self.radio, **changes))

    def summary_line(self) -> str:
        env = self.environment
        size = f"{env.size_m[0]:g} m x {env.size_m[1]:g} m"
        return (
            f"{env.kind}, {size}, {self.n_objects} objects, {len(self.robot.stations)} stations"
            + (f", {len(self.obstacles)} obstacles" if self.obstacles else "")
            + (f": {self.description}" if self.description else "")
        )


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario from TOML; errors name the file and the field."""
    data = load_toml(path)
    try:
        return from_dict(Scenario, data)
    except ConfigError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    save_toml(scenario, path)


def scenario_to_dict(scenario: Scenario) -> dict:
    return to_dict(scenario)
