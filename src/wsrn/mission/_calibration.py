"""The robot's ranging model (eq. 1), calibrated before the mission as Table 1's runs are.

A real deployment calibrates its motes once, at known distances; the simulation does the same
on separate runs of the same scenario and configuration (the paper's fixed path, seeds
:data:`CALIBRATION_SEEDS`, never the mission's own seed), with the true distances known:
:func:`wsrn.mapping.calibrate` fits ``P0``, ``eta``, the residual ``sigma_dB`` and each mote's
RSSI offset.
"""

from __future__ import annotations

import functools
from dataclasses import replace

from wsrn.config import dump_toml
from wsrn.mission._config import RunConfig

__all__ = ["calibration_model", "CALIBRATION_SEEDS"]

#: The same calibration seeds as the Table 1 experiment.
CALIBRATION_SEEDS = (1000, 1001, 1002, 1003)


@functools.lru_cache(maxsize=16)
def _cached(key: str, scenario_toml: str) -> dict:
    import tomllib

    from wsrn.config import from_dict
    from wsrn.mapping._from_run import calibrate, run_data_from_radio_run
    from wsrn.mission._radio_run import simulate_radio
    from wsrn.world import Scenario

    cfg = from_dict(RunConfig, tomllib.loads(key))
    sc = from_dict(Scenario, tomllib.loads(scenario_toml))
    runs = [run_data_from_radio_run(simulate_radio(sc, cfg, s)) for s in CALIBRATION_SEEDS]
    return calibrate(runs).to_dict()


def calibration_model(config: RunConfig):
    """The :class:`~wsrn.mapping.PathLossModel` calibrated for this scenario and configuration.

    Cached per process (the same configuration is calibrated once).
    """
    from wsrn.mapping import PathLossModel

    base = replace(config, mission=type(config.mission)(), camera=type(config.camera)(),
                   vision=type(config.vision)())
    sc = config.resolve_scenario()
    return PathLossModel.from_dict(_cached(dump_toml(base), dump_toml(sc)))
