"""The online range map: iSAM2 over harvesting stations, and where to harvest next.

The robot harvests multichannel RSSI at stations it chooses itself (SPEC §3.1); after each
station the map is updated incrementally and asked which candidate station would reduce its
uncertainty most. :class:`OnlineRangeMap` is a plain class over numpy arrays (no simulator,
no simulated time):

* **keyframes**: one ``Pose2`` per station (``X(0)`` the start pose, under a tight prior;
  ``X(k)`` station ``k - 1``), joined by ``BetweenFactorPose2`` from the odometry increments
  driven in between, composed with their covariance exactly as the batch mapper composes them
  (:func:`compose_odometry`, the adjoint rule of :mod:`wsrn.mapping._graph`);
* **ranges**: the RSSI samples of a (station, object) link averaged over channels (the paper's
  ``P̄rx``) and inverted with eq. (2); a robust (Huber) ``RangeFactor2D`` whose sigma is the
  log-normal model of the batch mapper, ``Lmean(r_hat, d) * sigma_ln`` with ``d`` the distance
  in the current estimate, re-weighted at every update (the factor is swapped when its sigma
  moved by more than ``reweight_tol``); object-object ranges (eq. 4's internode links) as
  ``RangeFactor2``, one per pair over the running mean of all its samples (shadowing between
  two motes that do not move is one draw: its samples are not independent);
* **camera fixes** (§4: the stereo distance to a recognised object, with the bearing of its
  features): ``BearingRangeFactor2D`` from the station's keyframe;
* **delayed initialisation**: range-only maps are multimodal (one station gives a ring, two a
  pair of mirror points), so an object enters iSAM2 only once the grid posterior over the
  area (flat prior, Huber-robust log-normal likelihood of each of its ranges from the
  stations' *current* pose estimates, recomputed at each update) is compact: its largest std
  below ``init_max_std_m`` with ranges from ``init_min_stations`` distinct stations. Its
  initial value is the grid's MAP refined on finer grids, with a weak prior. Until then the
  map reports the grid's mean and covariance (the MMSE estimate under that posterior).

:meth:`OnlineRangeMap.expected_gain` scores candidate stations by the expected drop in
``sum_i log det Sigma_i`` that ``n_samples`` readings per object taken there would give
(D-optimal design), with the Fisher information of one log-normal range averaged over each
object's current posterior; :meth:`OnlineRangeMap.best_station` divides it by the cost of
getting there.

References
----------
M. Kaess, H. Johannsson, R. Roberts, V. Ila, J. Leonard, F. Dellaert, "iSAM2: Incremental
smoothing and mapping using the Bayes tree", IJRR 31(2), 2012.
J. Djugash, S. Singh, "Motion-aided network SLAM with range", IJRR 31(5), 2012 (delayed,
multimodal initialisation of range-only landmarks).
F. Pukelsheim, "Optimal Design of Experiments", SIAM, 2006 (D-optimality).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import gtsam
import numpy as np

from wsrn.mapping._graph import HUBER_K, ODOMETRY_COV_FLOOR, L, X, _log_mean, _pose2_inverse, pose2_adjoint
from wsrn.mapping._observations import MappingError
from wsrn.mapping._ranging import PathLossModel

__all__ = [
    "OnlineMapParams",
    "OnlineRangeMap",
    "MapEstimate",
    "compose_odometry",
    "replay_run",
    "MIN_RANGE_M",
    "GAIN_CRITERIA",
]

#: Ranges are clamped to this at the short end (as in :mod:`wsrn.mapping._from_run`).
MIN_RANGE_M = 0.2
OPTIMIZERS = ("dogleg", "gauss-newton")
GAIN_CRITERIA = ("logdet", "trace", "std")
GAIN_POSTERIORS = ("map", "grid")
_GAIN_CHUNK = 1_000_000  # elements of a (candidates, samples) block
#: The dB model's range factors: linearised no nearer than this (m), with a slope of at least
#: this (dB/m) and a sigma of at most this (m).
DB_MIN_DISTANCE_M = 0.05
DB_MIN_SLOPE_DB_PER_M = 0.05
DB_MAX_SIGMA_M = 100.0


@dataclass(frozen=True)
class OnlineMapParams:
    """Hyperparameters of :class:`OnlineRangeMap` (validated on construction).

    Attributes
    ----------
    cell_m : float
        Cell of the grid posterior (coarsened so that the grid has at most ``max_grid_cells``).
    max_grid_cells : int
    init_max_std_m : float
        An object enters iSAM2 once the largest std of its grid posterior is below this ...
    init_min_stations : int
        ... and it has ranges from at least this many distinct stations.
    huber_k : float
        Huber threshold in units of the sigma (range factors and the grid's likelihood).
    reweight_tol : float
        A range factor is swapped for one with the log-normal sigma of the current estimate
        once that sigma moved by more than this fraction.
    relinearize_threshold : float
        iSAM2 relinearisation threshold (tangent-space delta); relinearisation is checked at
        every update.
    extra_updates : int
        iSAM2 iterations without new factors after each update's own (the re-weighted,
        newly entered objects settle faster).
    db_iterations : int
        With a dB-domain model (:attr:`PathLossModel.has_floor`): further rounds per update in
        which the range factors are re-linearised at the new estimate and iSAM2 updated again
        (see :meth:`OnlineRangeMap._range_factors`).
    optimizer : {"dogleg", "gauss-newton"}
        iSAM2's step (Powell's dog leg keeps range-only steps inside a trust region).
    polish_max_variables : int
        While the map has at most this many variables (keyframes + placed objects), each
        update ends with a Levenberg-Marquardt polish of iSAM2's graph and re-seeds iSAM2
        there (see :meth:`OnlineRangeMap._polish`); 0 turns it off (pure iSAM2).
    polish_iterations : int
        Its iteration limit.
    cov_refresh_every : int
        iSAM2 marginals are recomputed for the objects whose factors changed in an update, and
        for all of them every this many updates (and after every polish): an object the new
        station did not range keeps its covariance until then (its change, through the poses,
        is second order).
    landmark_prior_sigma_m : float
        Weak prior on an object when it enters iSAM2, centred on its initial value.
    start_sigma_m, start_sigma_rad : float
        The tight prior on the start pose (it anchors the map frame).
    max_range_m : float
        The radio's range: a candidate farther than this from an object gains nothing on it.
    sigma_per_average : bool
        True: the model's ``sigma_db`` is that of a channel-averaged ``P̄rx`` (how
        :func:`wsrn.mapping.calibrate` fits it), so ``sigma_ln = model.log_range_sigma(1)``
        whatever the number of samples (averaging does not remove shadowing). False: it is the
        std of one reading, ``sigma_ln = model.log_range_sigma(k)`` for ``k`` samples.
    sigma_dist_frac, sigma_heading_rad_per_m, sigma_heading_rad_per_step : float
        Odometry noise model (as :class:`wsrn.mapping.Odometry`), used when
        :meth:`OnlineRangeMap.add_station` gets no covariances and to predict the pose
        uncertainty at a candidate in :meth:`OnlineRangeMap.best_station`.
    gain_samples : int
        Posterior samples per object in :meth:`OnlineRangeMap.expected_gain`.
    gain_criterion : {"logdet", "trace", "std"}
        What :meth:`OnlineRangeMap.expected_gain` expects to drop, summed over objects:
        ``log det Sigma`` (D-optimal), ``trace Sigma`` (A-optimal, m^2) or
        ``sqrt(trace Sigma)`` (the RMS position error, m: what a mean-error target asks for).
    gain_posterior : {"map", "grid"}
        The posterior :meth:`OnlineRangeMap.expected_gain` samples for an object in iSAM2:
        ``"map"`` (the default) iSAM2's Gaussian marginal; ``"grid"`` the grid posterior of all
        its ranges from the stations' current poses (as before it entered: keeps the tails and
        a second mode that the Gaussian hides; an object with a camera fix keeps the marginal).
        Measured in docs/BENCHMARKS.md, "Where to measure".
    height_offset_m : float
        Typical height difference between the robot's antenna and the objects' motes: a range
        is ``sqrt(d^2 + h^2)``, so a station right above an object tells little about its
        horizontal position (the gain's near field; the range factors stay 2-D).
    shadowing_corr_m, shadowing_fraction : float
        Shadowing is spatially correlated (Gudmundson: ``rho = exp(-dx / corr)``): a reading
        next to an earlier station repeats its shadowing draw. With ``shadowing_corr_m > 0``
        the gain counts only the information a reading adds to one so correlated with it:
        two readings of correlation ``r`` carry ``2 / (1 + r)`` readings' worth, so the new
        one's variance is taken as ``sigma_ln^2 (1 + r) / (1 - r)``, ``r = f rho`` (``f`` the
        correlated fraction of the variance, ``rho`` to the nearest station so far). 0 turns
        it off (every reading independent).
    seed : int
        Seed of those samples (the gain is deterministic between updates).
    """

    cell_m: float = 0.1
    max_grid_cells: int = 40_000
    init_max_std_m: float = 1.25
    init_min_stations: int = 3
    huber_k: float = HUBER_K
    reweight_tol: float = 0.05
    relinearize_threshold: float = 0.01
    extra_updates: int = 1
    db_iterations: int = 3
    optimizer: str = "dogleg"
    polish_max_variables: int = 200
    polish_iterations: int = 20
    cov_refresh_every: int = 10
    landmark_prior_sigma_m: float = 10.0
    start_sigma_m: float = 1e-4
    start_sigma_rad: float = 1e-5
    max_range_m: float = 20.0
    sigma_per_average: bool = True
    sigma_dist_frac: float = 0.03
    sigma_heading_rad_per_m: float = 0.02
    sigma_heading_rad_per_step: float = 0.002
    gain_samples: int = 200
    gain_criterion: str = "logdet"
    gain_posterior: str = "map"
    height_offset_m: float = 0.0
    shadowing_corr_m: float = 0.0
    shadowing_fraction: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("optimizer", "gain_criterion", "gain_posterior"):
                choices = {"optimizer": OPTIMIZERS, "gain_criterion": GAIN_CRITERIA,
                           "gain_posterior": GAIN_POSTERIORS}[f.name]
                if v not in choices:
                    raise MappingError(f"online.{f.name}: expected one of {choices}, got {v!r}")
                continue
            if f.name in ("sigma_per_average",):
                if not isinstance(v, bool):
                    raise MappingError(f"online.{f.name}: expected a bool, got {v!r}")
                continue
            if f.name in ("max_grid_cells", "init_min_stations", "extra_updates", "gain_samples", "seed",
                          "db_iterations", "polish_max_variables", "polish_iterations", "cov_refresh_every"):
                if not isinstance(v, (int, np.integer)) or isinstance(v, bool):
                    raise MappingError(f"online.{f.name}: expected an int, got {v!r}")
                low = {"max_grid_cells": 100, "init_min_stations": 1, "gain_samples": 1,
                       "polish_iterations": 1, "cov_refresh_every": 1}.get(f.name, 0)
                if v < low:
                    raise MappingError(f"online.{f.name}: must be >= {low}, got {v!r}")
                continue
            if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v)):
                raise MappingError(f"online.{f.name}: expected a finite number, got {v!r}")
            if f.name in ("sigma_dist_frac", "sigma_heading_rad_per_m", "sigma_heading_rad_per_step",
                          "reweight_tol", "height_offset_m", "shadowing_corr_m"):
                if v < 0:
                    raise MappingError(f"online.{f.name}: must be >= 0, got {v!r}")
            elif f.name == "shadowing_fraction":
                if not 0 <= v < 1:
                    raise MappingError(f"online.{f.name}: must be in [0, 1), got {v!r}")
            elif v <= 0:
                raise MappingError(f"online.{f.name}: must be > 0, got {v!r}")


@dataclass(frozen=True)
class MapEstimate:
    """The online map now.

    Attributes
    ----------
    ids : tuple of str
    means : (n, 2) array
        iSAM2's estimate for placed objects, the grid posterior's mean for the others (the
        area's centre for an object with no range yet).
    covs : (n, 2, 2) array
        iSAM2's marginal covariance, or the grid posterior's.
    placed : (n,) bool array
        In iSAM2 (unimodal and compact, or fixed by the camera).
    pose : (3,) array
        The robot's latest keyframe (the last station, or the start).
    pose_cov : (3, 3) array
        Its marginal covariance (GTSAM's tangent space: x, y, heading in the robot frame).
    station_poses : (k, 3) array
        Every station's pose (the start pose excluded).
    """

    ids: tuple[str, ...]
    means: np.ndarray
    covs: np.ndarray
    placed: np.ndarray
    pose: np.ndarray
    pose_cov: np.ndarray
    station_poses: np.ndarray


# --------------------------------------------------------------------------- odometry


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], np.angle(np.exp(1j * (a[2] + b[2])))])


def compose_odometry(increments: np.ndarray, covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose and its covariance over a sequence of odometry increments.

    Each increment ``(d, h)`` moves by ``d`` along the mid-step heading and turns by ``h``
    (:func:`wsrn.mapping.integrate_odometry`); its ``(d, h)`` covariance is mapped into the
    ``Pose2`` tangent space at its end, and the chain is composed with the adjoint:
    ``Sigma_ac = Ad(T_bc^-1) Sigma_ab Ad(T_bc^-1)^T + Sigma_bc`` (as
    :func:`wsrn.mapping._graph.build_keyframes` does), plus :data:`ODOMETRY_COV_FLOOR`.

    Parameters
    ----------
    increments : (m, 2) array
        ``(delta_dist_m, delta_heading_rad)``; ``m`` may be 0.
    covariances : (m, 2, 2) array

    Returns
    -------
    between : (3,) array
        ``(x, y, heading)`` of the end in the frame of the start.
    cov : (3, 3) array
    """
    inc = np.asarray(increments, float).reshape(-1, 2)
    cov_in = np.asarray(covariances, float).reshape(-1, 2, 2)
    if len(cov_in) != len(inc):
        raise MappingError(f"compose_odometry: {len(inc)} increments but {len(cov_in)} covariances")
    if not (np.all(np.isfinite(inc)) and np.all(np.isfinite(cov_in))):
        raise MappingError("compose_odometry: increments and covariances must be finite")
    t = np.zeros(3)
    sig = np.zeros((3, 3))
    for (d, h), c2 in zip(inc, cov_in):
        ch, sh, cf, sf = np.cos(0.5 * h), np.sin(0.5 * h), np.cos(h), np.sin(h)
        piece = np.array([d * ch, d * sh, h])
        dt = np.array([[ch, -0.5 * d * sh], [sh, 0.5 * d * ch]])  # d t / d(d, h), start frame
        jac = np.zeros((3, 2))
        jac[:2] = np.array([[cf, sf], [-sf, cf]]) @ dt  # into the end frame
        jac[2, 1] = 1.0
        ad = pose2_adjoint(_pose2_inverse(piece))
        sig = ad @ sig @ ad.T + jac @ c2 @ jac.T
        t = _compose(t, piece)
    return t, 0.5 * (sig + sig.T) + ODOMETRY_COV_FLOOR


# --------------------------------------------------------------------------- the map


def _huber(u: np.ndarray, k: float) -> np.ndarray:
    a = np.abs(u)
    return np.where(a <= k, 0.5 * a * a, k * a - 0.5 * k * k)


def _logdet2(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """log det of symmetric 2x2 ``[[a, b], [b, c]]`` (elementwise)."""
    return np.log(np.maximum(a * c - b * b, 1e-300))


@dataclass
class _Link:
    """One averaged link: a (station, object) range or an object pair."""

    rssi_sum: float
    n: int
    channels: set
    range_m: float
    sigma_ln: float
    factor: int = -1  # iSAM2 factor index, -1: not in the graph
    sigma_used: float = np.nan
    dirty: bool = True  # new samples since the factor was built
    pbar: float = np.nan  # P̄rx with the calibrated offset removed (dBm)
    range_used: float = np.nan  # the factor's measured range (the dB model's equivalent range)


class OnlineRangeMap:
    """Incremental range-only map of smart objects (iSAM2 with delayed initialisation).

    Parameters
    ----------
    model : PathLossModel
        Calibrated eq. (1); its per-object offsets are removed before eq. (2).
    object_ids : sequence of str
        Objects known from the start (more with :meth:`add_object`).
    bounds : ((xmin, ymin), (xmax, ymax))
        The area the objects lie in (the grid posterior's support and flat prior).
    start_pose : (x, y, heading)
        The robot's known start pose (it anchors the map frame).
    params : OnlineMapParams

    Notes
    -----
    Call order: ``add_station`` (odometry since the previous station) → ``add_ranges`` /
    ``add_object_ranges`` / ``add_camera_fix`` → ``update`` → ``estimate`` /
    ``expected_gain``. Nothing enters iSAM2 before :meth:`update`; between updates the new
    stations' poses are dead-reckoned from the last estimate. See the module docstring for
    the model (Kaess et al. 2012 for iSAM2; eq. 2 for the ranges, eq. 4 for internode links).
    """

    def __init__(
        self,
        model: PathLossModel,
        object_ids: Sequence[str] = (),
        *,
        bounds: tuple[tuple[float, float], tuple[float, float]],
        start_pose: Sequence[float],
        params: OnlineMapParams | None = None,
    ) -> None:
        self.model = model
        self.params = params = params if params is not None else OnlineMapParams()
        b = np.asarray(bounds, float)
        if b.shape != (2, 2) or not np.all(np.isfinite(b)) or np.any(b[1] <= b[0]):
            raise MappingError(f"online.bounds: expected ((xmin, ymin), (xmax, ymax)) with max > min, got {bounds!r}")
        pose0 = np.asarray(start_pose, float)
        if pose0.shape != (3,) or not np.all(np.isfinite(pose0)):
            raise MappingError(f"online.start_pose: expected (x, y, heading), got {start_pose!r}")
        self.bounds = b
        ext = b[1] - b[0]
        cell = max(params.cell_m, float(np.sqrt(ext[0] * ext[1] / params.max_grid_cells)))
        nx, ny = max(1, int(np.ceil(ext[0] / cell))), max(1, int(np.ceil(ext[1] / cell)))
        gx = b[0, 0] + (np.arange(nx) + 0.5) * ext[0] / nx
        gy = b[0, 1] + (np.arange(ny) + 0.5) * ext[1] / ny
        self._cell = np.array([ext[0] / nx, ext[1] / ny])
        self._cells = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        self._cell_var = self._cell**2 / 12.0

        isam_params = gtsam.ISAM2Params()
        isam_params.setRelinearizeThreshold(params.relinearize_threshold)
        isam_params.relinearizeSkip = 1
        if params.optimizer == "dogleg":
            isam_params.setOptimizationParams(gtsam.ISAM2DoglegParams())
        self._isam_params = isam_params
        self._isam = gtsam.ISAM2(isam_params)
        self._live: dict[int, tuple[gtsam.NonlinearFactor, tuple[str, object]]] = {}  # factor index -> factor
        self._huber = gtsam.noiseModel.mEstimator.Huber.Create(params.huber_k)

        self._ids: list[str] = []
        self._index: dict[str, int] = {}
        # keyframes: 0 = start pose; k >= 1 = station k - 1
        self._between: list[np.ndarray] = []
        self._between_cov: list[np.ndarray] = []
        self._poses = pose0[None].copy()  # current estimate (dead-reckoned beyond the last update)
        self._pose_sigma = np.zeros(1)  # xy std of each keyframe when it was first estimated
        self._n_in_graph = 0  # keyframes in iSAM2
        self._pose_cov = np.diag([params.start_sigma_m**2] * 2 + [params.start_sigma_rad**2])
        # objects
        self._placed = np.zeros(0, bool)
        self._means = np.zeros((0, 2))
        self._covs = np.zeros((0, 2, 2))
        self._cov_stale = np.zeros(0, bool)  # placed objects whose marginal must be recomputed
        self._n_updates = 0
        self._ranges: dict[tuple[int, int], _Link] = {}  # (keyframe, object)
        self._pairs: dict[tuple[int, int], _Link] = {}  # (i, j), i < j
        self._links_of: list[list[tuple[int, int]]] = []  # per object: its (keyframe, object) keys
        self._pairs_of: list[list[tuple[int, int]]] = []  # per object: its pair keys
        self._support: list[np.ndarray | None] = []  # per object: grid cells it can be in (None: all)
        self._grid_cache: list[tuple | None] = []  # per object: (anchor signature, cells, ll, n_stations)
        self._fixes: list[tuple[int, int, float, float, float, float]] = []
        self._fix_factor: list[int] = []
        self._samples: np.ndarray | None = None
        self._info: np.ndarray | None = None
        for oid in object_ids:
            self.add_object(oid)

    # ------------------------------------------------------------------ inputs

    @property
    def object_ids(self) -> tuple[str, ...]:
        return tuple(self._ids)

    @property
    def n_stations(self) -> int:
        return len(self._poses) - 1

    def add_object(self, object_id: str) -> None:
        """Register an object (discovered by its HELLO, §2); its posterior starts flat over the area."""
        oid = str(object_id)
        if oid in self._index:
            raise MappingError(f"online.add_object: {oid!r} is already in the map")
        self._index[oid] = len(self._ids)
        self._ids.append(oid)
        self._placed = np.append(self._placed, False)
        self._cov_stale = np.append(self._cov_stale, False)
        self._links_of.append([])
        self._support.append(None)
        self._grid_cache.append(None)
        self._pairs_of.append([])
        mean, cov = self._flat_prior()
        self._means = np.vstack([self._means, mean[None]])
        self._covs = np.concatenate([self._covs, cov[None]])
        self._samples = None

    def add_station(self, odometry: np.ndarray, covariances: np.ndarray | None = None) -> int:
        """A new keyframe where the robot harvests; returns the station's index (0 first).

        Parameters
        ----------
        odometry : (m, 2) array
            ``(delta_dist_m, delta_heading_rad)`` increments driven since the previous station
            (or the start); may be empty.
        covariances : (m, 2, 2) array, optional
            Their ``(dist, heading)`` covariances; default from the params' odometry noise
            model (as :meth:`wsrn.mapping.Odometry.increment_covariance`).
        """
        inc = np.asarray(odometry, float).reshape(-1, 2)
        if covariances is None:
            covariances = self._increment_covariance(inc[:, 0])
        between, cov = compose_odometry(inc, covariances)
        self._between.append(between)
        self._between_cov.append(cov)
        self._poses = np.vstack([self._poses, _compose(self._poses[-1], between)[None]])
        # until estimated: the last estimate's xy std grown by this leg's
        sp = np.sqrt(self._pose_sigma[-1] ** 2 + 0.5 * (cov[0, 0] + cov[1, 1]))
        self._pose_sigma = np.append(self._pose_sigma, sp)
        return self.n_stations - 1

    def _increment_covariance(self, d: np.ndarray) -> np.ndarray:
        p = self.params
        a = np.abs(d)
        out = np.zeros((len(a), 2, 2))
        out[:, 0, 0] = (p.sigma_dist_frac * a) ** 2 + 1e-8
        out[:, 1, 1] = p.sigma_heading_rad_per_m**2 * a + p.sigma_heading_rad_per_step**2 + 1e-10
        return out

    def _object(self, object_id: str, where: str) -> int:
        j = self._index.get(str(object_id))
        if j is None:
            raise MappingError(f"online.{where}: unknown object {object_id!r}; call add_object first")
        return j

    def _keyframe(self, station: int, where: str) -> int:
        if not (isinstance(station, (int, np.integer)) and 0 <= station < self.n_stations):
            raise MappingError(f"online.{where}: station must be in [0, {self.n_stations}), got {station!r}")
        return int(station) + 1

    def _sigma_ln(self, n: int, d_m: float | np.ndarray | None = None) -> float | np.ndarray:
        """Std of a log range (eq. 2): the model's, at distance ``d_m`` for a curved model."""
        return self.model.log_range_sigma(1 if self.params.sigma_per_average else n, d_m=d_m)

    def _db_terms(self, pbar: np.ndarray | float, dh: np.ndarray, dz: float, pose_var: np.ndarray | float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The dB-domain likelihood of a link (eq. 1', :attr:`PathLossModel.has_floor`).

        For horizontal distances ``dh`` and a height difference ``dz``: the whitened residual
        ``(P̄ - h(d)) / s`` with ``d = sqrt(dh^2 + dz^2)`` and ``s^2 = sigma(d)^2 + g^2 pose_var``,
        ``g = h'(d) dh / d`` the slope of the mean power along the horizontal distance (dB/m),
        and ``g`` and ``s`` themselves.
        """
        m = self.model
        dh = np.maximum(np.asarray(dh, float), 1e-3)
        d = np.sqrt(dh * dh + dz * dz)
        g = np.asarray(m.rssi_slope(d), float) * dh / d
        s = np.sqrt(np.square(m.sigma_at(d)) + g * g * pose_var)
        return (pbar - np.asarray(m.rssi(d), float)) / s, g, s

    @staticmethod
    def _samples_in(rssi_dbm: np.ndarray, channels: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(rssi_dbm, float).ravel()
        c = np.asarray(channels).ravel()
        if len(p) == 0 or len(c) != len(p) or not np.all(np.isfinite(p)):
            raise MappingError(f"online.{where}: need matching non-empty finite rssi_dbm and channels, got "
                               f"{len(p)} and {len(c)}")
        return p, c

    def _accumulate(self, links: dict, key: tuple[int, int], p: np.ndarray, c: np.ndarray,
                    offset_db: float) -> None:
        link = links.get(key)
        if link is None:
            link = links[key] = _Link(0.0, 0, set(), np.nan, np.nan)
            if links is self._ranges:
                self._links_of[key[1]].append(key)
            else:
                self._pairs_of[key[0]].append(key)
                self._pairs_of[key[1]].append(key)
        link.rssi_sum += float(p.sum())
        link.n += len(p)
        link.channels.update(int(x) for x in c)
        pbar = link.rssi_sum / link.n  # P̄rx over every sample of the link (the paper's channel mean)
        link.pbar = pbar - offset_db
        link.range_m = max(MIN_RANGE_M, float(self.model.distance(pbar - offset_db)))
        link.sigma_ln = float(self._sigma_ln(link.n, link.range_m if self.model.curvature_db else None))
        link.dirty = True

    def add_ranges(self, station: int, object_id: str, rssi_dbm: np.ndarray, channels: np.ndarray) -> None:
        """Robot-object RSSI samples of one station (both directions, every channel and round).

        They are averaged in dB (``P̄rx``, with earlier samples of the same link) and inverted
        with eq. (2) after removing the object's calibrated offset; log-normal sigma from
        ``model.log_range_sigma`` (see :attr:`OnlineMapParams.sigma_per_average`).
        """
        k = self._keyframe(station, "add_ranges")
        j = self._object(object_id, "add_ranges")
        p, c = self._samples_in(rssi_dbm, channels, "add_ranges")
        self._accumulate(self._ranges, (k, j), p, c, self.model.offset(self._ids[j]))

    def add_object_ranges(self, a: str, b: str, rssi_dbm: np.ndarray, channels: np.ndarray) -> None:
        """Object-object RSSI samples (eq. 4's internode links), accumulated per pair."""
        i, j = self._object(a, "add_object_ranges"), self._object(b, "add_object_ranges")
        if i == j:
            raise MappingError(f"online.add_object_ranges: a range from {a!r} to itself")
        p, c = self._samples_in(rssi_dbm, channels, "add_object_ranges")
        corr = 0.5 * (self.model.offset(self._ids[i]) + self.model.offset(self._ids[j]))
        self._accumulate(self._pairs, (min(i, j), max(i, j)), p, c, corr)

    def add_camera_fix(self, station: int, object_id: str, range_m: float, bearing_rad: float,
                       sigma_range_m: float, sigma_bearing_rad: float) -> None:
        """The stereo fix of a recognised object (§4, eq. 8) from a station, in the robot's frame.

        Becomes a ``BearingRangeFactor2D`` from the station's keyframe; an object not yet in
        iSAM2 enters at the next update, initialised from the fix.
        """
        k = self._keyframe(station, "add_camera_fix")
        j = self._object(object_id, "add_camera_fix")
        vals = np.array([range_m, bearing_rad, sigma_range_m, sigma_bearing_rad], float)
        if not np.all(np.isfinite(vals)) or range_m <= 0 or sigma_range_m <= 0 or sigma_bearing_rad <= 0:
            raise MappingError(f"online.add_camera_fix: need finite range > 0 and sigmas > 0, got {vals.tolist()}")
        self._fixes.append((k, j, *map(float, vals)))
        self._fix_factor.append(-1)

    # ------------------------------------------------------------------ grid posterior

    def _flat_prior(self) -> tuple[np.ndarray, np.ndarray]:
        ext = self.bounds[1] - self.bounds[0]
        return 0.5 * (self.bounds[0] + self.bounds[1]), np.diag(ext**2 / 12.0)

    def _grid_loglik(self, j: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Object ``j``'s grid posterior (unnormalised, log) on its support.

        The support is the area's cells within radio range (``max_range_m`` plus three pose
        stds and a metre) of every station that heard the object; it only shrinks, and is kept.
        The result is cached and reused while no anchor (station pose, placed partner) moved by
        more than a quarter cell and no range changed.

        Returns
        -------
        cells : (G, 2) array
        ll : (G,) array
        n_stations : int
            Distinct stations with a range to the object.
        """
        p = self.params
        sig_rows = [(self._poses[k, 0], self._poses[k, 1], self._pose_sigma[k], self._ranges[(k, j)].range_m,
                     self._ranges[(k, j)].sigma_ln) for k, _ in self._links_of[j]]
        for a, b in self._pairs_of[j]:
            o = b if a == j else a
            if self._placed[o]:
                link = self._pairs[(a, b)]
                sig_rows.append((self._means[o, 0], self._means[o, 1], np.sqrt(0.5 * np.trace(self._covs[o])),
                                 link.range_m, link.sigma_ln))
        signature = np.array(sig_rows, float).reshape(-1, 5)
        cached = self._grid_cache[j]
        if cached is not None and cached[0].shape == signature.shape and \
                np.max(np.abs(cached[0] - signature), initial=0.0) <= 0.25 * float(self._cell.min()):
            return cached[1], cached[2], cached[3]
        sup = self._support[j]
        cells = self._cells if sup is None else self._cells[sup]
        ll = np.zeros(len(cells))
        n_st = 0
        keep = np.ones(len(cells), bool)
        db = self.model.has_floor
        for k, _ in self._links_of[j]:
            link = self._ranges[(k, j)]
            d = np.maximum(np.hypot(cells[:, 0] - self._poses[k, 0], cells[:, 1] - self._poses[k, 1]), 1e-3)
            keep &= d <= p.max_range_m + 3.0 * self._pose_sigma[k] + 1.0
            if db:
                u, _, sd = self._db_terms(link.pbar, d, p.height_offset_m, self._pose_sigma[k] ** 2)
                ll -= _huber(u, p.huber_k) + np.log(sd)
            else:
                sig = np.sqrt(link.sigma_ln**2 + (self._pose_sigma[k] / d) ** 2)
                ll -= _huber((np.log(link.range_m) - np.log(d)) / sig, p.huber_k)
            n_st += 1
        for a, b in self._pairs_of[j]:
            link = self._pairs[(a, b)]
            o = b if a == j else a
            if not self._placed[o]:
                continue
            d = np.maximum(np.hypot(cells[:, 0] - self._means[o, 0], cells[:, 1] - self._means[o, 1]), 1e-3)
            s2 = 0.5 * np.trace(self._covs[o])
            if db:
                u, _, sd = self._db_terms(link.pbar, d, 0.0, s2)
                ll -= _huber(u, p.huber_k) + np.log(sd)
            else:
                sig = np.sqrt(link.sigma_ln**2 + s2 / d**2)
                ll -= _huber((np.log(link.range_m) - np.log(d)) / sig, p.huber_k)
        if n_st and keep.any() and not keep.all():
            idx = np.flatnonzero(keep) if sup is None else sup[keep]
            self._support[j] = idx
            cells, ll = cells[keep], ll[keep]
        self._grid_cache[j] = (signature, cells, ll, n_st)
        return cells, ll, n_st

    @staticmethod
    def _weights(ll: np.ndarray) -> np.ndarray:
        w = np.exp(ll - ll.max())
        return w / w.sum()

    def _grid_moments(self, cells: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean = w @ cells
        dev = cells - mean
        cov = (dev * w[:, None]).T @ dev + np.diag(self._cell_var)
        return mean, cov

    def _refine(self, j: int, cells: np.ndarray, ll: np.ndarray) -> np.ndarray:
        """The grid's MAP refined on two finer grids (1/6 of the step, +-1.5 cells)."""
        xy = cells[int(np.argmax(ll))]
        step = self._cell.copy()
        anchors, ranges, sig = [], [], []
        for k, _ in self._links_of[j]:
            link = self._ranges[(k, j)]
            anchors.append(self._poses[k, :2])
            ranges.append(link.range_m)
            sig.append(link.sigma_ln)
        a, r, s = np.array(anchors), np.log(np.array(ranges)), np.array(sig)
        pbar = np.array([self._ranges[(k, j)].pbar for k, _ in self._links_of[j]])
        for _ in range(2):
            off = np.arange(-9, 10) / 6.0
            cand = xy + np.stack(np.meshgrid(off * step[0], off * step[1], indexing="ij"), -1).reshape(-1, 2)
            d = np.maximum(np.linalg.norm(cand[:, None, :] - a[None], axis=2), 1e-3)
            if self.model.has_floor:
                u, _, sd = self._db_terms(pbar[None], d, self.params.height_offset_m)
                cost = (_huber(u, self.params.huber_k) + np.log(sd)).sum(axis=1)
            else:
                cost = _huber((r[None] - np.log(d)) / s[None], self.params.huber_k).sum(axis=1)
            xy = cand[int(np.argmin(cost))]
            step = step / 6.0
        return np.clip(xy, self.bounds[0], self.bounds[1])

    # ------------------------------------------------------------------ update

    def update(self) -> None:
        """One iSAM2 update with everything added since the last (plus ``extra_updates``).

        In order: the grid posteriors of the objects not yet in iSAM2 are recomputed from the
        stations' current poses, and the compact ones enter (Notes of the class); new
        keyframes, ranges, internode links and camera fixes are added; range factors whose
        log-normal sigma moved by more than ``reweight_tol`` at the current estimate are
        swapped; then iSAM2 (Kaess et al. 2012) updates and the estimate is read back.
        """
        p = self.params
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        slots: list[tuple[str, object]] = []
        remove: list[int] = []

        def add(f: gtsam.NonlinearFactor, slot: tuple[str, object]) -> None:
            graph.add(f)
            slots.append(slot)

        # 1. new keyframes
        for k in range(self._n_in_graph, len(self._poses)):
            values.insert(X(k), gtsam.Pose2(*self._poses[k]))
            if k == 0:
                noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([p.start_sigma_m, p.start_sigma_m,
                                                                   p.start_sigma_rad]))
                add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*self._poses[0]), noise), ("other", None))
            else:
                noise = gtsam.noiseModel.Gaussian.Covariance(self._between_cov[k - 1])
                add(gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(*self._between[k - 1]), noise),
                    ("other", None))
        self._n_in_graph = len(self._poses)

        # 2. delayed initialisation: grid posteriors, entries
        fixed = {j: (k, r, b) for k, j, r, b, _, _ in self._fixes}
        for j in np.flatnonzero(~self._placed):
            if j in fixed:
                k, r, b = fixed[j]
                q = self._poses[k]
                xy = q[:2] + r * np.array([np.cos(q[2] + b), np.sin(q[2] + b)])
                enter = True
            elif not self._links_of[j]:
                continue  # never ranged: still the flat prior
            else:
                cells, ll, n_st = self._grid_loglik(int(j))
                w = self._weights(ll)
                self._means[j], self._covs[j] = self._grid_moments(cells, w)
                top = float(np.sqrt(np.linalg.eigvalsh(self._covs[j])[-1]))
                enter = n_st >= p.init_min_stations and top < p.init_max_std_m
                xy = self._refine(int(j), cells, ll) if enter else None
            if enter:
                self._placed[j] = True
                self._means[j] = xy
                values.insert(L(int(j)), np.asarray(xy, float))
                prior = gtsam.noiseModel.Isotropic.Sigma(2, p.landmark_prior_sigma_m)
                add(gtsam.PriorFactorPoint2(L(int(j)), np.asarray(xy, float), prior), ("other", None))

        # 3. ranges (new or re-weighted) of placed objects, robot-object then object-object
        touched = np.zeros(len(self._ids), bool)
        self._range_factors(add, remove, touched)
        for q, (k, j, r, b, sr, sb) in enumerate(self._fixes):
            if self._fix_factor[q] < 0:
                touched[j] = True
                noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([sb, sr]))
                add(gtsam.BearingRangeFactor2D(X(k), L(j), gtsam.Rot2(b), r, noise), ("fix", q))

        # 4. iSAM2 (with the dB model: re-linearised range factors, up to db_iterations rounds)
        rounds = 1 + (p.db_iterations if self.model.has_floor else 0)
        polished = False
        for it in range(rounds):
            if it:
                graph, values, slots, remove = gtsam.NonlinearFactorGraph(), gtsam.Values(), [], []
                self._range_factors(add, remove, touched)
                if not graph.size():
                    break
            if graph.size() or remove:
                res = self._isam.update(graph, values, remove)
                for idx in remove:
                    self._live.pop(int(idx), None)
                self._assign(res.getNewFactorsIndices(), [(graph.at(i), slots[i]) for i in range(graph.size())])
            for _ in range(p.extra_updates):
                self._isam.update()
            n_vars = len(self._poses) + int(self._placed.sum())
            if bool(self._live) and n_vars <= p.polish_max_variables:
                self._polish()
                polished = True
            est = self._isam.calculateEstimate()
            for k in range(len(self._poses)):
                q = est.atPose2(X(k))
                self._poses[k] = q.x(), q.y(), q.theta()
            for j in np.flatnonzero(self._placed):
                self._means[j] = est.atPoint2(L(int(j)))
        last = len(self._poses) - 1
        self._pose_cov = np.asarray(self._isam.marginalCovariance(X(last)))
        c = self._pose_cov[:2, :2]
        self._pose_sigma[last] = np.sqrt(0.5 * np.trace(c))
        self._n_updates += 1
        if polished or self._n_updates % p.cov_refresh_every == 0:
            touched[:] = True
        self._cov_stale |= touched & self._placed
        self._samples = None

    def _range_factors(self, add, remove: list[int], touched: np.ndarray) -> None:
        """(Re-)build the range factors whose measurement or sigma moved at the current estimate.

        Log-normal ranges (eq. 2): sigma ``Lmean(r_hat, d) * sigma_ln``, swapped once it moved
        by more than ``reweight_tol``. The dB model (eq. 1'): the range factor is the
        linearisation of ``(P̄ - h(d)) / sigma(d)`` at the current horizontal distance ``d_c``
        (robot-object links at the height ``height_offset_m``, object pairs level): measured
        range ``d_c + (P̄ - h(d_c)) / g`` and sigma ``sigma(d_c) / |g|``, ``g`` the slope of
        the mean power (dB/m), so its whitened residual and gradient at ``d_c`` are the dB
        model's; swapped once that range moved by more than ``reweight_tol`` sigmas or the
        sigma by more than ``reweight_tol``. Its fixed points are the dB model's optimum.
        """
        p = self.params
        db = self.model.has_floor
        for links, robot in ((self._ranges, True), (self._pairs, False)):
            items = [(key, link) for key, link in links.items()
                     if self._placed[key[1]] and (robot or self._placed[key[0]])]
            if not items:
                continue
            ka = np.array([key[0] for key, _ in items])
            jb = np.array([key[1] for key, _ in items])
            a_xy = self._poses[ka, :2] if robot else self._means[ka]
            d = np.hypot(*(a_xy - self._means[jb]).T)
            if db:
                pbar = np.array([link.pbar for _, link in items])
                dc = np.maximum(d, DB_MIN_DISTANCE_M)
                u, g, sd = self._db_terms(pbar, dc, p.height_offset_m if robot else 0.0)
                g = np.minimum(g, -DB_MIN_SLOPE_DB_PER_M)
                r_new = np.clip(dc - u * sd / np.abs(g), 0.0, 2.0 * p.max_range_m)
                s_new = np.minimum(sd / np.abs(g), DB_MAX_SIGMA_M)
            else:
                r_new = np.array([link.range_m for _, link in items])
                s_ln = np.array([link.sigma_ln for _, link in items])
                s_new = np.maximum(1e-3, _log_mean(r_new, d) * s_ln)
            s_old = np.array([link.sigma_used for _, link in items])
            fresh = np.array([link.factor < 0 or link.dirty for _, link in items])
            redo = fresh | (np.abs(s_new / np.where(np.isfinite(s_old), s_old, 1.0) - 1.0) > p.reweight_tol)
            if db:
                r_old = np.array([link.range_used for _, link in items])
                redo |= ~(np.abs(r_new - r_old) <= p.reweight_tol * s_new)
            for q in np.flatnonzero(redo):
                (a, b), link = items[q]
                if link.factor >= 0:
                    remove.append(link.factor)
                    link.factor = -1
                noise = gtsam.noiseModel.Robust.Create(self._huber, gtsam.noiseModel.Isotropic.Sigma(1, s_new[q]))
                f = gtsam.RangeFactor2D(X(a), L(b), float(r_new[q]), noise) if robot else \
                    gtsam.RangeFactor2(L(a), L(b), float(r_new[q]), noise)
                link.sigma_used, link.range_used, link.dirty = float(s_new[q]), float(r_new[q]), False
                add(f, ("link", link))
                touched[b] = True
                if not robot:
                    touched[a] = True

    def _assign(self, indices: Sequence[int], entries: list[tuple[gtsam.NonlinearFactor, tuple[str, object]]]
                ) -> None:
        for idx, (f, (kind, ref)) in zip(indices, entries):
            self._live[int(idx)] = (f, (kind, ref))
            if kind == "link":
                ref.factor = int(idx)
            elif kind == "fix":
                self._fix_factor[ref] = int(idx)

    def _polish(self) -> None:
        """Levenberg-Marquardt over iSAM2's graph from its estimate, then iSAM2 re-seeded there.

        iSAM2's Gauss-Newton or dog-leg steps (Kaess et al. 2012) on a range-only graph with
        robust factors can stall or oscillate around a newly entered object; on small maps a
        damped batch solve of the same factors settles it. iSAM2 then starts afresh from that
        solution (one batch elimination), with the same factors (their indices remapped).
        """
        order = sorted(self._live)
        graph = gtsam.NonlinearFactorGraph()
        for i in order:
            graph.add(self._live[i][0])
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(self.params.polish_iterations)
        values = gtsam.LevenbergMarquardtOptimizer(graph, self._isam.calculateEstimate(), lm).optimize()
        entries = [self._live[i] for i in order]
        self._isam = gtsam.ISAM2(self._isam_params)
        self._live = {}
        res = self._isam.update(graph, values)
        self._assign(res.getNewFactorsIndices(), entries)

    # ------------------------------------------------------------------ outputs

    def _refresh_covs(self) -> None:
        for j in np.flatnonzero(self._cov_stale):
            self._covs[j] = np.asarray(self._isam.marginalCovariance(L(int(j))))
        self._cov_stale[:] = False

    def estimate(self) -> MapEstimate:
        """The map now (see :class:`MapEstimate`); iSAM2 marginals are computed once per update."""
        self._refresh_covs()
        return MapEstimate(tuple(self._ids), self._means.copy(), self._covs.copy(), self._placed.copy(),
                           self._poses[-1].copy(), self._pose_cov.copy(), self._poses[1:].copy())

    def _posterior_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Samples (n, s, 2) of every object's posterior and the information matrices (n, 2, 2)."""
        if self._samples is not None:
            return self._samples, self._info
        self._refresh_covs()
        p = self.params
        rng = np.random.default_rng(p.seed)
        n, s = len(self._ids), p.gain_samples
        out = np.empty((n, s, 2))
        covs = self._covs.copy()
        z = rng.standard_normal((s, 2))
        for j in range(n):
            if p.gain_posterior == "grid" and self._placed[j] and self._links_of[j] and not \
                    any(jj == j for _, jj, *_ in self._fixes):
                cells, ll, _ = self._grid_loglik(j)
                w = self._weights(ll)
                idx = rng.choice(len(w), size=s, p=w)
                out[j] = cells[idx] + (rng.random((s, 2)) - 0.5) * self._cell
                covs[j] = self._grid_moments(cells, w)[1]
            elif self._placed[j]:
                chol = np.linalg.cholesky(self._covs[j] + 1e-12 * np.eye(2))
                out[j] = self._means[j] + z @ chol.T
            elif not self._links_of[j]:  # the flat prior
                out[j] = self.bounds[0] + rng.random((s, 2)) * (self.bounds[1] - self.bounds[0])
            else:
                cells, ll, _ = self._grid_loglik(j)
                w = self._weights(ll)
                idx = rng.choice(len(w), size=s, p=w)
                out[j] = cells[idx] + (rng.random((s, 2)) - 0.5) * self._cell
        self._samples = out
        self._gain_covs = covs
        self._info = np.linalg.inv(covs)
        return out, self._info

    def expected_gain(self, candidates: np.ndarray, n_samples: int,
                      pose_sigma: float | np.ndarray | None = None, criterion: str | None = None) -> np.ndarray:
        """Expected drop of the map's uncertainty from harvesting at each candidate.

        For object ``i`` with posterior covariance ``Sigma_i`` (iSAM2's marginal, or the grid
        posterior's for objects not yet placed or with ``gain_posterior="grid"``), and samples
        of that posterior, one channel-averaged log-normal range (eq. 2)
        from ``c`` has Fisher information ``J(c, p) = u u^T / (sigma_ln(n)^2 ||c - p||^2 +
        sigma_p^2)`` at object position ``p`` (``u`` the unit vector; ``sigma_p`` the
        candidate's position std, which reaches the log range as ``sigma_p / ||c - p||``; with
        ``height_offset_m = h`` the distance is ``sqrt(||c - p||^2 + h^2)`` and ``J`` shrinks
        by its horizontal share), zero beyond ``max_range_m``; with a dB-domain model (eq. 1')
        ``sigma_ln(n) ||c - p||`` is the model's :meth:`~PathLossModel.range_std` at that
        distance, so far links (on the reverberant floor) gain nearly nothing and near ones
        much. It is averaged over samples of
        the object's posterior, ``Sigma_i+ = (Sigma_i^-1 + E[J])^-1``, and the gain is
        ``log det Sigma_i - log det Sigma_i+`` (``"logdet"``, D-optimal, nats),
        ``tr Sigma_i - tr Sigma_i+`` (``"trace"``, m^2) or ``sqrt(tr Sigma_i) - sqrt(tr
        Sigma_i+)`` (``"std"``, m), summed over objects.

        Parameters
        ----------
        candidates : (m, 2) array
        n_samples : int
            Readings per object at the candidate (matters with ``sigma_per_average=False``).
        pose_sigma : float or (m,) array, optional
            Position std of the robot at each candidate (m); default the current pose's.
        criterion : {"logdet", "trace", "std"}, optional
            Default :attr:`OnlineMapParams.gain_criterion`.

        Returns
        -------
        (m,) array
            Summed over objects (>= 0).
        """
        crit = self.params.gain_criterion if criterion is None else criterion
        if crit not in GAIN_CRITERIA:
            raise MappingError(f"online.expected_gain: criterion must be one of {GAIN_CRITERIA}, got {crit!r}")
        c = np.asarray(candidates, float).reshape(-1, 2)
        if not np.all(np.isfinite(c)):
            raise MappingError("online.expected_gain: candidates must be finite")
        if int(n_samples) < 1:
            raise MappingError(f"online.expected_gain: n_samples must be >= 1, got {n_samples!r}")
        if len(self._ids) == 0 or len(c) == 0:
            return np.zeros(len(c))
        if pose_sigma is None:
            pose_sigma = float(np.sqrt(0.5 * np.trace(self._pose_cov[:2, :2])))
        ps = np.broadcast_to(np.asarray(pose_sigma, float), (len(c),))
        samples, info = self._posterior_samples()
        sig0 = float(self._sigma_ln(int(n_samples)))
        curved = bool(self.model.curvature_db)
        db = self.model.has_floor
        s2 = np.full(len(c), sig0**2)
        corr = self.params.shadowing_corr_m
        if corr > 0 and self.n_stations:
            st = self._poses[1:, :2]
            gap = np.sqrt(np.min(((c[:, None, :] - st[None]) ** 2).sum(axis=2), axis=1))
            rho = self.params.shadowing_fraction * np.exp(-gap / corr)
            s2 *= (1.0 + rho) / (1.0 - rho)
        h2 = self.params.height_offset_m**2
        n_s = samples.shape[1]
        r2max = self.params.max_range_m**2
        base = _logdet2(info[:, 0, 0], info[:, 0, 1], info[:, 1, 1])
        tr0 = self._gain_covs[:, 0, 0] + self._gain_covs[:, 1, 1]
        out = np.zeros(len(c))
        ps2 = ps**2
        step = max(1, _GAIN_CHUNK // n_s)
        for j, pts in enumerate(samples):
            # candidates within radio range of the samples' bounding box
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            gap = np.maximum(np.maximum(lo - c, c - hi), 0.0)
            near = np.flatnonzero(gap[:, 0] ** 2 + gap[:, 1] ** 2 <= r2max)
            for a in range(0, len(near), step):
                sel = near[a:a + step]
                dx = c[sel, 0, None] - pts[None, :, 0]
                dy = c[sel, 1, None] - pts[None, :, 1]
                d2 = dx * dx
                d2 += dy * dy
                far = d2 > r2max
                d2 += h2
                np.maximum(d2, MIN_RANGE_M**2, out=d2)
                if db:  # the dB model: the distance's std at each candidate-sample distance
                    wgt = np.square(self.model.range_std(np.sqrt(d2))) * (s2[sel, None] / sig0**2)
                elif curved:  # the log range's std at each candidate-sample distance
                    wgt = np.square(self._sigma_ln(int(n_samples), np.sqrt(d2))) * (s2[sel, None] / sig0**2)
                    wgt *= d2
                else:
                    wgt = s2[sel, None] * d2
                wgt += ps2[sel, None]
                wgt *= d2
                np.divide(1.0 / n_s, wgt, out=wgt)
                wgt[far] = 0.0
                wx = wgt * dx
                mxx = info[j, 0, 0] + np.einsum("ms,ms->m", wx, dx)
                mxy = info[j, 0, 1] + np.einsum("ms,ms->m", wx, dy)
                wgt *= dy
                myy = info[j, 1, 1] + np.einsum("ms,ms->m", wgt, dy)
                if crit == "logdet":
                    g = _logdet2(mxx, mxy, myy) - base[j]
                else:
                    tr1 = (mxx + myy) / np.maximum(mxx * myy - mxy * mxy, 1e-300)
                    g = tr0[j] - tr1 if crit == "trace" else np.sqrt(tr0[j]) - np.sqrt(tr1)
                out[sel] += np.maximum(g, 0.0)
        return out

    def predicted_pose_sigma(self, path_lengths: np.ndarray) -> np.ndarray:
        """Position std (m) after driving ``path_lengths`` from the current pose (odometry model).

        ``sigma^2 = sigma_now^2 + (frac L)^2 + sigma_h^2 L^3 / 3``: the distance error grows
        with ``L``, a heading random walk of ``sigma_heading_rad_per_m^2`` per metre moves the
        end point sideways by ``L^3 / 3`` times it.
        """
        p = self.params
        lengths = np.asarray(path_lengths, float)
        var_now = 0.5 * np.trace(self._pose_cov[:2, :2])
        h2 = p.sigma_heading_rad_per_m**2 + 0.0 * lengths
        return np.sqrt(var_now + (p.sigma_dist_frac * lengths) ** 2 + h2 * lengths**3 / 3.0)

    def best_station(self, candidates: np.ndarray, path_lengths: np.ndarray, n_samples: int,
                     cost_per_station_m: float, criterion: str | None = None) -> tuple[int, np.ndarray]:
        """The candidate with the largest expected gain per metre, and every candidate's score.

        ``score = expected_gain(c, n_samples, predicted_pose_sigma(L)) / (L + cost_per_station_m)``
        with ``L`` the path length to the candidate (from the controller's distance map;
        ``inf`` for an unreachable one).
        """
        c = np.asarray(candidates, float).reshape(-1, 2)
        lengths = np.asarray(path_lengths, float).ravel()
        if len(lengths) != len(c):
            raise MappingError(f"online.best_station: {len(c)} candidates but {len(lengths)} path lengths")
        if not cost_per_station_m > 0:
            raise MappingError(f"online.best_station: cost_per_station_m must be > 0, got {cost_per_station_m!r}")
        if len(c) == 0:
            raise MappingError("online.best_station: no candidates")
        ok = np.isfinite(lengths) & (lengths >= 0)
        score = np.zeros(len(c))
        if ok.any():
            sig = self.predicted_pose_sigma(lengths[ok])
            score[ok] = self.expected_gain(c[ok], n_samples, sig, criterion) / (lengths[ok] + cost_per_station_m)
        score[~ok] = -np.inf
        return int(np.argmax(score)), score


# --------------------------------------------------------------------------- replay


def replay_run(run, model: PathLossModel, bounds: tuple[tuple[float, float], tuple[float, float]],
               params: OnlineMapParams | None = None, *, internode: bool = True,
               update_every_station: bool = True) -> OnlineRangeMap:
    """Feed a recorded run (:class:`wsrn.mapping._from_run.RunData`) to an online map, station by station.

    Odometry increments up to each station's arrival go to that station; its robot-object
    samples (both directions) and the object-object samples heard during its harvest follow;
    then :meth:`OnlineRangeMap.update` (once at the end with ``update_every_station=False``).
    ``bounds``: the area (e.g. ``(0, 0)`` to the scenario's ``environment.size_m``).
    """
    from wsrn.mapping._from_run import ROBOT

    ids = run.object_ids
    start = np.array(run.summary["robot"]["start"], float)
    m = OnlineRangeMap(model, ids, bounds=bounds, start_pose=start, params=params)
    arrivals = [s.get("arrived_s") for s in run.summary["stations"]]
    odo = run.odometry
    t_prev = -np.inf
    robot_tx = run.tx == ROBOT
    robot_rx = run.rx == ROBOT
    for st, t_arr in enumerate(arrivals):
        if t_arr is None:
            continue
        sel = (odo[:, 0] > t_prev) & (odo[:, 0] <= t_arr + 1e-9)
        t_prev = t_arr + 1e-9
        k = m.add_station(odo[sel, 1:3])
        here = run.station == st
        for oid in ids:
            mask = here & ((robot_tx & (run.rx == oid)) | (robot_rx & (run.tx == oid)))
            if mask.any():
                m.add_ranges(k, oid, run.rssi_dbm[mask], run.channel[mask])
        if internode:
            pair = here & ~robot_tx & ~robot_rx
            for a in range(len(ids)):
                for b in range(a + 1, len(ids)):
                    ab = ((run.tx == ids[a]) & (run.rx == ids[b])) | ((run.tx == ids[b]) & (run.rx == ids[a]))
                    mask = pair & ab
                    if mask.any():
                        m.add_object_ranges(ids[a], ids[b], run.rssi_dbm[mask], run.channel[mask])
        if update_every_station:
            m.update()
    if not update_every_station:
        m.update()
    return m
