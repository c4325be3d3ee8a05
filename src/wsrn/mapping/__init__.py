"""Mapping: RSSI ranging (eq. 1-2), observations, and the mappers (EKF, PF, MDS, factor graph)."""

from wsrn.mapping._base import (
    MAPPER_MODULES,
    MAPPERS,
    PAPER_PARAMS,
    Mapper,
    MapResult,
    make_mapper,
    mapper_names,
    register,
)
from wsrn.mapping._g2o import g2o_text, write_g2o
from wsrn.mapping._observations import (
    GroundTruth,
    MappingError,
    ObjectRanges,
    Observations,
    Odometry,
    RobotRanges,
    integrate_odometry,
    poses_at,
)
from wsrn.mapping._ranging import (
    PathLossModel,
    RangingError,
    channel_average,
    fit_path_loss,
    rssi_to_distance,
)

__all__ = [
    "MAPPERS",
    "MAPPER_MODULES",
    "PAPER_PARAMS",
    "mapper_names",
    "GroundTruth",
    "MapResult",
    "Mapper",
    "MapEstimate",
    "MappingError",
    "ObjectRanges",
    "Observations",
    "Odometry",
    "OnlineMapParams",
    "OnlineRangeMap",
    "PathLossModel",
    "RangingError",
    "RobotRanges",
    "channel_average",
    "fit_path_loss",
    "g2o_text",
    "integrate_odometry",
    "make_mapper",
    "poses_at",
    "register",
    "rssi_to_distance",
    "write_g2o",
]

#: Exported lazily: the online map imports gtsam, which ``import wsrn.mapping`` must not pay for.
_LAZY = {"MapEstimate": "wsrn.mapping._online", "OnlineMapParams": "wsrn.mapping._online",
         "OnlineRangeMap": "wsrn.mapping._online"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'wsrn.mapping' has no attribute {name!r}")
