"""The systematic range-error model chosen from the data (graph ``bias="auto"``, ``scale="auto"``).

Synthetic logs with a known error (seeded): the information criterion picks the model that made
them, the selected solve recovers the offset / scale, and the other mappers are served the same
calibration (:func:`wsrn.mapping.calibrate_ranges`).
"""

from __future__ import annotations

import numpy as np
import pytest

from wsrn.mapping import GroundTruth, Observations, Odometry, RobotRanges, integrate_odometry, make_mapper
from wsrn.mapping._graph import RANGE_ERROR_MODELS, FactorGraphMapper
from wsrn.mapping._range_error import apply_range_error, calibrate_ranges

BEACONS = np.array([[5.0, 18.0], [-14.0, 6.0], [2.0, -16.0], [20.0, -2.0]])
SIGMA_M = 0.3


def noisy_log(offset_m: float | np.ndarray = 0.0, scale: float = 0.0, seed: int = 3, n_steps: int = 1000,
              every: int = 4) -> tuple[Observations, GroundTruth]:
    """A wiggly 250 m tour among 4 beacons: odometry with 1 % / 2 mrad noise, ranges with
    ``r = (1 + scale) d + offset + N(0, 0.3 m)`` every ``every`` steps."""
    rng = np.random.default_rng(seed)
    k = np.arange(n_steps)
    d = np.full(n_steps, 0.25)
    h = 0.25 / 9.0 * (0.5 + np.sin(2 * np.pi * k / 330.0))
    pose0 = np.array([0.0, -6.0, 0.3])
    poses = integrate_odometry(pose0, d, h)
    t = 0.25 * (k + 1)
    at = np.arange(every - 1, n_steps, every)
    ti = np.repeat(t[at], len(BEACONS))
    oi = np.tile(np.arange(len(BEACONS)), len(at))
    dist = np.linalg.norm(poses[at + 1, None, :2] - BEACONS[None], axis=2).ravel()
    off = np.broadcast_to(np.asarray(offset_m, float), (len(BEACONS),))[oi]
    r = (1.0 + scale) * dist + off + rng.normal(0.0, SIGMA_M, len(dist))
    odo = Odometry(t, d * (1 + rng.normal(0, 0.01, n_steps)), h + rng.normal(0, 0.002, n_steps),
                   sigma_dist_frac=0.01, sigma_heading_rad_per_m=0.005, sigma_heading_rad_per_step=0.002)
    obs = Observations(tuple(f"b{j}" for j in range(len(BEACONS))), odo,
                       RobotRanges(ti, oi, np.maximum(r, 0.0), np.full(len(r), SIGMA_M)), pose0, 0.0)
    return obs, GroundTruth(BEACONS.copy(), np.concatenate([[0.0], t]), poses[:, :2])


CASES = [
    ("none", {}),
    ("offset", {"offset_m": 1.2}),
    ("scale", {"scale": 0.06}),
    ("offset+scale", {"offset_m": 0.8, "scale": 0.05}),
    ("offset-per-object", {"offset_m": np.array([1.5, -0.5, 0.4, 2.5])}),
]


@pytest.mark.parametrize("expected, error", CASES, ids=[c[0] for c in CASES])
def test_selection_picks_the_model_that_made_the_log(expected, error):
    obs, truth = noisy_log(**error)
    res = FactorGraphMapper(covariances=False).locate(obs)
    sel = res.info["range_error_model"]
    assert sel["selected"] == expected, [(c["model"], round(c["bic"], 1)) for c in sel["candidates"]]
    assert [c["model"] for c in sel["candidates"]] == list(RANGE_ERROR_MODELS.values())
    # a per-object offset trades against moving the object along its ranges: looser
    assert res.errors(truth).max() < (1.0 if expected == "offset-per-object" else 0.35)
    if "scale" in error:
        assert sel["scale_value"] == pytest.approx(error["scale"], abs=0.006)
    if expected == "offset":
        assert sel["offset_m"] == pytest.approx(1.2, abs=0.15)
    assert sel["sigma_m"] == pytest.approx(SIGMA_M, rel=0.2)


def test_fixed_settings_restrict_the_candidates():
    obs, _ = noisy_log(offset_m=0.8, scale=0.05)
    sel = FactorGraphMapper(scale="none", covariances=False).locate(obs).info["range_error_model"]
    assert [c["model"] for c in sel["candidates"]] == ["none", "offset", "offset-per-object"]
    assert sel["selected"] in ("offset", "offset-per-object")
    res = FactorGraphMapper(bias="none", scale="none").locate(obs)
    assert "candidates" not in (res.info or {}).get("range_error_model", {})


def test_isam2_selects_among_offsets_only():
    obs, _ = noisy_log(offset_m=1.2, n_steps=600)
    sel = FactorGraphMapper(solver="isam2", covariances=False).locate(obs).info["range_error_model"]
    assert [c["model"] for c in sel["candidates"]] == ["none", "offset", "offset-per-object"]
    assert sel["selected"] == "offset"


def test_auto_is_none_for_rssi_ranges():
    obs, _ = noisy_log(scale=0.06, n_steps=400)
    rssi = -40.0 - 20.0 * np.log10(np.maximum(obs.ranges.range_m, 0.1))
    from dataclasses import replace

    obs = replace(obs, ranges=replace(obs.ranges, rssi_dbm=rssi))
    info = FactorGraphMapper(covariances=False).locate(obs).info
    assert info["range_error_model"]["selected"] == "none" and "RSSI" in info["range_error_model"]["reason"]
    assert info["bias_mode"] == "none" and info["scale_mode"] == "none"


def test_other_mappers_are_served_the_calibration():
    obs, truth = noisy_log(offset_m=0.8, scale=0.05, seed=5)
    corrected, model = calibrate_ranges(obs)
    assert model["selected"] == "offset+scale"
    rr, cr = obs.ranges, corrected.ranges
    want = np.maximum(0.0, (rr.range_m - model["offset_m"]) / (1 + model["scale_value"]))
    np.testing.assert_allclose(cr.range_m, want)
    np.testing.assert_allclose(cr.sigma_m, rr.sigma_m / (1 + model["scale_value"]))
    raw = make_mapper("ekf").locate(obs).errors(truth).mean()
    cal = make_mapper("ekf").locate(corrected).errors(truth).mean()
    assert cal < 0.5 * raw
    # a model that corrects nothing leaves the ranges as they are
    same = apply_range_error(obs, {"selected": "none", "offset_m": None, "scale_value": 0.0})
    np.testing.assert_array_equal(same.ranges.range_m, rr.range_m)
