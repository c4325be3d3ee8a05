"""Weighted multidimensional scaling: the paper's MDS (eq. 3) and MDS Internode (eq. 4).

The smart objects ``1..n`` are placed relative to *virtual beacons*, the robot's
dead-reckoned positions where it measured ranges (§3.2). Only objects move; beacons stay
fixed. The cost is minimised by majorisation (SMACOF, Costa et al.'s dwMDS), eq. (5)-(7).

Cost functions
--------------
With per-pair weights ``w`` and measured ranges ``d_hat`` (``d_ij(Theta)`` the distance in
the current configuration)::

    S(Theta) = sum_i sum_b 2 w_ib (d_hat_ib - d_ib(Theta))^2                         (3)
             + 1/2 sum_i sum_{j != i} w_ij (d_hat_ij - d_ij(Theta))^2                 (4)
             + sum_i r_i ||theta_i - theta_bar_i||^2                    (dwMDS prior)

Eq. (4) is read as Costa et al.'s *global* cost, the sum of the local costs ``S_i`` of the
paper's eq. (4) in which each object pair's term is shared between ``S_i`` and ``S_j``:
with symmetric ``w``, ``d_hat`` each unordered pair counts once with weight ``w_ij``, a
robot-object pair with ``2 w_ib``. This is the cost that the paper's update (5)-(7) with
``alpha = 1`` for object-object and ``alpha = 2`` for object-beacon terms majorises exactly,
so no update can increase it. (Counting each pair twice, as a literal reading of the double
sum suggests, gives a cost whose minimum is *not* a fixed point of (5)-(7); the paper's
update can then increase it.)

Update (one object, everything else fixed)::

    theta_i <- a_i * ( r_i theta_bar_i
                       + sum_{j<=n} w_ij  [theta_j + d_hat_ij (theta_i - theta_j) / d_ij]
                       + sum_{j>n} 2 w_ij [theta_j + d_hat_ij (theta_i - theta_j) / d_ij] )  (5)-(7)
    a_i = ( sum_{j<=n, j!=i} w_ij + sum_{j>n} 2 w_ij + r_i )^-1                              (6)

When ``d_ij(Theta) = 0`` the term ``d_hat_ij (theta_i - theta_j) / d_ij`` is taken as 0: the
majorising inequality ``-||x|| <= -x.y / ||y||`` becomes ``-||x|| <= 0``, still valid, so
the step stays a majorisation.

References
----------
.. [1] A. Bardella et al., "Autonomous robot exploration in smart environments exploiting
   wireless sensors and visual features", Ann. Telecommun., 2012, §3.2, eq. (3)-(7).
.. [2] J. A. Costa, N. Patwari, A. O. Hero III, "Distributed weighted-multidimensional scaling
   for node localization in sensor networks", ACM Trans. Sensor Networks 2(1), 2006.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from wsrn.mapping._base import Mapper, MapResult, register
from wsrn.mapping._observations import MappingError, Observations

__all__ = [
    "DEFAULT_PTH_DBM",
    "INIT_OFFSET_FRACTION",
    "INIT_ROTATION_RAD",
    "VirtualBeacons",
    "virtual_beacons",
    "weight_paper",
    "weight_costa",
    "weight_inverse_variance",
    "mds_stress",
    "mds_iterate",
    "mds_covariance",
    "mds_initial_guess",
    "WeightedMds",
    "MdsInternode",
]

#: Default ranging power threshold ``Pth`` of the paper's weight: the CC2420's sensitivity.
DEFAULT_PTH_DBM = -95.0

#: The ``init="paper"`` guess leaves the strongest beacon by this fraction of its measured
#: range. Small: the object is within that range of the beacon, and from close to it the
#: iteration reaches the global minimum more often than from the full range away (exact
#: ranges, 100 random layouts of 5 objects x 4 beacon geometries: 100 % at 0.001-0.5 against
#: 99.2-99.8 % at 1.0).
INIT_OFFSET_FRACTION = 0.1

#: ... toward the beacons' centroid turned by this angle, so that collinear beacons (a
#: straight path) do not pin the guess, and with it every later iterate, to the
#: mirror-symmetry line.
INIT_ROTATION_RAD = 0.1

Weighting = Literal["paper", "costa", "inverse-variance"]
Sweep = Literal["gauss-seidel", "jacobi"]
_WEIGHTINGS = ("paper", "costa", "inverse-variance")
_SWEEPS = ("gauss-seidel", "jacobi")


# --------------------------------------------------------------------------------------------
# Weights
# --------------------------------------------------------------------------------------------


def weight_paper(p_dbm: np.ndarray | float, pth_dbm: float = DEFAULT_PTH_DBM) -> np.ndarray:
    """The paper's weight ``w = exp(-P_rx^2 / P_th^2)`` (§3.2, after eq. 3).

    Parameters
    ----------
    p_dbm : array
        Channel-averaged received power ``P_rx`` in dBm (NaN propagates).
    pth_dbm : float
        Ranging power threshold ``P_th`` in dBm (non-zero).

    Returns
    -------
    array
        Weights in (0, 1]: a weak signal (large ``|P_rx|``) gets a small weight.
    """
    if not np.isfinite(pth_dbm) or pth_dbm == 0:
        raise MappingError(f"pth_dbm must be finite and non-zero, got {pth_dbm!r}")
    p = np.asarray(p_dbm, float)
    return np.exp(-(p**2) / pth_dbm**2)


def weight_costa(d_hat: np.ndarray | float, h: np.ndarray | float) -> np.ndarray:
    """Costa et al.'s weight ``w_ij = exp(-d_hat_ij^2 / h_i^2)`` [2]_.

    Parameters
    ----------
    d_hat : array
        Measured ranges (m).
    h : array, broadcastable to ``d_hat``
        The largest range measured at the node (m); 0 is treated as "no scale" (weight 1).
    """
    d, h = np.broadcast_arrays(np.asarray(d_hat, float), np.asarray(h, float))
    ratio = np.divide(d, h, out=np.zeros(d.shape), where=h > 0)
    out = np.exp(-(ratio**2))
    return out if out.ndim else out[()]


def weight_inverse_variance(sigma_m: np.ndarray | float) -> np.ndarray:
    """Inverse-variance weight ``w = 1 / sigma^2`` (the maximum-likelihood weight)."""
    s = np.asarray(sigma_m, float)
    if np.any(s <= 0):
        raise MappingError("weight_inverse_variance: sigma must be > 0")
    return 1.0 / s**2


# --------------------------------------------------------------------------------------------
# Core: cost, update, covariance
# --------------------------------------------------------------------------------------------


@dataclass
class _Problem:
    """Validated arrays in the form the update uses (one entry per unordered pair)."""

    beacons: np.ndarray  # (m, 2)
    c_ob: np.ndarray  # (n, m): 2 w_ib, 0 where missing
    d_ob: np.ndarray  # (n, m): d_hat, 0 where missing
    c_oo: np.ndarray  # (n, n) symmetric, zero diagonal: (w_ij + w_ji) / 2
    d_oo: np.ndarray  # (n, n) symmetric: weighted mean of d_hat_ij, d_hat_ji
    const_oo: float  # cost left over by the symmetrisation (0 for symmetric input)
    prior: np.ndarray  # (n, 2)
    r: np.ndarray  # (n,)

    @property
    def coupled(self) -> bool:
        return bool(np.any(self.c_oo > 0))

    @property
    def a_inv(self) -> np.ndarray:
        """``1 / a_i`` of eq. (6) (with the prior's ``r_i``), (n,)."""
        return self.c_ob.sum(axis=1) + self.c_oo.sum(axis=1) + self.r


def _check_matrix(x: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    a = np.asarray(x, float)
    if a.shape != shape:
        raise MappingError(f"{name}: expected shape {shape}, got {a.shape}")
    return a


def _prepare(
    theta: Any,
    beacons: Any,
    d_ob: Any,
    w_ob: Any,
    d_oo: Any = None,
    w_oo: Any = None,
    prior: Any = None,
    r: Any = None,
) -> tuple[np.ndarray, _Problem]:
    th = np.asarray(theta, float)
    if th.ndim != 2 or th.shape[1] != 2:
        raise MappingError(f"theta: expected an (n, 2) array, got shape {th.shape}")
    if not np.all(np.isfinite(th)):
        raise MappingError("theta: positions must be finite (drop the objects that cannot be placed)")
    n = th.shape[0]
    b = np.asarray(beacons, float).reshape(-1, 2) if np.size(beacons) else np.zeros((0, 2))
    if not np.all(np.isfinite(b)):
        raise MappingError("beacons: positions must be finite")
    m = b.shape[0]
    w = _check_matrix(w_ob, (n, m), "w_ob")
    d = _check_matrix(d_ob, (n, m), "d_ob")
    if np.any(~np.isfinite(w)) or np.any(w < 0):
        raise MappingError("w_ob: weights must be finite and >= 0")
    used = w > 0
    if np.any(~np.isfinite(d[used])) or np.any(d[used] < 0):
        raise MappingError("d_ob: ranges with a positive weight must be finite and >= 0")
    c_ob = np.where(used, 2.0 * w, 0.0)
    d_ob_ = np.where(used, d, 0.0)

    if (d_oo is None) != (w_oo is None):
        raise MappingError("d_oo and w_oo go together: give both or neither")
    if w_oo is None:
        c_oo = np.zeros((n, n))
        dd_oo = np.zeros((n, n))
        const = 0.0
    else:
        wo = _check_matrix(w_oo, (n, n), "w_oo").copy()
        do = _check_matrix(d_oo, (n, n), "d_oo").copy()
        np.fill_diagonal(wo, 0.0)
        if np.any(~np.isfinite(wo)) or np.any(wo < 0):
            raise MappingError("w_oo: weights must be finite and >= 0")
        uo = wo > 0
        if np.any(~np.isfinite(do[uo])) or np.any(do[uo] < 0):
            raise MappingError("d_oo: ranges with a positive weight must be finite and >= 0")
        do = np.where(uo, do, 0.0)
        wsum = wo + wo.T
        c_oo = 0.5 * wsum
        with np.errstate(invalid="ignore", divide="ignore"):
            dd_oo = np.where(wsum > 0, (wo * do + wo.T * do.T) / wsum, 0.0)
        const = float(0.5 * np.sum(wo * (do - dd_oo) ** 2))

    if (prior is None) != (r is None):
        raise MappingError("prior and r go together: give both or neither")
    if r is None:
        rr = np.zeros(n)
        pr = np.zeros((n, 2))
    else:
        rr = np.broadcast_to(np.asarray(r, float), (n,)).copy()
        pr = _check_matrix(prior, (n, 2), "prior")
        if np.any(~np.isfinite(rr)) or np.any(rr < 0):
            raise MappingError("r: prior weights must be finite and >= 0")
        if np.any(~np.isfinite(pr[rr > 0])):
            raise MappingError("prior: positions with a positive r must be finite")
        pr = np.where(rr[:, None] > 0, pr, 0.0)
    return th, _Problem(b, c_ob, d_ob_, c_oo, dd_oo, const, pr, rr)


def _dist_ob(th: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    diff = th[:, None, :] - b[None, :, :]
    return diff, np.sqrt(np.einsum("nmk,nmk->nm", diff, diff))


def _stress(th: np.ndarray, p: _Problem) -> float:
    _, dist = _dist_ob(th, p.beacons)
    s = float(np.sum(p.c_ob * (p.d_ob - dist) ** 2))
    if p.coupled:
        _, do = _dist_ob(th, th)
        s += 0.5 * float(np.sum(p.c_oo * (p.d_oo - do) ** 2)) + p.const_oo
    if np.any(p.r > 0):
        s += float(np.sum(p.r * np.sum((th - p.prior) ** 2, axis=1)))
    return s


def mds_stress(
    theta: np.ndarray,
    beacons: np.ndarray,
    d_ob: np.ndarray,
    w_ob: np.ndarray,
    d_oo: np.ndarray | None = None,
    w_oo: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    r: np.ndarray | float | None = None,
) -> float:
    """The weighted stress ``S(Theta)`` of eq. (3), or of eq. (4) with object-object ranges.

    Parameters
    ----------
    theta : (n, 2) array
        Object positions.
    beacons : (m, 2) array
        Virtual beacon positions (fixed).
    d_ob, w_ob : (n, m) arrays
        Object-beacon ranges ``d_hat_ib`` and weights ``w_ib >= 0``; a missing pair has
        weight 0 (its range may then be NaN).
    d_oo, w_oo : (n, n) arrays, optional
        Object-object ranges and weights (eq. 4); the diagonal is ignored. Each ordered pair
        enters with ``w_ij / 2`` (see the module notes): for symmetric input each unordered
        pair counts once with ``w_ij``.
    prior : (n, 2) array, optional
        dwMDS prior positions ``theta_bar_i`` [2]_.
    r : (n,) array or float, optional
        Prior weights ``r_i >= 0`` (with ``prior``).

    Returns
    -------
    float
        ``sum 2 w_ib (d_hat_ib - d_ib)^2 + 1/2 sum_{i != j} w_ij (d_hat_ij - d_ij)^2
        + sum r_i ||theta_i - theta_bar_i||^2``.
    """
    th, p = _prepare(theta, beacons, d_ob, w_ob, d_oo, w_oo, prior, r)
    return _stress(th, p)


def _beacon_pull(th: np.ndarray, p: _Problem) -> np.ndarray:
    """``sum_b 2 w_ib [b + d_hat_ib (theta_i - b) / d_ib]`` for every object, (n, 2)."""
    diff, dist = _dist_ob(th, p.beacons)
    ratio = np.divide(p.c_ob * p.d_ob, dist, out=np.zeros_like(dist), where=dist > 0)
    return p.c_ob @ p.beacons + np.einsum("nm,nmk->nk", ratio, diff)


def _object_push(th: np.ndarray, p: _Problem) -> np.ndarray:
    """``sum_j w_ij d_hat_ij (theta_i - theta_j) / d_ij`` for every object, (n, 2)."""
    diff, dist = _dist_ob(th, th)
    ratio = np.divide(p.c_oo * p.d_oo, dist, out=np.zeros_like(dist), where=dist > 0)
    return np.einsum("nm,nmk->nk", ratio, diff)


def _sweep_uncoupled(th: np.ndarray, p: _Problem, active: np.ndarray, a_inv: np.ndarray) -> np.ndarray:
    """Eq. (5)-(7) for all objects at once: exact when objects do not interact (eq. 3)."""
    num = _beacon_pull(th, p) + p.r[:, None] * p.prior
    out = th.copy()
    out[active] = num[active] / a_inv[active, None]
    return out


def _sweep_jacobi(th: np.ndarray, p: _Problem, active: np.ndarray, v_pinv: np.ndarray) -> np.ndarray:
    """SMACOF Guttman transform: minimise the joint majoriser, ``V Theta = B(Theta_h)``."""
    rhs = _beacon_pull(th, p) + _object_push(th, p) + p.r[:, None] * p.prior
    out = th.copy()
    out[active] = v_pinv @ rhs[active]
    return out


@dataclass
class _Links:
    """Per-object neighbour lists for the Gauss-Seidel sweep."""

    beacon_idx: list[np.ndarray]
    beacon_pos: list[np.ndarray]
    beacon_c: list[np.ndarray]
    beacon_cd: list[np.ndarray]
    beacon_sum: np.ndarray  # (n, 2): sum_b c_ib b
    obj_idx: list[np.ndarray]
    obj_c: list[np.ndarray]
    obj_cd: list[np.ndarray]


def _links(p: _Problem) -> _Links:
    n = p.c_ob.shape[0]
    bi = [np.flatnonzero(p.c_ob[i] > 0) for i in range(n)]
    oi = [np.flatnonzero(p.c_oo[i] > 0) for i in range(n)]
    return _Links(
        bi,
        [p.beacons[k] for k in bi],
        [p.c_ob[i, k] for i, k in enumerate(bi)],
        [p.c_ob[i, k] * p.d_ob[i, k] for i, k in enumerate(bi)],
        p.c_ob @ p.beacons,
        oi,
        [p.c_oo[i, k] for i, k in enumerate(oi)],
        [p.c_oo[i, k] * p.d_oo[i, k] for i, k in enumerate(oi)],
    )


def _pull(x: np.ndarray, pos: np.ndarray, c: np.ndarray, cd: np.ndarray) -> np.ndarray:
    """``sum_j c_j [p_j + d_hat_j (x - p_j) / d_j]`` for one point, (2,)."""
    diff = x - pos
    dist = np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2)
    ratio = np.divide(cd, dist, out=np.zeros_like(dist), where=dist > 0)
    return c @ pos + ratio @ diff


def _sweep_gauss_seidel(th: np.ndarray, p: _Problem, active: np.ndarray, a_inv: np.ndarray, ln: _Links) -> np.ndarray:
    """The paper's per-object update (5)-(7), each object using the others' latest positions."""
    out = th.copy()
    for i in np.flatnonzero(active):
        x = out[i]
        num = p.r[i] * p.prior[i]
        if len(ln.beacon_idx[i]):
            diff = x - ln.beacon_pos[i]
            dist = np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2)
            ratio = np.divide(ln.beacon_cd[i], dist, out=np.zeros_like(dist), where=dist > 0)
            num = num + ln.beacon_sum[i] + ratio @ diff
        if len(ln.obj_idx[i]):
            num = num + _pull(x, out[ln.obj_idx[i]], ln.obj_c[i], ln.obj_cd[i])
        out[i] = num / a_inv[i]
    return out


def mds_iterate(
    theta0: np.ndarray,
    beacons: np.ndarray,
    d_ob: np.ndarray,
    w_ob: np.ndarray,
    d_oo: np.ndarray | None = None,
    w_oo: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    r: np.ndarray | float | None = None,
    eps: float = 1e-6,
    max_iter: int = 500,
    sweep: Sweep = "gauss-seidel",
) -> tuple[np.ndarray, list[float]]:
    """Minimise ``S(Theta)`` (eq. 3 or 4) by the majorisation updates of eq. (5)-(7).

    Parameters
    ----------
    theta0 : (n, 2) array
        Initial object positions (finite).
    beacons, d_ob, w_ob, d_oo, w_oo, prior, r
        As in :func:`mds_stress`.
    eps : float
        Stop when ``S(h-1) - S(h) < eps`` (the paper's rule; absolute, in the cost's units).
    max_iter : int
        At most this many updates (sweeps over all objects).
    sweep : {"gauss-seidel", "jacobi"}
        Only matters with object-object ranges. ``"gauss-seidel"``: the paper's per-object
        update (5)-(7) in index order, each object seeing the others' latest positions (an
        exact block majorisation). ``"jacobi"``: the SMACOF Guttman transform, all objects at
        once from the joint majoriser, ``V Theta(h+1) = B(Theta(h))`` with the constant
        ``V = diag(1/a_i) - W_oo`` factorised once. Without object-object ranges the objects
        do not interact and both reduce to one vectorised application of (5)-(7).

    Returns
    -------
    theta : (n, 2) array
    history : list of float
        ``S`` at the start and after every update; never increasing (up to rounding).

    Notes
    -----
    An object with no positive weight at all (and no prior) stays where it is. A group of
    objects tied only to each other floats: the cost does not fix its translation.
    """
    if not (np.isfinite(eps) and eps >= 0):
        raise MappingError(f"eps must be finite and >= 0, got {eps!r}")
    if int(max_iter) != max_iter or max_iter < 0:
        raise MappingError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    if sweep not in _SWEEPS:
        raise MappingError(f"sweep must be one of {_SWEEPS}, got {sweep!r}")
    th, p = _prepare(theta0, beacons, d_ob, w_ob, d_oo, w_oo, prior, r)
    a_inv = p.a_inv
    active = a_inv > 0
    coupled = p.coupled
    if not coupled:
        step = lambda x: _sweep_uncoupled(x, p, active, a_inv)  # noqa: E731
    elif sweep == "jacobi":
        ia = np.flatnonzero(active)
        v = np.diag(a_inv[ia]) - p.c_oo[np.ix_(ia, ia)]
        v_pinv = np.linalg.pinv(v)
        step = lambda x: _sweep_jacobi(x, p, active, v_pinv)  # noqa: E731
    else:
        ln = _links(p)
        step = lambda x: _sweep_gauss_seidel(x, p, active, a_inv, ln)  # noqa: E731
    history = [_stress(th, p)]
    for _ in range(int(max_iter)):
        th = step(th)
        history.append(_stress(th, p))
        if history[-2] - history[-1] < eps or history[-1] == 0.0:
            break
    return th, history


def mds_covariance(
    theta: np.ndarray,
    beacons: np.ndarray,
    d_ob: np.ndarray,
    w_ob: np.ndarray,
    d_oo: np.ndarray | None = None,
    w_oo: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    r: np.ndarray | float | None = None,
    var_ob: np.ndarray | None = None,
    var_oo: np.ndarray | None = None,
) -> np.ndarray:
    """Per-object 2x2 covariance from the curvature of the weighted stress at ``theta``.

    Gauss-Newton: treat each pair as a measurement ``d_hat_p = d_p(Theta) + e_p`` with
    ``var(e_p) = s^2 / c_p`` (``c_p`` its weight in ``S``: ``2 w_ib`` or ``w_ij``), so the
    information is ``H = J^T C J / s^2``, ``J`` the Jacobian of the distances (unit vectors),
    plus ``r_i I`` for the prior. The covariance of object ``i`` is the 2x2 diagonal block of
    ``H^-1`` (for eq. 4 the joint matrix is inverted, so the marginal includes the other
    objects' uncertainty), scaled by the residual variance of the object's own terms

        ``s_i^2 = max(S_i / (N_i - 2), sum_p c_p var_p / N_i)``,

    ``S_i = sum_p c_p (d_hat_p - d_p)^2`` over the ``N_i`` pairs of object ``i``: the a-posteriori
    variance (eq. 3's residuals) unless the a-priori one (from the ranging model's
    ``var_p``) is larger: exact data would otherwise claim a zero covariance, and an object
    with two links has no residual degree of freedom. Directions the data do not constrain
    (one beacon, collinear beacons) get a huge variance, from a regularisation of ``H`` by
    ``1e-9 * max(diag H, mean c)``.

    Parameters
    ----------
    theta, beacons, d_ob, w_ob, d_oo, w_oo, prior, r
        As in :func:`mds_stress`.
    var_ob : (n, m) array, optional
        Variance of each object-beacon range (m^2); NaN where missing.
    var_oo : (n, n) array, optional
        Variance of each object-object range (m^2).

    Returns
    -------
    (n, 2, 2) array
        Symmetric positive definite for every object with at least one link or a prior;
        NaN for an object with neither.
    """
    th, p = _prepare(theta, beacons, d_ob, w_ob, d_oo, w_oo, prior, r)
    n = th.shape[0]
    diff, dist = _dist_ob(th, p.beacons)
    u = np.divide(diff, dist[..., None], out=np.zeros_like(diff), where=dist[..., None] > 0)
    c = p.c_ob
    res2 = c * (p.d_ob - dist) ** 2
    s_num = res2.sum(axis=1)
    n_links = (c > 0).sum(axis=1).astype(float)
    vsum = np.zeros(n)
    if var_ob is not None:
        v = _check_matrix(var_ob, c.shape, "var_ob")
        vsum += np.sum(np.where(c > 0, c * np.nan_to_num(v), 0.0), axis=1)
    blocks = np.einsum("nm,nmk,nml->nkl", c, u, u, optimize=True)  # H_ii from the beacons
    h = None
    if p.coupled:
        diff_o, dist_o = _dist_ob(th, th)
        uo = np.divide(diff_o, dist_o[..., None], out=np.zeros_like(diff_o), where=dist_o[..., None] > 0)
        co = p.c_oo
        outer = co[..., None, None] * uo[..., :, None] * uo[..., None, :]  # (n, n, 2, 2)
        blocks = blocks + outer.sum(axis=1)
        s_num += np.sum(co * (p.d_oo - dist_o) ** 2, axis=1)
        n_links += (co > 0).sum(axis=1)
        if var_oo is not None:
            vo = _check_matrix(var_oo, co.shape, "var_oo")
            vsum += np.sum(np.where(co > 0, co * np.nan_to_num(vo), 0.0), axis=1)
        h = -outer.transpose(0, 2, 1, 3).reshape(2 * n, 2 * n)
    blocks = blocks + p.r[:, None, None] * np.eye(2)
    placed = (n_links > 0) | (p.r > 0)

    with np.errstate(invalid="ignore", divide="ignore"):
        s_post = np.where(n_links > 2, s_num / (n_links - 2), 0.0)
        s_prior = np.where(n_links > 0, vsum / n_links, 0.0)
    positive = np.concatenate([c[c > 0], p.c_oo[p.c_oo > 0]])
    scale = float(np.mean(positive)) if len(positive) else 1.0
    s2 = np.maximum(np.maximum(s_post, s_prior), 1e-12 * scale)

    cov = np.full((n, 2, 2), np.nan)
    if h is None:
        lam = 1e-9 * np.max(np.einsum("nkk->nk", blocks), axis=1, initial=scale)
        inv = np.linalg.inv(blocks[placed] + lam[placed, None, None] * np.eye(2))
        cov[placed] = inv
    else:
        for i in range(n):
            h[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = blocks[i]
        idx = np.flatnonzero(np.repeat(placed, 2))
        hp = h[np.ix_(idx, idx)]
        lam = 1e-9 * np.max(np.diag(hp), initial=scale)
        inv = np.linalg.inv(hp + lam * np.eye(len(idx)))
        k = np.arange(0, len(idx), 2)
        cov[placed] = np.stack([inv[j : j + 2, j : j + 2] for j in k]) if len(k) else np.zeros((0, 2, 2))
    cov = cov * s2[:, None, None]
    return 0.5 * (cov + cov.transpose(0, 2, 1))


# --------------------------------------------------------------------------------------------
# Initial guesses
# --------------------------------------------------------------------------------------------


def _rot(v: np.ndarray, ang: float) -> np.ndarray:
    ca, sa = np.cos(ang), np.sin(ang)
    return np.array([ca * v[0] - sa * v[1], sa * v[0] + ca * v[1]])


def _toward(origin: np.ndarray, target: np.ndarray, dist: float) -> np.ndarray:
    """``origin`` moved by ``dist`` toward ``target``, turned by :data:`INIT_ROTATION_RAD`."""
    v = target - origin
    nv = float(np.hypot(v[0], v[1]))
    u = v / nv if nv > 1e-9 else np.array([1.0, 0.0])
    return origin + dist * _rot(u, INIT_ROTATION_RAD)


def _multilaterate(anchors: np.ndarray, d: np.ndarray, w: np.ndarray) -> np.ndarray | None:
    """Weighted linear least squares on squared ranges; None if under-determined."""
    if len(anchors) < 3:
        return None
    wk = w / w.sum()
    bbar = wk @ anchors
    q = np.sum(anchors**2, axis=1) - d**2
    a = 2.0 * (anchors - bbar)
    y = q - wk @ q
    ata = (a * wk[:, None]).T @ a
    ev = np.linalg.eigvalsh(ata)
    if not ev[0] > 1e-6 * ev[1]:
        return None
    return np.linalg.solve(ata, (a * wk[:, None]).T @ y)


def _loudest(anchors: np.ndarray, d: np.ndarray, w: np.ndarray, rssi: np.ndarray | None) -> np.ndarray:
    """The paper-style guess: the loudest (else nearest) anchor, moved a little toward the rest."""
    j = int(np.nanargmax(rssi)) if rssi is not None and np.any(np.isfinite(rssi)) else int(np.argmin(d))
    centroid = (w @ anchors) / w.sum()
    return _toward(anchors[j], centroid, INIT_OFFSET_FRACTION * float(d[j]))


def mds_initial_guess(
    beacons: np.ndarray,
    d_ob: np.ndarray,
    w_ob: np.ndarray,
    rssi_ob: np.ndarray | None = None,
    d_oo: np.ndarray | None = None,
    w_oo: np.ndarray | None = None,
    method: Literal["paper", "multilateration"] = "paper",
) -> tuple[np.ndarray, int]:
    """A coarse starting configuration for :func:`mds_iterate`.

    ``"paper"``: the object starts at the virtual beacon that heard it loudest (largest mean
    RSSI; shortest range where no RSSI is known), moved by :data:`INIT_OFFSET_FRACTION` of
    that beacon's measured range toward the weighted centroid of the beacons that ranged the
    object (turned by :data:`INIT_ROTATION_RAD`). The paper seeds MDS from its particle
    filter's guess (§5) and says no more; the loudest beacon is the one piece of coarse
    position information the radio gives without any solver. Pass a particle filter's guess
    to the mappers as ``init``.

    ``"multilateration"``: weighted linear least squares on the squared ranges,
    ``2 (b_j - b_bar)^T theta = q_j - q_bar`` with ``q_j = ||b_j||^2 - d_hat_j^2``; objects
    with fewer than 3 links or near-collinear beacons fall back to ``"paper"``.

    Objects without a beacon link but with object-object ranges are then placed from their
    already placed neighbours, by multilateration where three or more of them are not
    collinear, else from the nearest one as above; objects reached by neither stay NaN.

    Returns
    -------
    theta0 : (n, 2) array
        NaN rows for objects that cannot be placed.
    n_fallback : int
        Objects for which multilateration fell back to the ``"paper"`` guess.
    """
    b = np.asarray(beacons, float).reshape(-1, 2)
    d = np.asarray(d_ob, float)
    w = np.asarray(w_ob, float)
    n = d.shape[0]
    rs = np.full_like(d, np.nan) if rssi_ob is None else np.asarray(rssi_ob, float)
    out = np.full((n, 2), np.nan)
    fallback = 0
    for i in range(n):
        k = np.flatnonzero(w[i] > 0)
        if not len(k):
            continue
        guess = _multilaterate(b[k], d[i, k], w[i, k]) if method == "multilateration" else None
        if guess is None:
            fallback += method == "multilateration"
            guess = _loudest(b[k], d[i, k], w[i, k], rs[i, k])
        out[i] = guess
    if w_oo is not None and d_oo is not None:
        wo = np.asarray(w_oo, float)
        wo = wo + wo.T
        do = np.asarray(d_oo, float)
        do = np.where(np.isfinite(do), do, do.T)
        changed = True
        while changed:
            changed = False
            for i in np.flatnonzero(np.isnan(out[:, 0])):
                k = np.flatnonzero((wo[i] > 0) & np.isfinite(out[:, 0]))
                if not len(k):
                    continue
                guess = _multilaterate(out[k], do[i, k], wo[i, k])
                out[i] = guess if guess is not None else _loudest(out[k], do[i, k], wo[i, k], None)
                changed = True
    return out, fallback


# --------------------------------------------------------------------------------------------
# Virtual beacons from Observations
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VirtualBeacons:
    """Robot-object ranges aggregated per virtual beacon (§3.2).

    Attributes
    ----------
    positions : (m, 2) array
        Dead-reckoned robot position at each beacon's mean reading time.
    time_s : (m,) array
        That mean time.
    station : (m,) int array
        Harvesting station of the beacon; -1 for a time bin of readings taken on the move.
    range_m, rssi_dbm : (n, m) arrays
        Mean range and mean RSSI per (object, beacon); NaN where there is none.
    var_m2 : (n, m) array
        Variance of that mean range, ``sum sigma^2 / k^2`` over its ``k`` readings.
    count : (n, m) int array
    """

    positions: np.ndarray
    time_s: np.ndarray
    station: np.ndarray
    range_m: np.ndarray
    rssi_dbm: np.ndarray
    var_m2: np.ndarray
    count: np.ndarray

    @property
    def n_beacons(self) -> int:
        return len(self.time_s)


def virtual_beacons(obs: Observations, bin_s: float = 5.0) -> VirtualBeacons:
    """Aggregate ``obs.ranges`` into virtual beacons.

    Readings with a station (``>= 0``) form one beacon per station; readings without
    (``-1``, ranges taken while driving) are binned by time, ``bin_s`` wide from the first
    such reading, one beacon per non-empty bin. Each beacon sits at the dead-reckoned robot
    position (:meth:`Observations.poses_at`) at the mean time of its readings; per (object,
    beacon) the ranges and RSSI values are averaged.
    """
    if not (np.isfinite(bin_s) and bin_s > 0):
        raise MappingError(f"bin_s must be finite and > 0, got {bin_s!r}")
    rg = obs.ranges
    n = obs.n_objects
    st = rg.station
    moving = st < 0
    key = np.where(moving, -1, st).astype(np.int64)
    if np.any(moving):
        t_mv = rg.time_s[moving]
        bins = np.floor((t_mv - t_mv.min()) / bin_s).astype(np.int64)
        key = key.copy()
        key[moving] = -1 - bins  # -1, -2, ...: time bins, never clashing with stations
    keys, beacon = np.unique(key, return_inverse=True)
    m = len(keys)
    cnt_b = np.bincount(beacon, minlength=m)
    t_b = np.bincount(beacon, weights=rg.time_s, minlength=m) / cnt_b
    pos = obs.poses_at(t_b)[:, :2]
    flat = rg.object_index * m + beacon
    cnt = np.bincount(flat, minlength=n * m).reshape(n, m)
    rsum = np.bincount(flat, weights=rg.range_m, minlength=n * m).reshape(n, m)
    vsum = np.bincount(flat, weights=rg.sigma_m**2, minlength=n * m).reshape(n, m)
    fin = np.isfinite(rg.rssi_dbm)
    psum = np.bincount(flat[fin], weights=rg.rssi_dbm[fin], minlength=n * m).reshape(n, m)
    pcnt = np.bincount(flat[fin], minlength=n * m).reshape(n, m)
    with np.errstate(invalid="ignore", divide="ignore"):
        rng = np.where(cnt > 0, rsum / cnt, np.nan)
        var = np.where(cnt > 0, vsum / cnt.astype(float) ** 2, np.nan)
        rssi = np.where(pcnt > 0, psum / pcnt, np.nan)
    station = np.where(keys >= 0, keys, -1)
    return VirtualBeacons(pos, t_b, station, rng, rssi, var, cnt)


def _object_pairs(obs: Observations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Object-object ranges averaged per unordered pair: range, RSSI, variance, (n, n) each."""
    o = obs.object_ranges
    n = obs.n_objects
    i = np.minimum(o.i, o.j)
    j = np.maximum(o.i, o.j)
    flat = i * n + j
    cnt = np.bincount(flat, minlength=n * n).reshape(n, n).astype(float)
    rsum = np.bincount(flat, weights=o.range_m, minlength=n * n).reshape(n, n)
    vsum = np.bincount(flat, weights=o.sigma_m**2, minlength=n * n).reshape(n, n)
    fin = np.isfinite(o.rssi_dbm)
    psum = np.bincount(flat[fin], weights=o.rssi_dbm[fin], minlength=n * n).reshape(n, n)
    pcnt = np.bincount(flat[fin], minlength=n * n).reshape(n, n)
    cnt, rsum, vsum, psum, pcnt = (a + a.T for a in (cnt, rsum, vsum, psum, pcnt))
    with np.errstate(invalid="ignore", divide="ignore"):
        rng = np.where(cnt > 0, rsum / cnt, np.nan)
        var = np.where(cnt > 0, vsum / cnt**2, np.nan)
        rssi = np.where(pcnt > 0, psum / pcnt, np.nan)
    return rng, rssi, var


# --------------------------------------------------------------------------------------------
# Mappers
# --------------------------------------------------------------------------------------------


def _component_with_beacons(has_beacon: np.ndarray, w_oo: np.ndarray) -> np.ndarray:
    """Objects with a beacon link or tied to one through object-object links."""
    reach = has_beacon.copy()
    adj = (w_oo + w_oo.T) > 0
    while True:
        new = reach | adj[:, reach].any(axis=1)
        if np.array_equal(new, reach):
            return reach
        reach = new


class WeightedMds(Mapper):
    """The paper's weighted MDS (eq. 3) on virtual beacons from odometry (§3.2).

    Parameters
    ----------
    weighting : {"inverse-variance", "paper", "costa"}
        The default ``"inverse-variance"``: ``1 / var`` of each mean range, the maximum-likelihood
        weight, which measures best (docs/BENCHMARKS.md: on the simulated testbeds 1.44 / 1.31 m
        indoors against the paper's 4.35 / 2.20 m; on Plaza1's UWB ranges, all of one sigma,
        Costa's weight, the paper's fallback without RSSI, is better: 0.56 against 0.67 m aligned).
        ``"paper"``: ``w = exp(-P_rx^2 / P_th^2)`` from the mean RSSI (pairs without RSSI,
        e.g. UWB ranges, fall back to ``"costa"``; ``info["weight_fallback"]`` counts them);
        ``"costa"``: ``w_ij = exp(-d_hat_ij^2 / h_i^2)``, ``h_i`` the largest (mean) range at
        object ``i``. :data:`wsrn.mapping.PAPER_PARAMS` holds the paper's choice (Table 1 uses
        it). Weights are divided by their mean, so ``eps`` is in m^2 whatever the weighting.
    pth_dbm : float
        ``P_th`` of the paper's weight.
    eps : float
        Stop when the stress decreases by less than this (m^2).
    max_iter : int
    prior_weight : float
        dwMDS prior ``r_i = prior_weight * sum_j alpha w_ij`` pulling each object toward its
        initial guess (0: the paper's plain MDS).
    init : {"paper", "multilateration"} or (n, 2) array
        Starting configuration (:func:`mds_initial_guess`); an array's NaN rows fall back to
        ``"paper"``.
    bin_s : float
        Width of the time bins that turn ranges taken on the move into virtual beacons.
    """

    name = "mds"
    paper = "Bardella et al. 2012 §3.2 eq. (3), (5)-(7); Costa et al. 2006 (dwMDS)"
    _internode = False

    def __init__(
        self,
        weighting: Weighting = "inverse-variance",
        pth_dbm: float = DEFAULT_PTH_DBM,
        eps: float = 1e-6,
        max_iter: int = 500,
        prior_weight: float = 0.0,
        init: Literal["paper", "multilateration"] | np.ndarray = "paper",
        bin_s: float = 5.0,
    ) -> None:
        if weighting not in _WEIGHTINGS:
            raise MappingError(f"{self.name}: weighting must be one of {_WEIGHTINGS}, got {weighting!r}")
        if not np.isfinite(pth_dbm) or pth_dbm == 0:
            raise MappingError(f"{self.name}: pth_dbm must be finite and non-zero, got {pth_dbm!r}")
        if not (np.isfinite(eps) and eps >= 0):
            raise MappingError(f"{self.name}: eps must be >= 0, got {eps!r}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise MappingError(f"{self.name}: max_iter must be a positive integer, got {max_iter!r}")
        if not (np.isfinite(prior_weight) and prior_weight >= 0):
            raise MappingError(f"{self.name}: prior_weight must be >= 0, got {prior_weight!r}")
        if not (np.isfinite(bin_s) and bin_s > 0):
            raise MappingError(f"{self.name}: bin_s must be > 0, got {bin_s!r}")
        if isinstance(init, str):
            if init not in ("paper", "multilateration"):
                raise MappingError(
                    f"{self.name}: init must be 'paper', 'multilateration' or an (n, 2) array, got {init!r}"
                )
        else:
            init = np.asarray(init, float)
            if init.ndim != 2 or init.shape[1] != 2:
                raise MappingError(f"{self.name}: init array must be (n, 2), got shape {init.shape}")
        self.weighting = weighting
        self.pth_dbm = float(pth_dbm)
        self.eps = float(eps)
        self.max_iter = int(max_iter)
        self.prior_weight = float(prior_weight)
        self.init = init
        self.bin_s = float(bin_s)

    def _sweep_kind(self) -> Sweep:
        return getattr(self, "sweep", "gauss-seidel")

    # -- weights ---------------------------------------------------------------------------
    def _weights(self, d: np.ndarray, rssi: np.ndarray, var: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, int]:
        """Weights for ranges ``d`` (NaN: missing) with scale ``h`` per row; (weights, #fallback)."""
        have = np.isfinite(d)
        if self.weighting == "inverse-variance":
            w = np.where(have, 1.0 / np.where(have, var, 1.0), 0.0)
            return w, 0
        costa = weight_costa(np.where(have, d, 0.0), h[:, None])
        if self.weighting == "costa":
            return np.where(have, costa, 0.0), 0
        fin = have & np.isfinite(rssi)
        w = np.where(fin, weight_paper(np.where(fin, rssi, 0.0), self.pth_dbm), costa)
        return np.where(have, w, 0.0), int(np.sum(have & ~fin))

    def _locate(self, obs: Observations) -> MapResult:
        n = obs.n_objects
        vb = virtual_beacons(obs, self.bin_s)
        d_ob = vb.range_m
        if self._internode:
            if len(obs.object_ranges) == 0:
                raise MappingError(
                    f"{self.name}: the observations carry no object-object ranges "
                    "(obs.object_ranges is empty); use 'mds' or supply ObjectRanges"
                )
            d_oo, rssi_oo, var_oo = _object_pairs(obs)
        else:
            d_oo = np.full((n, n), np.nan)
            rssi_oo = var_oo = d_oo
        h = np.max(np.where(np.isfinite(d_ob), d_ob, 0.0), axis=1, initial=0.0)
        h = np.maximum(h, np.max(np.where(np.isfinite(d_oo), d_oo, 0.0), axis=1, initial=0.0))
        w_ob, fb1 = self._weights(d_ob, vb.rssi_dbm, vb.var_m2, h)
        w_oo, fb2 = self._weights(d_oo, rssi_oo, var_oo, h)
        w_oo = 0.5 * (w_oo + w_oo.T)  # the Costa weight uses each end's own h
        positive = np.concatenate([w_ob[w_ob > 0], w_oo[w_oo > 0]])
        if not len(positive):
            raise MappingError(f"{self.name}: every range got a zero weight (check pth_dbm and the RSSI values)")
        scale = float(np.mean(positive))
        w_ob, w_oo = w_ob / scale, w_oo / scale

        has_beacon = (w_ob > 0).any(axis=1)
        placed = _component_with_beacons(has_beacon, w_oo) if self._internode else has_beacon
        n_links = (w_ob > 0).sum(axis=1) + (w_oo > 0).sum(axis=1)

        method = self.init if isinstance(self.init, str) else "paper"
        theta0, n_fallback = mds_initial_guess(
            vb.positions,
            d_ob,
            w_ob,
            vb.rssi_dbm,
            d_oo if self._internode else None,
            w_oo if self._internode else None,
            method,
        )
        if not isinstance(self.init, str):
            if self.init.shape != (n, 2):
                raise MappingError(f"{self.name}: init array has shape {self.init.shape}, expected ({n}, 2)")
            given = np.all(np.isfinite(self.init), axis=1)
            theta0[given] = self.init[given]

        ip = np.flatnonzero(placed)
        kw: dict[str, Any] = {}
        if self._internode:
            kw = {"d_oo": d_oo[np.ix_(ip, ip)], "w_oo": w_oo[np.ix_(ip, ip)]}
        r = None
        if self.prior_weight > 0:
            r = self.prior_weight * (2.0 * w_ob[ip].sum(axis=1) + w_oo[np.ix_(ip, ip)].sum(axis=1))
            kw.update(prior=theta0[ip], r=r)
        args = (vb.positions, d_ob[ip], w_ob[ip])
        theta, hist = mds_iterate(
            theta0[ip], *args, eps=self.eps, max_iter=self.max_iter, sweep=self._sweep_kind(), **kw
        )
        cov_kw = dict(kw)
        cov_kw["var_ob"] = vb.var_m2[ip]
        if self._internode:
            cov_kw["var_oo"] = var_oo[np.ix_(ip, ip)]
        cov_p = mds_covariance(theta, *args, **cov_kw)

        positions = np.full((n, 2), np.nan)
        covariances = np.full((n, 2, 2), np.nan)
        positions[ip] = theta
        covariances[ip] = cov_p
        ids = obs.object_ids
        info: dict[str, Any] = {
            "iterations": len(hist) - 1,
            "stress": [float(hist[0]), float(hist[-1])],
            "weighting": self.weighting,
            "init": method if isinstance(self.init, str) else "given",
            "n_beacons": vb.n_beacons,
            "unplaced": [ids[i] for i in np.flatnonzero(~placed)],
            "underdetermined": [ids[i] for i in np.flatnonzero(placed & (n_links < 3))],
        }
        if self.weighting == "paper":
            info["weight_fallback"] = fb1 + fb2 // 2
        if method == "multilateration":
            info["init_fallback"] = n_fallback
        return self._dead_reckoning_result(obs, positions, covariances, info=info)


class MdsInternode(WeightedMds):
    """MDS Internode (eq. 4): :class:`WeightedMds` plus the object-object ranges.

    Parameters
    ----------
    weighting, pth_dbm, eps, max_iter, prior_weight, init, bin_s
        As in :class:`WeightedMds`; the weights of object-object pairs come from their own
        RSSI, ranges or variances the same way.
    sweep : {"gauss-seidel", "jacobi"}
        ``"gauss-seidel"``: the paper's per-object update (5)-(7); ``"jacobi"``: the
        vectorised SMACOF Guttman transform (see :func:`mds_iterate`). Both never increase
        the stress.

    Notes
    -----
    ``obs.object_ranges`` must not be empty. Objects with no robot range but object-object
    ranges that tie them to placed objects are mapped too.
    """

    name = "mds-internode"
    paper = "Bardella et al. 2012 §3.2 eq. (4)-(7); Costa et al. 2006 (dwMDS)"
    _internode = True

    def __init__(
        self,
        weighting: Weighting = "inverse-variance",
        pth_dbm: float = DEFAULT_PTH_DBM,
        eps: float = 1e-6,
        max_iter: int = 500,
        prior_weight: float = 0.0,
        init: Literal["paper", "multilateration"] | np.ndarray = "paper",
        bin_s: float = 5.0,
        sweep: Sweep = "gauss-seidel",
    ) -> None:
        super().__init__(weighting, pth_dbm, eps, max_iter, prior_weight, init, bin_s)
        if sweep not in _SWEEPS:
            raise MappingError(f"{self.name}: sweep must be one of {_SWEEPS}, got {sweep!r}")
        self.sweep = sweep


register(WeightedMds)
register(MdsInternode)
