"""The run contract of a mission: typed outcomes, written out as ``summary.json``.

:class:`MissionResult` is what :class:`~wsrn.mission.Mission` returns; its
:meth:`MissionResult.summary` is the radio run's summary (rounds, samples, losses, energy,
discovery, harvests, ground truth) plus the mission's own sections: the policy and stations
chosen, the phases' timeline, per-object outcomes and errors, and headline numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wsrn.mission._log import PhaseRecord as PhaseSpan  # one phase record, in the log and in the result

__all__ = ["ObjectOutcome", "PhaseSpan", "StationVisit", "MissionResult", "OUTCOMES"]

#: What can end a target: approached, or the short word for what stopped it.
OUTCOMES = (
    "approached",      # stopped at the interaction point, facing the object
    "not-discovered",  # never heard by radio (out of range everywhere the robot went)
    "not-mapped",      # heard, but the map could not place it (too few ranges)
    "unreachable",     # no collision-free path to a viewpoint
    "transfer-failed",  # its descriptor cloud did not arrive (or failed its CRC)
    "not-found",       # never recognised in the camera within the search bound
    "lost",            # recognised, but the approach could not re-acquire it (or ran out of time)
    "blocked",         # the interaction point lies inside furniture: stopped where the floor plan ends
    "not-attempted",   # the mission stopped before this phase (--until) or not a --target
)


def _num(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


@dataclass
class StationVisit:
    """A harvesting station the robot chose (or took from the scenario's path)."""

    index: int
    true_xy: tuple[float, float]
    planned_xy: tuple[float, float]
    arrived_s: float
    policy: str
    gain: float | None = None
    path_m: float | None = None
    map_error_m: float | None = None  # the online map's mean object error after this harvest (truth known)

    def as_dict(self) -> dict[str, Any]:
        return {"index": self.index, "true_xy": list(self.true_xy), "planned_xy": list(self.planned_xy),
                "arrived_s": self.arrived_s, "policy": self.policy, "gain": _num(self.gain),
                "path_m": _num(self.path_m), "map_error_m": _num(self.map_error_m)}


@dataclass
class ObjectOutcome:
    """How the mission ended for one smart object, with its errors against the truth.

    Attributes
    ----------
    map_error_m : float or None
        Radio map (online iSAM2 estimate before any camera fix) against the true position.
    fused_error_m : float or None
        After the visual fix was added to the map as a measurement.
    approach_error_m : float or None
        Distance between where the robot stopped and the true interaction point (the point
        ``interaction_distance_m`` in front of the object's true surface along the robot's final
        heading).
    phase_s : dict
        Simulated seconds spent in each phase for this target.
    """

    id: str
    name: str
    outcome: str = "not-attempted"
    reason: str = ""
    map_xy: tuple[float, float] | None = None
    map_cov: tuple[tuple[float, float], tuple[float, float]] | None = None
    map_error_m: float | None = None
    fused_xy: tuple[float, float] | None = None
    fused_error_m: float | None = None
    approach_error_m: float | None = None
    stop_pose: tuple[float, float, float] | None = None
    phase_s: dict[str, float] = field(default_factory=dict)
    transfer: dict[str, Any] | None = None
    frames: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "reason": self.reason,
            "map_xy": None if self.map_xy is None else [float(v) for v in self.map_xy],
            "map_cov": None if self.map_cov is None else [[float(v) for v in r] for r in self.map_cov],
            "map_error_m": _num(self.map_error_m),
            "fused_xy": None if self.fused_xy is None else [float(v) for v in self.fused_xy],
            "fused_error_m": _num(self.fused_error_m),
            "approach_error_m": _num(self.approach_error_m),
            "stop_pose": None if self.stop_pose is None else [float(v) for v in self.stop_pose],
            "phase_s": {k: float(v) for k, v in self.phase_s.items()},
            "transfer": self.transfer,
            "frames": self.frames,
        }


def _mean(vals: list[float | None]) -> float | None:
    v = [x for x in vals if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else None


@dataclass
class MissionResult:
    """Everything a mission produced (the radio run inside it, and the mission's own record)."""

    radio: Any  # wsrn.mission.RadioRun
    policy: str
    until: str
    station_budget: int
    stations: list[StationVisit]
    phases: list[PhaseSpan]
    objects: dict[str, ObjectOutcome]
    ranging_model: dict[str, Any]
    complete: bool = True
    security: dict[str, Any] | None = None  # link-layer security and attacks (only with [security]/[attack])
    faults: dict[str, Any] | None = None  # what the faults did and cost (only with [faults])

    def headline(self) -> dict[str, Any]:
        outs = list(self.objects.values())
        return {
            "objects": len(outs),
            "approached": sum(o.outcome == "approached" for o in outs),
            "mean_map_error_m": _mean([o.map_error_m for o in outs]),
            "mean_fused_error_m": _mean([o.fused_error_m for o in outs]),
            "mean_approach_error_m": _mean([o.approach_error_m for o in outs]),
            "max_approach_error_m": max((o.approach_error_m for o in outs if o.approach_error_m is not None),
                                        default=None),
            "stations": len(self.stations),
            "mission_time_s": self.radio.sim_time_s,
        }

    def phase_totals(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for p in self.phases:
            out[p.name] = out.get(p.name, 0.0) + p.duration_s
        return out

    def summary(self) -> dict[str, Any]:
        """``summary.json``: the radio run's summary with the mission's sections merged in."""
        s = self.radio.summary()
        s["complete"] = self.complete
        s["mission"] = {
            "explore": self.policy,
            "until": self.until,
            "station_budget": self.station_budget,
            "phase_totals_s": self.phase_totals(),
        }
        s["stations"] = [v.as_dict() for v in self.stations]
        s["phases"] = [p.as_dict() for p in self.phases]
        for o in s["objects"]:
            out = self.objects.get(o["id"])
            if out is not None:
                o.update(out.as_dict())
        s["ranging_model"] = self.ranging_model
        if self.security is not None:
            s["security"] = self.security
        if self.faults is not None:
            s["faults"] = self.faults
        avoid = getattr(self.radio.robot, "avoidance", None)
        if avoid is not None:  # [protocol.harvest] avoid_loss_above (off by default)
            s["channel_avoidance"] = avoid.summary()
        s["headline"] = self.headline()
        return s
