"""The robot's ranging model (eq. 1), calibrated before the mission.

A real deployment calibrates its motes once, at known distances; the simulation does the same
on separate runs of the same scenario and configuration (seeds :data:`CALIBRATION_SEEDS`,
never the mission's own seed), with the true distances known: :func:`wsrn.mapping.calibrate`
fits ``P0``, ``eta``, the residual ``sigma_dB``, each mote's RSSI offset and (``curvature``) the
bend of the power-distance curve. Three tours:

* ``"path"`` (the default): the scenario's fixed path, a straight eq. (1): exactly Table 1's
  calibration (the ranges of eq. 2 the paper's mappers use);
* ``"both"``: the fixed path's runs and the lattice tour's together (near and far links),
  fitted with eq. (1'), the reverberant floor and a distance-dependent std
  (:func:`~wsrn.mapping.fit_path_loss` with ``floor``): a model for the RSSI (dB) domain,
  whose Fisher information tells near links (precise) from far ones (on the floor, nearly
  blind). The batch graph's likelihood in Table 1 and ``bench.stations``; given to the
  mission (``ranging=``), its online map works in the dB domain too (measured no better at
  choosing stations: docs/BENCHMARKS.md, "Where to measure");
* ``"lattice"``: up to :data:`LATTICE_STATIONS` stations on a :data:`LATTICE_SPACING_M` lattice
  of the free floor, so that the calibration sees the near links (< 1 m) a robot that chooses
  its stations takes, with the curved model, which reads them without the straight line's
  30-40 % short bias. Measured, it maps worse (far ranges become the noisy ones):
  docs/BENCHMARKS.md, "Where to measure".
"""

from __future__ import annotations

import functools
from dataclasses import replace

from wsrn.config import dump_toml
from wsrn.mission._config import RunConfig

__all__ = ["calibration_model", "calibration_seeds", "CALIBRATION_SEEDS"]

#: The same calibration seeds as the Table 1 experiment.
CALIBRATION_SEEDS = (1000, 1001, 1002, 1003)
#: The lattice tour: station spacing and the most stations per run (a seeded subset).
LATTICE_SPACING_M = 1.0
LATTICE_STATIONS = 40
TOURS = ("path", "lattice", "both")


def _lattice(scenario):
    import numpy as np

    from wsrn.mission._planner import OccupancyGrid

    pts = OccupancyGrid.from_scenario(scenario).free_points(LATTICE_SPACING_M)
    if len(pts) > LATTICE_STATIONS:
        keep = np.sort(np.random.default_rng(0).choice(len(pts), LATTICE_STATIONS, replace=False))
        pts = pts[keep]
    # visit them in a nearest-neighbour order from the start (a tour, not a zig-zag)
    order, here, left = [], np.asarray(scenario.robot.start[:2], float), list(range(len(pts)))
    while left:
        k = min(left, key=lambda i: float(np.hypot(*(pts[i] - here))))
        order.append(k)
        left.remove(k)
        here = pts[k]
    return replace(scenario, robot=replace(scenario.robot, stations=tuple((float(x), float(y)) for x, y in pts[order])))


@functools.lru_cache(maxsize=16)
def _cached(key: str, scenario_toml: str, tour: str, seeds: tuple[int, ...]) -> dict:
    import tomllib

    from wsrn.config import from_dict
    from wsrn.mapping._from_run import calibrate, run_data_from_radio_run
    from wsrn.mission._radio_run import simulate_radio
    from wsrn.world import Scenario

    cfg = from_dict(RunConfig, tomllib.loads(key))
    sc = from_dict(Scenario, tomllib.loads(scenario_toml))
    scenarios = {"path": [sc], "lattice": [_lattice(sc)], "both": [sc, _lattice(sc)]}[tour]
    runs = [run_data_from_radio_run(simulate_radio(s_, cfg, s)) for s_ in scenarios for s in seeds]
    return calibrate(runs, curvature=tour == "lattice", floor=tour == "both").to_dict()


def calibration_model(config: RunConfig, tour: str = "path", exclude_seed: int | None = None):
    """The :class:`~wsrn.mapping.PathLossModel` calibrated for this scenario and configuration.

    ``tour``: see the module docstring. ``exclude_seed``: the mission's own seed, never used
    for calibration (the next free seed takes its place). Cached per process (the same
    configuration is calibrated once).
    """
    from wsrn.mapping import PathLossModel

    if tour not in TOURS:
        raise ValueError(f"tour must be one of {TOURS}, got {tour!r}")
    base = replace(config, mission=type(config.mission)(), camera=type(config.camera)(),
                   vision=type(config.vision)(), security=None, attack=None, faults=None)  # the channel is the same
    sc = config.resolve_scenario()
    return PathLossModel.from_dict(_cached(dump_toml(base), dump_toml(sc), tour, calibration_seeds(exclude_seed)))


def calibration_seeds(exclude_seed: int | None = None) -> tuple[int, ...]:
    """The seeds :func:`calibration_model` simulates: :data:`CALIBRATION_SEEDS`, the mission's own
    ``exclude_seed`` replaced by the next free one."""
    seeds = [s for s in CALIBRATION_SEEDS if s != exclude_seed]
    if len(seeds) < len(CALIBRATION_SEEDS):
        seeds.append(max(CALIBRATION_SEEDS) + 1)
    return tuple(seeds)
