"""The factor graph in the RSSI (dB) domain: eq. (1') with the reverberant floor."""

from dataclasses import replace

import numpy as np
import pytest

from wsrn.mapping import MappingError, PathLossModel, fit_path_loss, make_mapper
from wsrn.mapping._synthetic import synthetic_problem

#: A room like the indoor scenario's: direct ray eta 2.4, diffuse floor 13 dB below 1 m.
ROOM = PathLossModel(-42.0, 2.4, 3.0, floor_dbm=-55.0, sigma_exponent=0.2)
HEIGHT = 0.4


def _rssi_problem(seed: int, noise: bool = True):
    """Exact synthetic geometry; RSSI drawn from ROOM; eq. (2) ranges from a straight fit of it."""
    obs, truth = synthetic_problem(6, 14, seed=seed, area_m=10.0, odometry_noise=0.02 if noise else 0.0)
    rng = np.random.default_rng(100 + seed)

    def draw(dh: np.ndarray, dz: float) -> np.ndarray:
        d = np.sqrt(dh**2 + dz**2)
        return ROOM.rssi(d) + (rng.normal(0.0, 1.0, d.shape) * ROOM.sigma_at(d) if noise else 0.0)

    d_cal = rng.uniform(0.4, 9.0, 3000)
    straight = fit_path_loss(d_cal, draw(d_cal, 0.0))
    rr, oo = obs.ranges, obs.object_ranges
    p_r, p_o = draw(rr.range_m, HEIGHT), draw(oo.range_m, 0.0)
    sig = straight.log_range_sigma()
    r_r, r_o = np.maximum(0.2, straight.distance(p_r)), np.maximum(0.2, straight.distance(p_o))
    obs = replace(obs, ranges=replace(rr, range_m=r_r, sigma_m=r_r * sig, rssi_dbm=p_r),
                  object_ranges=replace(oo, range_m=r_o, sigma_m=r_o * sig, rssi_dbm=p_o))
    return obs, truth


def test_floor_model_is_exact_on_noise_free_rssi():
    obs, truth = _rssi_problem(1, noise=False)
    # (no pull towards the biased eq. 2 start, iterated to convergence)
    graph = make_mapper("graph", covariances=False, height_offset_m=HEIGHT, rssi_prior_sigma_m=1e3,
                        rssi_iterations=40)
    res = graph.locate(replace(obs, rssi_model=ROOM))
    assert res.info["range_noise"] == "rssi"
    # exact (< 5 cm) for half the objects; the others end in a local optimum of the dB cost
    # (its far field is flat), still closer on average than the straight eq. (2) ranges put them
    assert np.sum(res.errors(truth) < 0.05) >= 3
    base = make_mapper("graph", covariances=False).locate(obs)
    assert np.mean(res.errors(truth)) < np.mean(base.errors(truth))


def test_floor_model_beats_log_normal_ranges_in_a_reverberant_room():
    errs = {"lognormal": [], "rssi": []}
    for seed in range(6):
        obs, truth = _rssi_problem(seed)
        for mode in errs:
            o = replace(obs, rssi_model=ROOM) if mode == "rssi" else obs
            res = make_mapper("graph", covariances=False, height_offset_m=HEIGHT).locate(o)
            errs[mode].append(float(np.mean(res.errors(truth))))
    assert np.mean(errs["rssi"]) < 0.95 * np.mean(errs["lognormal"])


def test_rssi_mode_needs_a_floor_model():
    obs, _ = _rssi_problem(0)
    with pytest.raises(MappingError, match="rssi_model"):
        make_mapper("graph", range_noise="rssi").locate(obs)
    with pytest.raises(MappingError, match="batch"):
        make_mapper("graph", range_noise="rssi", solver="isam2")
