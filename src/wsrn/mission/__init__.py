"""Mission: the controller that runs the phases (now: discovery and RSSI harvesting)."""

from wsrn.mission._body import RobotBody, visit_stations
from wsrn.mission._config import RunConfig, load_run_config
from wsrn.mission._log import MissionLog, MissionLogError
from wsrn.mission._planner import OccupancyGrid, distance_map, path_length, plan_path
from wsrn.mission._radio_run import (
    RSSI_CSV_COLUMNS,
    RadioRun,
    run_radio_to_dir,
    simulate_radio,
    summary_json,
    write_radio_outputs,
)

__all__ = [
    "OccupancyGrid",
    "RobotBody",
    "distance_map",
    "path_length",
    "plan_path",
    "visit_stations",
    "MissionLog",
    "MissionLogError",
    "RSSI_CSV_COLUMNS",
    "RadioRun",
    "RunConfig",
    "load_run_config",
    "run_radio_to_dir",
    "simulate_radio",
    "summary_json",
    "write_radio_outputs",
]
