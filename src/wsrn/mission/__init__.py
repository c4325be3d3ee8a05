"""Mission: the robot as a whole (controller, body, planner) and the run (configuration, result, outputs)."""

from wsrn.mission._body import RobotBody, visit_stations
from wsrn.mission._calibration import CALIBRATION_SEEDS, calibration_model
from wsrn.mission._config import CameraParams, MissionParams, RunConfig, VisionParams, load_run_config
from wsrn.mission._controller import Mission, MissionError, run_mission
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
from wsrn.mission._result import OUTCOMES, MissionResult, ObjectOutcome, PhaseSpan, StationVisit
from wsrn.mission._run_dir import run_mission_to_dir

__all__ = [
    "OccupancyGrid",
    "RobotBody",
    "distance_map",
    "path_length",
    "plan_path",
    "visit_stations",
    "CALIBRATION_SEEDS",
    "OUTCOMES",
    "CameraParams",
    "Mission",
    "MissionError",
    "MissionLog",
    "MissionLogError",
    "MissionParams",
    "MissionResult",
    "ObjectOutcome",
    "PhaseSpan",
    "StationVisit",
    "VisionParams",
    "calibration_model",
    "run_mission",
    "run_mission_to_dir",
    "RSSI_CSV_COLUMNS",
    "RadioRun",
    "RunConfig",
    "load_run_config",
    "run_radio_to_dir",
    "simulate_radio",
    "summary_json",
    "write_radio_outputs",
]
