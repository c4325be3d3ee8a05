"""Range-only SLAM as a factor graph (GTSAM): keyframe poses, objects, range offset and scale.

The unknowns are the robot's poses at keyframes (``Pose2``), the objects' positions
(``Point2``) and, optionally, a systematic range error: a constant offset ``b`` (a ``double``
per object or one shared by all) and a shared scale error ``s``, the range model being
``r = (1 + s) ||t_k - l_j|| + b``. The factors are

* a tight prior on the first pose (the initial pose is known and anchors the map frame);
* ``BetweenFactorPose2`` between consecutive keyframes: the odometry increments between them
  composed, with their covariance propagated through the composition;
* a weak ``PriorFactorPoint2`` per object (large sigma) centred on its initial guess, so the
  system stays determinate while an object is seen through a single range;
* robot-object ranges: ``RangeFactor2D`` without offset, ``RangeFactorWithTransformBias2D``
  (native C++, identity sensor offset) with one, both with a robust (Huber or Tukey) noise
  model;
* object-object ranges: ``RangeFactor2`` (``Point2``-``Point2``), robust, never offset or
  scaled (offset and scale model the robot's ranging chain);
* a weak ``PriorFactorDouble`` per offset variable.

Two solvers: ``"batch"`` (Levenberg-Marquardt over the whole graph) and ``"isam2"``
(incremental: keyframes in time order, ``isam2_batch`` keyframes per update, an object
entering the graph when first seen).

Keyframes
---------
A keyframe is placed at the time of every distinct range reading (so a range always binds to
the pose at its own time; an odometry increment that straddles a reading is split at it, in
proportion to time, along its constant-curvature arc) and, between readings, whenever the
travelled distance crosses a multiple of ``keyframe_m`` or the accumulated turning crosses a
multiple of ``keyframe_rad`` (so long range-free stretches keep a well linearised chain), and
at the end of the log. Readings taken at the same instant (a harvesting station) share one
keyframe. Each piece's ``(dist, heading)`` covariance (``Odometry.increment_covariance``,
split pieces get the same fraction of it) is mapped into the ``Pose2`` tangent space and
composed with the adjoint: for ``T_ac = T_ab T_bc``,
``Sigma_ac = Ad(T_bc^-1) Sigma_ab Ad(T_bc^-1)^T + Sigma_bc``; a small floor
(:data:`ODOMETRY_COV_FLOOR`) keeps a one-step covariance (rank 2) invertible.

Initialisation
--------------
Range-only problems are multimodal, so a wrong initial guess ends in a wrong basin. Each
object's guess comes from :func:`coarse_range_search`: a grid over the dead-reckoned poses at
its readings, scored with a Huber loss, its best few local minima refined on finer grids
(optionally profiling an offset out: ``init_profile_bias``). With ``init="global"`` the
guesses use every reading (the isam2 solver is then incremental in its solve, not in its
initialisation); ``init="delayed"`` (isam2 only) buffers an object's readings until the robot
has travelled ``delay_m`` since its first one, then searches over the *current* iSAM2 pose
estimates: a causal, delayed initialisation. With ``two_stage=True`` the batch solver first
solves without offset and scale, then starts the full problem from that solution with each
offset at the median residual.

Notes
-----
A Python ``CustomFactor`` (:func:`error_biased_range`, ``bias_factor="custom"``) computes the
same biased range with analytic Jacobians; it is the reference twin of the native factor.
Measured on Plaza1 (3529 ranges, 5763 keyframes, shared offset): the batch solve takes about
57 s with it against 0.5 s native, iSAM2 88 s against 7 s. Standalone it linearises 3000
factors in 35 ms (native 1.5 ms); inside the optimisers it is far slower still. So it stays
out of the default path, and the scale (for which GTSAM has no native factor) is found by an
outer search over native solves (see :class:`FactorGraphMapper`).

References
----------
F. Dellaert, M. Kaess, "Square Root SAM", IJRR 25(12), 2006.
M. Kaess et al., "iSAM2: Incremental smoothing and mapping using the Bayes tree", IJRR 31(2),
2012.
J. Djugash, B. Hamner, S. Roth, "Navigating with Ranging Radios: Five Data Sets with Ground
Truth", CMU Robotics Institute, 2009 (the Plaza data).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, ClassVar

import gtsam
import numpy as np
from gtsam import symbol_shorthand

from wsrn.mapping._base import Mapper, MapResult, register
from wsrn.mapping._observations import MappingError, Observations, integrate_odometry, poses_at

__all__ = [
    "FactorGraphMapper",
    "KeyframeChain",
    "build_keyframes",
    "coarse_range_search",
    "error_biased_range",
    "pose2_adjoint",
    "FIRST_POSE_NOISE",
    "ODOMETRY_COV_FLOOR",
    "HUBER_K",
    "TUKEY_K",
    "SOLVERS",
    "BIAS_MODES",
    "SCALE_MODES",
    "RANGE_ERROR_MODELS",
    "CRITERIA",
    "ROBUST_LOSSES",
    "huber_log_normaliser",
]

X = symbol_shorthand.X  # keyframe poses
L = symbol_shorthand.L  # objects
B = symbol_shorthand.B  # range biases: B(j) per object, B(0) when shared

#: The initial pose is known: a tight prior (m, m, rad) anchors the map frame.
FIRST_POSE_NOISE = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-4, 1e-4, 1e-5]))
#: Added to every composed odometry covariance (m^2, m^2, rad^2): one increment is rank 2.
ODOMETRY_COV_FLOOR = np.diag([1e-6, 1e-6, 1e-8])
#: Default M-estimator thresholds, in units of the range sigma (95 % efficiency).
HUBER_K = 1.345
TUKEY_K = 4.685
SOLVERS = ("batch", "isam2")
BIAS_MODES = ("auto", "none", "shared", "per-object")
SCALE_MODES = ("auto", "none", "shared")
#: The systematic range-error models ``bias="auto"`` / ``scale="auto"`` choose from: (bias, scale) -> name.
RANGE_ERROR_MODELS = {
    ("none", "none"): "none",
    ("shared", "none"): "offset",
    ("per-object", "none"): "offset-per-object",
    ("none", "shared"): "scale",
    ("shared", "shared"): "offset+scale",
    ("per-object", "shared"): "offset-per-object+scale",
}
CRITERIA = ("bic", "aic")
ROBUST_LOSSES = ("huber", "tukey", "none")
RANGE_NOISES = ("auto", "gaussian", "lognormal", "rssi")
#: iSAM2: read the current pose estimate back every this many updates (for the next prediction).
ISAM2_REFRESH_UPDATES = 10
_INITS = ("global", "delayed", "mds")
_BIAS_FACTORS = ("native", "custom")
_IDENTITY_POSE = gtsam.Pose2()


# --------------------------------------------------------------------------- keyframes


@dataclass(frozen=True)
class KeyframeChain:
    """Keyframe poses and the odometry between them.

    Attributes
    ----------
    time_s : (K,) array
    poses : (K, 3) array
        Dead-reckoned poses at the keyframes (the initial pose first).
    between : (K-1, 3) array
        Relative pose ``poses[k]^-1 * poses[k+1]`` (x, y, heading in the frame of ``k``).
    between_cov : (K-1, 3, 3) array
        Its covariance in the ``Pose2`` tangent space (GTSAM order x, y, theta).
    distance_m : (K,) array
        Path length travelled up to each keyframe.
    range_keyframe : (N,) int array
        Keyframe of each robot-object range in ``obs.ranges``.
    """

    time_s: np.ndarray
    poses: np.ndarray
    between: np.ndarray
    between_cov: np.ndarray
    distance_m: np.ndarray
    range_keyframe: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)


def pose2_adjoint(poses: np.ndarray) -> np.ndarray:
    """Adjoint maps of ``Pose2`` poses (..., 3) -> (..., 3, 3), GTSAM's (x, y, theta) order."""
    p = np.asarray(poses, float)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    out = np.zeros((*p.shape[:-1], 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = c, -s, p[..., 1]
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = s, c, -p[..., 0]
    out[..., 2, 2] = 1.0
    return out


def _pose2_inverse(p: np.ndarray) -> np.ndarray:
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    return np.stack([-(c * p[..., 0] + s * p[..., 1]), s * p[..., 0] - c * p[..., 1], -p[..., 2]], axis=-1)


def _pose2_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 * b`` for pose arrays (..., 3); heading difference wrapped to (-pi, pi]."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    dth = np.angle(np.exp(1j * (b[..., 2] - a[..., 2])))
    return np.stack([c * dx + s * dy, -s * dx + c * dy, dth], axis=-1)


def build_keyframes(obs: Observations, keyframe_m: float = 1.0, keyframe_rad: float = 0.25) -> KeyframeChain:
    """Decimate the odometry into keyframes (see the module's Keyframes section).

    Parameters
    ----------
    obs : Observations
    keyframe_m : float
        At least one keyframe per ``keyframe_m`` of travel.
    keyframe_rad : float
        At least one keyframe per ``keyframe_rad`` of accumulated turning.

    Returns
    -------
    KeyframeChain
    """
    od = obs.odometry
    t0 = float(obs.t0_s)
    rt = obs.ranges.time_s
    n_inc = len(od)
    if n_inc == 0:
        return KeyframeChain(np.array([t0]), obs.initial_pose[None].copy(), np.zeros((0, 3)), np.zeros((0, 3, 3)),
                             np.zeros(1), np.zeros(len(rt), int))
    t_end = od.time_s
    t_start = np.concatenate([[t0], t_end[:-1]])
    cuts = np.unique(rt[(rt > t0) & (rt <= t_end[-1])])
    kc = np.searchsorted(t_end, cuts, side="left")
    dur = t_end[kc] - t_start[kc]
    with np.errstate(divide="ignore", invalid="ignore"):
        fc = np.where(dur > 0, (cuts - t_start[kc]) / np.where(dur > 0, dur, 1.0), 1.0)
    fc = np.clip(fc, np.finfo(float).tiny, 1.0)

    # piece boundaries: every range time (a cut) and every increment's natural end
    kb = np.concatenate([kc, np.arange(n_inc)])
    fb = np.concatenate([fc, np.ones(n_inc)])
    tb = np.concatenate([cuts, t_end])
    cut = np.concatenate([np.ones(len(cuts), bool), np.zeros(n_inc, bool)])
    order = np.lexsort((~cut, fb, kb))  # by increment, then fraction, a cut before a natural end
    kb, fb, tb, cut = kb[order], fb[order], tb[order], cut[order]
    same_inc = np.concatenate([[False], kb[1:] == kb[:-1]])
    keep = ~(same_inc & np.concatenate([[False], fb[1:] == fb[:-1]]))
    kb, fb, tb, cut = kb[keep], fb[keep], tb[keep], cut[keep]
    same_inc = np.concatenate([[False], kb[1:] == kb[:-1]])
    width = fb - np.where(same_inc, np.concatenate([[0.0], fb[:-1]]), 0.0)

    d_p = width * od.delta_dist_m[kb]
    h_p = width * od.delta_heading_rad[kb]
    c_p = width[:, None, None] * od.increment_covariance(kb)
    poses_p = integrate_odometry(obs.initial_pose, d_p, h_p)[1:]

    cum_d = np.cumsum(np.abs(d_p))
    cum_h = np.cumsum(np.abs(h_p))
    prev_d = np.concatenate([[0.0], cum_d[:-1]])
    prev_h = np.concatenate([[0.0], cum_h[:-1]])
    sel_mask = cut | (np.floor(cum_d / keyframe_m) > np.floor(prev_d / keyframe_m))
    sel_mask |= np.floor(cum_h / keyframe_rad) > np.floor(prev_h / keyframe_rad)
    sel_mask[-1] = True
    sel = np.flatnonzero(sel_mask)

    # piece covariance in its own tangent space, then in the world frame (adjoint at its end)
    half = 0.5 * h_p
    ch, sh, cfull, sfull = np.cos(half), np.sin(half), np.cos(h_p), np.sin(h_p)
    dt = np.stack([np.stack([ch, -0.5 * d_p * sh], -1), np.stack([sh, 0.5 * d_p * ch], -1)], -2)  # d t / d(d, h)
    r_inv = np.stack([np.stack([cfull, sfull], -1), np.stack([-sfull, cfull], -1)], -2)
    jac = np.zeros((len(d_p), 3, 2))
    jac[:, :2, :] = r_inv @ dt
    jac[:, 2, 1] = 1.0
    sigma_p = jac @ c_p @ np.swapaxes(jac, -1, -2)
    ad_p = pose2_adjoint(poses_p)
    w = ad_p @ sigma_p @ np.swapaxes(ad_p, -1, -2)
    starts = np.concatenate([[0], sel[:-1] + 1])
    w_seg = np.add.reduceat(w, starts, axis=0)
    ad_end_inv = pose2_adjoint(_pose2_inverse(poses_p[sel]))
    cov = ad_end_inv @ w_seg @ np.swapaxes(ad_end_inv, -1, -2)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2)) + ODOMETRY_COV_FLOOR

    kf_t = np.concatenate([[t0], tb[sel]])
    kf_p = np.vstack([obs.initial_pose[None], poses_p[sel]])
    between = _pose2_between(kf_p[:-1], kf_p[1:])
    dist = np.concatenate([[0.0], cum_d[sel]])
    rclip = np.clip(rt, t0, t_end[-1])
    rk = np.where(rt <= t0, 0, np.searchsorted(kf_t, rclip, side="left"))
    rk = np.minimum(rk, len(kf_t) - 1)
    return KeyframeChain(kf_t, kf_p, between, cov, dist, rk.astype(int))


