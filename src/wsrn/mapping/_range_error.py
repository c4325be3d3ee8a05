"""One calibration of the ranges' systematic error, served to every mapper.

The factor graph chooses the ranges' systematic error model from the data
(:class:`~wsrn.mapping._graph.FactorGraphMapper` with ``bias="auto"``, ``scale="auto"``: none,
an offset, a scale or both, the offset shared or per object, by an information criterion on the
graph's residuals) and estimates it with the map. The mappers that cannot estimate it
themselves (EKF, PF, MDS) are served the ranges it implies, ``r' = (r - b_j) / (1 + s)`` and
``sigma' = sigma / (1 + s)``: :func:`calibrate_ranges`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from wsrn.mapping._observations import MappingError, Observations

__all__ = ["calibrate_ranges", "apply_range_error", "MODEL_SETTINGS"]

#: Model name -> the graph's (bias, scale) settings.
MODEL_SETTINGS = {
    "auto": ("auto", "auto"),
    "none": ("none", "none"),
    "offset": ("shared", "none"),
    "offset-per-object": ("per-object", "none"),
    "scale": ("none", "shared"),
    "offset+scale": ("shared", "shared"),
    "offset-per-object+scale": ("per-object", "shared"),
}


def calibrate_ranges(obs: Observations, model: str = "auto", **graph_params: Any
                     ) -> tuple[Observations, dict[str, Any]]:
    """Estimate the ranges' systematic error with the factor graph and remove it.

    Parameters
    ----------
    obs : Observations
    model : str
        A key of :data:`MODEL_SETTINGS`: ``"auto"`` chooses it from the data.
    **graph_params
        Further :class:`~wsrn.mapping._graph.FactorGraphMapper` parameters.

    Returns
    -------
    corrected : Observations
        ``obs`` with the robot-object ranges corrected (:func:`apply_range_error`).
    report : dict
        The graph's ``info["range_error_model"]`` (model, criterion table, offset(s), scale).
    """
    from wsrn.mapping._graph import FactorGraphMapper

    try:
        bias, scale = MODEL_SETTINGS[model]
    except KeyError:
        raise MappingError(f"range error model: expected one of {tuple(MODEL_SETTINGS)}, got {model!r}") from None
    params = {"covariances": False, **graph_params, "bias": bias, "scale": scale}
    res = FactorGraphMapper(**params).locate(obs)
    info = res.info or {}
    report = dict(info.get("range_error_model") or {})
    if "offset_m" not in report:  # a fixed model: the graph's estimate
        report.update(selected=next(k for k, v in MODEL_SETTINGS.items() if v == (bias, scale)),
                      offset_m=info.get("bias_m"), scale_value=float(info.get("scale") or 0.0))
    return apply_range_error(obs, report), report


def apply_range_error(obs: Observations, report: dict[str, Any]) -> Observations:
    """``obs`` with ranges ``(r - b_j) / (1 + s)`` (clipped at 0) and sigmas ``sigma / (1 + s)``.

    ``report["offset_m"]`` is None (no offset), one number (shared) or one per object (None
    for an object without ranges); ``report["scale_value"]`` is ``s``.
    """
    rr = obs.ranges
    off = report.get("offset_m")
    if off is None:
        b = np.zeros(len(rr))
    elif np.ndim(off) == 0:
        b = np.full(len(rr), float(off))
    else:
        per = np.array([0.0 if v is None else float(v) for v in off])
        if len(per) != obs.n_objects:
            raise MappingError(f"range error model: {len(per)} offsets for {obs.n_objects} objects")
        b = per[rr.object_index]
    s = float(report.get("scale_value") or 0.0)
    if not b.any() and s == 0.0:
        return obs
    return replace(obs, ranges=replace(rr, range_m=np.maximum(0.0, (rr.range_m - b) / (1.0 + s)),
                                       sigma_m=rr.sigma_m / (1.0 + s)))
