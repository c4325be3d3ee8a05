"""One interface for every mapper: observations in, object positions with covariance out.

A mapper is a small class whose ``__init__`` holds hyperparameters only (literal defaults);
the public :meth:`Mapper.locate` checks the input, times the work and calls the subclass's
``_locate`` hook. :data:`MAPPERS` is the registry the CLI and the experiments use.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from wsrn.mapping._observations import GroundTruth, MappingError, Observations
from wsrn.registry import MAPPER_MODULES

__all__ = ["Mapper", "MapResult", "MAPPERS", "MAPPER_MODULES", "PAPER_PARAMS", "register", "make_mapper",
           "mapper_names"]


@dataclass
class MapResult:
    """A mapper's answer.

    Attributes
    ----------
    algorithm : str
    object_ids : tuple of str
    positions : (n, 2) array
        Estimated object positions; NaN rows for objects the mapper could not place.
    covariances : (n, 2, 2) array
    robot_path : (K, 3) array
        The mapper's estimate of the robot's poses (dead reckoning if it does not estimate them).
    robot_path_time_s : (K,) array
    seconds : float
        Wall time of ``locate``.
    info : dict
        Algorithm-specific diagnostics (iterations, final cost, ...), JSON-friendly.
    """

    algorithm: str
    object_ids: tuple[str, ...]
    positions: np.ndarray
    covariances: np.ndarray
    robot_path: np.ndarray
    robot_path_time_s: np.ndarray
    seconds: float = 0.0
    info: dict[str, Any] | None = None

    def errors(self, truth: GroundTruth) -> np.ndarray:
        """Per-object Euclidean error against the ground truth, (n,)."""
        return np.linalg.norm(self.positions - np.asarray(truth.object_xy, float), axis=1)

    def to_json(self, truth: GroundTruth | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {
            "algorithm": self.algorithm,
            "objects": [
                {
                    "id": oid,
                    "x": _num(self.positions[i, 0]),
                    "y": _num(self.positions[i, 1]),
                    "cov": [[_num(v) for v in row] for row in self.covariances[i]],
                }
                for i, oid in enumerate(self.object_ids)
            ],
            "robot_path": [[_num(v) for v in p] for p in self.robot_path],
        }
        if self.info:
            out["info"] = self.info
        if truth is not None:
            err = self.errors(truth)
            for i, o in enumerate(out["objects"]):
                o["error_m"] = _num(err[i])
            out["mean_error_m"] = _num(float(np.nanmean(err)))
        return out


def _num(v: float) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


class Mapper:
    """Base class: subclasses set ``name`` and ``paper`` and implement ``_locate``."""

    name: ClassVar[str] = ""
    paper: ClassVar[str] = ""

    def locate(self, obs: Observations) -> MapResult:
        """Estimate the objects' positions from ``obs``."""
        if not isinstance(obs, Observations):
            raise MappingError(f"{self.name}: expected Observations, got {type(obs).__name__}")
        t0 = time.perf_counter()
        try:
            res = self._locate(obs)
        except (RuntimeError, np.linalg.LinAlgError) as exc:
            text = " ".join(str(exc).split())
            if not any(w in text.lower() for w in ("indeterminant", "indeterminate", "singular", "not positive")):
                raise
            near = re.search(r"near variable\s+(\S+)(?:\s+\(Symbol:\s*([^)]+)\))?", text)
            where = f" near variable {near.group(2) or near.group(1)}" if near else ""
            raise MappingError(f"{self.name}: cannot solve: the linear system is indeterminate{where} (the "
                               "observations leave an unknown unconstrained, or their values are absurd)") from None
        res.seconds = time.perf_counter() - t0
        n = obs.n_objects
        if res.positions.shape != (n, 2) or res.covariances.shape != (n, 2, 2):
            raise AssertionError(f"{self.name}: result has the wrong shape")  # a bug, not input
        return res

    def _locate(self, obs: Observations) -> MapResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def _dead_reckoning_result(
        self, obs: Observations, positions: np.ndarray, covariances: np.ndarray, info: dict | None = None
    ) -> MapResult:
        t, poses = obs.dead_reckoning()
        return MapResult(self.name, obs.object_ids, positions, covariances, poses, t, info=info)


MAPPERS: dict[str, type[Mapper]] = {}

#: The paper's own settings of its mappers where the defaults differ (the defaults are what measures
#: best): Table 1 and the experiments that compare with the paper's numbers use these.
PAPER_PARAMS: dict[str, dict[str, Any]] = {"mds": {"weighting": "paper"}, "mds-internode": {"weighting": "paper"}}


def register(cls: type[Mapper]) -> type[Mapper]:
    if not cls.name:
        raise TypeError("a mapper needs a name")
    MAPPERS[cls.name] = cls
    return cls




def mapper_names() -> list[str]:
    """Every mapper the registry knows, in the paper's order, ours last."""
    return list(MAPPER_MODULES)


def make_mapper(name: str, **params: Any) -> Mapper:
    if name not in MAPPERS and name in MAPPER_MODULES:
        import importlib

        importlib.import_module(MAPPER_MODULES[name])
    try:
        cls = MAPPERS[name]
    except KeyError:
        raise MappingError(f"unknown mapper {name!r} (known: {', '.join(sorted(MAPPERS))})") from None
    return cls(**params)