# --------------------------------------------------------------------------- initial guesses


def _huber(u: np.ndarray, k: float) -> np.ndarray:
    a = np.abs(u)
    return np.where(a <= k, 0.5 * a * a, k * a - 0.5 * k * k)


def _grid_scores(cells: np.ndarray, anchors: np.ndarray, ranges: np.ndarray, inv_sigma: np.ndarray,
                 with_bias: bool, bias_max: float, k: float) -> tuple[np.ndarray, np.ndarray]:
    n_s = len(ranges)
    chunk = max(1, int(2_000_000 // max(n_s, 1)))
    cost = np.empty(len(cells))
    bias = np.zeros(len(cells))
    for s in range(0, len(cells), chunk):
        c = cells[s:s + chunk]
        d = np.hypot(c[:, None, 0] - anchors[None, :, 0], c[:, None, 1] - anchors[None, :, 1])
        e = ranges[None, :] - d
        if with_bias:
            b = np.clip(np.median(e, axis=1), -bias_max, bias_max)
            e -= b[:, None]
            bias[s:s + chunk] = b
        cost[s:s + chunk] = _huber(e * inv_sigma[None, :], k).sum(axis=1)
    return cost, bias


def _grid(centre: np.ndarray, half: np.ndarray, step: float) -> tuple[np.ndarray, tuple[int, int]]:
    nx = int(np.ceil(half[0] / step))
    ny = int(np.ceil(half[1] / step))
    gx = centre[0] + step * np.arange(-nx, nx + 1)
    gy = centre[1] + step * np.arange(-ny, ny + 1)
    return np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2), (len(gx), len(gy))


def _local_minima(cost: np.ndarray, shape: tuple[int, int], k: int) -> np.ndarray:
    """Flat indices of the ``k`` lowest cells that are no higher than their 8 neighbours."""
    c = cost.reshape(shape)
    padded = np.pad(c, 1, constant_values=np.inf)
    is_min = np.ones(shape, bool)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx or dy:
                is_min &= c <= padded[1 + dx:1 + dx + shape[0], 1 + dy:1 + dy + shape[1]]
    idx = np.flatnonzero(is_min.ravel())
    if len(idx) == 0:
        idx = np.array([int(np.argmin(cost))])
    return idx[np.argsort(cost[idx])[:k]]


def coarse_range_search(
    anchors: np.ndarray,
    ranges: np.ndarray,
    sigmas: np.ndarray,
    *,
    with_bias: bool = False,
    cell_m: float = 1.0,
    bias_max_m: float = 5.0,
    huber_k: float = HUBER_K,
    max_samples: int = 250,
    max_side: int = 100,
    candidates: int = 3,
) -> tuple[np.ndarray, float, float]:
    """Position (and range bias) that best explains ranges from known anchors, by grid search.

    Minimises ``sum_i rho((r_i - b - ||a_i - p||) / sigma_i)`` (Huber ``rho``) over a grid
    covering the anchors' bounding box grown by the largest range. The ``candidates`` lowest
    local minima of that grid are each refined on finer grids (1/5 of the step, +-2.5 steps)
    until the step is below 2 cm, and the best refined one wins: a coarse grid may rank the
    true basin below a spurious one (a mirror image across a nearly straight path). With
    ``with_bias`` each cell's bias is the median residual, clipped to ``+-bias_max_m``.

    Parameters
    ----------
    anchors : (N, 2) array
        Where the ranges were taken from (robot positions, or placed objects).
    ranges, sigmas : (N,) arrays
    with_bias : bool
    cell_m : float
        Step of the first grid (coarsened so that it has at most ``max_side`` cells a side).
    bias_max_m, huber_k : float
    max_samples : int
        At most this many readings are used (evenly spaced in their order).
    max_side, candidates : int

    Returns
    -------
    xy : (2,) array
    bias : float
        0 when ``with_bias`` is False.
    cost : float
        The robust cost at ``xy`` (over the readings used).
    """
    a = np.asarray(anchors, float).reshape(-1, 2)
    r = np.asarray(ranges, float).ravel()
    s = np.asarray(sigmas, float).ravel()
    if len(r) == 0 or len(a) != len(r) or len(s) != len(r):
        raise MappingError(f"coarse_range_search: need matching non-empty anchors/ranges/sigmas, got "
                           f"{len(a)}, {len(r)}, {len(s)}")
    if len(r) > max_samples:
        idx = np.unique(np.linspace(0, len(r) - 1, max_samples).round().astype(int))
        a, r, s = a[idx], r[idx], s[idx]
    inv_s = 1.0 / s
    reach = float(r.max()) + (bias_max_m if with_bias else 0.0) + cell_m
    lo = a.min(axis=0) - reach
    hi = a.max(axis=0) + reach
    step0 = max(cell_m, float((hi - lo).max()) / max_side)
    cells, shape = _grid(0.5 * (lo + hi), 0.5 * (hi - lo), step0)
    cost, bias = _grid_scores(cells, a, r, inv_s, with_bias, bias_max_m, huber_k)
    best_xy, best_b, best_c = cells[0], 0.0, np.inf
    for i in _local_minima(cost, shape, candidates):
        xy, b, c, step = cells[i], float(bias[i]), float(cost[i]), step0
        while step >= 0.02:
            fine, _ = _grid(xy, np.full(2, 2.5 * step), step / 5.0)
            fc, fb = _grid_scores(fine, a, r, inv_s, with_bias, bias_max_m, huber_k)
            j = int(np.argmin(fc))
            if fc[j] <= c:
                xy, b, c = fine[j], float(fb[j]), float(fc[j])
            step /= 5.0
        if c < best_c:
            best_xy, best_b, best_c = xy, b, c
    return np.asarray(best_xy, float).copy(), best_b, best_c


def huber_log_normaliser(k: float) -> float:
    """``ln Z`` of the Huber density ``exp(-rho_k(u)) / Z`` (unit scale)."""
    from scipy.stats import norm

    return float(math.log(math.sqrt(2.0 * math.pi) * (2.0 * norm.cdf(k) - 1.0) + 2.0 * math.exp(-0.5 * k * k) / k))


# --------------------------------------------------------------------------- custom factor


def error_biased_range(measured: float, this: gtsam.CustomFactor, values: gtsam.Values,
                       jacobians: list[np.ndarray] | None) -> np.ndarray:
    """Error ``||t - l|| + b - measured`` of a biased range, keys (Pose2, Point2, double).

    For a ``gtsam.CustomFactor`` (bind ``measured`` with :func:`functools.partial`). The
    Jacobians are analytic: with ``u = (l - t) / ||l - t||`` and GTSAM's right perturbation
    ``t' = t + R dt``, d/d(pose) = ``[-u^T R, 0]``, d/dl = ``u^T``, d/db = 1.
    """
    keys = this.keys()
    pose = values.atPose2(keys[0])
    lm = values.atPoint2(keys[1])
    b = values.atDouble(keys[2])
    diff = np.asarray(lm, float) - np.array([pose.x(), pose.y()])
    d = float(np.hypot(diff[0], diff[1]))
    if jacobians is not None:
        u = diff / d if d > 1e-12 else np.array([1.0, 0.0])
        c, s = np.cos(pose.theta()), np.sin(pose.theta())
        jacobians[0] = np.array([[-(u[0] * c + u[1] * s), -(-u[0] * s + u[1] * c), 0.0]])
        jacobians[1] = u[None, :]
        jacobians[2] = np.ones((1, 1))
    return np.array([d + b - measured])


# --------------------------------------------------------------------------- the mapper


@dataclass
class _Problem:
    """What one ``locate`` call works on (keeps the mapper itself stateless)."""

    obs: Observations
    chain: KeyframeChain
    has_ranges: np.ndarray  # (n,) bool: the robot ranged the object
    guess: np.ndarray  # (n, 2), NaN: not placed (yet)
    prior_xy: np.ndarray | None = None  # (n, 2): the objects' priors centred here instead of at the guess
    prior_sigma_m: float | None = None


def _log_mean(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Logarithmic mean ``(a - b) / (ln a - ln b)`` (``a`` where ``a == b``), elementwise."""
    a = np.maximum(np.asarray(a, float), 1e-6)
    b = np.maximum(np.asarray(b, float), 1e-6)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (a - b) / (np.log(a) - np.log(b))
    return np.where(np.abs(a - b) < 1e-9 * np.maximum(a, b), a, out)


@register
class FactorGraphMapper(Mapper):
    """Range-only SLAM by factor-graph optimisation (GTSAM), batch or incremental.

    Parameters
    ----------
    solver : {"batch", "isam2"}
        Levenberg-Marquardt over the whole graph, or iSAM2 fed keyframe by keyframe.
    bias : {"auto", "none", "shared", "per-object"}
        Estimate a constant range offset ``b``: none, one for all objects, or one per object
        (robot-object ranges only). ``"auto"`` (the default): chosen from the data, see
        ``criterion``.
    scale : {"auto", "none", "shared"}
        Also estimate a range scale error ``s``, the model becoming
        ``r = (1 + s) ||t - l|| + b`` (batch only; see Notes). ``"auto"`` (the default):
        chosen from the data (with isam2: ``"none"``).
    criterion : {"bic", "aic"}
        How ``"auto"`` chooses the systematic error model (:data:`RANGE_ERROR_MODELS`, the
        candidates being those the fixed one of ``bias`` / ``scale`` allows): every candidate
        is solved and scored by an information criterion on the graph's residuals,
        ``2 NLL + k ln N`` (BIC) or ``2 NLL + 2 k`` (AIC), ``k`` the offsets and scale
        estimated, ``N`` the robot-object ranges. ``NLL`` is the negative log-likelihood at
        the solution: the odometry factors' cost plus the ranges' under the Huber density
        (whatever ``robust``) with its scale, a common factor on every range's sigma,
        fitted by maximum likelihood. The lowest wins; ``info["range_error_model"]`` has the
        table. Only for ranges without RSSI (time of flight): RSSI ranges are calibrated by
        their path-loss model, and ``"auto"`` means ``"none"`` for them.
    range_scale : float
        A known range scale error ``s`` (a calibration), used as is with ``scale="none"``
        (either solver) and as the search's starting point with ``scale="shared"``.
    robust : {"huber", "tukey", "none"}
        M-estimator on every range factor.
    robust_k : float, optional
        Its threshold in units of the range sigma (default :data:`HUBER_K` / :data:`TUKEY_K`).
    keyframe_m, keyframe_rad : float
        Keyframe spacing between range readings (see the module's Keyframes section).
    landmark_prior_sigma_m : float
        Sigma of the weak prior on each object, centred on its initial guess.
    bias_prior_sigma_m : float
        Sigma of the weak prior on each offset, centred on its initial value.
    two_stage : bool
        Batch with bias or scale: solve without either first, then start from that solution.
    init : {"global", "delayed", "mds"}
        Initial guesses from all readings over dead reckoning, or (isam2 only) from the
        readings of the first ``delay_m`` of travel over the current iSAM2 estimate, or
        ``"mds"``: the objects from the ``mds`` mapper's map (large sparse problems, issue 10:
        one pass over the pairs instead of a grid search per object), those it cannot place by
        the grid search.
    delay_m : float
        Travel after an object's first reading before it is initialised (``init="delayed"``).
    init_cell_m : float
        First grid step of :func:`coarse_range_search`.
    init_profile_bias : bool
        Let the grid search profile out an offset (otherwise it assumes none and the offsets
        start at 0, or at the stage-one median residual with ``two_stage``).
    init_bias_max_m : float
        Bound on the offset profiled out by the grid search.
    scale_max : float
        Bound on ``|s|``.
    max_iterations : int
        Levenberg-Marquardt iterations (per solve).
    relinearize_threshold : float
        iSAM2's relinearisation threshold (tangent-space delta).
    relinearize_skip : int
        iSAM2 checks for relinearisation every this many updates.
    isam2_batch : int
        Keyframes per iSAM2 update (1: one update per keyframe).
    final_updates : int
        Extra iSAM2 updates after the last keyframe (let the relinearisation settle).
    bias_factor : {"native", "custom"}
        ``RangeFactorWithTransformBias2D`` (C++) or the Python ``CustomFactor`` twin
        (:func:`error_biased_range`; much slower, kept for reference).
    covariances : bool
        Compute marginal covariances (NaN when False: faster for benchmarks).
    range_noise : {"auto", "gaussian", "lognormal"}
        Error model of the ranges. ``"lognormal"``: ranges from eq. (2) are log-normal,
        ``ln r_hat - ln d ~ N(0, sigma_ln)``; that likelihood is the Gaussian range factor
        whose sigma is ``Lmean(r_hat, d) * sigma_ln`` (``Lmean`` the logarithmic mean), so it is
        solved by re-weighting: solve, set each factor's sigma from the current distance ``d``,
        solve again (``lognormal_iterations`` times; ``sigma_ln = sigma_m / r_hat`` of the
        input). ``"auto"``: log-normal when the ranges come from RSSI (``rssi_dbm`` given),
        Gaussian otherwise (time-of-flight ranges such as Plaza1's).
    lognormal_iterations : int
        Re-weighted solves for the log-normal model.

    Notes
    -----
    The scale is not a graph variable (GTSAM has no native factor for it and a Python
    ``CustomFactor`` is far too slow in the optimiser's loop). For a fixed ``s`` the model is
    solved exactly with native factors by dividing each range and its sigma by ``1 + s`` (the
    whitened residuals are unchanged, the offset is ``b / (1 + s)``); the profile cost
    ``C(s)`` is then minimised by a safeguarded secant search on its exact derivative, which
    by the envelope theorem is the partial derivative at the optimum of the other unknowns.
    Covariances are conditional on the estimated ``s``.

    ``MapResult.info`` holds the number of keyframes, iterations per solve, final error, the
    initial guesses, the offset(s) and scale with their sigmas, and the time spent per step.
    The robot path is the optimised keyframe poses.
    """

    name: ClassVar[str] = "graph"
    paper: ClassVar[str] = ("Dellaert & Kaess 2006 (Square Root SAM); Kaess et al. 2012 (iSAM2); "
                            "range-only SLAM data: Djugash, Hamner & Roth 2009")

    def __init__(
        self,
        solver: str = "batch",
        bias: str = "auto",
        scale: str = "auto",
        range_scale: float = 0.0,
        robust: str = "huber",
        robust_k: float | None = None,
        keyframe_m: float = 1.0,
        keyframe_rad: float = 0.25,
        landmark_prior_sigma_m: float = 100.0,
        bias_prior_sigma_m: float = 10.0,
        two_stage: bool = True,
        init: str = "global",
        delay_m: float = 10.0,
        init_cell_m: float = 1.0,
        init_profile_bias: bool = False,
        init_bias_max_m: float = 5.0,
        scale_max: float = 0.3,
        max_iterations: int = 100,
        relinearize_threshold: float = 0.01,
        relinearize_skip: int = 10,
        isam2_batch: int = 10,
        final_updates: int = 5,
        bias_factor: str = "native",
        covariances: bool = True,
        range_noise: str = "auto",
        lognormal_iterations: int = 1,
        rssi_iterations: int = 6,
        height_offset_m: float = 0.4,
        rssi_prior_sigma_m: float = 3.0,
        criterion: str = "bic",
    ) -> None:
        for pname, value, choices in (("solver", solver, SOLVERS), ("bias", bias, BIAS_MODES),
                                      ("scale", scale, SCALE_MODES), ("robust", robust, ROBUST_LOSSES),
                                      ("init", init, _INITS), ("bias_factor", bias_factor, _BIAS_FACTORS),
                                      ("criterion", criterion, CRITERIA)):
            if value not in choices:
                raise MappingError(f"graph.{pname}: expected one of {choices}, got {value!r}")
        if init == "delayed" and solver != "isam2":
            raise MappingError("graph.init: 'delayed' needs solver='isam2' (the batch solver has no time order)")
        if scale == "shared" and solver != "batch":
            raise MappingError("graph.scale: estimating a range scale needs solver='batch' (it is searched by "
                               "repeated solves); use bias= with isam2")
        for pname, value in (("keyframe_m", keyframe_m), ("keyframe_rad", keyframe_rad),
                             ("landmark_prior_sigma_m", landmark_prior_sigma_m),
                             ("bias_prior_sigma_m", bias_prior_sigma_m), ("init_cell_m", init_cell_m),
                             ("init_bias_max_m", init_bias_max_m), ("relinearize_threshold", relinearize_threshold)):
            if not (np.isfinite(value) and value > 0):
                raise MappingError(f"graph.{pname}: must be > 0, got {value!r}")
        if not (0 < scale_max < 1):
            raise MappingError(f"graph.scale_max: must be in (0, 1), got {scale_max!r}")
        if not (np.isfinite(range_scale) and abs(range_scale) < scale_max):
            raise MappingError(f"graph.range_scale: must be finite and below scale_max={scale_max!r} in size, "
                               f"got {range_scale!r}")
        if robust_k is not None and not (np.isfinite(robust_k) and robust_k > 0):
            raise MappingError(f"graph.robust_k: must be > 0, got {robust_k!r}")
        if not delay_m >= 0:
            raise MappingError(f"graph.delay_m: must be >= 0, got {delay_m!r}")
        if int(max_iterations) < 1 or int(final_updates) < 0 or int(relinearize_skip) < 1 or int(isam2_batch) < 1:
            raise MappingError(f"graph: max_iterations, relinearize_skip and isam2_batch must be >= 1 and "
                               f"final_updates >= 0, got {max_iterations!r}, {relinearize_skip!r}, "
                               f"{isam2_batch!r}, {final_updates!r}")
        self.solver = solver
        self.bias = bias
        self.scale = scale
        self.range_scale = float(range_scale)
        self.robust = robust
        self.robust_k = float(robust_k) if robust_k is not None else (TUKEY_K if robust == "tukey" else HUBER_K)
        self.keyframe_m = float(keyframe_m)
        self.keyframe_rad = float(keyframe_rad)
        self.landmark_prior_sigma_m = float(landmark_prior_sigma_m)
        self.bias_prior_sigma_m = float(bias_prior_sigma_m)
        self.two_stage = bool(two_stage)
        self.init = init
        self.delay_m = float(delay_m)
        self.init_cell_m = float(init_cell_m)
        self.init_profile_bias = bool(init_profile_bias)
        self.init_bias_max_m = float(init_bias_max_m)
        self.scale_max = float(scale_max)
        self.max_iterations = int(max_iterations)
        self.relinearize_threshold = float(relinearize_threshold)
        self.relinearize_skip = int(relinearize_skip)
        self.isam2_batch = int(isam2_batch)
        self.final_updates = int(final_updates)
        self.bias_factor = bias_factor
        self.covariances = bool(covariances)
        if range_noise not in RANGE_NOISES:
            raise MappingError(f"graph: range_noise must be one of {RANGE_NOISES}, got {range_noise!r}")
        if int(rssi_iterations) < 1 or not (np.isfinite(height_offset_m) and height_offset_m >= 0):
            raise MappingError(f"graph: rssi_iterations must be >= 1 and height_offset_m >= 0, got "
                               f"{rssi_iterations!r}, {height_offset_m!r}")
        if range_noise == "rssi" and solver != "batch":
            raise MappingError("graph: range_noise='rssi' needs solver='batch' (it re-linearises by repeated solves)")
        if int(lognormal_iterations) < 1:
            raise MappingError(f"graph: lognormal_iterations must be >= 1, got {lognormal_iterations!r}")
        self.range_noise = range_noise
        self.lognormal_iterations = int(lognormal_iterations)
        self.rssi_iterations = int(rssi_iterations)
        self.height_offset_m = float(height_offset_m)
        if not (np.isfinite(rssi_prior_sigma_m) and rssi_prior_sigma_m > 0):
            raise MappingError(f"graph.rssi_prior_sigma_m: must be > 0, got {rssi_prior_sigma_m!r}")
        self.rssi_prior_sigma_m = float(rssi_prior_sigma_m)
        self.criterion = criterion
        self._shared: dict[str, Any] | None = None  # work shared by the candidates of one "auto" selection

    # ------------------------------------------------------------------ noise and factors

    def _range_noise(self, sigma: float) -> gtsam.noiseModel.Base:
        base = gtsam.noiseModel.Isotropic.Sigma(1, float(sigma))
        if self.robust == "huber":
            return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(self.robust_k), base)
        if self.robust == "tukey":
            return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Tukey.Create(self.robust_k), base)
        return base

    def _psi(self, u: np.ndarray) -> np.ndarray:
        """Derivative of the robust loss (GTSAM's ``loss``) at whitened residuals ``u``."""
        k = self.robust_k
        if self.robust == "huber":
            return np.clip(u, -k, k)
        if self.robust == "tukey":
            return np.where(np.abs(u) <= k, u * (1.0 - (u / k) ** 2) ** 2, 0.0)
        return u

    def _range_factor(self, k: int, j: int, r: float, sigma: float, bias_key: int | None, scale: float,
                      noise_cache: dict[float, gtsam.noiseModel.Base]) -> gtsam.NonlinearFactor:
        sig = float(sigma) / (1.0 + scale)
        noise = noise_cache.get(sig)
        if noise is None:
            noise = noise_cache[sig] = self._range_noise(sig)
        z = float(r) / (1.0 + scale)
        if bias_key is None:
            return gtsam.RangeFactor2D(X(k), L(j), z, noise)
        if self.bias_factor == "native":
            return gtsam.RangeFactorWithTransformBias2D(X(k), L(j), bias_key, z, noise, _IDENTITY_POSE)
        return gtsam.CustomFactor(noise, [X(k), L(j), bias_key], partial(error_biased_range, z))

    def _bias_key(self, j: int) -> int:
        return B(0) if self.bias == "shared" else B(j)

    def _bias_keys(self, p: _Problem) -> list[int]:
        if self.bias == "none":
            return []
        if self.bias == "shared":
            return [B(0)]
        return [B(j) for j in np.flatnonzero(p.has_ranges)]

    def _landmark_prior(self, j: int, xy: np.ndarray) -> gtsam.NonlinearFactor:
        noise = gtsam.noiseModel.Isotropic.Sigma(2, self.landmark_prior_sigma_m)
        return gtsam.PriorFactorPoint2(L(j), np.asarray(xy, float), noise)

    def _bias_prior(self, key: int, b0_m: float, scale: float = 0.0) -> gtsam.NonlinearFactor:
        noise = gtsam.noiseModel.Isotropic.Sigma(1, self.bias_prior_sigma_m / (1.0 + scale))
        return gtsam.PriorFactorDouble(key, float(b0_m) / (1.0 + scale), noise)

    @staticmethod
    def _between(chain: KeyframeChain, k: int) -> gtsam.NonlinearFactor:
        noise = gtsam.noiseModel.Gaussian.Covariance(chain.between_cov[k])
        return gtsam.BetweenFactorPose2(X(k), X(k + 1), gtsam.Pose2(*chain.between[k]), noise)

    def _object_range_factor(self, i: int, j: int, r: float, sigma: float) -> gtsam.NonlinearFactor:
        return gtsam.RangeFactor2(L(int(i)), L(int(j)), float(r), self._range_noise(sigma))

    # ------------------------------------------------------------------ initial guesses

    def _search(self, anchors: np.ndarray, ranges: np.ndarray, sigmas: np.ndarray, with_bias: bool
                ) -> tuple[np.ndarray, float]:
        xy, b, _ = coarse_range_search(anchors, ranges, sigmas, with_bias=with_bias, cell_m=self.init_cell_m,
                                       bias_max_m=self.init_bias_max_m, huber_k=HUBER_K)
        return xy, b

    def _search_robot(self, anchors: np.ndarray, ranges: np.ndarray, sigmas: np.ndarray, with_bias: bool
                      ) -> tuple[np.ndarray, float]:
        """:meth:`_search` for robot ranges, corrected by ``range_scale``; the offset in metres."""
        c = 1.0 + self.range_scale
        xy, b = self._search(anchors, ranges / c, sigmas / c, with_bias)
        return xy, b * c

    def _global_guesses(self, p: _Problem, with_bias: bool) -> np.ndarray:
        """Fill ``p.guess`` from all readings over dead reckoning; returns the grid offsets (n,)."""
        if self.init == "mds":
            from wsrn.mapping._mds import WeightedMds

            start = WeightedMds().locate(p.obs).positions
            ok = np.all(np.isfinite(start), axis=1)
            p.guess[:] = np.nan
            p.guess[ok] = start[ok]
            if ok.all():
                return np.zeros(p.obs.n_objects)
        rr = p.obs.ranges
        anchors = p.chain.poses[p.chain.range_keyframe, :2]
        b0 = np.zeros(p.obs.n_objects)
        # Each object's readings in their order, grouped once (a mask per object is O(n R)).
        order = np.argsort(rr.object_index, kind="stable")
        cuts = np.searchsorted(rr.object_index[order], np.arange(p.obs.n_objects + 1))
        todo = p.has_ranges & np.isnan(p.guess[:, 0]) if self.init == "mds" else p.has_ranges
        for j in np.flatnonzero(todo):
            m = order[cuts[j]:cuts[j + 1]]
            p.guess[j], b0[j] = self._search_robot(anchors[m], rr.range_m[m], rr.sigma_m[m], with_bias)
        self._place_by_object_ranges(p)
        return b0

    def _place_by_object_ranges(self, p: _Problem) -> None:
        """Objects never ranged by the robot: grid search over the placed objects they range to."""
        oi = p.obs.object_ranges
        changed = len(oi) > 0
        while changed:
            changed = False
            for j in np.flatnonzero(np.isnan(p.guess[:, 0])):
                other = np.where(oi.i == j, oi.j, np.where(oi.j == j, oi.i, -1))
                m = (other >= 0) & ~np.isnan(p.guess[np.maximum(other, 0), 0])
                if m.any():
                    p.guess[j], _ = self._search(p.guess[other[m]], oi.range_m[m], oi.sigma_m[m], False)
                    changed = True

    # ------------------------------------------------------------------ locate

    def _noise_mode(self, obs: Observations) -> str:
        mode = self.range_noise
        if mode == "auto":
            if obs.rssi_model is not None and bool(np.all(np.isfinite(obs.ranges.rssi_dbm))) \
                    and self.solver == "batch":
                mode = "rssi"
            else:
                mode = "lognormal" if np.any(np.isfinite(obs.ranges.rssi_dbm)) else "gaussian"
        return mode

    def _candidates(self) -> list[tuple[str, str]]:
        """The (bias, scale) models ``"auto"`` chooses among, simplest first."""
        out = []
        for b, sc in RANGE_ERROR_MODELS:
            if self.bias not in ("auto", b) or self.scale not in ("auto", sc):
                continue
            if sc == "shared" and self.solver != "batch":
                continue
            out.append((b, sc))
        return out

    def _with_model(self, bias: str, scale: str) -> FactorGraphMapper:
        m = copy.copy(self)
        m.bias, m.scale = bias, scale
        return m

    def _locate(self, obs: Observations) -> MapResult:
        mode = self._noise_mode(obs)
        if self.bias == "auto" or self.scale == "auto":
            if mode == "gaussian" and len(obs.ranges):
                return self._locate_selected(obs)
            fixed = self._with_model("none" if self.bias == "auto" else self.bias,
                                     "none" if self.scale == "auto" else self.scale)
            res = fixed._locate(obs)
            (res.info or {}).setdefault("range_error_model", {
                "selected": RANGE_ERROR_MODELS[(fixed.bias, fixed.scale)], "bias": fixed.bias, "scale": fixed.scale,
                "reason": "RSSI ranges: their path-loss model is their calibration" if mode != "gaussian"
                else "no robot-object ranges"})
            return res
        res = self._locate_gaussian(obs)
        if mode == "gaussian":
            return res
        if mode == "rssi":
            return self._locate_rssi(obs, self._locate_lognormal(obs, res))
        return self._locate_lognormal(obs, res)

    def _locate_selected(self, obs: Observations) -> MapResult:
        """Solve every candidate error model, keep the one with the lowest information criterion."""
        rows: list[dict[str, Any]] = []
        best: tuple[float, FactorGraphMapper, dict[str, Any]] | None = None
        shared: dict[str, Any] = {}
        for b, sc in self._candidates():
            m = self._with_model(b, sc)
            m._shared = shared
            sol = m._solve_gaussian(obs)
            m._shared = None
            row = m._criterion(sol)
            rows.append(row)
            if best is None or row[self.criterion] < best[0]:
                best = (row[self.criterion], m, sol)
        assert best is not None
        _, m, sol = best
        res = m._finish(sol)
        info = res.info if res.info is not None else {}
        chosen = next(r for r in rows if r["model"] == RANGE_ERROR_MODELS[(m.bias, m.scale)])
        info["range_error_model"] = {
            "selected": chosen["model"], "bias": m.bias, "scale": m.scale, "criterion": self.criterion,
            "offset_m": info.get("bias_m"), "scale_value": float(sol["scale"]) if m.scale == "shared" else 0.0,
            "sigma_m": chosen["sigma_m"], "n_ranges": chosen["n_ranges"], "candidates": rows,
        }
        res.info = info
        return res

    def _criterion(self, sol: dict[str, Any]) -> dict[str, Any]:
        """NLL, BIC and AIC of one solved candidate (see ``criterion`` in the class docstring)."""
        from scipy.optimize import minimize_scalar

        p, values, scale = sol["p"], sol["values"], float(sol["scale"])
        rr, chain = p.obs.ranges, p.chain
        d = self._range_geometry(p, values)
        bias = np.zeros(len(rr))
        keys = [key for key in self._bias_keys(p) if values.exists(key)]
        if keys:
            bkey = np.array([self._bias_key(int(j)) for j in rr.object_index])
            for key in keys:
                bias[bkey == key] = values.atDouble(key)
        ok = np.isfinite(d)
        e = (rr.range_m - (1.0 + scale) * (d + bias))[ok]
        sig = rr.sigma_m[ok]
        k = self.robust_k if self.robust == "huber" else HUBER_K
        log_z = huber_log_normaliser(k)

        def nll(log_c: float) -> float:
            u = np.abs(e) / (sig * math.exp(log_c))
            rho = np.where(u <= k, 0.5 * u * u, k * u - 0.5 * k * k)
            return float(np.sum(np.log(sig)) + len(e) * (log_c + log_z) + np.sum(rho))

        fit = minimize_scalar(nll, bounds=(-12.0, 8.0), method="bounded", options={"xatol": 1e-6})
        odo = 0.0
        for j in range(len(chain) - 1):
            if values.exists(X(j)) and values.exists(X(j + 1)):
                odo += float(self._between(chain, j).error(values))
        total = float(fit.fun) + odo
        n_par = len(keys) + (1 if self.scale == "shared" else 0)
        n = int(ok.sum())
        return {"model": RANGE_ERROR_MODELS[(self.bias, self.scale)], "bias": self.bias, "scale": self.scale,
                "n_params": n_par, "n_ranges": n, "nll": total, "nll_odometry": odo,
                "sigma_m": float(np.median(sig) * math.exp(fit.x)),
                "bic": 2.0 * total + n_par * math.log(max(n, 1)), "aic": 2.0 * total + 2.0 * n_par,
                "scale_value": scale if self.scale == "shared" else 0.0,
                "offset_m": [float((1.0 + scale) * values.atDouble(key)) for key in keys]}

    def _locate_rssi(self, obs: Observations, res: MapResult) -> MapResult:
        """The dB-domain likelihood (eq. 1'), solved by re-linearisation from ``res``.

        Each reading's ``(P̄ - h(d)) / sigma(d)`` (``d`` the 3-D distance with the height
        ``height_offset_m`` for robot-object links, level object pairs) becomes, at the current
        horizontal distance ``d_c``, the Gaussian range factor with measured range
        ``d_c + (P̄ - h(d_c)) / g`` and sigma ``sigma(d_c) / |g|`` (``g`` the mean power's
        slope, dB/m): the same whitened residual and gradient at ``d_c``. Solve, re-linearise,
        solve again (warm), ``rssi_iterations`` times or until no object moves by a centimetre.
        Each object's weak prior is centred on the log-normal solution ``res`` with sigma
        ``rssi_prior_sigma_m``: a link on the reverberant floor only says "far", so an object
        heard by few stations, all far, would otherwise drift without bound.
        """
        m = obs.rssi_model
        if m is None or not m.has_floor:
            raise MappingError("graph: range_noise='rssi' needs Observations.rssi_model (a dB-domain model)")
        if not np.all(np.isfinite(obs.ranges.rssi_dbm)):
            raise MappingError("graph: range_noise='rssi' needs rssi_dbm for every range")
        ids = obs.object_ids
        p_r = obs.ranges.rssi_dbm - np.array([m.offset(ids[j]) for j in obs.ranges.object_index])
        oi = obs.object_ranges
        use_oo = len(oi) > 0 and bool(np.all(np.isfinite(oi.rssi_dbm)))
        p_o = oi.rssi_dbm - np.array([0.5 * (m.offset(ids[i]) + m.offset(ids[j])) for i, j in zip(oi.i, oi.j)]) \
            if use_oo else None

        def surrogate(p: np.ndarray, dh: np.ndarray, dz: float) -> tuple[np.ndarray, np.ndarray]:
            dc = np.maximum(dh, 0.05)
            d = np.sqrt(dc * dc + dz * dz)
            g = np.minimum(np.asarray(m.rssi_slope(d), float) * dc / d, -0.05)
            r = dc + (p - np.asarray(m.rssi(d), float)) / g
            return np.clip(r, 0.0, 100.0), np.clip(np.asarray(m.sigma_at(d), float) / np.abs(g), 1e-3, 100.0)

        if not np.all(np.isfinite(res.positions)):
            return res
        poses = poses_at(res.robot_path_time_s, res.robot_path, obs.ranges.time_s)
        cur = res.positions.copy()
        start = cur.copy()
        for _ in range(self.rssi_iterations):
            dh = np.linalg.norm(poses[:, :2] - cur[obs.ranges.object_index], axis=1)
            r, sg = surrogate(p_r, dh, self.height_offset_m)
            new = replace(obs, ranges=replace(obs.ranges, range_m=r, sigma_m=sg))
            if use_oo:
                d2 = np.linalg.norm(cur[oi.i] - cur[oi.j], axis=1)
                r2, s2 = surrogate(p_o, d2, 0.0)
                new = replace(new, object_ranges=replace(oi, range_m=r2, sigma_m=s2))
            res = self._locate_gaussian(new, warm=cur, prior_xy=start)
            if not np.all(np.isfinite(res.positions)):
                break
            moved = float(np.max(np.linalg.norm(res.positions - cur, axis=1)))
            cur = res.positions
            poses = poses_at(res.robot_path_time_s, res.robot_path, obs.ranges.time_s)
            if moved < 0.01:
                break
        (res.info or {}).update(range_noise="rssi", rssi_iterations=self.rssi_iterations)
        return res

    def _locate_lognormal(self, obs: Observations, res: MapResult) -> MapResult:
        sig_ln = obs.ranges.sigma_m / np.maximum(obs.ranges.range_m, 1e-6)
        oi = obs.object_ranges
        sig_ln_oo = oi.sigma_m / np.maximum(oi.range_m, 1e-6)
        for _ in range(self.lognormal_iterations):
            poses = poses_at(res.robot_path_time_s, res.robot_path, obs.ranges.time_s)
            d = np.linalg.norm(poses[:, :2] - res.positions[obs.ranges.object_index], axis=1)
            rg = replace(obs.ranges, sigma_m=np.maximum(1e-3, _log_mean(obs.ranges.range_m, d) * sig_ln))
            new = replace(obs, ranges=rg)
            if len(oi):
                d2 = np.linalg.norm(res.positions[oi.i] - res.positions[oi.j], axis=1)
                new = replace(new, object_ranges=replace(oi, sigma_m=np.maximum(1e-3, _log_mean(oi.range_m, d2)
                                                                                 * sig_ln_oo)))
            if not np.all(np.isfinite(new.ranges.sigma_m)):
                break  # an object could not be placed: keep the Gaussian solution
            res = self._locate_gaussian(new)
        (res.info or {}).update(range_noise="lognormal", lognormal_iterations=self.lognormal_iterations)
        return res

    def _locate_gaussian(self, obs: Observations, warm: np.ndarray | None = None,
                         prior_xy: np.ndarray | None = None) -> MapResult:
        return self._finish(self._solve_gaussian(obs, warm, prior_xy))

    def _solve_gaussian(self, obs: Observations, warm: np.ndarray | None = None,
                        prior_xy: np.ndarray | None = None) -> dict[str, Any]:
        t_start = time.perf_counter()
        shared = self._shared
        chain = shared.get("chain") if shared is not None else None
        if chain is None:
            chain = build_keyframes(obs, self.keyframe_m, self.keyframe_rad)
            if shared is not None:
                shared["chain"] = chain
        n = obs.n_objects
        p = _Problem(obs, chain, np.bincount(obs.ranges.object_index, minlength=n) > 0, np.full((n, 2), np.nan),
                     prior_xy, self.rssi_prior_sigma_m)
        t_kf = time.perf_counter()
        if self.solver == "batch":
            values, graph, scale, info, marg = self._solve_batch(p, warm)
        else:
            values, graph, scale, info, marg = self._solve_isam2(p)
        return {"p": p, "values": values, "graph": graph, "scale": scale, "info": info, "marg": marg,
                "t": (t_start, t_kf, time.perf_counter())}

    def _finish(self, sol: dict[str, Any]) -> MapResult:
        p, values, graph, scale, info, marg = (sol[k] for k in ("p", "values", "graph", "scale", "info", "marg"))
        t_start, t_kf, t_solve = sol["t"]
        obs, chain, n = p.obs, p.chain, p.obs.n_objects
        placed = np.array([values.exists(L(j)) for j in range(n)])
        positions = np.full((n, 2), np.nan)
        covs = np.full((n, 2, 2), np.nan)
        for j in np.flatnonzero(placed):
            positions[j] = values.atPoint2(L(j))
        bias_keys = [key for key in self._bias_keys(p) if values.exists(key)]
        bias_sigma: dict[int, float] = {}
        if self.covariances:
            if marg is None:
                marg = gtsam.Marginals(graph, values)
            for j in np.flatnonzero(placed):
                covs[j] = marg.marginalCovariance(L(j))
            for key in bias_keys:
                bias_sigma[key] = float((1.0 + scale) * np.sqrt(marg.marginalCovariance(key)[0, 0]))
        t_marg = time.perf_counter()
        path = np.array([[q.x(), q.y(), q.theta()] for q in (values.atPose2(X(k)) for k in range(len(chain)))])
        path[:, 2] = np.unwrap(path[:, 2])
        bias_m = {key: (1.0 + scale) * values.atDouble(key) for key in bias_keys}
        if self.bias == "shared":
            info["bias_m"] = bias_m.get(B(0))
            info["bias_sigma_m"] = bias_sigma.get(B(0))
        elif self.bias == "per-object":
            info["bias_m"] = [bias_m.get(B(j)) for j in range(n)]
            info["bias_sigma_m"] = [bias_sigma.get(B(j)) for j in range(n)]
        info.update(
            solver=self.solver, bias_mode=self.bias, scale_mode=self.scale, robust=self.robust, init=self.init,
            n_keyframes=len(chain), n_range_factors=len(obs.ranges), final_error=float(graph.error(values)),
            initial_positions=[[float(c) for c in g] if np.all(np.isfinite(g)) else None for g in p.guess],
            seconds_keyframes=t_kf - t_start, seconds_solve=t_solve - t_kf, seconds_marginals=t_marg - t_solve,
        )
        return MapResult(self.name, obs.object_ids, positions, covs, path, chain.time_s.copy(), info=info)

    # ------------------------------------------------------------------ batch

    def _build_graph(self, p: _Problem, use_bias: bool, b0: dict[int, float], scale: float
                     ) -> gtsam.NonlinearFactorGraph:
        obs, chain = p.obs, p.chain
        placed = ~np.isnan(p.guess[:, 0])
        graph = gtsam.NonlinearFactorGraph()
        graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*obs.initial_pose), FIRST_POSE_NOISE))
        for k in range(len(chain) - 1):
            graph.add(self._between(chain, k))
        for j in np.flatnonzero(placed):
            if p.prior_xy is not None and np.all(np.isfinite(p.prior_xy[j])):
                noise = gtsam.noiseModel.Isotropic.Sigma(2, float(p.prior_sigma_m))
                graph.add(gtsam.PriorFactorPoint2(L(j), np.asarray(p.prior_xy[j], float), noise))
            else:
                graph.add(self._landmark_prior(j, p.guess[j]))
        rr = obs.ranges
        cache: dict[float, gtsam.noiseModel.Base] = {}
        for i in range(len(rr)):
            j = int(rr.object_index[i])
            graph.add(self._range_factor(int(chain.range_keyframe[i]), j, rr.range_m[i], rr.sigma_m[i],
                                         self._bias_key(j) if use_bias else None, scale, cache))
        oi = obs.object_ranges
        for i, j, r, s in zip(oi.i, oi.j, oi.range_m, oi.sigma_m):
            if placed[i] and placed[j]:
                graph.add(self._object_range_factor(i, j, r, s))
        if use_bias:
            for key, b in b0.items():
                graph.add(self._bias_prior(key, b, scale))
        return graph

    def _lm(self, graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values) -> tuple[gtsam.Values, int]:
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.max_iterations)
        params.setRelativeErrorTol(1e-10)
        params.setAbsoluteErrorTol(1e-12)
        opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
        result = opt.optimize()
        return result, int(opt.iterations())

    @staticmethod
    def _range_geometry(p: _Problem, values: gtsam.Values) -> np.ndarray:
        """Distance from each reading's keyframe to its object at ``values``, (N,)."""
        kf = p.chain.range_keyframe
        ks = np.unique(kf)
        xy = np.zeros((len(p.chain), 2))
        for k in ks:
            q = values.atPose2(X(int(k)))
            xy[k] = q.x(), q.y()
        lm = np.array([values.atPoint2(L(j)) if values.exists(L(j)) else np.full(2, np.nan)
                       for j in range(p.obs.n_objects)])
        return np.linalg.norm(xy[kf] - lm[p.obs.ranges.object_index], axis=1)

    def _median_offsets(self, p: _Problem, values: gtsam.Values, scale: float) -> dict[int, float]:
        """Offsets (m): the median of ``r - (1 + s) ||t - l||`` at ``values``, clipped to the init bound."""
        rr = p.obs.ranges
        e = rr.range_m - (1.0 + scale) * self._range_geometry(p, values)
        lim = self.init_bias_max_m
        if self.bias == "shared":
            return {B(0): float(np.clip(np.median(e), -lim, lim))}
        return {B(j): float(np.clip(np.median(e[rr.object_index == j]), -lim, lim))
                for j in np.flatnonzero(p.has_ranges)}

    def _scale_slope(self, p: _Problem, values: gtsam.Values, use_bias: bool, b0: dict[int, float],
                     scale: float) -> tuple[float, float]:
        """``dC/ds`` at fixed unknowns, and its Gauss-Newton curvature ignoring the coupling."""
        rr = p.obs.ranges
        d = self._range_geometry(p, values)
        bias = np.zeros(len(rr))
        if use_bias:
            keys = np.array([self._bias_key(int(j)) for j in rr.object_index])
            for key in b0:
                bias[keys == key] = values.atDouble(key)
        dd = d + bias
        u = (rr.range_m - (1.0 + scale) * dd) / rr.sigma_m
        psi = self._psi(u)
        jac = -dd / rr.sigma_m
        weight = np.where(np.abs(u) > 1e-12, psi / np.where(np.abs(u) > 1e-12, u, 1.0), 1.0)
        slope = float(np.sum(psi * jac))
        curv = float(np.sum(weight * jac * jac))
        if use_bias:
            sb = self.bias_prior_sigma_m
            for key, b in b0.items():
                bp = values.atDouble(key)
                slope += (bp * (1.0 + scale) - b) / sb * bp / sb
                curv += (bp / sb) ** 2
        return slope, curv

    def _solve_batch(self, p: _Problem, warm: np.ndarray | None = None
                     ) -> tuple[gtsam.Values, gtsam.NonlinearFactorGraph, float, dict, Any]:
        t0 = time.perf_counter()
        use_bias = self.bias != "none"
        with_scale = self.scale != "none"
        if warm is not None and not use_bias and not with_scale:  # a re-linearised solve starts at the last one
            p.guess[:] = np.where(p.has_ranges[:, None], warm, np.nan)
            self._place_by_object_ranges(p)
            b_grid = np.zeros(p.obs.n_objects)
        elif self._shared is not None and "guess" in self._shared and not (use_bias and self.init_profile_bias):
            p.guess[:] = self._shared["guess"]
            b_grid = np.zeros(p.obs.n_objects)
        else:
            b_grid = self._global_guesses(p, use_bias and self.init_profile_bias)
            if self._shared is not None and not (use_bias and self.init_profile_bias):
                self._shared["guess"] = p.guess.copy()
        t_init = time.perf_counter()
        initial = gtsam.Values()
        for k in range(len(p.chain)):
            initial.insert(X(k), gtsam.Pose2(*p.chain.poses[k]))
        for j in np.flatnonzero(~np.isnan(p.guess[:, 0])):
            initial.insert(L(j), p.guess[j])
        iterations: list[int] = []
        s0 = self.range_scale
        stage1 = self._shared.get("stage1") if self._shared is not None and warm is None else None
        if (use_bias or with_scale) and self.two_stage:
            if stage1 is not None:  # the same first stage as another candidate's
                initial, it = gtsam.Values(stage1[0]), stage1[1]
            else:
                initial, it = self._lm(self._build_graph(p, False, {}, s0), initial)
                if self._shared is not None and warm is None:
                    self._shared["stage1"] = (gtsam.Values(initial), it)
            iterations.append(it)
        b0: dict[int, float] = {}  # offsets in metres, the variables hold b / (1 + s)
        if use_bias:
            if self.two_stage:
                b0 = self._median_offsets(p, initial, s0)
            elif self.bias == "shared":
                w = np.bincount(p.obs.ranges.object_index, minlength=p.obs.n_objects)
                b0 = {B(0): float(np.average(b_grid, weights=w))}
            else:
                b0 = {B(j): float(b_grid[j]) for j in np.flatnonzero(p.has_ranges)}
            for key, b in b0.items():
                initial.insert(key, b / (1.0 + s0))
        info: dict[str, Any] = {"iterations": iterations, "seconds_init": t_init - t0, "scale": s0}
        if not with_scale:
            graph = self._build_graph(p, use_bias, b0, s0)
            if not use_bias and stage1 is not None:  # this solve is the shared first stage
                values, it = gtsam.Values(stage1[0]), stage1[1]
            else:
                values, it = self._lm(graph, initial)
                if not use_bias and self._shared is not None and warm is None:
                    self._shared["stage1"] = (gtsam.Values(values), it)
            iterations.append(it)
            return values, graph, s0, info, None
        values, graph, scale, sinfo = self._profile_scale(p, initial, use_bias, b0, iterations)
        info.update(sinfo)
        return values, graph, scale, info, None

    def _profile_scale(self, p: _Problem, initial: gtsam.Values, use_bias: bool, b0: dict[int, float],
                       iterations: list[int]) -> tuple[gtsam.Values, gtsam.NonlinearFactorGraph, float, dict]:
        """Minimise the profile cost over the range scale (safeguarded secant on its slope)."""
        tol = 1e-5
        history: list[dict[str, Any]] = []

        def evaluate(s: float, warm: gtsam.Values, s_warm: float) -> dict[str, Any]:
            v = gtsam.Values(warm)
            for key in b0:
                v.update(key, v.atDouble(key) * (1.0 + s_warm) / (1.0 + s))
            graph = self._build_graph(p, use_bias, b0, s)
            vals, it = self._lm(graph, v)
            iterations.append(it)
            slope, curv = self._scale_slope(p, vals, use_bias, b0, s)
            rec = {"s": s, "values": vals, "graph": graph, "slope": slope, "curv": curv, "cost": graph.error(vals)}
            history.append(rec)
            return rec

        lo, hi = -self.scale_max, self.scale_max

        def narrow(rec: dict[str, Any]) -> None:
            nonlocal lo, hi
            if rec["slope"] > 0:
                hi = min(hi, rec["s"])
            elif rec["slope"] < 0:
                lo = max(lo, rec["s"])

        prev = evaluate(self.range_scale, initial, self.range_scale)
        narrow(prev)
        step = -prev["slope"] / prev["curv"] if prev["curv"] > 0 else 0.0
        step = float(np.sign(step) * np.clip(abs(step), 1e-3, 0.5 * self.scale_max)) if step else 0.0
        s_next = float(np.clip(prev["s"] + step, lo, hi))
        for _ in range(20):
            if step == 0.0 or hi - lo < tol:
                break
            best = min(history, key=lambda h: h["cost"])
            cur = evaluate(s_next, best["values"], best["s"])
            narrow(cur)
            if abs(cur["s"] - prev["s"]) < tol or hi - lo < tol:
                break
            den = cur["slope"] - prev["slope"]
            s_new = cur["s"] - cur["slope"] * (cur["s"] - prev["s"]) / den if den != 0 else 0.5 * (lo + hi)
            if not lo < s_new < hi:
                s_new = 0.5 * (lo + hi)
            prev, s_next = cur, float(s_new)
        best = min(history, key=lambda h: h["cost"])
        sigma = None
        near = sorted(history, key=lambda h: abs(h["s"] - best["s"]))[:2]
        if len(near) == 2 and near[0]["s"] != near[1]["s"]:
            c2 = (near[0]["slope"] - near[1]["slope"]) / (near[0]["s"] - near[1]["s"])
            sigma = float(1.0 / np.sqrt(c2)) if c2 > 0 else None
        return best["values"], best["graph"], float(best["s"]), {
            "scale": float(best["s"]), "scale_sigma": sigma, "scale_evaluations": len(history),
        }

    # ------------------------------------------------------------------ isam2

    def _solve_isam2(self, p: _Problem) -> tuple[gtsam.Values, gtsam.NonlinearFactorGraph, float, dict, Any]:
        t0 = time.perf_counter()
        obs, chain = p.obs, p.chain
        n = obs.n_objects
        rr = obs.ranges
        delayed = self.init == "delayed"
        use_bias = self.bias != "none"
        profile = use_bias and self.init_profile_bias
        b_grid = np.zeros(n) if delayed else self._global_guesses(p, profile)
        t_init = time.perf_counter()

        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.relinearize_threshold)
        params.relinearizeSkip = self.relinearize_skip
        isam = gtsam.ISAM2(params)
        full = gtsam.NonlinearFactorGraph()  # everything added, for the final error
        cache: dict[float, gtsam.noiseModel.Base] = {}

        order = np.argsort(chain.range_keyframe, kind="stable")
        bounds = np.searchsorted(chain.range_keyframe[order], np.arange(len(chain) + 1))
        in_graph = np.zeros(n, bool)
        bias_in: set[int] = set()
        buffered: dict[int, list[int]] = {}
        first_dist = np.full(n, np.nan)
        oi = obs.object_ranges
        oi_added = np.zeros(len(oi), bool)

        s0 = self.range_scale

        def range_factor(k: int, i: int, j: int) -> gtsam.NonlinearFactor:
            return self._range_factor(k, j, rr.range_m[i], rr.sigma_m[i], self._bias_key(j) if use_bias else None,
                                      s0, cache)

        def add_object(j: int, xy: np.ndarray, b0: float, f: gtsam.NonlinearFactorGraph, v: gtsam.Values) -> None:
            in_graph[j] = True
            p.guess[j] = xy
            v.insert(L(j), np.asarray(xy, float))
            f.add(self._landmark_prior(j, xy))
            key = self._bias_key(j)
            if use_bias and p.has_ranges[j] and key not in bias_in:
                bias_in.add(key)
                v.insert(key, float(b0) / (1.0 + s0))
                f.add(self._bias_prior(key, b0, s0))

        def init_delayed(j: int, f: gtsam.NonlinearFactorGraph, v: gtsam.Values) -> None:
            idx = np.asarray(buffered.pop(j))
            est = isam.calculateEstimate()
            kfs = chain.range_keyframe[idx]
            anchors = np.array([[q.x(), q.y()] for q in
                                (est.atPose2(X(int(k))) if est.exists(X(int(k))) else v.atPose2(X(int(k)))
                                 for k in kfs)])
            xy, b0 = self._search_robot(anchors, rr.range_m[idx], rr.sigma_m[idx], profile)
            add_object(j, xy, b0, f, v)
            for i, k in zip(idx, kfs):
                f.add(range_factor(int(k), int(i), j))

        def add_object_ranges(f: gtsam.NonlinearFactorGraph) -> None:
            for q in np.flatnonzero(~oi_added & in_graph[oi.i] & in_graph[oi.j]):
                f.add(self._object_range_factor(oi.i[q], oi.j[q], oi.range_m[q], oi.sigma_m[q]))
                oi_added[q] = True

        last = gtsam.Pose2(*obs.initial_pose)
        f = gtsam.NonlinearFactorGraph()
        v = gtsam.Values()
        n_updates = 0
        for k in range(len(chain)):
            if k == 0:
                f.add(gtsam.PriorFactorPose2(X(0), last, FIRST_POSE_NOISE))
                v.insert(X(0), last)
            else:
                f.add(self._between(chain, k - 1))
                v.insert(X(k), last.compose(gtsam.Pose2(*chain.between[k - 1])))
            for i in order[bounds[k]:bounds[k + 1]]:
                j = int(rr.object_index[i])
                if not in_graph[j]:
                    if delayed:
                        buffered.setdefault(j, []).append(int(i))
                        if np.isnan(first_dist[j]):
                            first_dist[j] = chain.distance_m[k]
                        continue
                    add_object(j, p.guess[j], b_grid[j], f, v)
                f.add(range_factor(k, int(i), j))
            if delayed:
                for j in [j for j in buffered if chain.distance_m[k] - first_dist[j] >= self.delay_m]:
                    init_delayed(j, f, v)
            add_object_ranges(f)
            last = v.atPose2(X(k))
            if (k + 1) % self.isam2_batch == 0 or k == len(chain) - 1:
                full.push_back(f)
                isam.update(f, v)
                n_updates += 1
                # the next pose is predicted from this one's estimate; reading it back costs a
                # back-substitution of the whole tree, so it is refreshed only now and then
                if n_updates % ISAM2_REFRESH_UPDATES == 0:
                    last = isam.calculateEstimatePose2(X(k))
                f = gtsam.NonlinearFactorGraph()
                v = gtsam.Values()
        # the end of the log: objects still waiting, then objects known only through object ranges
        f = gtsam.NonlinearFactorGraph()
        v = gtsam.Values()
        for j in list(buffered):
            init_delayed(j, f, v)
        if len(oi):
            self._place_by_object_ranges(p)
            for j in np.flatnonzero(~in_graph & ~np.isnan(p.guess[:, 0])):
                add_object(int(j), p.guess[j], 0.0, f, v)
            add_object_ranges(f)
        if f.size():
            full.push_back(f)
            isam.update(f, v)
        for _ in range(self.final_updates):
            isam.update()
        values = isam.calculateBestEstimate()
        info: dict[str, Any] = {"seconds_init": t_init - t0, "scale": s0}
        return values, full, s0, info, isam
